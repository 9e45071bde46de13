"""Voxel metrics for batches of grids, in numpy and in torch.

IoU of a predicted occupancy probability ``p`` against a binary target at threshold ``t``: the
prediction is ``p >= t`` (the paper thresholds at 0.3 and 0.4; choose ``t`` on validation data), and

    IoU = |pred ∧ target| / |pred ∨ target|,

with IoU = 1 when both are empty (nothing to find, nothing predicted).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mov3d.errors import ParameterError

PAPER_THRESHOLDS = (0.3, 0.4)


def _thresholds(thresholds: float | Sequence[float]) -> list[float]:
    ts = [float(thresholds)] if np.isscalar(thresholds) else [float(t) for t in thresholds]
    if not ts or any(not 0.0 <= t <= 1.0 for t in ts):
        raise ParameterError(f"thresholds must be in [0, 1], got {thresholds!r}")
    return ts


def voxel_iou(pred, target, thresholds: float | Sequence[float] = 0.5):
    """Intersection over union per grid and per threshold.

    Args:
        pred: occupancy probabilities in [0, 1] (or bools), shape (B, N, N, N) or (N, N, N);
            a numpy array or a torch tensor.
        target: ground-truth occupancy (bool or 0/1), the same shape.
        thresholds: one threshold or a sequence of K.

    Returns:
        IoU of shape (B, K) (numpy in, numpy out; torch in, torch out on pred's device), float64 for
        numpy, float32 for torch. A single grid gives shape (1, K).
    """
    ts = _thresholds(thresholds)
    if type(pred).__module__.startswith("torch"):
        return _voxel_iou_torch(pred, target, ts)
    pred = np.asarray(pred)
    target = np.asarray(target)
    if pred.shape != target.shape:
        raise ParameterError(f"pred and target shapes differ: {pred.shape} vs {target.shape}")
    if pred.ndim == 3:
        pred, target = pred[None], target[None]
    if pred.ndim != 4:
        raise ParameterError(f"expected grids of shape (B, N, N, N), got {pred.shape}")
    b = pred.shape[0]
    flat_p = pred.reshape(b, -1).astype(np.float64)
    flat_t = target.reshape(b, -1).astype(bool)
    out = np.empty((b, len(ts)))
    for k, t in enumerate(ts):
        occ = flat_p >= t
        inter = np.count_nonzero(occ & flat_t, axis=1)
        union = np.count_nonzero(occ | flat_t, axis=1)
        out[:, k] = np.where(union > 0, inter / np.maximum(union, 1), 1.0)
    return out


def _voxel_iou_torch(pred, target, ts: list[float]):
    import torch

    target = torch.as_tensor(target, device=pred.device)
    if pred.shape != target.shape:
        raise ParameterError(f"pred and target shapes differ: {tuple(pred.shape)} vs {tuple(target.shape)}")
    if pred.dim() == 3:
        pred, target = pred[None], target[None]
    if pred.dim() != 4:
        raise ParameterError(f"expected grids of shape (B, N, N, N), got {tuple(pred.shape)}")
    b = pred.shape[0]
    flat_p = pred.reshape(b, -1).float()
    flat_t = target.reshape(b, -1).bool()
    cols = []
    for t in ts:
        occ = flat_p >= t
        inter = (occ & flat_t).sum(1).float()
        union = (occ | flat_t).sum(1).float()
        cols.append(torch.where(union > 0, inter / union.clamp_min(1), torch.ones_like(union)))
    return torch.stack(cols, dim=1)
