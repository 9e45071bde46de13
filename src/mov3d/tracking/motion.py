"""A cue that needs no training: motion. With a still camera, what moves is foreground.

:class:`MotionProposer` runs OpenCV's MOG2 background subtractor on each frame; the foreground mask
is cleaned (an opening removes speckle: sensor noise, compression flicker; a closing joins an
object's pieces) and each connected blob large enough becomes a box proposal. A textured still
background proposes nothing once the model has seen it — unlike a detector trained on one floor.
The ``motion`` tracker associates these proposals into tracks with the same
:class:`~mov3d.tracking.associate.Associator` as the detector's tracker.

Limits, by design: an object that stops moving fades into the background (its track ends after
the associator's ``max_age``); an object of one flat colour moving slowly shows motion only at its
edges (the aperture problem); a moving camera makes everything foreground — :func:`camera_moves`
tells, and the tracker says so in its notes so that one uses the detector instead.
"""

from __future__ import annotations

import numpy as np


class MotionProposer:
    """Per-frame box proposals ``[x0, y0, x1, y1]`` of moving blobs.

    Args:
        history: frames the background model remembers.
        var_threshold: MOG2's squared Mahalanobis distance for "foreground".
        min_area: the least blob area, as a fraction of the frame.
        warmup: frames the model learns before it proposes (the very first frames are all "new").
        work_side: frames whose shorter side is at least twice this are subtracted at 1/k of their
            size (k the largest integer keeping that side >= ``work_side``; area averaging) and the
            boxes scaled back: a blob of the least area is still ~25 pixels there, and the subtraction
            costs 1/k² (0 or a side larger than the frame: full size).
    """

    WARMUP = 3  # the default warm-up, frames

    def __init__(self, *, history: int = 120, var_threshold: float = 25.0, min_area: float = 0.0015,
                 warmup: int = WARMUP, work_side: int = 128):
        import cv2

        if isinstance(work_side, bool) or not isinstance(work_side, int) or work_side < 0:
            from mov3d.errors import ParameterError

            raise ParameterError(f"work_side must be a whole number of pixels >= 0, got {work_side!r}")
        self.work_side = work_side
        self.cv2 = cv2
        self.subtractor = cv2.createBackgroundSubtractorMOG2(history=history, varThreshold=var_threshold,
                                                             detectShadows=False)
        self.min_area, self.warmup, self.frames = min_area, warmup, 0
        self.foreground_fraction: list[float] = []

    def __call__(self, rgb: np.ndarray) -> np.ndarray:
        """Boxes (k, 4) float in pixels of the moving blobs of this frame (H, W, 3) uint8."""
        cv2 = self.cv2
        full_h, full_w = rgb.shape[:2]
        k = max(1, min(full_h, full_w) // self.work_side) if self.work_side else 1
        if k > 1:
            rgb = cv2.resize(np.ascontiguousarray(rgb), (full_w // k, full_h // k), interpolation=cv2.INTER_AREA)
        # RGB as it is: MOG2 treats the channels alike (one variance per Gaussian), so their order does
        # not matter, and the BGR copy cost a third as much as the subtraction itself
        mask = self.subtractor.apply(np.ascontiguousarray(rgb))
        self.frames += 1
        h, w = mask.shape
        side = max(3, int(round(min(h, w) / 100)) | 1)  # odd kernel, ~1% of the frame
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (side, side))
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, kernel)
        mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, kernel, iterations=2)
        self.foreground_fraction.append(float((mask > 0).mean()))
        if self.frames <= self.warmup:
            return np.zeros((0, 4))
        count, _, stats, _ = cv2.connectedComponentsWithStats((mask > 0).astype(np.uint8), connectivity=8)
        boxes = [[x, y, x + bw, y + bh] for x, y, bw, bh, area in stats[1:count]
                 if area >= self.min_area * h * w]
        boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
        if k > 1:  # back to the frame's pixels (the scaled frame may have lost a last row or column)
            boxes = np.minimum(boxes * k, [full_w, full_h, full_w, full_h])
        return boxes


def camera_moves(foreground_fraction: list[float], *, threshold: float = 0.4, share: float = 0.3) -> bool:
    """Whether a video looks hand-held or panning: in more than ``share`` of its frames more than
    ``threshold`` of the picture is foreground (a still camera with a few objects: a few percent)."""
    fractions = np.asarray(foreground_fraction[3:], np.float64)
    return bool(fractions.size and (fractions > threshold).mean() > share)
