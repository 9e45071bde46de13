"""One Sound20K-style scene sample: objects fall, collide, ring; a video, the sounds and the truth.

A sample is drawn entirely from ``(config, seed)``: objects (category, shape seed, material, size),
their initial poses and velocities, then simulation, rendering, impacts and synthesis. It is
written as one folder (DESIGN.md, "Data contracts"), atomically::

    video.mp4  audio.wav  sources/objK.flac  sources/floor.flac  voxels/objK.npz  meta.json

``audio.wav`` (float32) is the sum of the sources (the floor rings too; it is never reconstructed).
The sources are stored as 24-bit FLAC with a power-of-two gain ``g`` (:func:`mov3d.acoustics.wav.write_source`),
so the files in ``sources/`` sum to the mix within ``sum(g) * 2**-24`` plus the mix's own float32
rounding (samples made before generator 5 have float32 ``.wav`` sources that sum to it exactly).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from mov3d import __version__
from mov3d.acoustics.materials import MATERIAL_NAMES, OBJECT_MATERIALS, get_material  # noqa: F401 (re-exported)
from mov3d.acoustics.modal import modal_model
from mov3d.acoustics.synthesis import Hit, synthesize
from mov3d.config import config_from_dict
from mov3d.errors import ParameterError
from mov3d.scenes.build import MAX_OBJECTS, object_body, scene_xml
from mov3d.scenes.look import (
    CAMERA_MOTIONS,
    TRAIN_IMAGES,
    apply_sensor,
    camera_path,
    draw_look,
    fixed_look,
    with_camera_motion,
)
from mov3d.scenes.simulate import Impact, boxes_from_masks, simulate
from mov3d.shapes.categories import category_names, get_category, make_shape
from mov3d.shapes.grid import VoxelGrid

GENERATOR_VERSION = 7  # 2: category seed streams keyed by the whole name, random looks; 3: image floors,
# sensor effects, the third object drawn; 4: distractors; 5: sources as 24-bit FLAC; 6: frames without
# multisample anti-aliasing (scenes/build.py OFFSCREEN_SAMPLES); 7: objects drawn with ≤ 2,000 triangles
# (render_faces), float32 sensor noise and OpenCV's blur, masks without the floor as an occluder
SPLITS = ("train", "val", "test")


@dataclass
class SceneConfig:
    """What a scene dataset is made of. Every field has a sensible default (a 3 s, 30 fps, 256²
    video of 1-3 objects); ``to_dict``/``from_dict`` round-trip it through JSON."""

    objects: tuple[int, int] = (1, 3)
    duration_s: float = 3.0
    fps: int = 30
    width: int = 256
    height: int = 256
    res: int = 32
    sr: int = 44100
    categories: list[str] = field(default_factory=category_names)
    materials: list[str] = field(default_factory=lambda: list(OBJECT_MATERIALS))
    size_range_m: tuple[float, float] = (0.12, 0.3)
    floor_material: str = "wood"
    timestep_s: float = 0.002
    mesh_res: int = 40
    render_faces: int = 2000  # triangles an object is drawn with at most (mov3d.shapes.decimate); 0: all
    split_fractions: tuple[float, float, float] = (0.8, 0.1, 0.1)
    meshes: list[str] = field(default_factory=list)  # mesh files drawn alongside the categories
    randomize: bool = True  # a random look per scene (floor, backdrop, lights, camera, object colours, sensor)
    floor_images: list[str] = field(default_factory=lambda: list(TRAIN_IMAGES))  # skimage.data floor pictures
    bank: str = ""  # a shape bank to draw the objects from (mov3d.datasets.bank); "": make new shapes
    protocol: str = "unseen-shape"  # with a bank: "unseen-shape" (split by shape) or "seen-shape" (by scene)
    camera_motion: str = "static"  # static, pan (a slow swing), shake (hand-held) or random (a third each)

    def validate(self) -> SceneConfig:
        lo, hi = self.objects
        if not (isinstance(lo, int) and isinstance(hi, int)) or lo < 1 or hi < lo or hi > MAX_OBJECTS:
            raise ParameterError(f"objects must be a range within 1-{MAX_OBJECTS}, got {lo}-{hi}")
        validate_draws(self)
        validate_bank(self)
        from mov3d.scenes.look import check_floor_image

        for name in self.floor_images:
            check_floor_image(name)
        get_material(self.floor_material)
        if not isinstance(self.render_faces, int) or self.render_faces < 0 or 0 < self.render_faces < 12:
            raise ParameterError(f"render_faces must be 0 (every triangle) or at least 12, got {self.render_faces}")
        if self.camera_motion not in CAMERA_MOTIONS:
            raise ParameterError(f"camera_motion must be one of {', '.join(CAMERA_MOTIONS)}, "
                                 f"got {self.camera_motion!r}")
        if self.duration_s <= 0 or self.fps <= 0:
            raise ParameterError("duration_s and fps must be positive")
        if self.width % 2 or self.height % 2 or min(self.width, self.height) < 16:
            raise ParameterError(f"video size must be even and at least 16, got {self.width}x{self.height}")
        for path in self.meshes:
            _mesh_object(path, self.res)  # a missing or broken mesh fails here, before anything runs
        return self

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> SceneConfig:
        return config_from_dict(cls, data)


def validate_draws(config) -> None:
    """Checks shared by scene and single-view configs: what objects are drawn from, and how."""
    if not config.categories or not config.materials:
        raise ParameterError("categories and materials must not be empty")
    for name in config.categories:
        get_category(name)
    for name in config.materials:
        get_material(name)
    if not 0 < config.size_range_m[0] <= config.size_range_m[1]:
        raise ParameterError(f"size_range_m must be (low, high) > 0, got {config.size_range_m}")
    if len(config.split_fractions) != 3 or abs(sum(config.split_fractions) - 1.0) > 1e-9 \
            or min(config.split_fractions) < 0:
        raise ParameterError("split_fractions must be three non-negative numbers summing to 1")
    if config.res % 2 or not 8 <= config.res <= 128:
        raise ParameterError(f"res must be even, 8-128, got {config.res}")
    if config.sr <= 0:
        raise ParameterError(f"sr must be positive, got {config.sr}")


def validate_bank(config) -> None:
    """The bank and protocol of a scene or single-view config: a known protocol, ``seen-shape`` only
    with a bank, and a bank at the config's resolution."""
    from mov3d.datasets.bank import PROTOCOLS, open_bank

    if config.protocol not in PROTOCOLS:
        raise ParameterError(f"protocol must be one of {', '.join(PROTOCOLS)}, got {config.protocol!r}")
    if not config.bank:
        if config.protocol != "unseen-shape":
            raise ParameterError("the seen-shape protocol draws from a fixed set of shapes: give a --bank")
        return
    bank = open_bank(config.bank)
    if bank.config.res != config.res:
        raise ParameterError(f"{config.bank} holds {bank.config.res}³ shapes, the config asks for {config.res}³")
    if getattr(config, "meshes", None):
        raise ParameterError("with a bank, mesh files belong in the bank (mov3d synth bank --meshes)")
    for split, fraction in zip(SPLITS, config.split_fractions, strict=True):  # before anything is written
        if fraction > 0:
            bank.candidates(split=split, protocol=config.protocol, categories=config.categories)


