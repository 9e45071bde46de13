import math

import numpy as np
import pytest

from conftest import assert_close
from mov3d.errors import ParameterError
from mov3d.shapes.sdf import (
    Box,
    Capsule,
    Cone,
    Cylinder,
    Ellipsoid,
    HalfSpace,
    RoundedBox,
    Sphere,
    Torus,
    rotation_matrix,
    union,
)


def test_box_distances_by_hand():
    box = Box((0.5, 0.25, 0.1))
    pts = np.array([[1.0, 0, 0], [0, 0, 0], [0.5, 0.25, 0.1], [1.5, 1.25, 1.1], [0, 0, 0.05]])
    # outside a face: 0.5; centre: -(smallest half size); corner: 0; off the corner: sqrt(3); inside near z face
    assert_close(box(pts), [0.5, -0.1, 0.0, math.sqrt(3.0), -0.05])


def test_primitive_distances_by_hand():
    assert_close(Sphere(0.3)(np.array([[0.0, 0.4, 0.0], [0, 0, 0]])), [0.1, -0.3])
    cyl = Cylinder(0.2, 0.5)
    # radially out, above the cap, beyond the rim edge, inside nearer the side
    assert_close(cyl(np.array([[0.5, 0, 0], [0, 0, 0.75], [0.5, 0, 0.9], [0.15, 0, 0]])),
                 [0.3, 0.25, 0.5, -0.05])
    cap = Capsule(0.1, 0.4)
    assert_close(cap(np.array([[0, 0, 0.8], [0.3, 0, 0.2], [0, 0, 0]])), [0.3, 0.2, -0.1])
    tor = Torus(0.5, 0.1)
    assert_close(tor(np.array([[0.5, 0, 0], [0, 0, 0], [0.5, 0, 0.3]])), [-0.1, 0.4, 0.2])
    rbox = RoundedBox((0.5, 0.5, 0.5), 0.1)
    # past a rounded corner the distance is to a sphere of radius 0.1 centred at (0.4, 0.4, 0.4)
    assert_close(rbox(np.array([[1.0, 1.0, 1.0]])), [math.sqrt(3 * 0.6**2) - 0.1], atol=1e-12)


def test_cone_by_hand():
    cone = Cone(0.3, 0.0, 0.4)  # base radius 0.3 at z=-0.4, apex at z=+0.4
    slant = math.hypot(0.3, 0.8)
    pts = np.array([[0, 0, 0.5], [0, 0, -0.5], [0.0, 0, -0.4], [0.3, 0, -0.4], [1.0, 0, -0.4]])
    expected = [0.1, 0.1, 0.0, 0.0, 0.7]
    assert_close(cone(pts), expected, atol=1e-12)
    # a point on the axis at height 0: inside, nearest the slanted side at distance r(z)·cos
    r0 = 0.15
    assert_close(cone(np.array([[0.0, 0.0, 0.0]])), [-r0 * 0.8 / slant], atol=1e-12)


def _surface_samples(sdf, lo, hi, n=160):
    """Dense points where the SDF changes sign on a lattice: an independent proxy for the surface."""
    axis = [np.linspace(lo[i], hi[i], n) for i in range(3)]
    grid = np.stack(np.meshgrid(*axis, indexing="ij"), -1)
    v = sdf(grid.reshape(-1, 3)).reshape(n, n, n)
    pts = []
    for ax in range(3):
        a = np.take(v, range(n - 1), axis=ax)
        b = np.take(v, range(1, n), axis=ax)
        ga = np.take(grid, range(n - 1), axis=ax)
        gb = np.take(grid, range(1, n), axis=ax)
        m = (a < 0) != (b < 0)
        t = (a[m] / (a[m] - b[m]))[:, None]
        pts.append(ga[m] + t * (gb[m] - ga[m]))
    return np.concatenate(pts)


@pytest.mark.parametrize("name", ["ellipsoid", "csg"])
def test_values_bound_the_true_distance(name, rng):
    """|f(p)| <= distance from p to the surface (what the adaptive voxelizer relies on)."""
    if name == "ellipsoid":
        sdf = Ellipsoid((0.4, 0.2, 0.1))
    else:
        seat = Box((0.3, 0.3, 0.03)).translate((0, 0, 0.1))
        leg = Cylinder(0.03, 0.2).translate((0.25, 0.25, -0.1))
        back = Box((0.03, 0.3, 0.2)).rotate("y", 0.2).translate((-0.28, 0, 0.3))
        sdf = (seat | leg | back) - Sphere(0.1).translate((0, 0, 0.1))
    surface = _surface_samples(sdf, (-0.6, -0.6, -0.6), (0.6, 0.6, 0.6))
    pts = rng.uniform(-0.6, 0.6, size=(400, 3))
    nearest = np.min(np.linalg.norm(pts[:, None, :] - surface[None, :, :], axis=2), axis=1)
    spacing = 1.2 / 159
    assert np.all(np.abs(sdf(pts)) <= nearest + spacing), "SDF value exceeds the distance to the surface"


