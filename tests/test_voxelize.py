import math

import numpy as np
import pytest
import trimesh

from mov3d.errors import MeshError, ParameterError
from mov3d.shapes.sdf import Box, Cylinder, Sphere, Torus
from mov3d.shapes.voxelize import (
    mesh_inside_lattice,
    normalize_mesh,
    occupancy_to_mesh,
    sdf_inside_extent,
    sdf_inside_lattice,
    sdf_to_mesh,
    tight_bounds,
    voxelize_mesh,
    voxelize_sdf,
)


def test_aligned_box_is_exact():
    # Faces on voxel boundaries: every voxel is wholly in or out, whatever the rule.
    occ = voxelize_sdf(Box((0.25, 0.125, 0.5)), 32)
    assert occ.sum() == 16 * 8 * 32
    assert occ[8:24, 12:20, :].all()


def test_closed_hollow_box_is_hollow_by_hand():
    n = 32
    occ = voxelize_sdf(Box((0.5, 0.5, 0.5)).shell(2 / n), n)
    assert occ.sum() == n**3 - (n - 4) ** 3
    assert not occ[2:-2, 2:-2, 2:-2].any()


def test_sphere_volume():
    r = 0.4
    occ = voxelize_sdf(Sphere(r), 64, min_fraction=0.5)
    volume = occ.sum() / 64**3
    assert abs(volume - 4 / 3 * math.pi * r**3) / (4 / 3 * math.pi * r**3) < 0.02


def test_thin_wall_survives():
    # A wall 0.6 voxel thick centred on a voxel boundary (z = 0 at 32³) covers 0.3 of two layers:
    # one of the four sub-sample rows per layer, a quarter, enough for the default rule. Along x and
    # y it spans ±9.6 voxels: 18 whole voxels, the partial ones fall under a quarter. By hand: 2·18².
    wall = Box((0.3, 0.3, 0.3 / 32))
    occ = voxelize_sdf(wall, 32)
    assert occ.sum() == 2 * 18 * 18
    assert occ[:, :, 15].sum() == occ[:, :, 16].sum() == 18 * 18
    assert not voxelize_sdf(wall, 32, min_fraction=0.5).any()  # a majority rule would lose it


def test_adaptive_lattice_matches_brute_force(rng):
    prog = (Box((0.3, 0.2, 0.1)).rotate("z", 0.4) | Torus(0.25, 0.05).translate((0, 0, 0.2))) - Sphere(0.12)
    lo, hi = np.array([-0.5, -0.45, -0.4]), np.array([0.5, 0.4, 0.45])
    shape = (40, 37, 35)
    got = sdf_inside_lattice(prog, lo, hi, shape)
    spacing = (hi - lo) / np.array(shape)
    centres = lo + (np.indices(shape).reshape(3, -1).T + 0.5) * spacing
    expected = (prog(centres) < 0).reshape(shape)
    assert np.array_equal(got, expected)


@pytest.mark.parametrize("which", ["mixed", "thin legs", "off the lattice", "empty"])
def test_inside_extent_is_the_brute_force_lattices(which):
    """The extremes found without the whole lattice equal the brute-force lattice's (every cell centre
    evaluated): thin parts far apart (only they set the extremes), a lattice whose last blocks reach past it,
    a solid partly outside the lattice, and nothing inside (None)."""
    if which == "mixed":
        prog = (Box((0.3, 0.2, 0.1)).rotate("z", 0.4) | Torus(0.25, 0.05).translate((0, 0, 0.2))) - Sphere(0.12)
        lo, hi, shape = np.array([-0.5, -0.45, -0.4]), np.array([0.5, 0.4, 0.45]), (40, 37, 35)
    elif which == "thin legs":  # four legs of a table, a few cells thick, and a thin top
        legs = [Box((0.01, 0.012, 0.2)).translate((x, y, -0.1)) for x in (-0.4, 0.37) for y in (-0.3, 0.33)]
        prog = Box((0.42, 0.35, 0.008)).translate((0, 0, 0.1))
        for leg in legs:
            prog = prog | leg
        lo, hi, shape = np.full(3, -0.5), np.full(3, 0.5), (96, 96, 96)
    elif which == "off the lattice":
        prog = Sphere(0.3).translate((0.35, 0.0, -0.2))
        lo, hi, shape = np.full(3, -0.5), np.array([0.5, 0.5, 0.2]), (33, 50, 21)
    else:
        prog = Sphere(0.1).translate((2.0, 0, 0))
        lo, hi, shape = np.full(3, -0.5), np.full(3, 0.5), (24, 24, 24)
    spacing = (hi - lo) / np.array(shape)
    centres = lo + (np.indices(shape).reshape(3, -1).T + 0.5) * spacing
    inside = np.argwhere((prog(centres) < 0).reshape(shape))
    got = sdf_inside_extent(prog, lo, hi, shape)
    if which == "empty":
        assert len(inside) == 0 and got is None
        return
    assert np.array_equal(got[0], inside.min(axis=0)) and np.array_equal(got[1], inside.max(axis=0))


