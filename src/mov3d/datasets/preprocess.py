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
from mov3d.errors import MovError, ParameterError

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


def _cache_inputs(spec: InputSpec) -> dict:
    """What of ``spec`` the cache key holds: every field but the target frame, which is applied when an item is
    read (the cached voxels are in the shape's own frame), so runs asked for either frame share one cache. The
    frame is written as canonical, so the keys are those every cache made before had for the canonical frame
    (a cache made for the extents frame before was the same arrays under a key of its own)."""
    return {**spec.inputs_dict(), "target_frame": "canonical"}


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

    return cached_arrays(sample, {"kind": "single", "inputs": _cache_inputs(spec)}, cache_root, build)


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

    return cached_arrays(sample, {"kind": "scene", "inputs": _cache_inputs(spec)}, cache_root, build)


def scene_mix_arrays(sample: Path, cache_root: Path | None = None, spec: InputSpec | None = None) -> dict:
    """``patches``: the log-mel patch of the scene's *mix* (every object and the floor) at every frame
    (F, n_mels, n_steps) float16 — what each object of a user's video hears in ``mov3d reconstruct``,
    where no object's own sound exists (cached, as :func:`scene_arrays`). The mix is the video's own
    soundtrack, decoded as ``reconstruct`` decodes it (``VideoReader.audio``: the AAC track, not
    ``audio.wav``, so that training hears the codec a user's video is heard through; before session 30
    it was ``audio.wav``, under another cache key). Patches depend on the frame times only, so one array
    serves every object of the scene."""
    from mov3d.datasets.inputs import frame_audio
    from mov3d.scenes.video import VideoReader

    sample = Path(sample)
    spec = spec or InputSpec()

    def build(meta: dict) -> dict:
        mix = VideoReader(sample / "video.mp4").audio(spec.sr) if (sample / "video.mp4").is_file() else None
        if mix is None or not len(mix):
            raise MovError(f"{sample}: video.mp4 has no soundtrack (the scene's mix)")
        times = np.arange(int(meta["n_frames"])) / meta["fps"]
        patches = frame_audio((mix, spec.sr), times, spec, video_times_s=times)
        return {"patches": patches.astype(np.float16)}

    return cached_arrays(sample, {"kind": "scene-mix", "source": "video", "inputs": _cache_inputs(spec)}, cache_root,
                         build)


def _scene_job(args: tuple) -> str:
    sample, spec, mix = args
    scene_arrays(Path(sample), spec=spec)
    if mix:
        scene_mix_arrays(Path(sample), spec=spec)
    return sample


def preprocess_dataset(root: str | Path, spec: InputSpec | None = None, *, workers: int = 1,
                       progress: bool = True, mix: bool = False) -> int:
    """Fill the cache of every finished sample of a scene dataset (all splits) with ``workers``
    processes, so that training starts with every sample decoded; returns the number of samples.
    Samples already cached are only checked (their cache file opened). ``mix``: also the mix's
    patches (:func:`scene_mix_arrays`, for ``mov3d train --mix-audio``)."""
    from tqdm import tqdm

    from mov3d.datasets.parallel import run_parallel
    from mov3d.datasets.torch_data import _manifest, _samples

    root, spec = Path(root), spec or InputSpec()
    if not isinstance(workers, int) or workers < 1:
        raise ParameterError(f"workers must be a positive integer, got {workers!r}")
    names = _samples(root, _manifest(root, "scenes"), None)
    jobs = [(str(root / n), spec, mix) for n in names]
    with tqdm(total=len(jobs), desc="preprocess", unit="scene", disable=not progress) as bar:
        if workers == 1:
            for job in jobs:
                _scene_job(job)
                bar.update(1)
        else:
            # spawned processes, as synth's: a fork of a process that has started torch's or OpenMP's threads
            # can hang; a worker that dies costs a new pool for the scenes not yet cached (a cache file is
            # written whole, so redoing one is only time)
            run_parallel(_scene_job, jobs, workers, lambda _: bar.update(1))
    return len(jobs)


def main(argv: list[str] | None = None) -> int:
    import argparse

    parser = argparse.ArgumentParser(prog="python -m mov3d.datasets.preprocess",
                                     description="Decode every scene of a dataset into the training cache "
                                                 "(ROOT/.preprocess/KEY/), in parallel, before training.")
    parser.add_argument("root", help="a scene dataset folder (mov3d synth scenes)")
    parser.add_argument("--workers", type=int, default=1, help="processes (default: 1)")
    parser.add_argument("--inputs", nargs="+", default=[], metavar="KEY=VALUE",
                        help="input spec fields other than the defaults, as for mov3d train --inputs")
    parser.add_argument("--mix", action="store_true", help="also the mix's patches (for mov3d train --mix-audio)")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    from mov3d.config import key_value

    try:
        spec = InputSpec.from_dict(dict(key_value(item) for item in args.inputs))
        n = preprocess_dataset(args.root, spec, workers=args.workers, progress=not args.quiet, mix=args.mix)
    except MovError as exc:
        parser.exit(2, f"error: {exc}\n")
    print(f"{n} samples cached under {Path(args.root) / '.preprocess'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
