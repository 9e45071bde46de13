"""A shape bank: shapes made, voxelized and modally solved once, for scenes and single-view samples
to draw from (``mov3d synth bank``; ``mov3d synth scenes --bank BANK``).

A bank folder holds ``manifest.json`` (kind ``"bank"``, generator version, config, base seed, and every
entry's split), one folder per shape — ``shape_000123/`` (procedural: ``voxels.npz`` at the bank's
resolution, ``mesh.ply`` in grid units, ``shape.json``) or ``mesh_000004/`` (a mesh file of the
config's ``meshes``) — and ``modes/``: the modal cache (:mod:`mov3d.acoustics.modal`, keyed by
content) holding every shape's solve and the floor plate's. One solve per (shape, Poisson ratio)
serves every material and size; by default a bank solves each shape once, at one reference ratio,
for every material (``ratios="one"``: frequencies within 0.5% median and 5% at worst of each
material's own solve, measured by ``benchmarks/bank.py``), or once per distinct ratio of its
materials (``ratios="each"``, exact). A scene drawn from a warm bank does no modal solve at all
(``timings["modal_solves"]`` counts them).

Entry ``i`` is drawn from ``sample_seed(seed, i)`` alone (category, then shape seed), and its split
is the shape's own (a hash of its category and seed, as for datasets without a bank), so a bank is
sharded, resumed and extended like a dataset. A mesh entry's split is a hash of the file's bytes.
Mesh files that cannot be used are skipped and listed in the manifest with the reason.

Protocols (how scenes use a bank; recorded in the scene dataset's config):

- ``unseen-shape``: a scene of split S draws only shapes of split S — no shape is in two splits.
- ``seen-shape`` (Sound20K's): every scene draws from all the bank's shapes; scenes are split by
  scene, so test scenes reuse training shapes (the paper's setting).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from mov3d.errors import MovError, ParameterError

PROTOCOLS = ("unseen-shape", "seen-shape")
# A bank's own version (its entries depend on the shapes and the solver, not on how scenes look):
# 2 = the shape draws of scene generator version 2 (seed streams keyed by the whole category name).
BANK_VERSION = 2
MESH_SUFFIXES = (".off", ".obj", ".ply", ".stl")


def _object_materials() -> list[str]:
    from mov3d.scenes.sample import OBJECT_MATERIALS

    return list(OBJECT_MATERIALS)


def _categories() -> list[str]:
    from mov3d.shapes.categories import category_names

    return category_names()


@dataclass
class BankConfig:
    """What a bank is made of: shapes (categories, mesh files) at one resolution, solved at the
    Poisson ratios of ``materials`` (and of ``floor_materials`` for the floor plate)."""

    res: int = 32
    mesh_res: int = 40
    categories: list[str] = field(default_factory=_categories)
    meshes: list[str] = field(default_factory=list)  # mesh files (folders are expanded by mesh_files)
    materials: list[str] = field(default_factory=_object_materials)
    floor_materials: list[str] = field(default_factory=lambda: ["wood"])
    split_fractions: tuple[float, float, float] = (0.8, 0.1, 0.1)
    max_modes: int = 60
    # "one": each shape solved once, at reference_ratio, and that solve serves every material (the
    # frequencies move by 0.5% median, 5% at worst, over the object materials: benchmarks/bank.py);
    # "each": one solve per distinct Poisson ratio of ``materials``, exact
    ratios: str = "one"
    reference_ratio: float = 0.28  # the median ν of the seven object materials

    def validate(self) -> BankConfig:
        from mov3d.acoustics.materials import get_material
        from mov3d.shapes.categories import get_category

        if not self.categories and not self.meshes:
            raise ParameterError("a bank needs categories or mesh files")
        for name in self.categories:
            get_category(name)
        if not self.materials:
            raise ParameterError("a bank needs at least one material (its Poisson ratio is solved)")
        for name in [*self.materials, *self.floor_materials]:
            get_material(name)
        if self.res % 2 or not 8 <= self.res <= 128:
            raise ParameterError(f"res must be even, 8-128, got {self.res}")
        if len(self.split_fractions) != 3 or abs(sum(self.split_fractions) - 1.0) > 1e-9 \
                or min(self.split_fractions) < 0:
            raise ParameterError("split_fractions must be three non-negative numbers summing to 1")
        if not isinstance(self.max_modes, int) or self.max_modes < 1:
            raise ParameterError(f"max_modes must be a positive integer, got {self.max_modes!r}")
        if self.ratios not in ("one", "each"):
            raise ParameterError(f"ratios must be 'one' or 'each', got {self.ratios!r}")
        from mov3d.acoustics.fem import lame

        lame(self.reference_ratio)  # a valid Poisson ratio
        return self

    def poisson_ratios(self) -> list[float]:
        """The Poisson ratios solved for objects, ascending."""
        from mov3d.acoustics.materials import get_material

        if self.ratios == "one":
            return [float(self.reference_ratio)]
        return sorted({get_material(m).poisson_ratio for m in self.materials})

    def solve_ratio(self) -> float | None:
        """The ratio every object's modes come from (None: each material's own)."""
        return float(self.reference_ratio) if self.ratios == "one" else None

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> BankConfig:
        from mov3d.config import config_from_dict

        return config_from_dict(cls, data)


def mesh_files(paths: list[str | os.PathLike]) -> list[str]:
    """Mesh files from files and folders (a folder gives its .off/.obj/.ply/.stl files, recursively,
    sorted), as absolute paths. A folder with none, or a path that does not exist, is an error."""
    out: list[str] = []
    for p in paths:
        path = Path(p).expanduser()
        if path.is_dir():
            found = sorted(f for f in path.rglob("*") if f.is_file() and f.suffix.lower() in MESH_SUFFIXES)
            if not found:
                raise MovError(f"{path} holds no mesh file ({', '.join(MESH_SUFFIXES)})")
            out += [str(f.resolve()) for f in found]
        elif path.is_file():
            out.append(str(path.resolve()))
        else:
            raise MovError(f"mesh file or folder not found: {path}")
    return out


def entry_name(index: int, n: int) -> str:
    """``shape_000123`` for the procedural entries 0..n-1, ``mesh_000004`` for the mesh files after them."""
    return f"shape_{index:06d}" if index < n else f"mesh_{index - n:06d}"


def draw_entry(config: BankConfig, seed: int, index: int, n: int) -> dict:
    """What entry ``index`` is — category, shape seed (or mesh file) and split — from the seeds alone."""
    from mov3d.scenes.sample import sample_seed, split_of_key, split_of_shape

    if index >= n:
        path = config.meshes[index - n]
        try:
            split = split_of_key(Path(path).read_bytes(), config.split_fractions)
        except OSError as exc:
            raise MovError(f"{path}: cannot read ({exc})") from None
        return {"category": f"mesh:{Path(path).name}", "shape_seed": -1, "source": path, "split": split}
    rng = np.random.default_rng(sample_seed(seed, index))
    category = str(config.categories[int(rng.integers(len(config.categories)))])
    shape_seed = int(rng.integers(0, 2**31 - 1))
    return {"category": category, "shape_seed": shape_seed, "source": "procedural",
            "split": split_of_shape(category, shape_seed, config.split_fractions)}


def make_entry(out: Path, config: BankConfig, seed: int, index: int, n: int) -> dict:
    """Make, voxelize and solve one entry into ``out/<entry>`` (atomically) and ``out/modes``;
    returns its timings (``modal_solves``: solves that were not in the cache)."""
    from mov3d.acoustics.modal import shape_modes
    from mov3d.fileio import atomic_dir
    from mov3d.shapes.grid import VoxelGrid

    clock = time.perf_counter()
    info = draw_entry(config, seed, index, n)
    if info["source"] == "procedural":
        from mov3d.shapes.categories import make_shape

        shape = make_shape(info["category"], info["shape_seed"])
        occupancy = shape.voxelize(config.res).occupancy
        mesh = shape.mesh(config.mesh_res)
        info["shape_params"] = shape.params
    else:
        from mov3d.scenes.sample import _mesh_object

        occupancy, mesh = _mesh_object(info["source"], config.res)
    timings = {"shape_s": time.perf_counter() - clock}
    clock = time.perf_counter()
    solves = 0
    for nu in config.poisson_ratios():
        modes = shape_modes(occupancy, nu, max_modes=config.max_modes, cache_dir=out)
        solves += "cached" not in modes.stats
    timings.update(modal_s=time.perf_counter() - clock, modal_solves=solves)
    info.update(res=config.res, voxels=int(occupancy.sum()))
    with atomic_dir(out / entry_name(index, n)) as tmp:
        VoxelGrid(occupancy, 1.0).save(tmp / "voxels.npz")
        mesh.export(tmp / "mesh.ply")
        (tmp / "shape.json").write_text(json.dumps(info, indent=1, sort_keys=True, default=str) + "\n")
    return timings


def solve_floor(out: Path, config: BankConfig) -> int:
    """The floor plate's solves at the floor materials' Poisson ratios; returns how many were new."""
    from mov3d.acoustics.materials import get_material
    from mov3d.acoustics.modal import shape_modes
    from mov3d.scenes.sample import floor_plate

    plate = floor_plate(config.res).occupancy
    new = 0
    for name in config.floor_materials:
        new += "cached" not in shape_modes(plate, get_material(name).poisson_ratio, max_modes=config.max_modes,
                                           cache_dir=out).stats
    return new


class Bank:
    """A finished bank folder, read for drawing: its config, and per entry its category and split."""

    def __init__(self, root: str | os.PathLike):
        from mov3d.datasets.torch_data import read_manifest

        self.root = Path(root).resolve()
        manifest = read_manifest(self.root)
        if manifest.get("kind") != "bank":
            raise MovError(f"{self.root} holds a '{manifest.get('kind')}' dataset, not a shape bank "
                           "(make one with `mov3d synth bank`)")
        self.config = BankConfig.from_dict(manifest["config"])
        self.entries: list[dict] = []
        for name in sorted(manifest.get("splits", {})):
            info_path = self.root / name / "shape.json"
            if info_path.is_file():  # finished entries only
                self.entries.append({"name": name, **json.loads(info_path.read_text())})
        if not self.entries:
            raise MovError(f"{self.root}: the bank has no finished shapes; run its `mov3d synth bank` command")
        self._grids: dict[str, tuple[np.ndarray, object]] = {}

    def candidates(self, *, split: str, protocol: str, categories: list[str] | None = None) -> list[dict]:
        """The entries a scene of ``split`` may draw under ``protocol`` (categories: procedural ones to
        keep; mesh entries are always kept)."""
        if protocol not in PROTOCOLS:
            raise ParameterError(f"protocol must be one of {', '.join(PROTOCOLS)}, got {protocol!r}")
        pool = [e for e in self.entries if categories is None or e["source"] != "procedural"
                or e["category"] in categories]
        if protocol == "unseen-shape":
            pool = [e for e in pool if e["split"] == split]
        if not pool:
            raise MovError(f"{self.root} has no {split} shape of the categories asked for (protocol {protocol}); "
                           "make the bank larger")
        return pool

    def shape(self, name: str):
        """(occupancy (N³) bool, mesh in grid units) of entry ``name``."""
        if name not in self._grids:
            import trimesh

            from mov3d.shapes.grid import VoxelGrid

            occupancy = VoxelGrid.load(self.root / name / "voxels.npz").occupancy
            mesh = trimesh.load(self.root / name / "mesh.ply", process=False, force="mesh")
            self._grids[name] = (occupancy, mesh)
        return self._grids[name]


_OPEN: dict[str, Bank] = {}


def open_bank(root: str | os.PathLike) -> Bank:
    """The :class:`Bank` at ``root``, read once per process (again after its manifest changed)."""
    path = Path(root).resolve()
    manifest = path / "manifest.json"
    key = f"{path}|{manifest.stat().st_mtime_ns if manifest.is_file() else 0}"
    if key not in _OPEN:
        _OPEN[key] = Bank(path)
    return _OPEN[key]