def test_tight_bounds_of_a_rotated_cylinder():
    cyl = Cylinder(0.1, 0.3).rotate("y", math.pi / 2)  # along x: conservative box is loose after rotation
    lo, hi = tight_bounds(cyl, res=128)
    assert np.all(lo <= [-0.3, -0.1, -0.1]) and np.all(hi >= [0.3, 0.1, 0.1])
    assert np.all(hi - lo <= np.array([0.6, 0.2, 0.2]) + 3 * 0.6 / 128)


def test_sdf_mesh_is_closed_with_the_right_volume():
    mesh = sdf_to_mesh(Sphere(0.4), 64)
    assert mesh.is_watertight
    assert abs(mesh.volume - 4 / 3 * math.pi * 0.4**3) / (4 / 3 * math.pi * 0.4**3) < 0.01


def test_parity_matches_trimesh_contains(rng):
    """Ray parity against trimesh's own point-in-mesh test (an independent implementation)."""
    mesh = trimesh.creation.torus(0.3, 0.1, major_sections=48, minor_sections=24)
    mesh.apply_transform(trimesh.transformations.rotation_matrix(0.5, [1, 1, 0]))
    r = 24
    got = mesh_inside_lattice(np.asarray(mesh.vertices), np.asarray(mesh.faces), r)
    centres = (np.indices((r, r, r)).reshape(3, -1).T + 0.5) / r - 0.5
    expected = mesh.contains(centres).reshape(r, r, r)
    assert (got != expected).sum() <= 2, f"{(got != expected).sum()} lattice points disagree"
    assert got.sum() > 100


def test_mesh_and_sdf_voxelize_alike():
    prog = Box((0.4, 0.2, 0.1)) | Cylinder(0.08, 0.35).translate((0.2, 0, 0))
    occ_sdf = voxelize_sdf(prog, 32)
    occ_mesh = voxelize_mesh(sdf_to_mesh(prog, 96), 32)
    iou = (occ_sdf & occ_mesh).sum() / (occ_sdf | occ_mesh).sum()
    assert iou > 0.97


def test_open_meshes_and_the_fill_rules():
    mesh = trimesh.creation.box((0.8, 0.8, 0.8))
    side = np.isclose(mesh.face_normals[:, 0], -1.0)  # both triangles of the cube's -x side
    holed = trimesh.Trimesh(mesh.vertices, mesh.faces[~side], process=True)  # that side open
    assert side.sum() == 2 and not holed.is_watertight
    with pytest.raises(MeshError, match="not closed"):
        voxelize_mesh(holed, 16, fill="parity")
    closed = voxelize_mesh(mesh, 16, fill="parity")
    assert np.array_equal(closed, voxelize_sdf(Box((0.4, 0.4, 0.4)), 16))
    # auto: a closed bulky mesh gets exactly its parity occupancy; the open one too (the rays along
    # the open face's normal are outvoted by the other two axes)
    assert np.array_equal(voxelize_mesh(mesh, 16), closed)
    assert np.array_equal(voxelize_mesh(holed, 16), closed)
    flooded = voxelize_mesh(mesh, 16, fill="flood")
    assert (closed & flooded).sum() / (closed | flooded).sum() > 0.85


def test_parts_thinner_than_a_voxel_are_kept():
    """A frame of rods 1/5 voxel thick (a chair's legs at 32³): the sub-sample rule sees nothing, the
    auto rule keeps every rod as a line of surface voxels, connected, along its whole length."""
    rods = []
    for x in (-0.3, 0.3):
        for y in (-0.3, 0.3):
            rod = trimesh.creation.cylinder(radius=0.003, height=0.8, sections=8)
            rod.apply_translation((x, y, 0.0))
            rods.append(rod)
    top = trimesh.creation.box((0.7, 0.7, 0.004))
    top.apply_translation((0, 0, 0.4))
    mesh = trimesh.util.concatenate([*rods, top])
    assert not voxelize_mesh(mesh, 32, fill="parity").any()  # every part thinner than the sub-sample rule
    occ = voxelize_mesh(mesh, 32)
    from scipy import ndimage

    assert ndimage.label(occ, structure=np.ones((3, 3, 3)))[1] == 1  # legs and top hold together
    for x in (-0.3, 0.3):
        for y in (-0.3, 0.3):
            i, j = (int(np.floor((v + 0.5) * 32)) for v in (x, y))
            column = occ[max(i - 1, 0):i + 2, max(j - 1, 0):j + 2].any(axis=(0, 1))
            assert column.sum() >= 24, f"rod at {x, y}: {column.sum()} of ~26 voxels"  # 0.8 of 32
    assert occ[:, :, int((0.4 + 0.5) * 32) - 1:int((0.4 + 0.5) * 32) + 1].sum() >= 20 * 20  # the thin top


