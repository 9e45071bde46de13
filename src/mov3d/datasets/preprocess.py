"""From dataset samples to network inputs, cached.

Scene samples: per object, every frame's crop and the aligned log-mel patch of the object's own
source (the paper's setting), made by :func:`mov3d.datasets.inputs.object_inputs` — the function
``mov3d reconstruct`` uses too. Single-view samples: every view resized to the crop size, grayscale,
and the log-mel patch of the hit paired with it (:func:`mov3d.datasets.inputs.hit_input`).

Preprocessed arrays are cached per sample in ``ROOT/.preprocess/<key>/<sample>.npz``, where the key
hashes the kind of arrays, the :class:`~mov3d.datasets.inputs.InputSpec` and this module's version: a
change of settings makes a new cache, and a sample is decoded once (an epoch then reads a few small
arrays per item instead of decoding video, PNGs and WAVs).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from mov3d.datasets.inputs import InputSpec, crops_to_uint8, object_inputs, to_gray
from mov3d.errors import MovError

PREPROCESS_VERSION = 2  # 2: arrays made by datasets.inputs under an InputSpec (hashed into the key). Kept at 2
# when silence became 0 (it was 1): only a wholly silent object's patches changed, and generated objects all land
# and ring, so no cached array differs; a rebuild of every cache would buy nothing


def preprocess_key(settings: dict) -> str:
    blob = json.dumps({"version": PREPROCESS_VERSION, **settings}, sort_keys=True).encode()
    return hashlib.sha256(blob).hexdigest()[:12]


def decode_frames(video: Path) -> np.ndarray:
    """All frames of a video as (F, H, W) float32 grayscale."""
    import av

    if not Path(video).is_file():
        raise MovError(f"video not found (or not a regular file): {video}")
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
    if not (sample / "meta.json").exists():
        raise MovError(f"{sample} is not a mov3d sample (no meta.json)")
    from mov3d.datasets.torch_data import read_meta

    arrays = build(read_meta(sample))
    with atomic_file(cache) as tmp:
        write_npz(tmp, arrays)
    return arrays


def single_arrays(sample: Path, cache_root: Path | None = None, spec: InputSpec | None = None) -> dict:
    """Views (V, S, S) uint8, the paired hits' log-mel patches (V, n_mels, n_steps) float16, voxels
    (N, N, N) bool and the material id of a single-view sample (cached; S = ``spec.crop_size``)."""
    from PIL import Image

    from mov3d.acoustics.wav import read_wav
    from mov3d.datasets.inputs import hit_input, view_input
    from mov3d.fileio import read_image
    from mov3d.shapes.grid import VoxelGrid

    sample = Path(sample)
    spec = spec or InputSpec()

    def build(meta: dict) -> dict:
        views, patches, hits = [], [], {}
        for v, view in enumerate(meta["views"]):
            views.append(view_input(Image.fromarray(read_image(sample / "views" / f"{v:02d}.png")), spec))
            if view["hit"] not in hits:
                y, sr = read_wav(sample / "audio" / f"hit{view['hit']}.wav")
                hits[view["hit"]] = hit_input(y, sr, spec)
            patches.append(hits[view["hit"]])
        return {"views": np.stack(views), "patches": np.stack(patches),
                "voxels": VoxelGrid.load(sample / "voxels.npz").occupancy,
                "material": np.array(meta["object"]["material_id"], np.int64)}

    return cached_arrays(sample, {"kind": "single", "inputs": spec.to_dict()}, cache_root, build)


def scene_arrays(sample: Path, cache_root: Path | None = None, spec: InputSpec | None = None) -> dict:
    """Per-object crops (n_obj, F, S, S) uint8, audio patches (n_obj, F, n_mels, n_steps) float16,
    voxels (n_obj, N, N, N) bool, material ids (n_obj,), from a scene sample (cached; S =
    ``spec.crop_size``). Crops and patches are :func:`~mov3d.datasets.inputs.object_inputs` of the
    object's boxes in every frame and its own source."""
    from mov3d.acoustics.wav import read_wav, source_file
    from mov3d.shapes.grid import VoxelGrid

    sample = Path(sample)
    spec = spec or InputSpec()

    def build(meta: dict) -> dict:
        frames = decode_frames(sample / "video.mp4")
        times = np.arange(len(frames)) / meta["fps"]
        crops, patches, voxels, materials = [], [], [], []
        for obj in meta["objects"]:
            n = min(len(obj["boxes"]), len(frames))
            path = source_file(sample, obj["name"])
            if path is None:
                raise MovError(f"{sample}: object {obj['name']} has no source in sources/")
            audio = read_wav(path)
            c, p = object_inputs(frames[:n], obj["boxes"][:n], times[:n], audio, spec, video_times_s=times)
            crops.append(crops_to_uint8(c))
            patches.append(p.astype(np.float16))
            voxels.append(VoxelGrid.load(sample / "voxels" / f"{obj['name']}.npz").occupancy)
            materials.append(obj["material_id"])
        return {"crops": np.stack(crops), "patches": np.stack(patches), "voxels": np.stack(voxels),
                "materials": np.array(materials, np.int64)}

    return cached_arrays(sample, {"kind": "scene", "inputs": spec.to_dict()}, cache_root, build)
