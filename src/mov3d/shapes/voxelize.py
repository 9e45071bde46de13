"""Occupancy from signed-distance programs and from closed meshes, and meshes from both.

Both voxelizers use one rule, so a shape and its mesh voxelize alike: each voxel is split into
``supersample³`` sub-cells; a voxel is occupied when at least ``min_fraction`` of its sub-cell
centres are inside the solid. With the defaults (4³ = 64 samples, 0.25) a wall half a voxel thick
survives wherever it lies, and a voxel that is a quarter full counts as material.

All functions here work in *grid units*: the grid cube is ``[-0.5, 0.5]³`` (edge 1); multiply by
``size_m`` for metres.
"""

from __future__ import annotations

import numpy as np

from mov3d.errors import MeshError, ParameterError
from mov3d.shapes.grid import check_res
from mov3d.shapes.sdf import SDF

DEFAULT_SUPERSAMPLE = 4
DEFAULT_MIN_FRACTION = 0.25
_HALF_DIAG = np.sqrt(3.0) / 2.0
_MAX_POINTS_PER_CHUNK = 1 << 20


def _check_rule(supersample: int, min_fraction: float) -> None:
    if not isinstance(supersample, int | np.integer) or not 1 <= supersample <= 8:
        raise ParameterError(f"supersample must be an integer from 1 to 8, got {supersample!r}")
    if not 0.0 < min_fraction <= 1.0:
        raise ParameterError(f"min_fraction must be in (0, 1], got {min_fraction!r}")


def _evaluate_chunked(sdf: SDF, points: np.ndarray) -> np.ndarray:
    out = np.empty(len(points))
    for start in range(0, len(points), _MAX_POINTS_PER_CHUNK):
        out[start:start + _MAX_POINTS_PER_CHUNK] = sdf.evaluate(points[start:start + _MAX_POINTS_PER_CHUNK])
    return out


