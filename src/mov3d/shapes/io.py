"""Mesh files (OFF, OBJ, PLY, STL) and binvox voxel files.

Frames: mov3d's object frame is z-up. ShapeNet meshes and ShapeNetVox32 binvox files are y-up; their
readers take ``up="y"`` and rotate +90° about x on read (``(x, y, z) -> (x, -z, y)``), so that the
file's up axis becomes +z. ModelNet's aligned OFF files are already z-up (``up="z"``, the default for
meshes).
"""

from __future__ import annotations

import os
import re
import warnings
from pathlib import Path

import numpy as np

from mov3d.errors import MeshError, ParameterError, VoxelFormatError
from mov3d.fileio import atomic_file
from mov3d.shapes.grid import VoxelGrid

MESH_SUFFIXES = (".off", ".obj", ".ply", ".stl")
MAX_BINVOX_DIM = 1024  # 1024³ voxels is 1 GB of booleans; ShapeNetVox32 is 32³

# (3, 3) rotation taking a y-up frame to mov3d's z-up frame: +90° about x.
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _check_up(up: str) -> str:
    if up not in ("y", "z"):
        raise ParameterError(f"up must be 'y' or 'z', got {up!r}")
    return up


# -- OFF ------------------------------------------------------------------------------------------

def parse_off(text: str, *, source: str = "<string>") -> tuple[np.ndarray, np.ndarray]:
    """Parse an OFF file's text into ``(vertices (V, 3) float64, faces (F, 3) int64)``.

    Polygons are fan-triangulated. Accepts ModelNet's quirk of a first line with ``OFF`` glued to
    the counts (``OFF490 518 0``) and ``#`` comments.
    """
    lines = [ln.split("#", 1)[0].strip() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln]
    if not lines:
        raise MeshError(f"{source}: empty OFF file")
    head = re.match(r"^(C|N|ST|4)?OFF\s*(.*)$", lines[0])
    if head is None:
        raise MeshError(f"{source}: not an OFF file (first line {lines[0][:40]!r} does not start with 'OFF')")
    if head.group(1):
        raise MeshError(f"{source}: {head.group(1)}OFF variants are not supported; save it as plain OFF")
    rest = head.group(2).split()
    body = lines[1:]
    if not rest:  # the counts are on the next line
        if not body:
            raise MeshError(f"{source}: truncated OFF file (no vertex/face counts)")
        rest, body = body[0].split(), body[1:]
    try:
        n_vertices, n_faces = int(rest[0]), int(rest[1])
    except (IndexError, ValueError):
        raise MeshError(f"{source}: malformed OFF counts line {' '.join(rest)!r}; "
                        "expected 'n_vertices n_faces n_edges'") from None
    if n_vertices < 0 or n_faces < 0:
        raise MeshError(f"{source}: negative counts in the OFF header")
    if len(body) < n_vertices + n_faces:
        raise MeshError(f"{source}: truncated OFF file: header promises {n_vertices} vertices and {n_faces} "
                        f"faces, the file has {len(body)} data lines")
    try:
        vertices = np.array([[float(x) for x in ln.split()[:3]] for ln in body[:n_vertices]], dtype=np.float64)
    except ValueError as exc:
        raise MeshError(f"{source}: malformed vertex line ({exc})") from None
    if n_vertices and vertices.shape != (n_vertices, 3):
        raise MeshError(f"{source}: every vertex line needs three coordinates")
    triangles: list[tuple[int, int, int]] = []
    for ln in body[n_vertices:n_vertices + n_faces]:
        try:
            items = [int(x) for x in ln.split()]
        except ValueError:
            raise MeshError(f"{source}: malformed face line {ln[:40]!r}") from None
        if not items or len(items) < items[0] + 1 or items[0] < 3:
            raise MeshError(f"{source}: malformed face line {ln[:40]!r}")
        idx = items[1:items[0] + 1]
        if min(idx) < 0 or max(idx) >= n_vertices:
            raise MeshError(f"{source}: a face refers to a vertex that does not exist")
        triangles.extend((idx[0], idx[i], idx[i + 1]) for i in range(1, len(idx) - 1))
    faces = np.array(triangles, dtype=np.int64).reshape(-1, 3)
    if len(faces) and (faces.min() < 0 or faces.max() >= n_vertices):
        raise MeshError(f"{source}: a face refers to a vertex that does not exist")
    return vertices.reshape(-1, 3), faces


