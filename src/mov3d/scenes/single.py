"""Single-view samples (ShapeNet / ISNN style): renders of one object from known cameras, impact
sounds from different hit points, and its voxels.

Cameras follow 3D-R2N2's renders of ShapeNet: azimuth uniform in [0°, 360°), elevation uniform in
[25°, 30°], the object centred, at a distance that frames its bounding sphere. Views are grayscale
PNGs on a white background. Each view ``v`` is paired with hit ``v mod K`` (meta ``views[v].hit``),
so different views come with sounds from different points.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

import numpy as np

from mov3d import __version__
from mov3d.acoustics.materials import MATERIAL_NAMES, get_material
from mov3d.acoustics.modal import modal_model
from mov3d.acoustics.synthesis import Hit, surface_voxels, synthesize
from mov3d.config import config_from_dict
from mov3d.errors import ParameterError
from mov3d.scenes.build import CameraSpec, object_body, scene_xml
from mov3d.scenes.sample import (
    GENERATOR_VERSION,
    OBJECT_MATERIALS,
    _draw_shape_seed,
    _scene_split,
    bank_object,
    bank_ratio,
    validate_bank,
    validate_draws,
)
from mov3d.shapes.categories import category_names, make_shape
from mov3d.shapes.grid import VoxelGrid


@dataclass
class SingleConfig:
    views: int = 24
    hits: int = 4
    image_size: int = 224
    hit_duration_s: float = 3.0
    impulse_ns: float = 0.01
    res: int = 32
    sr: int = 44100
    categories: list[str] = field(default_factory=category_names)
    materials: list[str] = field(default_factory=lambda: list(OBJECT_MATERIALS))
    size_range_m: tuple[float, float] = (0.12, 0.3)
    mesh_res: int = 48
    split_fractions: tuple[float, float, float] = (0.8, 0.1, 0.1)
    bank: str = ""  # a shape bank to draw the shape from (mov3d.datasets.bank); "": make a new shape
    protocol: str = "unseen-shape"  # with a bank: "unseen-shape" (split by shape) or "seen-shape" (by sample)

    def validate(self) -> SingleConfig:
        if self.views < 1 or self.hits < 1:
            raise ParameterError("views and hits must be at least 1")
        if self.image_size % 2 or self.image_size < 16:
            raise ParameterError(f"image_size must be even and at least 16, got {self.image_size}")
        validate_draws(self)
        validate_bank(self)
        return self

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> SingleConfig:
        return config_from_dict(cls, data)


def _outward_normal(occ: np.ndarray, voxel: np.ndarray) -> np.ndarray:
    """Sum of the directions to the voxel's empty (or out-of-grid) face neighbours."""
    n = np.zeros(3)
    for axis in range(3):
        for sign in (-1, 1):
            nb = voxel.copy()
            nb[axis] += sign
            if not (0 <= nb[axis] < occ.shape[axis]) or not occ[tuple(nb)]:
                n[axis] += sign
    norm = np.linalg.norm(n)
    return n / norm if norm else np.array([0.0, 0.0, 1.0])


