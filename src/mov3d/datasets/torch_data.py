"""torch Datasets over mov3d dataset folders.

Every item is a dict: ``frames`` (T, 1, S, S) float in [0, 1], ``audio`` (T, 1, S, S) (the log-mel
patches zero-padded; S and the patch settings come from the dataset's
:class:`~mov3d.datasets.inputs.InputSpec`: 84 and 64×25 by default), ``voxels`` (N, N, N) float {0, 1},
``material`` () long, plus ``sample``, ``category`` and ``occluded`` (the object is partly hidden in some
frame of the window).

- :class:`SceneDataset`: per tracked object, windows of ``window`` frames (default 10) taken with
  frame strides 1, 2 and 3 (the paper's augmentation), from ground-truth boxes; optional crop jitter
  (random shift/zoom of the crop) when ``augment`` is on.
- :class:`SingleViewDataset`: per shape, ``views`` views (1..V) each with the impact sound paired
  with it in the sample's meta; with ``augment`` on, the views are a random ordered choice of the
  sample's V views (and their paired hits), shifted by the same crop jitter.

Random augmentation is a function of ``(seed, epoch key, item index)``: the trainer calls
``set_epoch`` before each epoch, so a resumed run draws exactly what an uninterrupted one draws.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mov3d.datasets.inputs import InputSpec, crops_from_uint8
from mov3d.errors import MovError


def read_manifest(root: str | Path) -> dict:
    """A dataset folder's manifest, or a clear error when the folder is not a mov3d dataset."""
    path = Path(root) / "manifest.json"
    if not path.is_file():
        raise MovError(f"{root} is not a mov3d dataset (no manifest.json); make one with `mov3d synth`")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError:
        raise MovError(f"{path} is damaged (not JSON)") from None


def _manifest(root: Path, kind: str) -> dict:
    manifest = read_manifest(root)
    if manifest.get("kind") != kind:
        raise MovError(f"{root} holds a '{manifest.get('kind')}' dataset, not '{kind}'")
    return manifest


def _samples(root: Path, manifest: dict, split: str | None) -> list[str]:
    names = [n for n, s in sorted(manifest["splits"].items()) if split in (None, s) and (root / n).is_dir()]
    if not names:
        raise MovError(f"{root} has no finished samples in split {split!r}")
    return names


def _item_rng(seed: int, epoch_key: tuple[int, ...], index: int) -> np.random.Generator:
    return np.random.default_rng([seed, *epoch_key, index])


def _jitter(crops: np.ndarray, rng: np.random.Generator, max_shift: int = 4) -> np.ndarray:
    """Shift (T, H, W) crops by up to ``max_shift`` px, the same for every frame (zeros come in)."""
    dy, dx = (int(v) for v in rng.integers(-max_shift, max_shift + 1, size=2))
    out = np.zeros_like(crops)
    h, w = crops.shape[1:]
    out[:, max(dy, 0):h + min(dy, 0), max(dx, 0):w + min(dx, 0)] = crops[:, max(-dy, 0):h + min(-dy, 0),
                                                                          max(-dx, 0):w + min(-dx, 0)]
    return out


