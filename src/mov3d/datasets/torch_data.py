"""torch Datasets over mov3d dataset folders.

Every item is a dict: ``frames`` (T, 1, S, S) float in [0, 1], ``audio`` (T, 1, S, S) (the log-mel
patches zero-padded; S and the patch settings come from the dataset's
:class:`~mov3d.datasets.inputs.InputSpec`: 84 and 64×25 by default), ``voxels`` (N, N, N) float {0, 1},
``material`` () long, plus ``sample``, ``category`` and ``occluded`` (the object is partly hidden in some
frame of the window).

- :class:`SceneDataset`: per tracked object, windows of ``window`` frames (default 10) taken with
  frame strides 1, 2 and 3 (the paper's augmentation), from ground-truth boxes; optional crop jitter
  (random shift of the crop) when ``augment`` is on, and with ``augment="strong"`` also a random zoom
  and the look of the picture changed (gain, offset, gamma, noise; :func:`strong_augment`).
- :class:`SingleViewDataset`: per shape, ``views`` views (1..V) each with the impact sound paired
  with it in the sample's meta; with ``augment`` on, the views are a random ordered choice of the
  sample's V views (and their paired hits), shifted by the same crop jitter.

Random augmentation is a function of ``(seed, epoch key, item index)``: the trainer calls
``set_epoch`` before each epoch, so a resumed run draws exactly what an uninterrupted one draws.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mov3d.datasets.inputs import InputSpec, crops_from_uint8
from mov3d.errors import MovError, ParameterError
from mov3d.shapes.grid import to_frame


def read_manifest(root: str | Path) -> dict:
    """A dataset folder's manifest, checked: a JSON object whose ``kind`` is a string, ``n`` a count,
    ``config`` an object and ``splits`` maps plain sample names (never a path out of the folder) to
    train/val/test. A folder without one is not a mov3d dataset; anything else is a clear error."""
    from mov3d.fileio import check_name, read_json

    path = Path(root) / "manifest.json"
    if not path.exists():
        raise MovError(f"{root} is not a mov3d dataset (no manifest.json); make one with `mov3d synth`")
    manifest = read_json(path, "dataset manifest")
    if not isinstance(manifest, dict):
        raise MovError(f"{path} is not a dataset manifest (a JSON object is expected)")
    if not isinstance(manifest.get("kind"), str):
        raise MovError(f"{path}: 'kind' must be a string (scenes, single or bank)")
    n = manifest.get("n", 0)
    if isinstance(n, bool) or not isinstance(n, int) or n < 0:
        raise MovError(f"{path}: 'n' must be a non-negative integer, got {n!r}")
    if not isinstance(manifest.get("config", {}), dict):
        raise MovError(f"{path}: 'config' must be an object")
    splits = manifest.get("splits")
    if not isinstance(splits, dict):
        raise MovError(f"{path}: 'splits' must map sample names to train/val/test")
    for name, split in splits.items():
        check_name(name, f"{path}: sample")
        if split not in ("train", "val", "test"):
            raise MovError(f"{path}: sample {name} has split {split!r}, not train/val/test")
    return manifest


def read_meta(sample: str | Path, kind: str | None = None) -> dict:
    """A sample's ``meta.json``, checked where the datasets rely on it: an object, ``n_frames`` a
    plausible count, every object named plainly (its files are ``sources/NAME.wav``, ``voxels/NAME.npz``).
    ``kind="scenes"`` also checks what :class:`SceneDataset` reads of each object: ``in_view`` (one
    bool per frame), ``visible_fraction`` (one number in [0, 1] per frame, optional), ``category`` (a
    string) and ``material_id`` (an integer, optional)."""
    from mov3d.fileio import check_name, read_json

    path = Path(sample) / "meta.json"
    meta = read_json(path, "sample meta.json")
    if not isinstance(meta, dict):
        raise MovError(f"{path} is not a sample's meta.json (a JSON object is expected)")
    if kind == "scenes" and not {"n_frames", "objects"} <= set(meta):
        raise MovError(f"{path}: a scene's meta.json needs 'n_frames' and 'objects'")
    n_frames = meta.get("n_frames", 0)
    if isinstance(n_frames, bool) or not isinstance(n_frames, int) or not 0 <= n_frames <= 10**6:
        raise MovError(f"{path}: n_frames must be an integer in [0, 10^6], got {n_frames!r}")
    objects = meta.get("objects", [])
    if not isinstance(objects, list) or not all(isinstance(o, dict) for o in objects):
        raise MovError(f"{path}: 'objects' must be a list of objects")
    for obj in objects:
        check_name(obj.get("name"), f"{path}: object")
    if kind == "scenes":
        for obj in objects:
            where = f"{path}: object {obj['name']}"
            in_view = obj.get("in_view")
            if not isinstance(in_view, list) or len(in_view) != n_frames or not all(isinstance(v, bool)
                                                                                     for v in in_view):
                raise MovError(f"{where}: 'in_view' must be {n_frames} true/false values")
            visible = obj.get("visible_fraction", [1.0] * n_frames)
            if not isinstance(visible, list) or len(visible) != n_frames or not all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v <= 1 for v in visible):
                raise MovError(f"{where}: 'visible_fraction' must be {n_frames} numbers in [0, 1]")
            if not isinstance(obj.get("category", ""), str):
                raise MovError(f"{where}: 'category' must be a string")
            mid = obj.get("material_id", 0)
            if isinstance(mid, bool) or not isinstance(mid, int) or mid < 0:
                raise MovError(f"{where}: 'material_id' must be a non-negative integer")
    return meta


CACHE_BYTES = 3 << 30
"""Decoded scene samples a :class:`SceneDataset` keeps in memory (bytes; least recently used out): a 3 s
object is ~1 MB, so 3 GiB holds the ~1,600 training scenes of a 2,000-scene set, read from disk once
rather than once per epoch (with 256 samples, as before, an epoch over 1,100 scenes missed ~80% of its
reads, and a miss costs ~20 ms of decompression: more than the tiny model's step)."""


def _manifest(root: Path, kind: str) -> dict:
    manifest = read_manifest(root)
    if manifest.get("kind") != kind:
        raise MovError(f"{root} holds a '{manifest.get('kind')}' dataset, not '{kind}'")
    return manifest


def _samples(root: Path, manifest: dict, split: str | None, max_samples: int = 0) -> list[str]:
    """The finished samples of ``split`` in name order; the first ``max_samples`` of them when set (so
    that smaller subsets are nested in larger ones: a learning curve's data sizes)."""
    names = [n for n, s in sorted(manifest["splits"].items()) if split in (None, s) and (root / n).is_dir()]
    if not names:
        raise MovError(f"{root} has no finished samples in split {split!r}")
    return names[:max_samples] if max_samples > 0 else names


AUGMENTS = ("none", "shift", "strong")
"""Training augmentation of the crops: none; ``shift`` (``True``): up to 4 px, the same for every frame of an
item; ``strong``: that, a zoom of 0.85-1.15 and a random look (:func:`strong_augment`)."""


def augment_mode(augment: bool | str) -> str:
    """``augment`` (a bool, as before, or one of :data:`AUGMENTS`) as one of :data:`AUGMENTS`."""
    if augment is True or augment is False:
        return "shift" if augment else "none"
    if augment not in AUGMENTS:
        raise ParameterError(f"augment must be one of {', '.join(AUGMENTS)}, got {augment!r}")
    return augment


def strong_augment(crops: np.ndarray, rng: np.random.Generator, *, zoom: tuple[float, float] = (0.85, 1.15),
                   max_shift: float = 6.0) -> np.ndarray:
    """(T, H, W) crops in [0, 1], one draw for the whole window (the same object seen through the same
    camera): zoomed about the centre by a factor in ``zoom`` and shifted by up to ``max_shift`` px
    (bilinear; zeros come in, as where a crop leaves the frame), then the look changed: ``gain *
    x^gamma + offset`` with gain 0.6-1.4, gamma 0.67-1.5 (log-uniform), offset ±0.15, plus Gaussian
    noise of σ up to 0.03 per pixel, clipped to [0, 1]. Colour no longer tells the material, so why
    should brightness: the network has to read shape."""
    from scipy.ndimage import affine_transform

    crops = np.asarray(crops, np.float32)
    t, h, w = crops.shape
    scale = rng.uniform(*zoom)
    shift = rng.uniform(-max_shift, max_shift, size=2)
    centre = np.array([(h - 1) / 2, (w - 1) / 2])
    # output pixel p samples input (p - centre - shift) / scale + centre
    offset = centre - (centre + shift) / scale
    out = np.empty_like(crops)
    for c, o in zip(crops, out, strict=True):
        affine_transform(c, np.full(2, 1 / scale), offset=offset, output=o, order=1, mode="constant", cval=0.0)
    gain, offset_v = np.float32(rng.uniform(0.6, 1.4)), np.float32(rng.uniform(-0.15, 0.15))
    gamma = np.float32(np.exp(rng.uniform(np.log(0.67), np.log(1.5))))
    np.clip(out, 0.0, 1.0, out=out)
    np.power(out, gamma, out=out)
    out *= gain
    out += offset_v
    out += rng.standard_normal(out.shape, dtype=np.float32) * np.float32(rng.uniform(0.0, 0.03))
    return np.clip(out, 0.0, 1.0, out=out)


def _augmented(crops: np.ndarray, mode: str, rng: np.random.Generator) -> np.ndarray:
    if mode == "strong":
        return strong_augment(crops, rng)
    return _jitter(crops, rng) if mode == "shift" else crops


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
                 strides: tuple[int, ...] = (1, 2, 3), augment: bool | str = False, seed: int = 0,
                 spec: InputSpec | None = None, max_samples: int = 0, mix_audio: float = 0.0):
        self.root = Path(root)
        self.spec = spec or InputSpec()
        self.manifest = _manifest(self.root, "scenes")
        if not 0.0 <= float(mix_audio) <= 1.0:
            raise ParameterError(f"mix_audio must be a probability in [0, 1], got {mix_audio!r}")
        self.mix_audio = float(mix_audio)
        self.augment = augment_mode(augment)
        self.window, self.strides, self.seed = window, strides, seed
        self.epoch_key: tuple[int, ...] = (0,)
        self.cache_bytes = CACHE_BYTES  # preprocessed samples kept in memory, least recently used out
        self.items: list[tuple[str, int, int, int]] = []  # (sample, object, start, stride)
        self.categories: dict[tuple[str, int], str] = {}
        self.visible: dict[tuple[str, int], np.ndarray] = {}
        for name in _samples(self.root, self.manifest, split, max_samples):
            meta = read_meta(self.root / name, kind="scenes")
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
        self._cached_bytes = 0

    def __len__(self) -> int:
        return len(self.items)

    def set_epoch(self, *key: int) -> None:
        """Key the augmentation draws of the coming epoch (e.g. ``(stage, epoch)``)."""
        self.epoch_key = tuple(int(k) for k in key)

    def _arrays(self, name: str) -> dict:
        from mov3d.datasets.preprocess import scene_arrays

        if name not in self._cache:
            arrays = scene_arrays(self.root / name, spec=self.spec)
            if self.mix_audio > 0:
                from mov3d.datasets.preprocess import scene_mix_arrays

                arrays = {**arrays, "mix": scene_mix_arrays(self.root / name, spec=self.spec)["patches"]}
            size = sum(a.nbytes for a in arrays.values())
            while self._cache and self._cached_bytes + size > self.cache_bytes:  # least recently used out
                self._cached_bytes -= sum(a.nbytes for a in self._cache.pop(next(iter(self._cache))).values())
            self._cache[name] = arrays
            self._cached_bytes += size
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
        if self.augment != "none":
            crops = _augmented(crops, self.augment, _item_rng(self.seed, self.epoch_key, index))
        patches = arrays["patches"][k, idx]
        # the mix instead of the object's own sound (what a user's video gives), drawn apart from the crops' draws
        if self.mix_audio > 0 and _item_rng(self.seed, (*self.epoch_key, 1), index).random() < self.mix_audio:
            patches = arrays["mix"][idx]
        audio = pad_to_image(patches.astype(np.float32), self.spec.crop_size)
        return {"frames": torch.from_numpy(crops[:, None]), "audio": torch.from_numpy(audio[:, None]),
                "voxels": torch.from_numpy(to_frame(arrays["voxels"][k], self.spec.target_frame).astype(np.float32)),
                "material": torch.tensor(int(arrays["materials"][k])), "sample": name,
                "category": self.categories[name, k],
                "occluded": bool(self.visible[name, k][idx].min(initial=1.0) < 0.9)}  # partly hidden in the window


