"""From dataset samples to network inputs: object crops and aligned spectrogram patches.

Crops follow the paper: the box's contents, grayscale, aspect ratio kept by padding the box to a
square (around its centre, with black outside the frame), resized to 84×84, values in [0, 1].
Audio: one 64×25 log-mel patch per frame (:func:`mov3d.acoustics.spectrogram.frame_patches`) of the
object's own source (the paper's setting), zero-padded to 84×84 when batched.

Single-view samples: every view resized to 84×84 grayscale, and the log-mel patch of the hit paired
with it (:func:`mov3d.acoustics.spectrogram.clip_patch`).

Preprocessed arrays are cached per sample in ``ROOT/.preprocess/<key>/<sample>.npz``, where the key
hashes the preprocessing settings: a change of settings makes a new cache, a sample is decoded once
(an epoch then reads a few small arrays per item instead of decoding video, PNGs and WAVs).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from mov3d.errors import MovError

CROP_SIZE = 84
PREPROCESS_VERSION = 1


def to_gray(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 -> (H, W) float32 in [0, 1] (ITU-R 601 luma)."""
    return (np.asarray(rgb, np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)) / 255.0


def crop_square(gray: np.ndarray, box, size: int = CROP_SIZE) -> np.ndarray:
    """Crop ``box = [x0, y0, x1, y1]`` (pixels, end exclusive) from a (H, W) image, padded to a square
    around the box centre (outside the frame is 0), resized to (size, size). An empty box gives
    zeros."""
    from PIL import Image

    x0, y0, x1, y1 = (int(v) for v in box)
    if x1 <= x0 or y1 <= y0:
        return np.zeros((size, size), np.float32)
    side = max(x1 - x0, y1 - y0)
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    sx0, sy0 = int(np.floor(cx - side / 2)), int(np.floor(cy - side / 2))
    h, w = gray.shape
    square = np.zeros((side, side), np.float32)
    ix0, iy0 = max(sx0, 0), max(sy0, 0)
    ix1, iy1 = min(sx0 + side, w), min(sy0 + side, h)
    square[iy0 - sy0:iy1 - sy0, ix0 - sx0:ix1 - sx0] = gray[iy0:iy1, ix0:ix1]
    img = Image.fromarray(square, mode="F").resize((size, size), Image.BILINEAR)
    return np.clip(np.asarray(img, np.float32), 0.0, 1.0)


def preprocess_key(settings: dict) -> str:
    blob = json.dumps({"version": PREPROCESS_VERSION, **settings}, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:12]


def decode_frames(video: Path) -> np.ndarray:
    """All frames of a video as (F, H, W) float32 grayscale."""
    import av

    try:
        with av.open(str(video)) as container:
            return np.stack([to_gray(f.to_ndarray(format="rgb24")) for f in container.decode(video=0)])
    except (av.FFmpegError, ValueError) as exc:
        raise MovError(f"{video}: cannot decode ({exc})") from None


def cached_arrays(sample: Path, settings: dict, cache_root: Path | None, build) -> dict:
    """The arrays ``build(meta)`` makes from ``sample``, cached under ``<root>/.preprocess/<key of
    settings>/<sample>.npz`` (``root``: ``cache_root`` or the dataset folder)."""
    from mov3d.fileio import atomic_file
    from mov3d.shapes.grid import write_npz

    cache = (cache_root or sample.parent) / ".preprocess" / preprocess_key(settings) / f"{sample.name}.npz"
    if cache.is_file():
        try:
            with np.load(cache) as d:
                return {k: d[k] for k in d.files}
        except (OSError, ValueError, EOFError):  # a damaged cache file is rebuilt, never trusted
            pass
    if not (sample / "meta.json").is_file():
        raise MovError(f"{sample} is not a mov3d sample (no meta.json)")
    arrays = build(json.loads((sample / "meta.json").read_text()))
    with atomic_file(cache) as tmp:
        write_npz(tmp, arrays)
    return arrays


def single_arrays(sample: Path, cache_root: Path | None = None, size: int = CROP_SIZE) -> dict:
    """Views (V, size, size) uint8, the paired hits' log-mel patches (V, 64, 25) float16, voxels
    (N, N, N) bool and the material id of a single-view sample (cached)."""
    from PIL import Image

    from mov3d.acoustics.spectrogram import clip_patch
    from mov3d.acoustics.wav import read_wav
    from mov3d.shapes.grid import VoxelGrid

    sample = Path(sample)

    def build(meta: dict) -> dict:
        views, patches, hits = [], [], {}
        for v, view in enumerate(meta["views"]):
            img = Image.open(sample / "views" / f"{v:02d}.png").convert("L").resize((size, size), Image.BILINEAR)
            views.append(np.asarray(img, np.uint8))
            if view["hit"] not in hits:
                y, sr = read_wav(sample / "audio" / f"hit{view['hit']}.wav")
                hits[view["hit"]] = clip_patch(y, sr=sr).astype(np.float16)
            patches.append(hits[view["hit"]])
        return {"views": np.stack(views), "patches": np.stack(patches),
                "voxels": VoxelGrid.load(sample / "voxels.npz").occupancy,
                "material": np.array(meta["object"]["material_id"], np.int64)}

    return cached_arrays(sample, {"kind": "single", "size": size}, cache_root, build)


def scene_arrays(sample: Path, cache_root: Path | None = None, size: int = CROP_SIZE) -> dict:
    """Per-object crops (n_obj, F, size, size) uint8, audio patches (n_obj, F, 64, 25) float16,
    voxels (n_obj, N, N, N) bool, material ids (n_obj,), from a scene sample (cached)."""
    from mov3d.acoustics.spectrogram import frame_patches
    from mov3d.acoustics.wav import read_wav
    from mov3d.shapes.grid import VoxelGrid

    sample = Path(sample)

    def build(meta: dict) -> dict:
        frames = decode_frames(sample / "video.mp4")
        times = np.arange(len(frames)) / meta["fps"]
        crops, patches, voxels, materials = [], [], [], []
        for obj in meta["objects"]:
            boxes = obj["boxes"][: len(frames)]
            crops.append(np.stack([np.round(crop_square(frames[f], boxes[f], size) * 255).astype(np.uint8)
                                   for f in range(len(boxes))]))
            y, sr = read_wav(sample / "sources" / f"{obj['name']}.wav")
            patches.append(frame_patches(y, times[: len(boxes)], sr=sr).astype(np.float16))
            voxels.append(VoxelGrid.load(sample / "voxels" / f"{obj['name']}.npz").occupancy)
            materials.append(obj["material_id"])
        return {"crops": np.stack(crops), "patches": np.stack(patches), "voxels": np.stack(voxels),
                "materials": np.array(materials, np.int64)}

    return cached_arrays(sample, {"kind": "scene", "size": size}, cache_root, build)