class SceneDataset:
    """Object-track windows of a scene dataset (a torch ``Dataset``: ``len`` and ``[i]``)."""

    def __init__(self, root: str | Path, split: str | None = "train", *, window: int = 10,
                 strides: tuple[int, ...] = (1, 2, 3), augment: bool = False, seed: int = 0,
                 spec: InputSpec | None = None):
        self.root = Path(root)
        self.spec = spec or InputSpec()
        self.manifest = _manifest(self.root, "scenes")
        self.window, self.strides, self.augment, self.seed = window, strides, augment, seed
        self.epoch_key: tuple[int, ...] = (0,)
        self.cache_samples = 256  # preprocessed samples kept in memory (~1 MB each at 2 s, 3 objects)
        self.items: list[tuple[str, int, int, int]] = []  # (sample, object, start, stride)
        self.categories: dict[tuple[str, int], str] = {}
        self.visible: dict[tuple[str, int], np.ndarray] = {}
        for name in _samples(self.root, self.manifest, split):
            meta = json.loads((self.root / name / "meta.json").read_text())
            n_frames = meta["n_frames"]
            for k, obj in enumerate(meta["objects"]):
                self.categories[name, k] = obj.get("category", "")
                self.visible[name, k] = np.asarray(obj.get("visible_fraction", [1.0] * n_frames), float)
                visible = np.asarray(obj["in_view"], bool)
                for stride in strides:
                    span = (window - 1) * stride + 1
                    for start in range(0, n_frames - span + 1, window * stride // 2 or 1):
                        if visible[start:start + span:stride].mean() >= 0.5:  # mostly in view
                            self.items.append((name, k, start, stride))
        self._cache: dict[str, dict] = {}

    def __len__(self) -> int:
        return len(self.items)

    def set_epoch(self, *key: int) -> None:
        """Key the augmentation draws of the coming epoch (e.g. ``(stage, epoch)``)."""
        self.epoch_key = tuple(int(k) for k in key)

    def _arrays(self, name: str) -> dict:
        from mov3d.datasets.preprocess import scene_arrays

        if name not in self._cache:
            if len(self._cache) >= self.cache_samples:  # least recently used out
                self._cache.pop(next(iter(self._cache)))
            self._cache[name] = scene_arrays(self.root / name, spec=self.spec)
        else:
            self._cache[name] = self._cache.pop(name)  # most recently used last
        return self._cache[name]

    def __getitem__(self, index: int) -> dict:
        import torch

        from mov3d.acoustics.spectrogram import pad_to_image

        name, k, start, stride = self.items[index]
        arrays = self._arrays(name)
        idx = np.arange(start, start + self.window * stride, stride)
        crops = crops_from_uint8(arrays["crops"][k, idx])
        if self.augment:
            crops = _jitter(crops, _item_rng(self.seed, self.epoch_key, index))
        audio = pad_to_image(arrays["patches"][k, idx].astype(np.float32), self.spec.crop_size)
        return {"frames": torch.from_numpy(crops[:, None]), "audio": torch.from_numpy(audio[:, None]),
                "voxels": torch.from_numpy(arrays["voxels"][k].astype(np.float32)),
                "material": torch.tensor(int(arrays["materials"][k])), "sample": name,
                "category": self.categories[name, k],
                "occluded": bool(self.visible[name, k][idx].min(initial=1.0) < 0.9)}  # partly hidden in the window


class SingleViewDataset:
    """Views of a single-view dataset with their paired impact sounds (preprocessed once per sample,
    :func:`mov3d.datasets.preprocess.single_arrays`)."""

    def __init__(self, root: str | Path, split: str | None = "train", *, views: int = 1, augment: bool = False,
                 seed: int = 0, spec: InputSpec | None = None):
        self.root = Path(root)
        self.spec = spec or InputSpec()
        self.manifest = _manifest(self.root, "single")
        self.views, self.augment, self.seed = views, augment, seed
        self.epoch_key: tuple[int, ...] = (0,)
        self.names = _samples(self.root, self.manifest, split)
        self.categories = {}
        for name in self.names:
            meta = json.loads((self.root / name / "meta.json").read_text())
            self.categories[name] = meta.get("object", {}).get("category", "")
        available = int(self.manifest.get("config", {}).get("views", views))
        if not 1 <= views <= available:
            raise MovError(f"{root}: asked for {views} views per item, the samples have {available}")

    def __len__(self) -> int:
        return len(self.names)

    def set_epoch(self, *key: int) -> None:
        """Key the augmentation draws of the coming epoch (e.g. ``(stage, epoch)``)."""
        self.epoch_key = tuple(int(k) for k in key)

    def __getitem__(self, index: int) -> dict:
        import torch

        from mov3d.acoustics.spectrogram import pad_to_image
        from mov3d.datasets.preprocess import single_arrays

        name = self.names[index]
        arrays = single_arrays(self.root / name, spec=self.spec)
        if self.augment:
            rng = _item_rng(self.seed, self.epoch_key, index)
            chosen = rng.permutation(len(arrays["views"]))[: self.views]
            frames = _jitter(crops_from_uint8(arrays["views"][chosen]), rng)
        else:
            chosen = np.arange(self.views)
            frames = crops_from_uint8(arrays["views"][chosen])
        audio = pad_to_image(arrays["patches"][chosen].astype(np.float32), self.spec.crop_size)
        return {"frames": torch.from_numpy(frames[:, None]), "audio": torch.from_numpy(audio[:, None]),
                "voxels": torch.from_numpy(arrays["voxels"].astype(np.float32)),
                "material": torch.tensor(int(arrays["material"])), "sample": name,
                "category": self.categories[name], "occluded": False}
