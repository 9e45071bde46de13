import numpy as np
import pytest

from mov3d.errors import ParameterError
from mov3d.shapes.decimate import decimate
from mov3d.shapes.voxelize import signed_volume


@pytest.fixture(scope="module")
def sphere():
    import trimesh

    mesh = trimesh.creation.icosphere(subdivisions=5, radius=1.0)  # 20,480 faces
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


def test_decimated_sphere_keeps_its_shape(sphere):
    v, f = sphere
    v2, f2 = decimate(v, f, 1000)
    assert len(f2) <= 1100 and len(f2) < len(f) / 15
    assert f2.min() >= 0 and f2.max() < len(v2)
    radius = np.linalg.norm(v2, axis=1)
    assert np.abs(radius - 1).max() < 0.01  # the collapsed vertices stay on the sphere (quadric error)
    # volume against the exact 4/3 pi: an inscribed polyhedron of ~500 vertices is within 1%
    assert abs(signed_volume(v2, f2) / (4 / 3 * np.pi) - 1) < 0.01
    assert abs(signed_volume(v, f) / (4 / 3 * np.pi) - 1) < 0.001


def test_small_meshes_pass_unchanged(sphere):
    v, f = sphere
    same_v, same_f = decimate(v, f, 0)
    assert np.array_equal(same_v, v) and np.array_equal(same_f, f)
    kept_v, kept_f = decimate(v, f, len(f))
    assert np.array_equal(kept_f, f)


def test_bad_meshes_and_targets(sphere):
    v, f = sphere
    with pytest.raises(ParameterError, match="at least 12"):
        decimate(v, f, 5)
    with pytest.raises(ParameterError, match="vertex"):
        decimate(v, f + len(v), 100)
    with pytest.raises(ParameterError, match=r"\(V, 3\)"):
        decimate(v[:, :2], f, 100)


def test_a_mesh_is_decimated_once_per_process(sphere, monkeypatch):
    """The second request for the same mesh and target gives the same arrays without simplifying again (and
    copies: changing them changes nothing kept); another target, or another mesh, is simplified anew."""
    import fast_simplification

    from mov3d.shapes import decimate as module

    monkeypatch.setattr(module, "_DECIMATED", type(module._DECIMATED)())
    calls = []
    simplify = fast_simplification.simplify
    monkeypatch.setattr(fast_simplification, "simplify", lambda *a, **k: calls.append(1) or simplify(*a, **k))
    v, f = sphere
    a_v, a_f = decimate(v, f, 1000)
    a_v[:] = 0  # the caller's copy
    b_v, b_f = decimate(v, f, 1000)
    assert len(calls) == 1 and np.array_equal(a_f, b_f) and np.abs(np.linalg.norm(b_v, axis=1) - 1).max() < 0.01
    monkeypatch.setattr(module, "DECIMATED_KEPT", 1)  # room for one
    decimate(v, f, 500)
    moved = v.copy()
    moved[0] *= 1.01
    decimate(moved, f, 1000)
    assert len(calls) == 3
    decimate(v, f, 1000)  # evicted by the two since
    assert len(calls) == 4 and len(module._DECIMATED) == 1