def bank_ratio(config) -> float | None:
    """The Poisson ratio a config's bank solved its shapes at (None: each material's own, or no bank)."""
    if not config.bank:
        return None
    from mov3d.datasets.bank import open_bank

    return open_bank(config.bank).config.solve_ratio()


def bank_object(config, rng: np.random.Generator, split: str):
    """Draw a shape from the config's bank for a sample of ``split``: (entry, occupancy, mesh)."""
    from mov3d.datasets.bank import open_bank

    bank = open_bank(config.bank)
    pool = bank.candidates(split=split, protocol=config.protocol, categories=config.categories)
    entry = pool[int(rng.integers(len(pool)))]
    occupancy, mesh = bank.shape(entry["name"])
    return entry, occupancy, mesh


def _mesh_object(path: str, res: int):
    """A mesh file as a scene object: (occupancy (res³), grid-unit mesh), voxelized by the ``"auto"``
    rule (closed or open meshes; thin parts kept)."""
    from mov3d.errors import MeshError
    from mov3d.shapes.io import load_mesh
    from mov3d.shapes.voxelize import normalize_mesh, voxelize_mesh

    mesh = normalize_mesh(load_mesh(path))
    occ = voxelize_mesh(mesh, res)
    if not occ.any():
        raise MeshError(f"{path}: no voxel is occupied at {res}³")
    return occ, mesh


def split_of_shape(category: str, shape_seed: int, fractions=(0.8, 0.1, 0.1)) -> str:
    """The split a shape belongs to, from a hash of its identity: no shape is in two splits."""
    return split_of_key(f"{category}:{shape_seed}".encode(), fractions)


