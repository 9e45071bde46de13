"""The :class:`VoxelGrid` type and its ``.npz`` file format.

A voxel grid is an N³ cube of edge ``size_m`` metres in the object frame (see :mod:`mov3d`): voxel
``(i, j, k)`` has its centre at ``((i + 0.5) / N - 0.5) * size_m`` along x (j along y, k along z).
"""

from __future__ import annotations

import io
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mov3d.errors import MovError, ParameterError, VoxelFormatError
from mov3d.fileio import atomic_file

MIN_RES = 4
MAX_RES = 256


def check_res(res: int, name: str = "res") -> int:
    """Validate a grid resolution (4 <= N <= 256) and return it as an int."""
    if isinstance(res, bool) or not isinstance(res, int | np.integer):
        raise ParameterError(f"{name} must be an integer, got {res!r}")
    if not MIN_RES <= res <= MAX_RES:
        raise ParameterError(
            f"{name} must be between {MIN_RES} and {MAX_RES} voxels per side, got {res} "
            f"(the paper uses 30, ShapeNetVox32 uses 32)")
    return int(res)


@dataclass(frozen=True, eq=False)
class VoxelGrid:
    """Occupancy of an object in its canonical frame.

    Attributes:
        occupancy: bool array of shape (N, N, N), indexed ``[i, j, k]`` along x, y, z.
        size_m: edge length of the whole grid cube, metres (> 0).
        material: optional uint8 array of shape (N, N, N): per-voxel material id (an index into
            :data:`mov3d.acoustics.materials.MATERIAL_NAMES`); values outside ``occupancy`` are 0.
    """

    occupancy: np.ndarray
    size_m: float = 1.0
    material: np.ndarray | None = None

    def __post_init__(self):
        occ = np.asarray(self.occupancy)
        if occ.ndim != 3 or len(set(occ.shape)) != 1:
            raise ParameterError(f"occupancy must be a cube (N, N, N), got shape {occ.shape}")
        check_res(occ.shape[0], "grid resolution")
        if occ.dtype != np.bool_:
            if not np.all((occ == 0) | (occ == 1)):
                raise ParameterError("occupancy must be boolean (or 0/1)")
            occ = occ.astype(bool)
        object.__setattr__(self, "occupancy", np.ascontiguousarray(occ))
        size = float(self.size_m)
        if not np.isfinite(size) or size <= 0:
            raise ParameterError(f"size_m must be a positive number of metres, got {self.size_m!r}")
        object.__setattr__(self, "size_m", size)
        if self.material is not None:
            mat = np.asarray(self.material)
            if mat.shape != occ.shape:
                raise ParameterError(f"material must have the occupancy's shape {occ.shape}, got {mat.shape}")
            if mat.dtype != np.uint8:
                if mat.min(initial=0) < 0 or mat.max(initial=0) > 255:
                    raise ParameterError("material ids must fit in uint8")
                mat = mat.astype(np.uint8)
            object.__setattr__(self, "material", np.ascontiguousarray(np.where(occ, mat, 0).astype(np.uint8)))

    @property
    def res(self) -> int:
        return self.occupancy.shape[0]

    @property
    def voxel_size_m(self) -> float:
        return self.size_m / self.res

    @property
    def count(self) -> int:
        return int(self.occupancy.sum())

    @property
    def volume_m3(self) -> float:
        return self.count * self.voxel_size_m**3

    def centers_m(self, which: np.ndarray | None = None) -> np.ndarray:
        """Centres of the voxels in ``which`` (default: occupied), metres, shape (M, 3)."""
        idx = np.argwhere(self.occupancy if which is None else which)
        return index_to_point(idx, self.res, self.size_m)

    def with_material(self, material_id: int) -> VoxelGrid:
        """The same grid with every occupied voxel made of material ``material_id``."""
        return VoxelGrid(self.occupancy, self.size_m, np.full(self.occupancy.shape, material_id, np.uint8))

    def __eq__(self, other) -> bool:
        if not isinstance(other, VoxelGrid):
            return NotImplemented
        same_mat = (self.material is None and other.material is None) or (
            self.material is not None and other.material is not None
            and np.array_equal(self.material, other.material))
        return bool(np.array_equal(self.occupancy, other.occupancy) and self.size_m == other.size_m and same_mat)

    # -- files ---------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> Path:
        """Write ``.npz`` (keys ``occupancy``, ``size_m`` and, when set, ``material``) atomically.

        The bytes depend only on the content (fixed zip timestamps), so equal grids give equal files.
        """
        path = Path(path)
        arrays = {"occupancy": self.occupancy, "size_m": np.float64(self.size_m)}
        if self.material is not None:
            arrays["material"] = self.material
        with atomic_file(path) as tmp:
            write_npz(tmp, arrays)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> VoxelGrid:
        """Read a grid written by :meth:`save` (or any ``.npz`` with those keys)."""
        data = read_npz(path, "voxel file", VoxelFormatError)
        if "occupancy" not in data:
            raise VoxelFormatError(f"{path} has no 'occupancy' array (keys: {sorted(data)})")
        from mov3d.acoustics.materials import MATERIAL_NAMES

        for key, value in data.items():
            if value.dtype.kind not in "biuf":
                raise VoxelFormatError(f"{path}: '{key}' has dtype {value.dtype}, not numbers")
        if "size_m" in data and data["size_m"].shape not in ((), (1,)):
            raise VoxelFormatError(f"{path}: 'size_m' must be one number, got shape {data['size_m'].shape}")
        material = data.get("material")
        if material is not None and material.dtype.kind == "f":
            raise VoxelFormatError(f"{path}: 'material' holds floats, not material ids")
        try:
            size = float(data["size_m"].reshape(-1)[0]) if "size_m" in data else 1.0
            grid = cls(data["occupancy"], size, material)
        except (ParameterError, TypeError, ValueError) as exc:
            raise VoxelFormatError(f"{path}: {exc}") from None
        if grid.material is not None and grid.material[grid.occupancy].max(initial=0) >= len(MATERIAL_NAMES):
            raise VoxelFormatError(f"{path}: material ids beyond the {len(MATERIAL_NAMES)} known materials")
        return grid


