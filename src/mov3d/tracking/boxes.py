"""Axis-aligned boxes ``[x0, y0, x1, y1]`` in pixels (end exclusive, as in ``meta.json``): IoU,
non-maximum suppression, SSD anchors and their box encoding."""

from __future__ import annotations

import numpy as np


def box_area(boxes: np.ndarray) -> np.ndarray:
    b = np.asarray(boxes, np.float64).reshape(-1, 4)
    return np.clip(b[:, 2] - b[:, 0], 0, None) * np.clip(b[:, 3] - b[:, 1], 0, None)


def intersection_matrix(a, b) -> np.ndarray:
    """(len(a), len(b)) areas of the pairwise intersections."""
    a = np.asarray(a, np.float64).reshape(-1, 4)
    b = np.asarray(b, np.float64).reshape(-1, 4)
    x0 = np.maximum(a[:, None, 0], b[None, :, 0])
    y0 = np.maximum(a[:, None, 1], b[None, :, 1])
    x1 = np.minimum(a[:, None, 2], b[None, :, 2])
    y1 = np.minimum(a[:, None, 3], b[None, :, 3])
    return np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)


def iou_matrix(a, b) -> np.ndarray:
    """(len(a), len(b)) intersection over union; an empty box has IoU 0 with everything."""
    a = np.asarray(a, np.float64).reshape(-1, 4)
    b = np.asarray(b, np.float64).reshape(-1, 4)
    inter = intersection_matrix(a, b)
    union = box_area(a)[:, None] + box_area(b)[None, :] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1), 0.0)


def nms(boxes, scores, iou_threshold: float = 0.45, max_out: int = 50) -> np.ndarray:
    """Indices of the boxes kept by greedy non-maximum suppression, highest score first."""
    boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
    order = np.argsort(-np.asarray(scores, np.float64), kind="stable")
    keep: list[int] = []
    while order.size and len(keep) < max_out:
        i = int(order[0])
        keep.append(i)
        if order.size == 1:
            break
        overlap = iou_matrix(boxes[i:i + 1], boxes[order[1:]])[0]
        order = order[1:][overlap <= iou_threshold]
    return np.array(keep, np.int64)


def is_empty(box) -> bool:
    x0, y0, x1, y1 = box
    return x1 <= x0 or y1 <= y0


def make_anchors(image_size: int, strides: tuple[int, ...], sizes: tuple[tuple[float, ...], ...],
                 aspects: tuple[float, ...] = (1.0, 0.5, 2.0)) -> np.ndarray:
    """SSD anchors (A, 4) as ``[cx, cy, w, h]`` in pixels of an ``image_size`` square input: for
    each feature map (one per stride), each cell, each size (fraction of the image) and aspect
    (w/h). Ordered map by map, row-major cells, then size, then aspect (the heads' order)."""
    out = []
    for stride, scale_sizes in zip(strides, sizes, strict=True):
        n = image_size // stride
        centres = (np.arange(n) + 0.5) * stride
        cy, cx = np.meshgrid(centres, centres, indexing="ij")
        shapes = [(s * image_size * np.sqrt(a), s * image_size / np.sqrt(a)) for s in scale_sizes for a in aspects]
        cell = np.stack([cx.ravel(), cy.ravel()], 1)
        block = np.concatenate([np.repeat(cell, len(shapes), 0),
                                np.tile(np.array(shapes), (len(cell), 1))], 1)
        out.append(block)
    return np.concatenate(out).astype(np.float32)


VARIANCES = (0.1, 0.2)


def encode(boxes: np.ndarray, anchors: np.ndarray) -> np.ndarray:
    """Corner boxes (A, 4) -> SSD regression targets relative to their anchors (A, 4)."""
    b = np.asarray(boxes, np.float64)
    w = np.maximum(b[:, 2] - b[:, 0], 1e-3)
    h = np.maximum(b[:, 3] - b[:, 1], 1e-3)
    cx, cy = b[:, 0] + w / 2, b[:, 1] + h / 2
    a = anchors.astype(np.float64)
    return np.stack([(cx - a[:, 0]) / a[:, 2] / VARIANCES[0], (cy - a[:, 1]) / a[:, 3] / VARIANCES[0],
                     np.log(w / a[:, 2]) / VARIANCES[1], np.log(h / a[:, 3]) / VARIANCES[1]], 1).astype(np.float32)


def decode(deltas: np.ndarray, anchors: np.ndarray) -> np.ndarray:
    """Inverse of :func:`encode`: regression outputs (A, 4) -> corner boxes (A, 4)."""
    d = np.asarray(deltas, np.float64)
    a = anchors.astype(np.float64)
    cx = a[:, 0] + d[:, 0] * VARIANCES[0] * a[:, 2]
    cy = a[:, 1] + d[:, 1] * VARIANCES[0] * a[:, 3]
    w = a[:, 2] * np.exp(np.clip(d[:, 2] * VARIANCES[1], -8, 8))
    h = a[:, 3] * np.exp(np.clip(d[:, 3] * VARIANCES[1], -8, 8))
    return np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], 1)


def corners(anchors: np.ndarray) -> np.ndarray:
    a = np.asarray(anchors, np.float64)
    return np.stack([a[:, 0] - a[:, 2] / 2, a[:, 1] - a[:, 3] / 2, a[:, 0] + a[:, 2] / 2, a[:, 1] + a[:, 3] / 2], 1)
