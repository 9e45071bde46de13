"""Every file reader of mov3d, as :class:`~mov3d.testing.fuzz.Reader` entries for the fuzzer: a way
to write one valid file, the read mov3d does, and what a result must satisfy.

``READERS`` maps a short name to a builder (so that importing this module stays cheap: nothing is
built until a reader is asked for).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mov3d.testing.fuzz import Reader, require


def _finite(a, what: str) -> None:
    a = np.asarray(a)
    require(a.dtype.kind in "fiub", f"{what} has dtype {a.dtype}")
    require(np.all(np.isfinite(a)), f"{what} holds NaN or inf")


# -- meshes and voxels ------------------------------------------------------------------------------

def _mesh_check(mesh) -> None:
    _finite(mesh.vertices, "vertices")
    require(len(mesh.faces) > 0, "no faces")
    require(int(np.max(mesh.faces)) < len(mesh.vertices) and int(np.min(mesh.faces)) >= 0, "face index out of range")


def _mesh(suffix: str, kind: str) -> Reader:
    def make(path: Path) -> None:
        import trimesh

        from mov3d.shapes.io import save_mesh

        mesh = trimesh.creation.icosphere(subdivisions=1, radius=0.5)
        if suffix == ".ply":  # ASCII PLY, so that text mutations reach its numbers
            path.write_bytes(trimesh.exchange.ply.export_ply(mesh, encoding="ascii"))
        else:
            save_mesh(path, mesh)

    def read(path: Path):
        from mov3d.shapes.io import load_mesh

        return load_mesh(path)

    return Reader(suffix[1:], f"mesh{suffix}", make, read, kind, _mesh_check)


def _sphere_grid(res: int = 16):
    from mov3d.shapes.grid import VoxelGrid

    c = (np.arange(res) + 0.5) / res - 0.5
    x, y, z = np.meshgrid(c, c, c, indexing="ij")
    return VoxelGrid(x**2 + y**2 + z**2 < 0.16, 0.25)


def _grid_check(grid) -> None:
    from mov3d.acoustics.materials import MATERIAL_NAMES

    occ = np.asarray(grid.occupancy)
    require(occ.dtype == bool and occ.ndim == 3 and len(set(occ.shape)) == 1, f"occupancy {occ.dtype} {occ.shape}")
    require(np.isfinite(grid.size_m) and grid.size_m > 0, f"size_m {grid.size_m}")
    if grid.material is not None:
        m = np.asarray(grid.material)
        require(m.shape == occ.shape and m.dtype == np.uint8, f"material {m.dtype} {m.shape}")
        require(m[occ].max(initial=0) < len(MATERIAL_NAMES), "material id out of range")


def _binvox() -> Reader:
    def make(path: Path) -> None:
        from mov3d.shapes.io import write_binvox

        write_binvox(path, _sphere_grid())

    def read(path: Path):
        from mov3d.shapes.io import read_binvox

        return read_binvox(path)

    return Reader("binvox", "shape.binvox", make, read, "bytes", _grid_check)


def _voxels_npz() -> Reader:
    def make(path: Path) -> None:
        from mov3d.shapes.grid import VoxelGrid

        g = _sphere_grid()
        VoxelGrid(g.occupancy, g.size_m, np.where(g.occupancy, 2, 0).astype(np.uint8)).save(path)

    def read(path: Path):
        from mov3d.shapes.grid import VoxelGrid

        return VoxelGrid.load(path)

    return Reader("voxels-npz", "voxels.npz", make, read, "npz", _grid_check)


# -- sound ----------------------------------------------------------------------------------------

def _block():
    from mov3d.shapes.grid import VoxelGrid

    occ = np.zeros((8, 8, 8), bool)
    occ[2:6, 2:6, 1:7] = True
    return VoxelGrid(occ, 0.1)


def _modes_check(m) -> None:
    n = len(m.frequencies_hz)
    _finite(m.frequencies_hz, "frequencies")
    require(np.all(np.asarray(m.frequencies_hz) > 0), "a frequency <= 0")
    for name in ("omega", "damping"):
        a = np.asarray(getattr(m, name))
        require(a.shape == (n,), f"{name} shape {a.shape} for {n} modes")
        _finite(a, name)
    require(np.asarray(m.shapes).ndim == 3 and np.asarray(m.shapes).shape[1:] == (3, n), "mode shapes shape")
    _finite(m.shapes, "mode shapes")
    require(np.asarray(m.nodes).shape == (np.asarray(m.shapes).shape[0], 3), "nodes shape")
    require(np.isfinite(m.size_m) and m.size_m > 0, f"size_m {m.size_m}")


def _modes_npz() -> Reader:
    def make(path: Path) -> None:
        from mov3d.acoustics.modal import modal_model

        modal_model(_block(), "steel", use_cache=False, max_modes=12).save(path)

    def read(path: Path):
        from mov3d.acoustics.modal import ModalModel

        return ModalModel.load(path)

    return Reader("modes-npz", "modes.npz", make, read, "npz", _modes_check)


def _modal_cache() -> Reader:
    def make(path: Path) -> None:
        from mov3d.acoustics.modal import shape_modes

        shape_modes(_block().occupancy, 0.3, max_modes=12, use_cache=False).save(path)

    def read(path: Path):
        from mov3d.acoustics.modal import ShapeModes

        return ShapeModes.load(path)

    def check(s) -> None:
        n = len(s.eigenvalues)
        _finite(s.eigenvalues, "eigenvalues")
        require(np.asarray(s.shapes).shape[1:] == (3, n), "shapes")
        require(np.asarray(s.piece).shape == (n,), "piece")
        require(0 < s.poisson_ratio < 0.5 and s.res > 0, "poisson_ratio/res")

    return Reader("modal-cache", "entry.npz", make, read, "npz", check)


def _wav() -> Reader:
    def make(path: Path) -> None:
        from mov3d.acoustics.wav import write_wav

        t = np.arange(4410) / 44100
        write_wav(path, (0.5 * np.sin(2 * np.pi * 440 * t) * np.exp(-20 * t)).astype(np.float32), 44100)

    def read(path: Path):
        from mov3d.acoustics.wav import read_wav

        return read_wav(path)

    def check(value) -> None:
        y, sr = value
        _finite(y, "samples")
        require(1000 <= sr <= 768000, f"sample rate {sr}")

    return Reader("wav", "hit.wav", make, read, "bytes", check)


def _video() -> Reader:
    def make(path: Path) -> None:
        from mov3d.scenes.video import write_video

        rng = np.random.default_rng(0)
        frames = rng.integers(0, 255, (6, 32, 32, 3), dtype=np.uint8)
        write_video(path, frames, 10, audio=np.zeros(26460, np.float32), sr=44100)

    def read(path: Path):
        from mov3d.scenes.video import VideoReader

        reader = VideoReader(path)
        frames = list(reader.frames())
        return frames, reader.audio()

    def check(value) -> None:
        frames, audio = value
        require(len(frames) > 0, "no frames")
        for t, img in frames:
            require(np.isfinite(t), "frame time not finite")
            require(img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8, "frame array")
        if audio is not None:
            _finite(audio, "audio")

    return Reader("video", "video.mp4", make, read, "bytes", check)


# -- datasets ---------------------------------------------------------------------------------------

def _manifest() -> Reader:
    def make(path: Path) -> None:
        path.write_text(json.dumps({"kind": "scenes", "n": 3, "seed": 0, "generator_version": 4,
                                    "config": {"fps": 30, "duration_s": 2.0},
                                    "splits": {"scene_000000": "train", "scene_000001": "val",
                                               "scene_000002": "test"}}, indent=1))

    def read(folder: Path):
        from mov3d.datasets.torch_data import read_manifest

        return read_manifest(folder)

    def check(m) -> None:
        require(isinstance(m, dict) and isinstance(m.get("splits"), dict), "splits")
        for name, split in m["splits"].items():
            require("/" not in name and ".." not in name, f"sample name {name!r}")
            require(split in ("train", "val", "test"), f"split {split!r}")

    return Reader("manifest", "manifest.json", make, read, "json", check, target="dir")


SCENE_META = {
    "n_frames": 6, "fps": 30, "duration_s": 0.2, "sr": 44100, "width": 64, "height": 64,
    "objects": [{"name": "obj0", "category": "mug", "material": "steel", "material_id": 4, "size_m": 0.2,
                 "in_view": [True] * 6, "visible_fraction": [1.0] * 6,
                 "boxes": [[10.0, 10.0, 30.0, 30.0]] * 6, "impacts": [{"time_s": 0.1}]}],
}


def _meta() -> Reader:
    def make(path: Path) -> None:
        path.write_text(json.dumps(SCENE_META, indent=1))

    def read(folder: Path):
        from mov3d.datasets.torch_data import read_meta

        return read_meta(folder, kind="scenes")

    def check(meta) -> None:
        n = meta["n_frames"]
        require(isinstance(n, int) and 0 <= n <= 10**6, "n_frames")
        for obj in meta["objects"]:
            require(isinstance(obj["name"], str) and "/" not in obj["name"], "object name")
            require(len(obj["in_view"]) == n and all(isinstance(v, bool) for v in obj["in_view"]), "in_view")
            vf = obj.get("visible_fraction", [1.0] * n)
            require(len(vf) == n and all(isinstance(v, (int, float)) and 0 <= v <= 1 for v in vf), "visible_fraction")
            require(isinstance(obj.get("category", ""), str), "category")

    return Reader("meta", "meta.json", make, read, "json", check, target="dir")


def _png() -> Reader:
    def make(path: Path) -> None:
        from PIL import Image

        rng = np.random.default_rng(0)
        Image.fromarray(rng.integers(0, 255, (48, 48, 3), dtype=np.uint8)).save(path)

    def read(path: Path):
        from mov3d.datasets.inputs import InputSpec
        from mov3d.fileio import read_image

        return read_image(path, max_pixels=4096**2).shape, InputSpec()

    def check(value) -> None:
        shape, _ = value
        require(len(shape) == 3 and shape[2] == 3, f"image shape {shape}")

    return Reader("png", "00.png", make, read, "bytes", check)


def _tracks() -> Reader:
    def make(path: Path) -> None:
        from mov3d.tracking.tracks import Track, TrackSet

        t = Track(1, [0, 1, 2], [[1.0, 2.0, 10.0, 12.0]] * 3, [0.9, 0.8, 0.7], "obj0")
        TrackSet([t], [0.0, 0.1, 0.2], (64, 48), "gt").write_json(path)

    def read(path: Path):
        from mov3d.tracking.tracks import TrackSet

        return TrackSet.read_json(path)

    def check(ts) -> None:
        require(len(ts.size) == 2 and all(isinstance(v, int) and v > 0 for v in ts.size), "size")
        _finite(np.asarray(ts.times, float), "times")
        require(all(b >= a for a, b in zip(ts.times, ts.times[1:], strict=False)), "times decrease")
        for t in ts.tracks:
            require(len(t.frames) == len(t.boxes) == len(t.scores), "track lists differ in length")
            require(all(isinstance(f, int) and 0 <= f < len(ts.times) for f in t.frames), "frame index")
            require(all(b > a for a, b in zip(t.frames, t.frames[1:], strict=False)), "frames not increasing")
            boxes = np.asarray(t.boxes, float).reshape(-1, 4) if t.boxes else np.zeros((0, 4))
            _finite(boxes, "boxes")
            require(np.all(boxes[:, 2] >= boxes[:, 0]) and np.all(boxes[:, 3] >= boxes[:, 1]), "box corners")
            _finite(np.asarray(t.scores, float), "scores")

    return Reader("tracks-json", "tracks.json", make, read, "json", check)


# -- configs and checkpoints ------------------------------------------------------------------------

def _config(name: str) -> Reader:
    def make(path: Path) -> None:
        from dataclasses import asdict

        from mov3d.datasets.synth import _config_class

        path.write_text(json.dumps(asdict(_config_class(name)()), indent=1))

    def read(path: Path):
        from mov3d.config import read_config
        from mov3d.datasets.synth import _config_class

        return read_config(_config_class(name), path)

    def check(config) -> None:
        config.validate()

    return Reader(f"config-{name}", "config.json", make, read, "json", check)


def _checkpoint() -> Reader:
    def make(path: Path) -> None:
        import torch

        from mov3d.models.checkpoint import save_checkpoint
        from mov3d.models.mov3d_net import build_model
        from mov3d.train.trainer import TrainConfig, model_args

        torch.manual_seed(0)
        config = TrainConfig(preset="tiny")
        args = model_args(config, 32)
        save_checkpoint(path, build_model("3d-mov", **args), model_name="3d-mov", model_args=args,
                        input_spec=config.input_spec, stage=0, epoch=0, step=0)

    def read(path: Path):
        from mov3d.models.checkpoint import load_checkpoint

        return load_checkpoint(path)

    def check(value) -> None:
        model, _ = value
        for name, p in model.state_dict().items():
            if p.is_floating_point():
                require(bool(p.isfinite().all()), f"{name} not finite")

    return Reader("checkpoint", "last.pt", make, read, "torch", check)


def _detector() -> Reader:
    def make(path: Path) -> None:
        import torch

        from mov3d.tracking.detector import AVOTDetector

        torch.manual_seed(0)
        model = AVOTDetector(width=4)
        torch.save({"kind": "mov3d-detector", "args": model.constructor_args(), "state_dict": model.state_dict()},
                   path)

    def read(path: Path):
        from mov3d.tracking.detector_training import load_detector

        return load_detector(path)

    def check(model) -> None:
        for name, p in model.state_dict().items():
            if p.is_floating_point():
                require(bool(p.isfinite().all()), f"{name} not finite")

    return Reader("detector", "detector.pt", make, read, "torch", check)


READERS = {
    "off": lambda: _mesh(".off", "text"), "obj": lambda: _mesh(".obj", "text"),
    "ply": lambda: _mesh(".ply", "text"), "stl": lambda: _mesh(".stl", "bytes"),
    "binvox": _binvox, "voxels-npz": _voxels_npz, "modes-npz": _modes_npz, "modal-cache": _modal_cache,
    "wav": _wav, "video": _video, "png": _png, "manifest": _manifest, "meta": _meta, "tracks-json": _tracks,
    "config-scenes": lambda: _config("scenes"), "config-single": lambda: _config("single"),
    "config-bank": lambda: _config("bank"), "checkpoint": _checkpoint, "detector": _detector,
}


def reader(name: str) -> Reader:
    """The :class:`Reader` called ``name`` (one of ``READERS``)."""
    return READERS[name]()


__all__ = ["READERS", "reader"]