def split_of_key(identity: bytes, fractions=(0.8, 0.1, 0.1)) -> str:
    """The split of anything identified by ``identity`` (a shape's name and seed, a mesh file's
    bytes), from its SHA-256: the same identity is always in the same split."""
    import hashlib

    digest = hashlib.sha256(identity).digest()
    u = int.from_bytes(digest[:8], "little") / 2**64
    edges = np.cumsum(fractions)
    return SPLITS[int(np.searchsorted(edges, u, side="right"))] if u < edges[-1] else SPLITS[-1]


def sample_seed(base_seed: int, index: int) -> int:
    """Seed of sample ``index`` of a dataset: independent of workers and shards."""
    return int(np.random.SeedSequence([int(base_seed), int(index)]).generate_state(1, np.uint32)[0])


def _scene_split(rng: np.random.Generator, fractions) -> str:
    return SPLITS[int(rng.choice(3, p=np.asarray(fractions) / np.sum(fractions)))]


def _draw_shape_seed(rng: np.random.Generator, category: str, split: str, fractions) -> int:
    while True:  # rejection: a shape seed whose hash puts it in this scene's split
        seed = int(rng.integers(0, 2**31 - 1))
        if split_of_shape(category, seed, fractions) == split:
            return seed


def _random_quat(rng: np.random.Generator) -> np.ndarray:
    q = rng.standard_normal(4)
    return q / np.linalg.norm(q)


@dataclass
class SceneResult:
    meta: dict
    frames: np.ndarray
    mix: np.ndarray
    sources: dict[str, np.ndarray]
    grids: list[VoxelGrid]
    timings: dict
    segmentation: np.ndarray | None = None  # (F, H, W) int8 object index, -1 background (not written)
    xml: str = ""  # the MJCF that was simulated (not written)


def _draw_object(config: SceneConfig, rng: np.random.Generator, split: str):
    """One object's category, material, size and shape (from the bank, a mesh file or the procedural
    generator): (category, material, size_m, shape_seed, shape_params, grid, mesh in grid units)."""
    pool = [*config.categories, *[f"mesh:{p}" for p in config.meshes]]
    category = str(pool[int(rng.integers(len(pool)))])
    material = get_material(str(rng.choice(config.materials)))
    size = float(rng.uniform(*config.size_range_m))
    if config.bank:
        entry, occ, mesh = bank_object(config, rng, split)
        category, shape_seed = entry["category"], entry["shape_seed"]
        params = {**entry.get("shape_params", {"path": entry["source"]}), "bank_entry": entry["name"]}
        grid = VoxelGrid(occ, size).with_material(material.id)
    elif category.startswith("mesh:"):  # a user's mesh: its identity is the file
        shape_seed, params = -1, {"path": category[5:]}
        occ, mesh = _mesh_object(category[5:], config.res)
        grid = VoxelGrid(occ, size).with_material(material.id)
    else:
        shape_seed = _draw_shape_seed(rng, category, split, config.split_fractions)
        shape = make_shape(category, shape_seed)
        params = shape.params
        grid = shape.voxelize(config.res, size_m=size).with_material(material.id)
        mesh = shape.mesh(config.mesh_res)
    return category, material, size, shape_seed, params, grid, mesh