def generate_single(config: SingleConfig, seed: int) -> dict:
    """Draw and render one single-view sample (nothing is written)."""
    from mov3d.scenes.simulate import import_mujoco

    mujoco = import_mujoco()

    config.validate()
    rng = np.random.default_rng(seed)
    split = _scene_split(rng, config.split_fractions)
    if config.bank:
        entry, occupancy, mesh = bank_object(config, rng, split)
        category, shape_seed = entry["category"], entry["shape_seed"]
        params = {**entry.get("shape_params", {"path": entry["source"]}), "bank_entry": entry["name"]}
    else:
        category = str(rng.choice(config.categories))
        shape_seed = _draw_shape_seed(rng, category, split, config.split_fractions)
        shape = make_shape(category, shape_seed)
        params = shape.params
    material = get_material(str(rng.choice(config.materials)))
    size = float(rng.uniform(*config.size_range_m))
    if config.bank:
        grid = VoxelGrid(occupancy, size).with_material(material.id)
    else:
        grid = shape.voxelize(config.res, size_m=size).with_material(material.id)
        mesh = shape.mesh(config.mesh_res)
    body = object_body("obj0", grid, mesh, material, np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3), np.zeros(3))
    radius = 0.5 * np.sqrt(3) * size
    views, images = [], []
    for v in range(config.views):
        azimuth = rng.uniform(0, 2 * np.pi)
        elevation = np.deg2rad(rng.uniform(25.0, 30.0))
        distance = radius / np.tan(np.deg2rad(22.5)) * rng.uniform(0.95, 1.1)
        eye = distance * np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth),
                                   np.sin(elevation)])
        cam = CameraSpec(tuple(eye), (0.0, 0.0, 0.0), 45.0)
        xml = scene_xml([body], floor=material, camera=cam, width=config.image_size, height=config.image_size,
                        with_floor=False)
        model = mujoco.MjModel.from_xml_string(xml)
        model.opt.gravity[:] = 0
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        with mujoco.Renderer(model, config.image_size, config.image_size) as renderer:
            renderer.update_scene(data, camera="cam")
            rgb = renderer.render()
            renderer.enable_segmentation_rendering()
            renderer.update_scene(data, camera="cam")
            mask = renderer.render()[..., 0] >= 0
        gray = (rgb.astype(np.float64) @ [0.299, 0.587, 0.114])
        gray = np.where(mask, gray, 255.0).round().astype(np.uint8)
        images.append(gray)
        views.append({"azimuth_deg": float(np.rad2deg(azimuth)), "elevation_deg": float(np.rad2deg(elevation)),
                      "distance_m": float(distance), "camera_position_m": eye.tolist(), "fovy_deg": 45.0,
                      "hit": v % config.hits})
    model_modes = modal_model(grid, material, cache_dir=config.bank or None, poisson_ratio=bank_ratio(config))
    surf = surface_voxels(grid.occupancy)
    hits, sounds = [], []
    for _ in range(config.hits):
        voxel = surf[rng.integers(len(surf))]
        normal = _outward_normal(grid.occupancy, voxel)
        point = ((voxel + 0.5) / grid.res - 0.5) * size + 0.5 * grid.voxel_size_m * normal
        hit = Hit(0.0, tuple(point), tuple(-normal), config.impulse_ns)  # pushing into the surface
        sounds.append(synthesize(model_modes, [hit], sr=config.sr, duration_s=config.hit_duration_s)
                      if model_modes.n_modes else np.zeros(int(config.hit_duration_s * config.sr), np.float32))
        hits.append({"point_m": np.round(point, 6).tolist(), "direction": np.round(-normal, 6).tolist(),
                     "impulse_ns": config.impulse_ns})
    meta = {"generator": "mov3d.scenes.single", "generator_version": GENERATOR_VERSION,
            "mov3d_version": __version__, "seed": int(seed), "split": split, "config": config.to_dict(),
            "object": {"category": category, "shape_seed": shape_seed, "shape_params": params,
                       "material": material.name, "material_id": material.id, "size_m": size, "mass_kg": body.mass,
                       "voxels": grid.count, "modes": int(model_modes.n_modes)},
            "views": views, "hits": hits, "sr": config.sr, "material_names": MATERIAL_NAMES}
    return {"meta": meta, "images": images, "sounds": sounds, "grid": grid}


def write_single(out_dir, sample: dict) -> None:
    from PIL import Image

    from mov3d.acoustics.wav import write_wav
    from mov3d.fileio import atomic_dir

    with atomic_dir(out_dir) as tmp:
        (tmp / "views").mkdir()
        (tmp / "audio").mkdir()
        for v, img in enumerate(sample["images"]):
            Image.fromarray(img, mode="L").save(tmp / "views" / f"{v:02d}.png")
        for k, y in enumerate(sample["sounds"]):
            write_wav(tmp / "audio" / f"hit{k}.wav", y, sample["meta"]["sr"])
        sample["grid"].save(tmp / "voxels.npz")
        (tmp / "meta.json").write_text(json.dumps(sample["meta"], indent=1, sort_keys=True) + "\n")