class SingleViewDataset:
    """Views of a single-view dataset with their paired impact sounds (preprocessed once per sample,
    :func:`mov3d.datasets.preprocess.single_arrays`)."""

    def __init__(self, root: str | Path, split: str | None = "train", *, views: int = 1, augment: bool | str = False,
                 seed: int = 0, spec: InputSpec | None = None, max_samples: int = 0):
        self.root = Path(root)
        self.spec = spec or InputSpec()
        self.manifest = _manifest(self.root, "single")
        self.views, self.augment, self.seed = views, augment_mode(augment), seed
        self.epoch_key: tuple[int, ...] = (0,)
        self.names = _samples(self.root, self.manifest, split, max_samples)
        self.categories = {}
        for name in self.names:
            meta = read_meta(self.root / name)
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
        if self.augment != "none":
            rng = _item_rng(self.seed, self.epoch_key, index)
            chosen = rng.permutation(len(arrays["views"]))[: self.views]
            frames = _augmented(crops_from_uint8(arrays["views"][chosen]), self.augment, rng)
        else:
            chosen = np.arange(self.views)
            frames = crops_from_uint8(arrays["views"][chosen])
        audio = pad_to_image(arrays["patches"][chosen].astype(np.float32), self.spec.crop_size)
        return {"frames": torch.from_numpy(frames[:, None]), "audio": torch.from_numpy(audio[:, None]),
                "voxels": torch.from_numpy(to_frame(arrays["voxels"], self.spec.target_frame).astype(np.float32)),
                "material": torch.tensor(int(arrays["material"])), "sample": name,
                "category": self.categories[name], "occluded": False}