def generate_scene(config: SceneConfig, seed: int) -> SceneResult:
    """Draw, simulate, render and sound one scene (nothing is written)."""
    config.validate()
    rng = np.random.default_rng(seed)
    timings: dict[str, float] = {}
    clock = time.perf_counter()
    split = _scene_split(rng, config.split_fractions)
    n_obj = int(rng.integers(config.objects[0], config.objects[1] + 1))
    bodies, objects, grids = [], [], []
    top = 0.0
    for k in range(n_obj):
        category, material, size, shape_seed, params, grid, mesh = _draw_object(config, rng, split)
        mode = str(rng.choice(["drop", "throw", "tip"]))
        angle = rng.uniform(0, 2 * np.pi)
        radius = rng.uniform(0.0, 0.18)
        # Stack the start positions so that no two objects' bounding spheres overlap.
        extent = np.ptp(np.argwhere(grid.occupancy), axis=0) + 1
        bound = 0.5 * np.linalg.norm(extent) * grid.voxel_size_m
        z = (top + bound + 0.03 + rng.uniform(0, 0.1)) if k else bound + rng.uniform(0.05, 0.25)
        top = z + bound
        pos = np.array([radius * np.cos(angle), radius * np.sin(angle), z])
        v = np.zeros(3)
        w = np.zeros(3)
        if mode == "throw":
            v = np.array([-pos[0], -pos[1], 0.0]) * rng.uniform(1.0, 3.0) + np.array([0, 0, rng.uniform(0, 1.0)])
            w = rng.normal(0, 3.0, 3)
        elif mode == "tip":
            w = rng.normal(0, 8.0, 3)
        quat = _random_quat(rng) if mode != "drop" or rng.random() < 0.7 else np.array([1.0, 0, 0, 0])
        body = object_body(f"obj{k}", grid, mesh, material, pos, quat, v, w, max_faces=config.render_faces)
        bodies.append(body)
        grids.append(grid)
        objects.append({"name": f"obj{k}", "category": category, "shape_seed": shape_seed,
                        "shape_params": params, "material": material.name, "material_id": material.id,
                        "size_m": size, "mass_kg": body.mass, "voxels": grid.count,
                        "initial": {"mode": mode, "position_m": pos.tolist(), "quaternion_wxyz": quat.tolist(),
                                    "velocity_m_s": v.tolist(), "angular_velocity_rad_s": w.tolist()}})
    timings["shapes_s"] = time.perf_counter() - clock
    floor = get_material(config.floor_material)
    materials = [b.material.name for b in bodies]
    # the look from its own stream, so that shapes and trajectories are the same with or without it
    look_rng = np.random.default_rng([seed, 1])
    look = draw_look(look_rng, materials, tuple(config.floor_images)) if config.randomize else fixed_look(materials)
    if config.camera_motion != "static":  # its own stream: a static scene is the same with or without the option
        look = with_camera_motion(look, config.camera_motion, np.random.default_rng([seed, 2]))
    path = camera_path(look, int(round(config.duration_s * config.fps)), config.fps) if look.camera_moves else None
    xml = scene_xml(bodies, floor=floor, timestep=config.timestep_s, width=config.width, height=config.height,
                    look=look)
    sim = simulate(xml, len(bodies), duration_s=config.duration_s, fps=config.fps, width=config.width,
                   height=config.height, velocities=[(b.linear_velocity, b.angular_velocity) for b in bodies],
                   camera_path=path)
    timings["simulate_s"] = sim.timings["simulate_s"]
    timings["render_s"] = sim.timings["render_s"]
    timings["mask_renders"] = sim.timings.get("alone_renders", 0)  # renders for amodal masks beside 2 a frame
    timings["masks_in_front"] = sim.timings.get("masks_in_front", 0)  # others in its reach, all behind it
    clock = time.perf_counter()
    sim.frames = apply_sensor(sim.frames, look, look_rng, in_place=True)
    timings["sensor_s"] = time.perf_counter() - clock

    # Sound: each object's modes excited by its impacts; the floor by its own.
    clock = time.perf_counter()
    cache = config.bank or None  # a bank holds its shapes' solves (and the floor's)
    ratio = bank_ratio(config)
    models = [modal_model(g, b.material, cache_dir=cache, poisson_ratio=ratio) for g, b in zip(grids, bodies,
                                                                                               strict=True)]
    floor_model = modal_model(floor_plate(config.res), floor, cache_dir=cache)
    timings["modal_s"] = time.perf_counter() - clock
    timings["modal_solves"] = sum("cached" not in m.stats for m in [*models, floor_model])
    clock = time.perf_counter()
    sources: dict[str, np.ndarray] = {}
    n_samples = int(round(config.duration_s * config.sr))
    for k, model in enumerate(models):
        hits = [Hit(i.time_s, tuple(i.point_obj), tuple(i.normal_obj), i.impulse_ns)
                for i in sim.impacts if i.body == k]
        sources[f"obj{k}"] = _sound(model, hits, config)
    floor_hits = [Hit(i.time_s, _floor_point(i, floor_model), (0.0, 0.0, -1.0), i.impulse_ns)
                  for i in sim.impacts if i.body == -1]
    sources["floor"] = _sound(floor_model, floor_hits, config)
    mix = np.sum([s.astype(np.float64) for s in sources.values()], axis=0).astype(np.float32)
    assert len(mix) == n_samples
    timings["synthesis_s"] = time.perf_counter() - clock

    # Truth per frame: visible and amodal boxes, visible fraction, poses.
    for k, obj in enumerate(objects):
        seen = sim.segmentation == k
        visible, _ = boxes_from_masks(seen)
        amodal, in_view = boxes_from_masks(sim.solo_masks[:, k])
        area_visible = seen.sum(axis=(1, 2))
        area_alone = sim.solo_masks[:, k].sum(axis=(1, 2))
        obj["boxes"] = visible.tolist()
        obj["amodal_boxes"] = amodal.tolist()
        obj["in_view"] = in_view.tolist()
        obj["visible_fraction"] = np.round(np.where(area_alone > 0, area_visible / np.maximum(area_alone, 1), 0.0),
                                           4).tolist()
        obj["poses"] = np.round(sim.poses[:, k], 6).tolist()
        obj["impacts"] = [_impact_dict(i) for i in sim.impacts if i.body == k]
    meta = {
        "generator": "mov3d.scenes", "generator_version": GENERATOR_VERSION, "mov3d_version": __version__,
        "seed": int(seed), "split": split, "config": config.to_dict(), "fps": config.fps,
        "duration_s": config.duration_s, "sr": config.sr, "n_frames": int(len(sim.frames)),
        "camera": sim.camera, "look": look.to_dict(),
        "floor": {"material": floor.name, "impacts": [_impact_dict(i) for i in sim.impacts
                                                                           if i.body == -1]},
        "objects": objects, "material_names": MATERIAL_NAMES,
    }
    return SceneResult(meta, sim.frames, mix, sources, grids, timings, sim.segmentation, xml)


