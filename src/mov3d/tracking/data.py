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


class DetectionDataset:
    """(scene, kept frame) items of a scene dataset split: image (3, S, S) float, audio (64, 25), anchor
    labels (A,) and targets (A, 4). ``augment``: random horizontal flips; ``frame_step``: every k-th
    frame only (neighbouring frames are nearly the same picture)."""

    def __init__(self, root: str | Path, split: str = "train", *, size: int = 128, augment: bool = False,
                 seed: int = 0, min_box_px: float = 2.0, frame_step: int = 1):
        from mov3d.datasets.torch_data import _manifest, _samples
        from mov3d.tracking.boxes import make_anchors
        from mov3d.tracking.detector import ASPECTS, SIZES, STRIDES

        self.root = Path(root)
        manifest = _manifest(self.root, "scenes")
        self.names = _samples(self.root, manifest, split)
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
        if self.augment and np.random.default_rng([self.seed, *self.epoch_key, index]).random() < 0.5:
            img = img[:, ::-1]
            boxes[:, [0, 2]] = self.size - boxes[:, [2, 0]]
        labels, targets = match_anchors(boxes, self.anchors)
        return {"image": torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1).float() / 255.0,
                "audio": torch.from_numpy(self.arrays[name]["patches"][f].astype(np.float32)),
                "labels": torch.from_numpy(labels), "targets": torch.from_numpy(targets)}