def shape_library(roots, split: str = "train", *, max_samples: int = 0, frame: str = "canonical") -> np.ndarray:
    """The distinct target shapes of ``split`` in the datasets ``roots`` (a folder or a list of them):
    (K, N, N, N) bool, in the order first met (samples in name order, objects in scene order).

    A scene set's objects and a single-view set's shapes count alike; two objects with the same
    occupancy are one entry (a seen-shape set's 40 bank shapes give 40). ``max_samples`` as in the
    datasets: only each root's first that many samples of the split. ``frame``: the target frame the
    shapes are given in (``InputSpec.target_frame``, :func:`mov3d.shapes.grid.to_frame`)."""
    from mov3d.shapes.grid import VoxelGrid

    roots = [roots] if isinstance(roots, (str, Path)) else list(roots)
    shapes: dict[bytes, np.ndarray] = {}
    for root in map(Path, roots):
        manifest = read_manifest(root)
        kind = manifest.get("kind")
        if kind not in ("scenes", "single"):
            raise MovError(f"{root} holds a '{kind}' dataset; a shape library comes from scenes or single-view sets")
        for name in _samples(root, manifest, split, max_samples):
            if kind == "scenes":
                files = [root / name / "voxels" / f"{o['name']}.npz"
                         for o in read_meta(root / name, kind="scenes")["objects"]]
            else:
                files = [root / name / "voxels.npz"]
            for path in files:
                occupancy = to_frame(np.asarray(VoxelGrid.load(path).occupancy, bool), frame)
                shapes.setdefault(np.packbits(occupancy).tobytes() + bytes(occupancy.shape), occupancy)
    if not shapes:
        raise MovError(f"{', '.join(map(str, roots))}: no shapes in split {split!r}")
    sizes = {s.shape for s in shapes.values()}
    if len(sizes) > 1:
        raise MovError(f"the shapes of {', '.join(map(str, roots))} have several grid sizes {sorted(sizes)}")
    return np.stack(list(shapes.values()))