def floor_plate(res: int = 32) -> VoxelGrid:
    """The floor's sounding body: a 1 m square plate, 3 voxels (9.4 cm at 32³) thick."""
    occ = np.zeros((res, res, res), bool)
    mid = res // 2
    occ[:, :, mid - 3:mid] = True  # top face at z = 0 of the plate's frame
    return VoxelGrid(occ, 1.0)


def _floor_point(impact: Impact, floor_model) -> tuple[float, float, float]:
    half = 0.5 - 0.5 / floor_model.res
    x, y = np.clip(impact.point_world[:2], -half, half)
    return (float(x), float(y), 0.0)


def _sound(model, hits: list[Hit], config: SceneConfig) -> np.ndarray:
    n_samples = int(round(config.duration_s * config.sr))
    if not hits or model.n_modes == 0:
        return np.zeros(n_samples, np.float32)
    # Contacts lie on the collision boxes (a 16³ max-pooled grid: up to one 32³ voxel proud of the
    # surface), midway between touching bodies, and deeper when a fast body penetrates within a
    # step: every contact is a real hit on the object, so it always snaps to the nearest surface.
    return synthesize(model, hits, sr=config.sr, duration_s=config.duration_s, snap_distance=np.inf)


def _impact_dict(i: Impact) -> dict:
    other = "floor" if i.other < 0 else f"obj{i.other}"
    out = {"time_s": round(i.time_s, 6), "other": other, "impulse_ns": float(f"{i.impulse_ns:.6g}"),
           "point_world_m": np.round(i.point_world, 6).tolist(), "normal_world": np.round(i.normal_world, 6).tolist()}
    if i.point_obj is not None:
        out["point_m"] = np.round(i.point_obj, 6).tolist()
        out["normal"] = np.round(i.normal_obj, 6).tolist()
    return out


def write_scene(out_dir: str | Path, result: SceneResult) -> dict:
    """Write a sample folder atomically; returns the encoding time."""
    from mov3d.acoustics.wav import write_source, write_wav
    from mov3d.fileio import atomic_dir
    from mov3d.scenes.video import write_video

    timings = {}
    with atomic_dir(out_dir) as tmp:
        (tmp / "sources").mkdir()
        (tmp / "voxels").mkdir()
        sr = result.meta["sr"]
        write_wav(tmp / "audio.wav", result.mix, sr)
        for name, y in result.sources.items():
            write_source(tmp / "sources" / f"{name}.flac", y, sr)
        for k, grid in enumerate(result.grids):
            grid.save(tmp / "voxels" / f"obj{k}.npz")
        clock = time.perf_counter()
        write_video(tmp / "video.mp4", result.frames, result.meta["fps"], result.mix, sr,
                    crf=int(result.meta.get("look", {}).get("crf", 20)))
        timings["encode_s"] = time.perf_counter() - clock
        (tmp / "meta.json").write_text(json.dumps(result.meta, indent=1, sort_keys=True, default=_json_default) + "\n")
    return timings


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
