"""Metrics (a leaf package): voxel IoU in numpy and torch, and the streaming Accumulator that
training's validation, ``mov3d eval`` and the experiments all report through."""

from mov3d.metrics.accumulate import THRESHOLDS, Accumulator, cases, evaluate_model
from mov3d.metrics.voxel import PAPER_THRESHOLDS, voxel_iou

__all__ = ["THRESHOLDS", "Accumulator", "cases", "evaluate_model", "PAPER_THRESHOLDS", "voxel_iou"]