def read_npz(path: str | os.PathLike, what: str, error: type[MovError] = MovError) -> dict[str, np.ndarray]:
    """Every array of an ``.npz`` file, read eagerly; a missing or unreadable file, a plain ``.npy``
    or a damaged member raises ``error`` naming ``what`` (never numpy's, zipfile's or zlib's own)."""
    import zlib

    path = Path(path)
    if not path.is_file():
        raise error(f"{what} not found: {path}")
    damaged = (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error, NotImplementedError)
    try:
        data = np.load(path, allow_pickle=False)
    except damaged as exc:
        raise error(f"{path} is not a readable .npz {what} ({exc})") from None
    if not isinstance(data, np.lib.npyio.NpzFile):
        raise error(f"{path} is a single .npy array, not an .npz {what}")
    with data:
        try:
            return {name: data[name] for name in data.files}
        except damaged as exc:
            raise error(f"{path} is not a readable .npz {what} ({exc})") from None


def write_npz(path: str | os.PathLike, arrays: dict[str, np.ndarray], *, stored: tuple[str, ...] = ()) -> None:
    """``np.savez_compressed`` with fixed timestamps, so that the bytes depend only on the arrays; the
    members named in ``stored`` are kept uncompressed (float data that deflates by ~15% but costs ~20 ms a
    megabyte to inflate on every read; ``np.load`` reads both kinds)."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, value in arrays.items():
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.asanyarray(value), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_STORED if name in stored else zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, buf.getvalue())


def index_to_point(index: np.ndarray, res: int, size_m: float = 1.0) -> np.ndarray:
    """Voxel indices (..., 3) -> centres in the object frame, same unit as ``size_m``."""
    return ((np.asarray(index, dtype=np.float64) + 0.5) / res - 0.5) * size_m


def point_to_index(points: np.ndarray, res: int, size_m: float = 1.0) -> np.ndarray:
    """Points (..., 3) in the object frame -> integer indices of the voxels holding them (may be
    outside ``[0, res)`` for points outside the grid)."""
    return np.floor((np.asarray(points, dtype=np.float64) / size_m + 0.5) * res).astype(np.int64)


TARGET_FRAMES = ("canonical", "extents")  # InputSpec.target_frame's choices, those of to_frame


def bounding_box(occupancy: np.ndarray) -> tuple[tuple[int, int], tuple[int, int], tuple[int, int]] | None:
    """The box of a (N, N, N) occupancy's occupied voxels: per axis (first, last + 1); None when empty."""
    occupied = np.asarray(occupancy, bool)
    if occupied.ndim != 3:
        raise ParameterError(f"expected a (N, N, N) grid, got shape {occupied.shape}")
    box = []
    for axis in range(3):
        along = np.flatnonzero(occupied.any(axis=tuple(a for a in range(3) if a != axis)))
        if along.size == 0:
            return None
        box.append((int(along[0]), int(along[-1]) + 1))
    return tuple(box)


def extent_order(occupancy: np.ndarray) -> tuple[int, int, int]:
    """The axes of a (N, N, N) occupancy by descending extent (the span of its occupied voxels along
    each axis, :func:`bounding_box`); ties keep the axes' order, an empty grid gives (0, 1, 2)."""
    box = bounding_box(occupancy)
    if box is None:
        return (0, 1, 2)
    extents = [hi - lo for lo, hi in box]
    return tuple(int(a) for a in np.argsort(-np.asarray(extents), kind="stable"))


def to_frame(grid: np.ndarray, frame: str, *, order_of: np.ndarray | None = None) -> np.ndarray:
    """``grid`` (N, N, N; occupancy or probabilities) in target frame ``frame`` (``InputSpec.target_frame``):
    ``"canonical"`` returns it as it is; ``"extents"`` reorders its axes so that the extents of
    ``order_of`` (default: ``grid`` itself) descend — a rotation or a reflection of the cube, so the
    voxels themselves are unchanged; a grid already in that frame stays as it is."""
    if frame == "canonical":
        return grid
    if frame != "extents":
        raise ParameterError(f"unknown target frame {frame!r} (known: {', '.join(TARGET_FRAMES)})")
    order = extent_order(grid if order_of is None else order_of)
    return grid if order == (0, 1, 2) else np.ascontiguousarray(np.transpose(grid, order))

