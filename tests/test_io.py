import numpy as np
import pytest
import trimesh

from mov3d.errors import MeshError, VoxelFormatError
from mov3d.shapes.grid import VoxelGrid
from mov3d.shapes.io import (
    Y_UP_TO_Z_UP,
    binvox_bytes,
    load_mesh,
    load_voxels,
    parse_off,
    read_binvox,
    save_mesh,
    write_binvox,
    write_off,
)

CUBE_OFF = """OFF
# a unit cube, quads
8 6 12
0 0 0
1 0 0
1 1 0
0 1 0
0 0 1
1 0 1
1 1 1
0 1 1
4 0 3 2 1
4 4 5 6 7
4 0 1 5 4
4 2 3 7 6
4 1 2 6 5
4 0 4 7 3
"""


def test_off_quads_are_triangulated():
    v, f = parse_off(CUBE_OFF)
    assert v.shape == (8, 3) and f.shape == (12, 3)
    mesh = trimesh.Trimesh(v, f)
    assert mesh.is_watertight and np.isclose(abs(mesh.volume), 1.0)


def test_off_modelnet_header_quirk():
    lines = CUBE_OFF.splitlines()
    glued = "\n".join(["OFF8 6 12"] + [ln for ln in lines[3:]])  # ModelNet: counts glued to 'OFF'
    v, f = parse_off(glued)
    assert v.shape == (8, 3) and f.shape == (12, 3)
    assert np.array_equal(parse_off(CUBE_OFF)[1], f)


@pytest.mark.parametrize("text,match", [
    ("", "empty"),
    ("PLY\n3 1 0\n", "not an OFF"),
    ("OFF\n8 6 0\n0 0 0\n", "truncated"),
    ("OFF\nx y z\n", "counts"),
    ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", "does not exist"),
    ("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1\n", "malformed face"),
    ("OFF\n3 1 0\n0 0 a\n1 0 0\n0 1 0\n3 0 1 2\n", "vertex"),
])
def test_off_bad_input(text, match):
    with pytest.raises(MeshError, match=match):
        parse_off(text)


def test_off_round_trip(tmp_path):
    mesh = trimesh.creation.icosphere(2)
    write_off(tmp_path / "s.off", mesh.vertices, mesh.faces)
    back = load_mesh(tmp_path / "s.off")
    assert np.allclose(back.vertices, mesh.vertices, atol=1e-8)
    assert back.is_watertight


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".stl"])
def test_other_formats_read_back(tmp_path, suffix):
    mesh = trimesh.creation.box((1.0, 2.0, 3.0))
    save_mesh(tmp_path / f"box{suffix}", mesh)
    back = load_mesh(tmp_path / f"box{suffix}")
    assert np.allclose(sorted(back.extents), [1, 2, 3])
    assert back.is_watertight


def test_y_up_meshes_are_turned_z_up(tmp_path):
    mesh = trimesh.creation.box((1.0, 3.0, 2.0))  # tallest along y
    save_mesh(tmp_path / "tall.ply", mesh)
    back = load_mesh(tmp_path / "tall.ply", up="y")
    assert np.allclose(back.extents, [1.0, 2.0, 3.0])
    assert np.allclose(Y_UP_TO_Z_UP @ [0, 1, 0], [0, 0, 1])


@pytest.mark.parametrize("content,match", [
    (b"", "could not read|empty"),
    (b"ply\nformat binary_little_endian 1.0\nelement vertex 100\nproperty float x\nend_header\n\x00\x01",
     "could not read|empty"),
    (b"\x89garbage\xff\xfe", "could not read|empty"),
])
def test_bad_mesh_files(tmp_path, content, match):
    path = tmp_path / "bad.ply"
    path.write_bytes(content)
    with pytest.raises(MeshError, match=match):
        load_mesh(path)


def test_missing_and_unsupported(tmp_path):
    with pytest.raises(MeshError, match="not found"):
        load_mesh(tmp_path / "nope.off")
    (tmp_path / "x.fbx").write_text("x")
    with pytest.raises(MeshError, match="unsupported"):
        load_mesh(tmp_path / "x.fbx")


def test_degenerate_mesh(tmp_path):
    (tmp_path / "p.off").write_text("OFF\n3 1 0\n0 0 0\n0 0 0\n0 0 0\n3 0 1 2\n")
    with pytest.raises(MeshError):
        load_mesh(tmp_path / "p.off")


# -- binvox ---------------------------------------------------------------------------------------

def _random_grid(rng, n=32):
    occ = rng.random((n, n, n)) < 0.2
    occ[:4] = True  # long runs (> 255) exercise run splitting
    return VoxelGrid(occ, 0.731)


@pytest.mark.parametrize("up", ["y", "z"])
def test_binvox_round_trip_bit_exact(tmp_path, rng, up):
    grid = _random_grid(rng)
    write_binvox(tmp_path / "g.binvox", grid, up=up)
    back = read_binvox(tmp_path / "g.binvox", up=up)
    assert back == grid
    assert binvox_bytes(back, up=up) == (tmp_path / "g.binvox").read_bytes()