def write_off(path: str | os.PathLike, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Write a triangle mesh as OFF (atomically)."""
    with atomic_file(path) as tmp, open(tmp, "w") as fh:
        fh.write(f"OFF\n{len(vertices)} {len(faces)} 0\n")
        np.savetxt(fh, np.asarray(vertices, float), fmt="%.9g")
        np.savetxt(fh, np.column_stack([np.full(len(faces), 3), faces]), fmt="%d")


# -- meshes ---------------------------------------------------------------------------------------

def load_mesh(path: str | os.PathLike, *, up: str = "z"):
    """Read a triangle mesh (OFF, OBJ, PLY or STL) into a ``trimesh.Trimesh`` in the z-up frame.

    Duplicate vertices are merged. Raises :class:`MeshError` for a missing, unreadable, truncated or
    empty file. The mesh is *not* normalised: see :func:`mov3d.shapes.voxelize.normalize_mesh`.
    """
    import trimesh

    _check_up(up)
    path = Path(path)
    if not path.is_file():
        raise MeshError(f"mesh file not found: {path}")
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise MeshError(f"{path}: unsupported mesh format {suffix!r}; use one of {', '.join(MESH_SUFFIXES)}")
    if suffix == ".off":
        try:
            text = path.read_text(errors="strict")
        except UnicodeDecodeError:
            raise MeshError(f"{path}: not a text OFF file") from None
        vertices, faces = parse_off(text, source=str(path))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            mesh = trimesh.Trimesh(vertices, faces, process=True)
    else:
        try:
            with warnings.catch_warnings():  # numpy's cast warnings on damaged numbers: the checks below decide
                warnings.simplefilter("ignore", RuntimeWarning)
                loaded = trimesh.load(path, force="mesh", process=True)
        except Exception as exc:  # trimesh raises many types for bad files
            raise MeshError(f"{path}: could not read the mesh ({type(exc).__name__}: {exc})") from None
        if not isinstance(loaded, trimesh.Trimesh):
            raise MeshError(f"{path}: the file holds no triangle mesh")
        mesh = loaded
    if len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise MeshError(f"{path}: the mesh is empty (no faces)")
    if not np.all(np.isfinite(mesh.vertices)):
        raise MeshError(f"{path}: the mesh has NaN or infinite vertex coordinates")
    mesh.remove_unreferenced_vertices()
    if np.ptp(mesh.vertices, axis=0).max() <= 0:
        raise MeshError(f"{path}: all vertices coincide; the mesh has no extent")
    if up == "y":
        mesh.vertices = mesh.vertices @ Y_UP_TO_Z_UP.T
    return mesh


def write_ply(path: str | os.PathLike, vertices: np.ndarray, faces: np.ndarray) -> Path:
    """A triangle mesh as binary little-endian PLY (float32 ``x y z``, ``vertex_indices`` as uchar-counted
    int32 lists: what MeshLab, Blender and trimesh read), written atomically, in numpy alone."""
    v = np.ascontiguousarray(vertices, "<f4").reshape(-1, 3)
    f = np.asarray(faces).reshape(-1, 3)
    if len(f) and (f.min() < 0 or f.max() >= len(v)):
        raise ParameterError(f"face indices must lie in [0, {len(v)}), got {f.min()}..{f.max()}")
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(v)}\nproperty float x\n"
              f"property float y\nproperty float z\nelement face {len(f)}\n"
              "property list uchar int vertex_indices\nend_header\n").encode("ascii")
    rows = np.zeros(len(f), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    rows["n"], rows["i"] = 3, f
    path = Path(path)
    with atomic_file(path) as tmp:
        tmp.write_bytes(header + v.tobytes() + rows.tobytes())
    return path


def save_mesh(path: str | os.PathLike, mesh) -> Path:
    """Write a mesh (format from the suffix: .ply, .obj, .off, .stl) atomically."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise ParameterError(f"unsupported mesh format {suffix!r}; use one of {', '.join(MESH_SUFFIXES)}")
    if suffix == ".off":
        write_off(path, mesh.vertices, mesh.faces)
        return path
    with atomic_file(path) as tmp:
        mesh.export(tmp, file_type=suffix[1:])
    return path


# -- binvox ---------------------------------------------------------------------------------------

def read_binvox(path: str | os.PathLike, *, up: str = "y") -> VoxelGrid:
    """Read a binvox file (https://www.patrickmin.com/binvox/binvox.html) as a :class:`VoxelGrid`.

    binvox stores voxels run-length encoded with x slowest, then z, then y. ShapeNetVox32's files
    are y-up, hence the default ``up="y"``, which turns them into mov3d's z-up frame. ``size_m`` is
    the file's ``scale`` (the grid's edge in model units). The file's ``translate`` is dropped: mov3d
    grids are centred on the object frame's origin.
    """
    _check_up(up)
    path = Path(path)
    if not path.is_file():
        raise VoxelFormatError(f"binvox file not found: {path}")
    raw = path.read_bytes()
    dims, scale, data_start = _parse_binvox_header(raw, str(path))
    rle = np.frombuffer(raw, dtype=np.uint8, offset=data_start)
    if len(rle) % 2:
        raise VoxelFormatError(f"{path}: truncated binvox data (odd number of run-length bytes)")
    values, counts = rle[0::2], rle[1::2].astype(np.int64)
    total = int(counts.sum())
    expected = int(np.prod(dims))
    if total != expected:
        raise VoxelFormatError(f"{path}: binvox data has {total} voxels, the header says {dims} = {expected}"
                               + (" (truncated file?)" if total < expected else ""))
    if np.any(values > 1):
        raise VoxelFormatError(f"{path}: binvox voxel values must be 0 or 1")
    flat = np.repeat(values.astype(bool), counts)
    data_xzy = flat.reshape(dims[0], dims[2], dims[1])  # C order: x slowest, y fastest
    if up == "y":
        occupancy = data_xzy[:, ::-1, :]  # ours [i, j, k] = file [x=i, y=k, z=N-1-j]
    else:
        occupancy = np.transpose(data_xzy, (0, 2, 1))
    try:
        return VoxelGrid(np.ascontiguousarray(occupancy), scale)
    except ParameterError as exc:
        raise VoxelFormatError(f"{path}: {exc}") from exc


def _parse_binvox_header(raw: bytes, source: str) -> tuple[tuple[int, int, int], float, int]:
    pos = 0
    lines: list[str] = []
    while True:
        end = raw.find(b"\n", pos)
        if end < 0:
            raise VoxelFormatError(f"{source}: truncated binvox header (no 'data' line)")
        line = raw[pos:end].decode("ascii", errors="replace").strip()
        pos = end + 1
        if line == "data":
            break
        lines.append(line)
        if len(lines) > 32:
            raise VoxelFormatError(f"{source}: not a binvox file (no 'data' line in the header)")
    if not lines or not lines[0].startswith("#binvox"):
        raise VoxelFormatError(f"{source}: not a binvox file (it must start with '#binvox')")
    dims = None
    scale = 1.0
    for line in lines[1:]:
        key, _, value = line.partition(" ")
        try:
            if key == "dim":
                d = [int(v) for v in value.split()]
                if len(d) != 3 or min(d) <= 0:
                    raise ValueError(value)
                if max(d) > MAX_BINVOX_DIM:
                    raise VoxelFormatError(f"{source}: binvox dim {' '.join(map(str, d))} is larger than "
                                           f"{MAX_BINVOX_DIM} (refused before reading the data)")
                dims = (d[0], d[1], d[2])
            elif key == "scale":
                scale = float(value)
                if not np.isfinite(scale) or scale <= 0:
                    raise VoxelFormatError(f"{source}: binvox scale must be a positive number, got {value!r}")
        except ValueError:
            raise VoxelFormatError(f"{source}: malformed binvox header line {line!r}") from None
    if dims is None:
        raise VoxelFormatError(f"{source}: binvox header has no 'dim' line")
    if len(set(dims)) != 1:
        raise VoxelFormatError(f"{source}: only cubic binvox grids are supported, got dim {dims}")
    return dims, scale, pos


def binvox_bytes(grid: VoxelGrid, *, up: str = "y") -> bytes:
    """The binvox encoding of ``grid`` (inverse of :func:`read_binvox` with the same ``up``)."""
    _check_up(up)
    n = grid.res
    if up == "y":
        data_xzy = grid.occupancy[:, ::-1, :]
    else:
        data_xzy = np.transpose(grid.occupancy, (0, 2, 1))
    flat = np.ascontiguousarray(data_xzy).reshape(-1).astype(np.uint8)
    change = np.flatnonzero(np.diff(flat)) + 1
    starts = np.concatenate([[0], change])
    lengths = np.diff(np.concatenate([starts, [len(flat)]]))
    values = flat[starts]
    # Runs longer than 255 are split into several (value, count) pairs.
    pieces = -(-lengths // 255)
    run_values = np.repeat(values, pieces)
    run_counts = np.full(int(pieces.sum()), 255, dtype=np.int64)
    last = np.cumsum(pieces) - 1
    run_counts[last] = lengths - 255 * (pieces - 1)
    rle = np.empty(2 * len(run_values), dtype=np.uint8)
    rle[0::2] = run_values
    rle[1::2] = run_counts
    half = grid.size_m / 2
    header = (f"#binvox 1\ndim {n} {n} {n}\ntranslate {-half!r} {-half!r} {-half!r}\n"
              f"scale {grid.size_m!r}\ndata\n").encode()
    return header + rle.tobytes()


def write_binvox(path: str | os.PathLike, grid: VoxelGrid, *, up: str = "y") -> Path:
    """Write ``grid`` as binvox (atomically); ``up="y"`` writes ShapeNetVox32's y-up layout."""
    path = Path(path)
    data = binvox_bytes(grid, up=up)
    with atomic_file(path) as tmp:
        tmp.write_bytes(data)
    return path


def load_voxels(path: str | os.PathLike) -> VoxelGrid:
    """Read ``.npz`` or ``.binvox`` (y-up, as ShapeNetVox32) by suffix."""
    suffix = Path(path).suffix.lower()
    if suffix == ".npz":
        return VoxelGrid.load(path)
    if suffix == ".binvox":
        return read_binvox(path)
    raise VoxelFormatError(f"{path}: unknown voxel format {suffix!r}; use .npz or .binvox")


def save_voxels(path: str | os.PathLike, grid: VoxelGrid) -> Path:
    """Write ``.npz`` or ``.binvox`` by suffix."""
    suffix = Path(path).suffix.lower()
    if suffix == ".npz":
        return grid.save(path)
    if suffix == ".binvox":
        return write_binvox(path, grid)
    raise ParameterError(f"{path}: unknown voxel format {suffix!r}; use .npz or .binvox")