def test_occupancy_mesh_round_trip(rng):
    # A random grid: voxels touching only along an edge make the surface non-manifold (trimesh does
    # not call it watertight), yet it is closed, so ray parity recovers every voxel centre exactly.
    occ = rng.random((12, 12, 12)) < 0.3
    mesh = occupancy_to_mesh(occ)
    inside = mesh_inside_lattice(np.asarray(mesh.vertices), np.asarray(mesh.faces), 12)
    assert np.array_equal(inside, occ)
    # A shape's grid gives a watertight mesh that the public voxelizer accepts.
    solid = voxelize_sdf(Box((0.3, 0.2, 0.1)) | Sphere(0.2).translate((0.2, 0, 0.1)), 16)
    mesh = occupancy_to_mesh(solid)
    assert mesh.is_watertight
    assert np.array_equal(voxelize_mesh(mesh, 16, supersample=1, min_fraction=1.0), solid)


def test_occupancy_surface_volume_and_ply_round_trip(tmp_path, rng):
    """A 5x4x3-voxel block's surface encloses a positive volume (outward faces) between the block
    shrunk by half a voxel on every side and the block itself, the same as trimesh's; trimesh reads
    the PLY back to the same arrays; bad faces write nothing."""
    from mov3d.shapes.io import write_ply
    from mov3d.shapes.voxelize import occupancy_surface, signed_volume

    occ = np.zeros((16, 16, 16), bool)
    occ[2:7, 3:7, 4:7] = True
    vertices, faces = occupancy_surface(occ)
    voxel = (1 / 16) ** 3  # marching cubes at 0.5 chamfers the block's edges and corners
    assert 4 * 3 * 2 * voxel < signed_volume(vertices, faces) < 60 * voxel
    mesh = occupancy_to_mesh(occ)
    assert np.isclose(signed_volume(vertices, faces), mesh.volume, rtol=1e-9)
    path = write_ply(tmp_path / "block.ply", vertices, faces)
    back = trimesh.load(path, process=False)
    assert np.allclose(back.vertices, vertices, atol=1e-6) and np.array_equal(back.faces, faces)
    # a random grid: the surface is closed and outward whatever the grid
    occ = rng.random((10, 10, 10)) < 0.4
    vertices, faces = occupancy_surface(occ)
    assert signed_volume(vertices, faces) > 0
    with pytest.raises(ParameterError):
        write_ply(tmp_path / "bad.ply", vertices, faces + len(vertices))
    assert not (tmp_path / "bad.ply").exists()


def test_normalize_mesh_centres_and_scales():
    mesh = trimesh.creation.box((2.0, 1.0, 0.5))
    mesh.apply_translation((5, -3, 1))
    out = normalize_mesh(mesh)
    assert np.allclose(out.bounds, [[-0.5, -0.25, -0.125], [0.5, 0.25, 0.125]])


@pytest.mark.parametrize("res", [3, 0, -1, 257, 10**6, 8.5, True])
def test_bad_resolution(res):
    with pytest.raises(ParameterError):
        voxelize_sdf(Sphere(0.3), res)


def test_bad_rule():
    with pytest.raises(ParameterError):
        voxelize_sdf(Sphere(0.3), 8, min_fraction=0)
    with pytest.raises(ParameterError):
        voxelize_mesh(trimesh.creation.box((0.5, 0.5, 0.5)), 8, fill="magic")


def test_extents_frame_orders_the_axes_by_extent_and_forgets_the_pose():
    """``to_frame(g, "extents")``: axes reordered so the extents descend; the same grid for any axis
    permutation of a shape with distinct extents; idempotent; ``canonical`` is the identity."""
    import itertools

    from mov3d.errors import ParameterError
    from mov3d.shapes.grid import extent_order, to_frame

    g = np.zeros((16, 16, 16), bool)
    g[5:11, 1:15, 3:13] = True  # extents 6, 14, 10
    g[5, 1, 3] = False  # not symmetric
    assert extent_order(g) == (1, 2, 0)
    framed = to_frame(g, "extents")
    assert [int(framed.any(axis=tuple(b for b in range(3) if b != a)).sum()) for a in range(3)] == [14, 10, 6]
    assert framed.sum() == g.sum() and np.array_equal(to_frame(framed, "extents"), framed)
    for perm in itertools.permutations(range(3)):
        assert np.array_equal(to_frame(np.transpose(g, perm), "extents"), framed)
    assert to_frame(g, "canonical") is g
    p = g * 0.7  # probabilities follow the order of their own occupancy only when asked
    assert np.array_equal(to_frame(p, "extents", order_of=g), framed * 0.7)
    assert extent_order(np.zeros((4, 4, 4))) == (0, 1, 2)
    with pytest.raises(ParameterError):
        to_frame(g, "upright")
    with pytest.raises(ParameterError):
        extent_order(np.zeros((4, 4)))