def _blocks(lo, hi, shape) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, np.ndarray]:
    """The coarsest blocks of :func:`sdf_inside_lattice`: ``(lo, spacing, shape, block, origins)``, blocks
    of ``block`` cells a side (a power of two: at most 8 blocks along the lattice's longest axis),
    ``origins`` (B, 3) the first cell of each."""
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    shape_a = np.asarray(shape, dtype=np.int64)
    spacing = (hi - lo) / shape_a
    block = 1
    while block * 8 < shape_a.max():
        block *= 2
    origins = np.indices(tuple(-(-shape_a // block))).reshape(3, -1).T * block
    return lo, spacing, shape_a, block, origins


def _decide(sdf: SDF, lo, spacing, origins: np.ndarray, b: int) -> tuple[np.ndarray, np.ndarray]:
    """Which blocks of ``b`` cells a side are decided at their centre, and whether the centre is inside:
    decided where the centre is farther from the surface than the block's farthest cell centre (every
    block of one cell is)."""
    d = _evaluate_chunked(sdf, lo + (origins + 0.5 * b) * spacing)
    reach = 0.5 * (b - 1) * np.linalg.norm(spacing)  # centre to its farthest cell centre
    decided = np.abs(d) >= reach if b > 1 else np.ones(len(d), dtype=bool)
    return decided, d < 0


def _split(origins: np.ndarray, b: int) -> np.ndarray:
    """The eight half-size blocks of each block of ``b`` cells a side."""
    offs = np.indices((2, 2, 2)).reshape(3, -1).T * (b // 2)
    return (origins[:, None, :] + offs[None, :, :]).reshape(-1, 3)


def sdf_inside_extent(sdf: SDF, lo: np.ndarray, hi: np.ndarray,
                      shape: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray] | None:
    """The first and last index along each axis of the inside cells of :func:`sdf_inside_lattice`'s
    lattice (``np.argwhere(inside).min(0)``, ``.max(0)``), or None if no cell is inside, without the
    whole lattice: the same blocks decided by the same rule, but a block is split only where it could
    still move one of the six extremes found so far (2-3× fewer evaluations for the generators' shapes;
    the same indices, tested)."""
    lo, spacing, shape_a, block, origins = _blocks(lo, hi, shape)
    first, last = np.full(3, np.iinfo(np.int64).max), np.full(3, -1)
    b = block
    while len(origins):
        decided, inside = _decide(sdf, lo, spacing, origins, b)
        found = origins[decided & inside]
        found = found[(found < shape_a).all(axis=1)]  # a block's cells past the lattice do not count
        if len(found):
            first = np.minimum(first, found.min(axis=0))
            last = np.maximum(last, np.minimum(found + b - 1, shape_a - 1).max(axis=0))
        if b == 1:
            break
        open_ = origins[~decided]
        open_ = open_[(open_ < shape_a).all(axis=1)]
        top = np.minimum(open_ + b - 1, shape_a - 1)
        open_ = open_[(open_ < first).any(axis=1) | (top > last).any(axis=1)]  # else wholly within the extremes
        origins = _split(open_, b)
        b //= 2
    return None if last[0] < 0 else (first, last)


def sdf_inside_lattice(sdf: SDF, lo: np.ndarray, hi: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    """Whether each cell centre of a regular lattice over the box ``[lo, hi]`` lies inside ``sdf``.

    Adaptive: the lattice is covered by blocks of 2^k cells that are split in eight only where the
    surface may pass. A block whose centre is farther from the surface than its farthest cell centre
    takes the centre's sign for all its cells (the SDF bounds the distance from below), so the cost
    grows with the surface area, not the volume.

    Returns:
        bool array of shape ``shape``.
    """
    lo, spacing, shape_a, block, origins = _blocks(lo, hi, shape)
    padded = -(-shape_a // block) * block
    levels: list[tuple[int, np.ndarray, np.ndarray]] = []  # (block size, origins, inside) decided
    b = block
    while len(origins):
        decided, inside = _decide(sdf, lo, spacing, origins, b)
        levels.append((b, origins[decided], inside[decided]))
        if b == 1:
            break
        origins = _split(origins[~decided], b)
        b //= 2
    inside = np.zeros(tuple(padded), dtype=bool)
    for b, orig, flag in levels:  # coarse to fine; finer blocks never overlap decided coarse ones
        if not len(orig):
            continue
        if b == 1:
            inside[orig[:, 0], orig[:, 1], orig[:, 2]] = flag
            continue
        coarse = np.zeros(tuple(padded // b), dtype=bool)
        mask = np.zeros_like(coarse)
        idx = orig // b
        coarse[idx[:, 0], idx[:, 1], idx[:, 2]] = flag
        mask[idx[:, 0], idx[:, 1], idx[:, 2]] = True
        up = np.repeat(np.repeat(np.repeat(coarse & mask, b, 0), b, 1), b, 2)
        inside |= up
    return inside[: shape[0], : shape[1], : shape[2]]


def fraction_to_occupancy(inside: np.ndarray, res: int, supersample: int, min_fraction: float) -> np.ndarray:
    """Reduce a (res·s)³ lattice of inside flags to a (res)³ occupancy by the voxel rule."""
    s = supersample
    counts = inside.reshape(res, s, res, s, res, s).sum(axis=(1, 3, 5))
    return counts >= min_fraction * s**3 - 1e-9


def voxelize_sdf(sdf: SDF, res: int = 32, *, supersample: int = DEFAULT_SUPERSAMPLE,
                 min_fraction: float = DEFAULT_MIN_FRACTION) -> np.ndarray:
    """Material occupancy of ``sdf`` on an ``res³`` grid over the grid cube ``[-0.5, 0.5]³``.

    Returns:
        bool array of shape (res, res, res), indexed ``[i, j, k]`` along x, y, z.
    """
    res = check_res(res)
    _check_rule(supersample, min_fraction)
    r = res * supersample
    inside = sdf_inside_lattice(sdf, np.full(3, -0.5), np.full(3, 0.5), (r, r, r))
    return fraction_to_occupancy(inside, res, supersample, min_fraction)


def tight_bounds(sdf: SDF, res: int = 128) -> tuple[np.ndarray, np.ndarray]:
    """A sampled axis-aligned bounding box of the solid, enlarged by one sample spacing so that it
    always holds the solid. Returns ``(lo, hi)``, each of shape (3,)."""
    lo, hi = sdf.bounds()
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))) or np.any(hi <= lo):
        raise ParameterError("the shape is unbounded or empty; clip half-spaces with a finite solid")
    pad = 1e-6 * np.max(hi - lo)
    lo, hi = lo - pad, hi + pad
    extent = sdf_inside_extent(sdf, lo, hi, (res, res, res))
    if extent is None:
        raise ParameterError("the shape has no material (its signed distance is positive everywhere)")
    spacing = (hi - lo) / res
    tlo = lo + extent[0] * spacing - 0.5 * spacing
    thi = lo + (extent[1] + 1) * spacing + 0.5 * spacing
    return np.maximum(tlo, lo), np.minimum(thi, hi)


def normalizing_transform(lo: np.ndarray, hi: np.ndarray, fill: float = 1.0) -> tuple[float, np.ndarray]:
    """Scale and offset that centre the box ``[lo, hi]`` at the origin with its longest side
    ``fill`` long (ShapeNetVox32's convention: the longest side spans the grid).

    A point ``p`` maps to ``p * scale + offset``.
    """
    extent = np.asarray(hi, float) - np.asarray(lo, float)
    if not np.all(np.isfinite(extent)) or extent.max() <= 0:
        raise ParameterError("cannot normalise an empty or unbounded shape")
    scale = fill / extent.max()
    offset = -0.5 * (np.asarray(lo, float) + np.asarray(hi, float)) * scale
    return float(scale), offset


def normalize_sdf(sdf: SDF, fill: float = 1.0) -> SDF:
    """``sdf`` centred in the grid cube with its longest side ``fill`` grid units long."""
    scale, offset = normalizing_transform(*tight_bounds(sdf), fill=fill)
    return sdf.scale(scale).translate(offset)


# -- meshes ---------------------------------------------------------------------------------------

def sdf_to_mesh(sdf: SDF, res: int = 64):
    """The smooth surface of ``sdf`` as a closed triangle mesh (marching cubes on a padded lattice of
    ``res`` samples across the grid cube). Returns a ``trimesh.Trimesh`` with outward normals."""
    import trimesh
    from skimage.measure import marching_cubes

    spacing = 1.0 / res
    n = res + 4  # two samples of padding on each side keep the surface closed
    lo = -0.5 - 1.5 * spacing
    axis = lo + np.arange(n) * spacing
    pts = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)
    values = _evaluate_chunked(sdf, pts).reshape(n, n, n)
    values[[0, -1], :, :] = values[:, [0, -1], :] = values[:, :, [0, -1]] = spacing  # outside
    if values.min() >= 0:
        raise ParameterError("the shape has no material inside the grid cube")
    verts, faces, _, _ = marching_cubes(values, level=0.0, spacing=(spacing,) * 3, method="lewiner")
    verts = verts + lo
    mesh = trimesh.Trimesh(verts, faces[:, ::-1], process=True)  # skimage winds inward for SDFs
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def occupancy_surface(occupancy: np.ndarray, *, level: float = 0.5,
                      smooth_sigma: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The closed surface around an occupancy (or probability) grid, in grid units, as arrays:
    ``vertices`` (V, 3) float64 and ``faces`` (F, 3) int64 wound so that normals point outward
    (positive enclosed volume). The arrays of :func:`occupancy_to_mesh` without trimesh (whose
    import is a few tenths of a second of ``mov3d reconstruct``'s cold start).

    Args:
        occupancy: array of shape (N, N, N), bool or probabilities in [0, 1].
        level: iso-level for probabilities (0.5 for a bool grid).
        smooth_sigma: Gaussian smoothing in voxels before meshing (0: blocky-but-exact).
    """
    from skimage.measure import marching_cubes

    grid = np.asarray(occupancy, dtype=np.float64)
    if grid.ndim != 3 or len(set(grid.shape)) != 1:
        raise ParameterError(f"occupancy must be a cube (N, N, N), got {grid.shape}")
    res = grid.shape[0]
    grid = np.pad(grid, 1)
    if smooth_sigma > 0:
        from scipy.ndimage import gaussian_filter

        grid = gaussian_filter(grid, smooth_sigma)
    if grid.max() <= level:
        raise ParameterError("the grid has no voxel above the iso-level; nothing to mesh")
    spacing = 1.0 / res
    verts, faces, _, _ = marching_cubes(grid, level=level, spacing=(spacing,) * 3, method="lewiner")
    verts = verts.astype(np.float64) - 0.5 - 0.5 * spacing  # padded index 1 is voxel 0, centred at -0.5 + spacing/2
    faces = faces.astype(np.int64)
    if signed_volume(verts, faces) < 0:
        faces = faces[:, ::-1].copy()
    return verts, faces


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """The volume a closed triangle mesh encloses (divergence theorem: the sum of the signed
    tetrahedra from the origin), positive when its faces are wound counter-clockwise seen from outside."""
    v = np.asarray(vertices, np.float64)[np.asarray(faces)]
    return float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0)


def occupancy_to_mesh(occupancy: np.ndarray, *, level: float = 0.5, smooth_sigma: float = 0.0):
    """A closed ``trimesh.Trimesh`` around an occupancy (or probability) grid, in grid units
    (:func:`occupancy_surface`'s arrays)."""
    import trimesh

    verts, faces = occupancy_surface(occupancy, level=level, smooth_sigma=smooth_sigma)
    mesh = trimesh.Trimesh(verts, faces, process=True)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def _ray_parity_inside(vertices: np.ndarray, faces: np.ndarray, axis: int, lo: float, spacing: float,
                       r: int) -> np.ndarray:
    """Inside flags of an r³ lattice of cell centres (lattice origin ``lo``, cell ``spacing``) by the
    parity of surface crossings along rays parallel to ``axis``. Shape (r, r, r), lattice order."""
    u, v = [a for a in range(3) if a != axis]
    tri = vertices[faces]  # (F, 3 corners, 3)
    # Rays sit at cell centres, nudged by an irrational fraction so that none passes exactly through
    # a vertex or along an edge of a mesh with "nice" coordinates.
    jitter = np.array([0.7236067977e-5, 0.4142135623e-5]) * spacing
    pu = tri[:, :, u] - jitter[0]
    pv = tri[:, :, v] - jitter[1]
    # Range of ray indices each triangle's projection can touch.
    i0 = np.clip(np.ceil((pu.min(1) - lo) / spacing - 0.5), 0, r).astype(np.int64)
    i1 = np.clip(np.floor((pu.max(1) - lo) / spacing - 0.5), -1, r - 1).astype(np.int64)
    j0 = np.clip(np.ceil((pv.min(1) - lo) / spacing - 0.5), 0, r).astype(np.int64)
    j1 = np.clip(np.floor((pv.max(1) - lo) / spacing - 0.5), -1, r - 1).astype(np.int64)
    nu = np.maximum(i1 - i0 + 1, 0)
    nv = np.maximum(j1 - j0 + 1, 0)
    counts = nu * nv
    total = int(counts.sum())
    crossings = np.zeros((r, r, r + 1), dtype=np.uint8)
    if total:
        chunk_faces = np.array_split(np.arange(len(faces)), max(1, total // 4_000_000 + 1))
        for fidx in chunk_faces:
            c = counts[fidx]
            t = np.repeat(fidx, c)
            local = np.arange(int(c.sum())) - np.repeat(np.cumsum(c) - c, c)
            iu = i0[t] + local // nv[t]
            iv = j0[t] + local % nv[t]
            x = lo + (iu + 0.5) * spacing
            y = lo + (iv + 0.5) * spacing
            ax, ay = pu[t, 0], pv[t, 0]
            bx, by = pu[t, 1], pv[t, 1]
            cx, cy = pu[t, 2], pv[t, 2]
            # Edge functions (twice the signed areas of the sub-triangles).
            w0 = (bx - x) * (cy - y) - (cx - x) * (by - y)
            w1 = (cx - x) * (ay - y) - (ax - x) * (cy - y)
            w2 = (ax - x) * (by - y) - (bx - x) * (ay - y)
            area = w0 + w1 + w2
            hit = (area != 0) & (((w0 >= 0) & (w1 >= 0) & (w2 >= 0)) | ((w0 <= 0) & (w1 <= 0) & (w2 <= 0)))
            if not hit.any():
                continue
            t, iu, iv = t[hit], iu[hit], iv[hit]
            w0, w1, w2, area = w0[hit], w1[hit], w2[hit], area[hit]
            depth = (w0 * tri[t, 0, axis] + w1 * tri[t, 1, axis] + w2 * tri[t, 2, axis]) / area
            # The first lattice centre beyond the crossing flips parity from there on.
            k = np.clip(np.ceil((depth - lo) / spacing - 0.5), 0, r).astype(np.int64)
            np.add.at(crossings, (iu, iv, k), 1)
    inside = (np.cumsum(crossings, axis=2, dtype=np.uint8)[:, :, :r] & 1).astype(bool)  # (u, v, axis)
    order = np.argsort([u, v, axis])
    return np.transpose(inside, order)


def mesh_inside_lattice(vertices: np.ndarray, faces: np.ndarray, r: int) -> np.ndarray:
    """Inside flags of the r³ lattice of cell centres over the grid cube for a closed mesh: the
    majority vote of ray parity along x, y and z (robust to a ray grazing an edge)."""
    spacing = 1.0 / r
    votes = np.zeros((r, r, r), dtype=np.uint8)
    for axis in range(3):
        votes += _ray_parity_inside(vertices, faces, axis, -0.5, spacing, r)
    return votes >= 2


def _surface_lattice(vertices: np.ndarray, faces: np.ndarray, r: int) -> np.ndarray:
    """Lattice cells (r³ over the grid cube) touched by the surface: triangles sampled densely."""
    tri = vertices[faces]
    spacing = 1.0 / r
    edge = np.max(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2), axis=1)
    steps = np.clip(np.ceil(edge / (0.5 * spacing)), 1, 256).astype(np.int64)
    surface = np.zeros((r, r, r), dtype=bool)
    for n in np.unique(steps):
        sel = tri[steps == n]
        a, b = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
        keep = a + b <= n
        bary = np.stack([a[keep], b[keep], n - a[keep] - b[keep]], axis=1) / n  # (S, 3)
        for start in range(0, len(sel), max(1, 2_000_000 // len(bary))):
            pts = np.einsum("sc,fcd->fsd", bary, sel[start:start + max(1, 2_000_000 // len(bary))])
            idx = np.clip(np.floor((pts.reshape(-1, 3) + 0.5) * r), 0, r - 1).astype(np.int64)
            surface[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    return surface


FILLS = ("auto", "parity", "flood")


def _thin_parts(occupancy: np.ndarray, surface: np.ndarray) -> np.ndarray:
    """The surface voxels of parts too thin for the sub-sample rule (legs, handles, sheets): the
    components (26-connected) of ``surface`` outside ``occupancy`` that reach beyond its one-voxel rim.
    The rim of a bulky part is not added, so closed bulky meshes keep their exact interior."""
    from scipy.ndimage import binary_dilation, label

    extra = surface & ~occupancy
    if not extra.any():
        return extra
    labels, count = label(extra, structure=np.ones((3, 3, 3), bool))
    far = extra & ~binary_dilation(occupancy, structure=np.ones((3, 3, 3), bool))
    keep = np.zeros(count + 1, bool)
    keep[np.unique(labels[far])] = True
    keep[0] = False
    return keep[labels]


def voxelize_mesh(mesh, res: int = 32, *, supersample: int = DEFAULT_SUPERSAMPLE,
                  min_fraction: float = DEFAULT_MIN_FRACTION, fill: str = "auto") -> np.ndarray:
    """Solid occupancy of a mesh already in grid units (see :func:`normalize_mesh`).

    Args:
        mesh: a ``trimesh.Trimesh``.
        res: voxels per side.
        fill: ``"auto"`` (default; closed or open meshes, as ShapeNet's are): the interior by the
            majority vote of ray parity along x, y and z — a hole misleads only the rays through it,
            so a box with a face missing is still a full box — with the sub-sample rule, plus the
            surface voxels of parts too thin for that rule (chair legs, handles, single sheets), as
            binvox keeps them; a closed bulky mesh gets exactly its ``"parity"`` occupancy.
            ``"parity"``: the interior alone, and the mesh must be closed. ``"flood"``: every voxel
            the surface touches and whatever they enclose (binvox's and ``trimesh``'s ``fill``: a
            little fuller, closes holes smaller than a voxel, fills closed cavities too).

    Returns:
        bool array of shape (res, res, res).
    """
    from scipy.ndimage import binary_fill_holes

    res = check_res(res)
    _check_rule(supersample, min_fraction)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if len(faces) == 0:
        raise MeshError("the mesh has no faces")
    r = res * supersample
    if fill == "auto":
        inside = fraction_to_occupancy(mesh_inside_lattice(vertices, faces, r), res, supersample, min_fraction)
        return inside | _thin_parts(inside, _surface_lattice(vertices, faces, res))
    if fill == "parity":
        if not mesh.is_watertight:
            raise MeshError(
                f"the mesh is not closed ({_open_edge_count(mesh)} edges belong to one face only), so its "
                "interior is undefined; repair it, or use fill='flood' (CLI: --fill flood) to fill what "
                "cannot be reached from outside")
        inside = mesh_inside_lattice(vertices, faces, r)
    elif fill == "flood":
        # Surface voxels and everything they enclose (binvox's and trimesh's rule): coarser than the
        # sub-sample rule, but it closes any hole smaller than a voxel.
        return binary_fill_holes(_surface_lattice(vertices, faces, res))
    else:
        raise ParameterError(f"fill must be one of {', '.join(FILLS)}, got {fill!r}")
    return fraction_to_occupancy(inside, res, supersample, min_fraction)


def _open_edge_count(mesh) -> int:
    import trimesh

    edges = mesh.edges_sorted
    groups = trimesh.grouping.group_rows(edges, require_count=1)
    return len(groups)


def normalize_mesh(mesh, fill: float = 1.0):
    """A copy of ``mesh`` centred at the origin with its longest side ``fill`` grid units long."""
    lo, hi = mesh.bounds
    scale, offset = normalizing_transform(lo, hi, fill=fill)
    out = mesh.copy()
    out.apply_scale(scale)
    out.apply_translation(offset)
    return out