def test_binvox_against_trimesh_reader(tmp_path, rng):
    """trimesh's binvox reader (independent) sees the file's own x, y, z axes."""
    from trimesh.exchange.binvox import load_binvox

    grid = _random_grid(rng, 16)
    write_binvox(tmp_path / "g.binvox", grid, up="z")  # file axes = ours
    with open(tmp_path / "g.binvox", "rb") as fh:
        theirs = load_binvox(fh).matrix
    assert np.array_equal(theirs, grid.occupancy)
    write_binvox(tmp_path / "h.binvox", grid, up="y")  # file is y-up: file y = our z, file z = our -y
    with open(tmp_path / "h.binvox", "rb") as fh:
        theirs = load_binvox(fh).matrix
    i, j, k = 3, 5, 11
    assert theirs[i, k, 15 - j] == grid.occupancy[i, j, k]
    assert np.array_equal(np.transpose(theirs, (0, 2, 1))[:, ::-1, :], grid.occupancy)


def test_binvox_written_by_trimesh_reads(tmp_path, rng):
    from trimesh.exchange.binvox import export_binvox
    from trimesh.voxel import VoxelGrid as TmGrid

    occ = rng.random((8, 8, 8)) < 0.5
    (tmp_path / "t.binvox").write_bytes(export_binvox(TmGrid(occ)))
    assert np.array_equal(read_binvox(tmp_path / "t.binvox", up="z").occupancy, occ)


@pytest.mark.parametrize("mutate,match", [
    (lambda b: b[: len(b) // 2], "truncated|voxels"),
    (lambda b: b.replace(b"#binvox", b"#voxbin"), "not a binvox"),
    (lambda b: b.replace(b"dim 8 8 8", b"dim 8 8 4"), "cubic"),
    (lambda b: b.replace(b"dim 8 8 8", b"dim 8 x 8"), "malformed"),
    (lambda b: b.split(b"data\n")[0], "no 'data'"),
    (lambda b: b[:-1], "truncated|voxels"),
])
def test_binvox_bad_input(tmp_path, rng, mutate, match):
    good = binvox_bytes(VoxelGrid(rng.random((8, 8, 8)) < 0.5))
    path = tmp_path / "bad.binvox"
    path.write_bytes(mutate(good))
    with pytest.raises(VoxelFormatError, match=match):
        read_binvox(path)


# -- npz ------------------------------------------------------------------------------------------

def test_npz_round_trip_bit_exact(tmp_path, rng):
    occ = rng.random((16, 16, 16)) < 0.3
    mat = rng.integers(0, 7, size=occ.shape).astype(np.uint8)
    grid = VoxelGrid(occ, 0.25, mat)
    grid.save(tmp_path / "a.npz")
    back = VoxelGrid.load(tmp_path / "a.npz")
    assert back == grid and back.material.dtype == np.uint8
    assert not back.material[~occ].any()
    back.save(tmp_path / "b.npz")
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    with np.load(tmp_path / "a.npz") as data:
        assert set(data.files) == {"occupancy", "material", "size_m"}
    assert load_voxels(tmp_path / "a.npz") == grid


def test_npz_bad_input(tmp_path, rng):
    grid = VoxelGrid(rng.random((8, 8, 8)) < 0.5)
    grid.save(tmp_path / "g.npz")
    raw = (tmp_path / "g.npz").read_bytes()
    (tmp_path / "t.npz").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(VoxelFormatError):
        VoxelGrid.load(tmp_path / "t.npz")
    np.savez(tmp_path / "k.npz", voxels=np.zeros((8, 8, 8), bool))
    with pytest.raises(VoxelFormatError, match="occupancy"):
        VoxelGrid.load(tmp_path / "k.npz")
    np.savez(tmp_path / "s.npz", occupancy=np.zeros((8, 8, 4), bool))
    with pytest.raises(VoxelFormatError, match="cube"):
        VoxelGrid.load(tmp_path / "s.npz")
    with pytest.raises(VoxelFormatError, match="not found"):
        VoxelGrid.load(tmp_path / "missing.npz")
    with pytest.raises(VoxelFormatError, match="unknown voxel format"):
        load_voxels(tmp_path / "g.vox")
    # a plain .npy under an .npz name, a directory, a damaged member, a complex size: each our error
    np.save(tmp_path / "plain.npy", np.zeros((8, 8, 8), bool))
    (tmp_path / "plain.npy").rename(tmp_path / "plain.npz")
    with pytest.raises(VoxelFormatError, match="single .npy array"):
        VoxelGrid.load(tmp_path / "plain.npz")
    (tmp_path / "dir.npz").mkdir()
    with pytest.raises(VoxelFormatError, match="not found"):
        VoxelGrid.load(tmp_path / "dir.npz")
    at = raw.index(b"occupancy.npy") + 200  # inside the compressed member's data
    (tmp_path / "z.npz").write_bytes(raw[:at] + bytes(b ^ 0xFF for b in raw[at:at + 16]) + raw[at + 16:])
    with pytest.raises(VoxelFormatError, match="not a readable"):
        VoxelGrid.load(tmp_path / "z.npz")
    np.savez(tmp_path / "c.npz", occupancy=np.zeros((8, 8, 8), bool), size_m=np.array(1 + 2j))
    with pytest.raises(VoxelFormatError):
        VoxelGrid.load(tmp_path / "c.npz")


def test_voxel_grid_frame():
    grid = VoxelGrid(np.zeros((4, 4, 4), bool), size_m=2.0)
    occ = grid.occupancy.copy()
    occ[0, 1, 3] = True
    grid = VoxelGrid(occ, 2.0)
    # centre of voxel (i, j, k) = ((i + 0.5) / N - 0.5) * size_m
    assert np.allclose(grid.centers_m(), [[-0.75, -0.25, 0.75]])
    assert grid.volume_m3 == pytest.approx(0.125)
