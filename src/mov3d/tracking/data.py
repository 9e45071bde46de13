"""Training data for the detector: every frame of a scene dataset, resized to the detector's input,
with the mix's log-mel patch at the frame's time and the visible ground-truth boxes. Preprocessed
once per scene into ``ROOT/.preprocess/<key>/<scene>.npz`` (see :mod:`mov3d.datasets.preprocess`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mov3d.errors import MovError


def detector_arrays(sample: Path, size: int) -> dict:
    """frames (F, size, size, 3) uint8, patches (F, 64, 25) float16, boxes (F, n_obj, 4) float32 in
    input pixels (empty boxes are zeros), from one scene sample (cached)."""
    from mov3d.acoustics.wav import read_wav
    from mov3d.datasets.preprocess import cached_arrays
    from mov3d.scenes.video import VideoReader
    from mov3d.tracking.audio import clip_reference, patches_at
    from mov3d.tracking.detections import prepare_frame

    sample = Path(sample)

    def build(meta: dict) -> dict:
        reader = VideoReader(sample / "video.mp4")
        frames, times = [], []
        for t, rgb in reader.frames():
            frames.append(prepare_frame(rgb, size))
            times.append(t)
        y, sr = read_wav(sample / "audio.wav")
        patches = patches_at(y, sr, times, clip_reference(y, sr))
        sx, sy = size / meta["config"]["width"], size / meta["config"]["height"]
        boxes = np.zeros((len(frames), len(meta["objects"]), 4), np.float32)
        for k, obj in enumerate(meta["objects"]):
            for f, b in enumerate(obj["boxes"][: len(frames)]):
                if b[2] > b[0] and b[3] > b[1]:
                    boxes[f, k] = (b[0] * sx, b[1] * sy, b[2] * sx, b[3] * sy)
        return {"frames": np.stack(frames), "patches": patches.astype(np.float16), "boxes": boxes}

    return cached_arrays(sample, {"kind": "detector", "size": size}, None, build)


AUGMENTS = ("none", "flip", "strong", "small")
# zoom_and_colour's (zoom range, probability) of each augmentation that zooms: "small" shrinks more frames, and
# further (an object of 40 px becomes 14-40 px in two thirds of the frames), for footage whose objects are small
ZOOMS = {"strong": ((0.6, 1.5), 0.5), "small": ((0.35, 1.3), 0.7)}


def zoom_and_colour(img: np.ndarray, boxes: np.ndarray, rng: np.random.Generator, *, zoom: tuple[float, float] =
                    ZOOMS["strong"][0], p_zoom: float = ZOOMS["strong"][1], min_box_px: float = 2.0,
                    min_kept: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """One (S, S, 3) uint8 training frame and its (n, 4) boxes, zoomed and recoloured.

    With probability ``p_zoom`` the frame is scaled by a factor drawn log-uniformly from ``zoom`` about a
    random point: below 1 it shrinks onto a canvas of its mean colour (SSD's "zoom out", which makes the
    small objects the detector misses), above 1 a window of it fills the frame (objects cut by the window
    keep the part inside it, and are dropped where less than ``min_kept`` of their area or under
    ``min_box_px`` a side is left). Then a brightness, contrast and per-channel gain jitter (±25%, ±25%,
    ±10%). Returns new arrays; the boxes are in the same pixel convention as the input (x0, y0, x1, y1)."""
    import cv2

    size = img.shape[0]
    out_boxes = np.asarray(boxes, np.float32).reshape(-1, 4).copy()
    if rng.random() < p_zoom:
        scale = float(np.exp(rng.uniform(np.log(zoom[0]), np.log(zoom[1]))))
        # the output pixel u shows input pixel (u - t) / scale; t places the scaled frame
        span = size * scale - size  # > 0 zoom in: the scaled frame overhangs; < 0 zoom out: it leaves a margin
        tx, ty = (-rng.uniform(0, span), -rng.uniform(0, span)) if span > 0 else (rng.uniform(0, -span),
                                                                                   rng.uniform(0, -span))
        # boxes: pixel j covers [j, j+1); OpenCV maps pixel centres (j + 0.5 here), hence the half-pixel term
        half = 0.5 * (scale - 1)
        matrix = np.array([[scale, 0, tx + half], [0, scale, ty + half]], np.float32)
        fill = tuple(float(c) for c in img.reshape(-1, 3).mean(0))
        img = cv2.warpAffine(np.ascontiguousarray(img), matrix, (size, size), flags=cv2.INTER_LINEAR,
                             borderMode=cv2.BORDER_CONSTANT, borderValue=fill)
        moved = out_boxes * scale + np.array([tx, ty, tx, ty], np.float32)
        clipped = np.clip(moved, 0, size)
        area = (moved[:, 2] - moved[:, 0]) * (moved[:, 3] - moved[:, 1])
        kept_area = (clipped[:, 2] - clipped[:, 0]) * (clipped[:, 3] - clipped[:, 1])
        keep = ((kept_area >= min_kept * np.maximum(area, 1e-9)) & (clipped[:, 2] - clipped[:, 0] >= min_box_px)
                & (clipped[:, 3] - clipped[:, 1] >= min_box_px))
        out_boxes = clipped[keep]
    gain = rng.uniform(0.75, 1.25) * rng.uniform(0.9, 1.1, size=3)
    contrast = rng.uniform(0.75, 1.25)
    x = img.astype(np.float32)
    mean = x.mean()
    x = ((x - mean) * contrast + mean) * gain
    return np.clip(x + 0.5, 0, 255).astype(np.uint8), out_boxes


class DetectionDataset:
    """(scene, kept frame) items of a scene dataset split: image (3, S, S) float, audio (64, 25), anchor
    labels (A,) and targets (A, 4). ``augment``: ``"flip"`` (or True) random horizontal flips; ``"strong"``
    flips and :func:`zoom_and_colour` (SSD's zoom out/in, colour jitter); ``"small"`` the same, zoomed out
    more often and further (:data:`ZOOMS`); ``"none"`` (or False) none.
    ``frame_step``: every k-th frame only (neighbouring frames are nearly the same picture)."""

    def __init__(self, root: str | Path, split: str = "train", *, size: int = 128, augment: bool | str = False,
                 seed: int = 0, min_box_px: float = 2.0, frame_step: int = 1):
        from mov3d.datasets.torch_data import _manifest, _samples
        from mov3d.tracking.boxes import make_anchors
        from mov3d.tracking.detector import ASPECTS, SIZES, STRIDES

        self.root = Path(root)
        manifest = _manifest(self.root, "scenes")
        self.names = _samples(self.root, manifest, split)
        augment = {True: "flip", False: "none"}.get(augment, augment)
        if augment not in AUGMENTS:
            raise MovError(f"unknown detector augmentation {augment!r}; choose one of {', '.join(AUGMENTS)}")
        self.size, self.augment, self.seed, self.min_box_px = size, augment, seed, min_box_px
        self.anchors = make_anchors(size, STRIDES, SIZES, ASPECTS)
        # only every frame_step-th frame is kept in memory (the whole seen-shape set at every frame would
        # be ~7 GB); items index the kept frames
        self.arrays = {name: {k: np.ascontiguousarray(v[::frame_step])
                              for k, v in detector_arrays(self.root / name, size).items()} for name in self.names}
        self.items = [(name, j) for name in self.names for j in range(len(self.arrays[name]["frames"]))]
        if not self.items:
            raise MovError(f"{root}: no frames in split {split!r}")
        self.epoch_key: tuple[int, ...] = (0,)

    def __len__(self) -> int:
        return len(self.items)

    def set_epoch(self, *key: int) -> None:
        self.epoch_key = tuple(int(k) for k in key)

    def gt_boxes(self, index: int) -> np.ndarray:
        name, f = self.items[index]
        b = self.arrays[name]["boxes"][f]
        keep = ((b[:, 2] - b[:, 0]) >= self.min_box_px) & ((b[:, 3] - b[:, 1]) >= self.min_box_px)
        return b[keep]

    def __getitem__(self, index: int) -> dict:
        import torch

        from mov3d.tracking.detector import match_anchors

        name, f = self.items[index]
        img = self.arrays[name]["frames"][f]
        boxes = self.gt_boxes(index).copy()
        rng = np.random.default_rng([self.seed, *self.epoch_key, index])
        if self.augment != "none" and rng.random() < 0.5:
            img = img[:, ::-1]
            boxes[:, [0, 2]] = self.size - boxes[:, [2, 0]]
        if self.augment in ZOOMS:
            zoom, p_zoom = ZOOMS[self.augment]
            img, boxes = zoom_and_colour(img, boxes, rng, zoom=zoom, p_zoom=p_zoom, min_box_px=self.min_box_px)
        labels, targets = match_anchors(boxes, self.anchors)
        return {"image": torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1).float() / 255.0,
                "audio": torch.from_numpy(self.arrays[name]["patches"][f].astype(np.float32)),
                "labels": torch.from_numpy(labels), "targets": torch.from_numpy(targets)}
