"""Modal analysis of voxel objects: the shape's modes once, scaled to any material and size.

:func:`shape_modes` solves the dimensionless problem ``K̂(ν) φ = λ̂ M̂ φ`` (E = ρ = 1, voxel edge 1;
see :mod:`mov3d.acoustics.fem`) for the lowest elastic modes; the result depends only on the
occupancy and Poisson's ratio, and is cached on disk by content hash. :func:`modal_model` turns it
into physical modes for a material and a size:

    ω² = λ̂ · (E / ρ) / h²,   h = size_m / N,   φ = φ̂ / sqrt(ρ h³)   (so that φᵀ M φ = 1 with M in kg),

keeps the modes whose damped frequency lies in [f_min, f_max] (20 Hz – 20 kHz by default) and
gives each its decay ``d = (α + β ω²) / 2`` (:mod:`mov3d.acoustics.materials`).

Disconnected voxels: the grid is split into face-connected pieces (voxels that share only an edge
or a corner are not joined: a hinge is no solid). Each piece of at least ``min_piece_voxels`` voxels
is analysed on its own (free-free, six rigid modes removed per piece) and the modes of all pieces
are merged by frequency; smaller crumbs are left out and counted in ``dropped_voxels``. A grid
with no piece that large raises :class:`~mov3d.errors.MovError`.
"""

from __future__ import annotations

import hashlib
import os
from collections import OrderedDict
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy import ndimage

from mov3d.acoustics.eigen import lowest_modes
from mov3d.acoustics.fem import HexMesh, assemble, hex_mesh, rigid_body_modes
from mov3d.acoustics.materials import Material, get_material
from mov3d.errors import MovError, ParameterError
from mov3d.shapes.grid import VoxelGrid, write_npz

SOLVER_VERSION = 2  # bump when a change alters the numbers (2: exact deflation in the dense path)
DEFAULT_MAX_MODES = 60
AUDIBLE_HZ = (20.0, 20000.0)