def test_rotation_matrix():
    r = rotation_matrix("z", math.pi / 2)
    assert_close(r @ np.array([1.0, 0, 0]), [0, 1, 0], atol=1e-15)
    r = rotation_matrix(np.array([1.0, 1.0, 1.0]), 2 * math.pi / 3)  # cycles the axes
    assert_close(r @ np.array([1.0, 0, 0]), [0, 1, 0], atol=1e-12)
    assert_close(r @ r.T, np.eye(3), atol=1e-12)
    assert math.isclose(np.linalg.det(r), 1.0)


def test_transform_matches_definition(rng):
    box = Box((0.3, 0.1, 0.05))
    r = rotation_matrix("x", 0.7) @ rotation_matrix("z", -0.3)
    t = np.array([0.1, -0.2, 0.3])
    moved = box.rotate("z", -0.3).rotate("x", 0.7).translate(t).scale(2.0)
    pts = rng.normal(size=(50, 3))
    expected = 2.0 * box((pts / 2.0 - t) @ r)  # f_T(p) = s f(R^T (p/s - t)) for scale after placement
    assert_close(moved(pts), expected, atol=1e-12)


def test_set_operations_signs():
    a = Sphere(0.5)
    b = Sphere(0.5).translate((0.6, 0, 0))
    pts = np.array([[-0.3, 0, 0], [0.3, 0, 0], [0.9, 0, 0], [2.0, 0, 0]])  # only a, both, only b, none
    assert list(a.__or__(b)(pts) < 0) == [True, True, True, False]
    assert list((a & b)(pts) < 0) == [False, True, False, False]
    assert list((a - b)(pts) < 0) == [True, False, False, False]


def test_shell_is_hollow():
    ball = Sphere(0.5).shell(0.1)
    v = ball(np.array([[0, 0, 0], [0.45, 0, 0], [0.35, 0, 0], [0.6, 0, 0]]))
    assert list(v < 0) == [False, True, False, False]
    assert_close(v[[1, 3]], [-0.05, 0.1], atol=1e-12)


def test_half_space_clips():
    bowl = Sphere(0.5).shell(0.05) & HalfSpace((0, 0, 1), 0.0)
    v = bowl(np.array([[0, 0, -0.48], [0, 0, 0.48]]))
    assert list(v < 0) == [True, False]
    lo, hi = bowl.bounds()
    assert_close(hi, [0.5, 0.5, 0.0])


def test_parts_report_placement_and_role():
    leg = Cylinder(0.02, 0.2).translate((0.1, 0.2, 0.3))
    prog = (Box((0.5, 0.5, 0.05)) | leg) - Sphere(0.1).rotate("z", 1.0).translate((0, 0, 0.5))
    parts = prog.parts()
    assert [type(p.primitive).__name__ for p in parts] == ["Box", "Cylinder", "Sphere"]
    assert [p.role for p in parts] == ["solid", "solid", "cut"]
    assert_close(parts[1].translation, [0.1, 0.2, 0.3])
    assert_close(parts[2].rotation, rotation_matrix("z", 1.0), atol=1e-12)
    scaled = prog.scale(2.0).translate((1, 0, 0)).parts()
    assert_close(scaled[1].translation, [1.2, 0.4, 0.6])
    assert scaled[1].scale == 2.0


def test_union_box_culling_keeps_values(rng):
    """The union skips children whose boxes are farther than the best value: same result as min."""
    parts = [Sphere(0.05).translate(c) for c in rng.uniform(-0.4, 0.4, size=(12, 3))]
    u = union(*parts)
    pts = rng.uniform(-0.5, 0.5, size=(2000, 3))
    naive = np.min([p(pts) for p in parts], axis=0)
    assert_close(u(pts), naive, atol=0, what="culled union vs plain minimum")


@pytest.mark.parametrize("make", [lambda: Sphere(-1), lambda: Box((1, 0, 1)), lambda: Cylinder(float("nan"), 1),
                                  lambda: RoundedBox((0.1, 0.1, 0.1), 0.2), lambda: HalfSpace((0, 0, 0), 1),
                                  lambda: Cone(0, 0, 1)])
def test_bad_parameters(make):
    with pytest.raises(ParameterError):
        make()


def test_points_must_be_p_by_3():
    with pytest.raises(ParameterError):
        Sphere(1.0)(np.zeros((4, 2)))