def default_cache_dir() -> Path:
    """``$MOV3D_CACHE`` or ``~/.cache/mov3d``; the modal cache lives in its ``modes/`` folder."""
    root = os.environ.get("MOV3D_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "mov3d"


@dataclass
class ShapeModes:
    """Dimensionless modes of a voxel shape (E = ρ = 1, voxel edge 1).

    Attributes:
        eigenvalues: λ̂ (n,), ascending, > 0.
        shapes: (V, 3, n) float32 M̂-normalised displacement of every node, per mode (zero on the
            nodes of other pieces).
        nodes: (V, 3) int lattice coordinates of the nodes (0..N).
        res: N.
        poisson_ratio: ν of the solve.
        piece: (n,) index of the piece each mode belongs to.
        dropped_voxels: voxels in pieces too small to analyse.
    """

    eigenvalues: np.ndarray
    shapes: np.ndarray
    nodes: np.ndarray
    res: int
    poisson_ratio: float
    piece: np.ndarray
    dropped_voxels: int = 0
    stats: dict = field(default_factory=dict)

    def save(self, path: str | os.PathLike) -> None:
        """Write the solve as ``.npz``, its mode shapes uncompressed (read ~7× faster; ~15% more bytes)."""
        write_npz(path, {"eigenvalues": self.eigenvalues, "shapes": self.shapes, "nodes": self.nodes,
                         "res": np.int64(self.res), "poisson_ratio": np.float64(self.poisson_ratio),
                         "piece": self.piece, "dropped_voxels": np.int64(self.dropped_voxels)}, stored=("shapes",))

    @classmethod
    def load(cls, path: str | os.PathLike) -> ShapeModes:
        """Read a solve written by :meth:`save`; any file that does not hold one, consistently shaped
        and finite, raises :class:`~mov3d.errors.MovError` (the cache then solves again)."""
        from mov3d.shapes.grid import read_npz

        d = read_npz(path, "modal cache entry")
        try:
            values, shapes, nodes, piece = d["eigenvalues"], d["shapes"], d["nodes"], d["piece"]
            n = len(values)
            ok = (values.ndim == 1 and shapes.ndim == 3 and shapes.shape[1:] == (3, n) and nodes.ndim == 2
                  and nodes.shape == (shapes.shape[0], 3) and piece.shape == (n,)
                  and np.issubdtype(values.dtype, np.floating) and np.all(np.isfinite(values)) and np.all(values > 0)
                  and np.issubdtype(shapes.dtype, np.floating) and np.all(np.isfinite(shapes)))
            scalars = [d[k] for k in ("res", "poisson_ratio", "dropped_voxels")]
            ok = ok and all(a.shape == () and a.dtype.kind in "iuf" and np.isfinite(a) for a in scalars)
            ok = ok and nodes.dtype.kind in "iu" and piece.dtype.kind in "iu"
            if not ok:
                raise MovError(f"{path}: the arrays of a modal solve do not fit together")
            res, nu, dropped = int(d["res"]), float(d["poisson_ratio"]), int(d["dropped_voxels"])
            if not (1 <= res <= 1024 and 0 < nu < 0.5 and dropped >= 0
                    and (nodes.size == 0 or (nodes.min() >= 0 and nodes.max() <= res))):
                raise MovError(f"{path}: a modal solve's res, Poisson ratio or nodes are out of range")
            return cls(values, shapes, nodes, res, nu, piece, dropped, {"cached": True})
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise MovError(f"{path} is not a modal cache entry ({exc})") from None


_LOADED: OrderedDict[tuple[str, int, int], ShapeModes] = OrderedDict()
LOADED_BYTES = 256 * 2**20
"""At most this many bytes of modal cache entries are kept in memory per process (:func:`_load_entry`)."""


def _load_entry(path: Path) -> ShapeModes:
    """:meth:`ShapeModes.load` once per process for each cache entry (path, modification time, size): a
    synth worker drawing from a bank meets the same few dozen solves scene after scene (reading and
    inflating one costs ~30 ms). The arrays are shared between the returned objects, so they are
    read-only; the least recently used entries go beyond :data:`LOADED_BYTES`."""
    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    hit = _LOADED.get(key)
    if hit is None:
        hit = ShapeModes.load(path)
        hit.shapes = canonical_signs(hit.shapes)  # an entry solved before the signs were fixed
        if _shapes_deflated(path) and _rewrite(hit, path):  # an entry written before its shapes were stored
            st = path.stat()
            key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
        for array in (hit.eigenvalues, hit.shapes, hit.nodes, hit.piece):
            array.setflags(write=False)
        _LOADED[key] = hit
        total = sum(m.shapes.nbytes + m.nodes.nbytes for m in _LOADED.values())
        while total > LOADED_BYTES and len(_LOADED) > 1:
            _, old = _LOADED.popitem(last=False)
            total -= old.shapes.nbytes + old.nodes.nbytes
    else:
        _LOADED.move_to_end(key)
    return replace(hit, stats={"cached": True})


SIGN_SEED = 20261222  # the fixed field each mode's sign is read against (canonical_signs)


def canonical_signs(shapes: np.ndarray) -> np.ndarray:
    """``shapes`` (V, 3, n) with each mode's sign fixed: its projection on a fixed pseudo-random field of
    the nodes (seeded, one value per node and axis) made positive. An eigenvector's sign is arbitrary, and
    the solver returns some modes negated with another BLAS thread count; a hit's sound sums each mode's
    φ·n, not (φ·n)², so a flipped mode changes how two close modes' rings add (one peak or two) and the
    same shape sounded otherwise on another machine. Idempotent; returns ``shapes`` itself when no sign
    changes (a new array otherwise)."""
    field = np.random.default_rng(SIGN_SEED).standard_normal(shapes.shape[:2])
    flip = np.einsum("va,vak->k", field, shapes, dtype=np.float64) < 0
    if not flip.any():
        return shapes
    return shapes * np.where(flip, -1, 1).astype(shapes.dtype)


def _shapes_deflated(path: Path) -> bool:
    """Whether a cache entry's mode shapes are compressed (entries written before they were stored)."""
    import zipfile

    try:
        with zipfile.ZipFile(path) as zf:
            return zf.getinfo("shapes.npy").compress_type != zipfile.ZIP_STORED
    except (OSError, KeyError, zipfile.BadZipFile):
        return False


def _rewrite(modes: ShapeModes, path: Path) -> bool:
    """Write ``modes`` over its cache entry ``path`` as :meth:`ShapeModes.save` does now (atomically: a
    worker reading it meanwhile reads the old file or the new one, the same arrays); False where the cache
    cannot be written (a read-only bank), which only leaves the entry slower to read."""
    from mov3d.fileio import atomic_file

    try:
        with atomic_file(path) as tmp:
            modes.save(tmp)
        return True
    except (OSError, MovError):
        return False


def shape_eigenvalues(occupancy: np.ndarray, poisson_ratio: float, *, max_modes: int = DEFAULT_MAX_MODES,
                      cache_dir: str | os.PathLike | None = None) -> np.ndarray:
    """The dimensionless eigenvalues of :func:`shape_modes`, read alone from its cache entry where there is one
    (not the mode shapes: ~2 MB a 32³ shape), else solved (and cached) by it."""
    occ = np.asarray(occupancy).astype(bool)
    path = _cache_path(occ, poisson_ratio, max_modes, 8, cache_dir)
    if path.is_file():
        try:
            with np.load(path) as entry:
                values = np.asarray(entry["eigenvalues"], np.float64)
            if values.ndim == 1 and values.size and np.isfinite(values).all():
                return values
        except (OSError, KeyError, ValueError):
            pass  # a damaged entry: shape_modes recomputes and replaces it
    return np.asarray(shape_modes(occ, poisson_ratio, max_modes=max_modes, cache_dir=cache_dir).eigenvalues)


def _cache_path(occ: np.ndarray, poisson_ratio: float, max_modes: int, min_piece_voxels: int,
                cache_dir: str | os.PathLike | None) -> Path:
    """Where :func:`shape_modes` caches the solve of ``occ`` (bool) with these settings."""
    key = occupancy_key(occ, poisson_ratio, max_modes, min_piece_voxels)
    return Path(cache_dir or default_cache_dir()) / "modes" / f"{key}.npz"


def occupancy_key(occupancy: np.ndarray, poisson_ratio: float, max_modes: int, min_piece_voxels: int = 8) -> str:
    """Content hash of everything a modal solve's result depends on (the cache key)."""
    occ = np.ascontiguousarray(occupancy, dtype=bool)
    h = hashlib.sha256()
    h.update(f"v{SOLVER_VERSION}|{occ.shape}|{float(poisson_ratio)!r}|{int(max_modes)}|{int(min_piece_voxels)}|"
             .encode())
    h.update(np.packbits(occ).tobytes())
    return h.hexdigest()[:32]


def pieces(occupancy: np.ndarray) -> tuple[np.ndarray, int]:
    """Face-connected components: (labels (N, N, N) int, count)."""
    labels, count = ndimage.label(np.asarray(occupancy, dtype=bool))  # 6-connectivity
    return labels, int(count)


def _solve_piece(mesh: HexMesh, poisson_ratio: float, n_modes: int, factorization: str):
    from threadpoolctl import threadpool_limits

    k, m = assemble(mesh, poisson_ratio)
    n = min(n_modes, mesh.n_dof - 6)
    # One BLAS thread while CHOLMOD's (system) OpenBLAS and numpy's bundled one alternate call by
    # call: their spinning worker threads slow each other down (1.5-2x measured on 2 cores). The
    # factorization alone, with nothing else running, uses every core.
    with threadpool_limits(1):
        return lowest_modes(k, m, n, deflate=rigid_body_modes(mesh), factorization=factorization,
                            factor_threads=os.cpu_count())


def shape_modes(occupancy: np.ndarray, poisson_ratio: float, *, max_modes: int = DEFAULT_MAX_MODES,
                min_piece_voxels: int = 8, cache_dir: str | os.PathLike | None = None, use_cache: bool = True,
                factorization: str = "auto") -> ShapeModes:
    """The lowest ``max_modes`` elastic modes of a voxel shape (dimensionless; see module doc).

    Args:
        occupancy: bool (N, N, N).
        poisson_ratio: ν in (-1, 0.5).
        max_modes: modes to compute, over all pieces.
        min_piece_voxels: smaller face-connected pieces are left out.
        cache_dir: where solves are cached (default :func:`default_cache_dir`); ``use_cache=False``
            neither reads nor writes it.
    """
    occ = np.asarray(occupancy)
    if occ.ndim != 3 or len(set(occ.shape)) != 1:
        raise ParameterError(f"occupancy must be a cube (N, N, N), got shape {occ.shape}")
    occ = occ.astype(bool)
    if not occ.any():
        raise MovError("the voxel grid is empty: there is no solid to analyse")
    if not isinstance(max_modes, int | np.integer) or max_modes < 1:
        raise ParameterError(f"max_modes must be a positive integer, got {max_modes!r}")
    from mov3d.acoustics.fem import lame

    lame(poisson_ratio)  # validates ν
    cache_path = _cache_path(occ, poisson_ratio, max_modes, min_piece_voxels, cache_dir)
    if use_cache and cache_path.is_file():
        try:
            return _load_entry(cache_path)
        except MovError:
            pass  # a damaged or foreign cache entry is a miss: recomputed and replaced atomically

    labels, count = pieces(occ)
    sizes = np.bincount(labels.ravel())[1:]
    keep = [i + 1 for i in range(count) if sizes[i] >= min_piece_voxels]
    if not keep:
        raise MovError(f"no connected solid: the largest face-connected piece has {sizes.max()} voxel(s), "
                       f"fewer than {min_piece_voxels}; voxels that touch only along edges or at corners "
                       "do not hold together")
    dropped = int(sizes.sum() - sum(sizes[i - 1] for i in keep))
    whole = hex_mesh(np.isin(labels, keep), order="lexicographic")
    n1 = occ.shape[0] + 1
    whole_keys = (whole.nodes[:, 0] * n1 + whole.nodes[:, 1]) * n1 + whole.nodes[:, 2]
    values, vectors, owner = [], [], []
    stats = {"pieces": len(keep), "solves": 0, "columns": 0, "factorization": None}
    for label in keep:
        mesh = hex_mesh(labels == label)
        result = _solve_piece(mesh, poisson_ratio, max_modes, factorization)
        stats["solves"] += result.solves
        stats["columns"] += result.columns
        stats["factorization"] = result.factorization
        keys = (mesh.nodes[:, 0] * n1 + mesh.nodes[:, 1]) * n1 + mesh.nodes[:, 2]
        rows = np.searchsorted(whole_keys, keys)
        full = np.zeros((len(whole.nodes), 3, len(result.values)), dtype=np.float32)
        full[rows] = result.vectors.reshape(len(mesh.nodes), 3, -1)
        values.append(result.values)
        vectors.append(full)
        owner.append(np.full(len(result.values), label - 1))
    values_all = np.concatenate(values)
    order = np.argsort(values_all, kind="stable")[:max_modes]
    shapes = canonical_signs(np.concatenate(vectors, axis=2)[:, :, order])
    modes = ShapeModes(values_all[order], shapes, whole.nodes, occ.shape[0], float(poisson_ratio),
                       np.concatenate(owner)[order], dropped, stats)
    if use_cache:
        from mov3d.fileio import atomic_file

        try:
            with atomic_file(cache_path) as tmp:
                modes.save(tmp)
        except (OSError, MovError):
            pass  # an unwritable cache costs time, not correctness
    return modes


@dataclass
class ModalModel:
    """Physical modes of an object of one material and size.

    Attributes:
        frequencies_hz: damped frequencies f_d = ω_d / 2π (n,), ascending, within the band.
        omega: undamped angular frequencies ω (n,), rad/s.
        damping: decay rates d (n,), 1/s (the envelope is exp(-d t)).
        shapes: (V, 3, n) mass-normalised mode shapes at the nodes (φᵀ M φ = 1, M in kg; unit
            kg^-1/2), so that an impulse J (N·s) along n at node a gives modal velocity φ_a·n J. Made
            on first use where the model was given ``unit_shapes`` instead (as :func:`modal_model` does:
            a hit needs the 8 nodes of one voxel, :meth:`shapes_at`, not every node's float64 copy).
        node_positions_m: (V, 3) node coordinates in the object frame, metres.
        nodes: (V, 3) integer lattice coordinates of the nodes (0..N).
        occupancy: the (N, N, N) grid the modes belong to.
        material: the material.
        size_m: grid edge, metres.
        res: N.
    """

    frequencies_hz: np.ndarray
    omega: np.ndarray
    damping: np.ndarray
    _shapes: np.ndarray | None  # ``shapes``; None where ``unit_shapes`` stands for it
    node_positions_m: np.ndarray
    nodes: np.ndarray
    material: Material
    size_m: float
    res: int
    occupancy: np.ndarray
    stats: dict = field(default_factory=dict)  # the shape solve's statistics ("cached" when read from the cache)
    # (unit (V, 3, N) float32 dimensionless shapes, keep (N,) bool, scale): shapes = unit[:, :, keep] / scale
    unit_shapes: tuple[np.ndarray, np.ndarray, float] | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        if (self._shapes is None) == (self.unit_shapes is None):
            raise ParameterError("a ModalModel takes its mode shapes or unit_shapes, exactly one of them")

    @property
    def shapes(self) -> np.ndarray:
        if self._shapes is None:
            self._shapes = self.shapes_at(slice(None))
        return self._shapes

    def shapes_at(self, rows: np.ndarray | slice) -> np.ndarray:
        """``shapes[rows]`` (len(rows), 3, n), the same numbers, without making ``shapes`` whole."""
        if self._shapes is not None:
            return self._shapes[rows]
        unit, keep, scale = self.unit_shapes
        return unit[rows][:, :, keep].astype(np.float64) / scale

    @property
    def n_modes(self) -> int:
        return len(self.frequencies_hz)

    @property
    def voxel_size_m(self) -> float:
        return self.size_m / self.res

    def save(self, path: str | os.PathLike) -> Path:
        """Write ``.npz`` (keys ``frequencies_hz``, ``damping``, ``omega``, ``mode_shapes`` (V, 3, n),
        ``node_positions_m``, ``nodes``, ``occupancy``, ``size_m``, ``material``) atomically."""
        from mov3d.fileio import atomic_file

        with atomic_file(path) as tmp:
            write_npz(tmp, {
                "frequencies_hz": self.frequencies_hz, "damping": self.damping, "omega": self.omega,
                "mode_shapes": self.shapes, "node_positions_m": self.node_positions_m, "nodes": self.nodes,
                "occupancy": self.occupancy, "size_m": np.float64(self.size_m),
                "material": np.array(self.material.name)})
        return Path(path)

    @classmethod
    def load(cls, path: str | os.PathLike) -> ModalModel:
        from mov3d.shapes.grid import read_npz

        d = read_npz(path, "modes file")
        keys = ("frequencies_hz", "omega", "damping", "mode_shapes", "node_positions_m", "nodes", "occupancy",
                "size_m", "material")
        missing = [k for k in keys if k not in d]
        if missing:
            raise MovError(f"{path} is not a modes file written by `mov3d sound modes` (missing {', '.join(missing)})")
        bad = MovError(f"{path}: the arrays of the modes file do not fit together (damaged?)")
        for key in keys[:6] + ("size_m",):
            if d[key].dtype.kind not in "iuf" or not np.all(np.isfinite(d[key])):
                raise MovError(f"{path}: '{key}' must hold finite numbers")
        freq, omega, damping, shapes, positions, nodes, occ = (d[k] for k in keys[:7])
        n = freq.shape[0] if freq.ndim == 1 else -1
        if n < 0 or omega.shape != (n,) or damping.shape != (n,) or shapes.ndim != 3 or shapes.shape[1:] != (3, n) \
                or positions.shape != (shapes.shape[0], 3) or nodes.shape != positions.shape:
            raise bad
        if np.any(freq <= 0) or np.any(omega <= 0) or np.any(damping < 0):
            raise MovError(f"{path}: frequencies must be positive and damping non-negative")
        if occ.ndim != 3 or len(set(occ.shape)) != 1 or occ.dtype != bool or d["size_m"].shape != ():
            raise bad
        size = float(d["size_m"])
        if size <= 0:
            raise MovError(f"{path}: size_m must be positive, got {size}")
        if d["material"].dtype.kind != "U" or d["material"].shape != ():
            raise bad
        if nodes.size and (nodes.min() < 0 or nodes.max() > occ.shape[0]):
            raise bad
        return cls(freq.astype(np.float64), omega.astype(np.float64), damping.astype(np.float64),
                   shapes.astype(np.float64), positions.astype(np.float64), nodes.astype(np.int64),
                   get_material(str(d["material"])), size, occ.shape[0], occ)


def modal_model(grid: VoxelGrid, material: str | Material, *, size_m: float | None = None,
                band_hz: tuple[float, float] = AUDIBLE_HZ, max_modes: int = DEFAULT_MAX_MODES,
                cache_dir: str | os.PathLike | None = None, use_cache: bool = True,
                factorization: str = "auto", poisson_ratio: float | None = None) -> ModalModel:
    """Modes of ``grid`` made of ``material`` with grid edge ``size_m`` (default ``grid.size_m``).

    Modes with damped frequency outside ``band_hz`` and overdamped modes are dropped.
    ``poisson_ratio``: solve at this ν instead of the material's (a shape bank solved at one ratio
    for every material; ``benchmarks/bank.py`` measures what that costs in accuracy).
    """
    mat = get_material(material)
    size = float(grid.size_m if size_m is None else size_m)
    if not np.isfinite(size) or size <= 0:
        raise ParameterError(f"size_m must be a positive number of metres, got {size_m!r}")
    lo, hi = band_hz
    if not 0 <= lo < hi:
        raise ParameterError(f"band_hz must be (low, high) with 0 <= low < high, got {band_hz!r}")
    nu = mat.poisson_ratio if poisson_ratio is None else float(poisson_ratio)
    base = shape_modes(grid.occupancy, nu, max_modes=max_modes, cache_dir=cache_dir,
                       use_cache=use_cache, factorization=factorization)
    h = size / grid.res
    omega = np.sqrt(np.maximum(base.eigenvalues, 0.0) * mat.youngs_modulus_pa / mat.density_kg_m3) / h
    d = mat.decay_rate(omega)
    under = d < omega
    omega_d = np.where(under, omega * np.sqrt(np.clip(1 - (d / np.where(omega > 0, omega, 1)) ** 2, 0, 1)), 0.0)
    f_d = omega_d / (2 * np.pi)
    keep = under & (f_d >= lo) & (f_d <= hi)
    # the shapes stay dimensionless until asked for: a scene's hits read 8 nodes each (~30 ms a model saved)
    return ModalModel(f_d[keep], omega[keep], d[keep], None, (base.nodes / grid.res - 0.5) * size,
                      base.nodes, mat, size, grid.res, grid.occupancy, dict(base.stats),
                      unit_shapes=(base.shapes, keep, float(np.sqrt(mat.density_kg_m3 * h**3))))
