import numpy as np
import pytest
from scipy import ndimage

from mov3d.errors import ParameterError, UnknownNameError
from mov3d.shapes import category_names, make_shape
from mov3d.shapes.categories import CATEGORIES
from mov3d.shapes.voxelize import voxelize_mesh

MODELNET10 = {"bathtub", "bed", "chair", "desk", "dresser", "monitor", "night_stand", "sofa", "table", "toilet"}
SEEDS = range(50)


def test_registry_holds_modelnet10_and_hollow_objects():
    names = set(category_names())
    assert MODELNET10 <= names
    assert {"bowl", "mug", "bottle", "hollow_box"} <= names
    assert len(names) >= 14


@pytest.mark.parametrize("category", category_names())
def test_fifty_seeds(category):
    """Each seed gives a valid, non-empty shape in the canonical pose; seeds differ."""
    grids = []
    params = []
    face = (np.indices((48, 48)).reshape(2, -1).T + 0.5) / 48 - 0.5
    for seed in SEEDS:
        shape = make_shape(category, seed)
        # inside the grid: no material on or beyond the cube's six faces
        for axis in range(3):
            for side in (-0.5, 0.5):
                pts = np.insert(face, axis, side, axis=1)
                assert np.all(shape.sdf(pts) > 0), f"{category} seed {seed} pokes out of the grid"
        occ = shape.voxelize(32).occupancy  # the ground truth's resolution; thin parts need 32³ to show
        assert occ.any(), f"{category} seed {seed} is empty"
        if seed < 10:
            # the longest side spans the grid (ShapeNetVox32's normalisation); the bounds are sampled
            # at 1/96 of the extent, so allow one voxel
            idx = np.argwhere(occ)
            extent = idx.max(0) - idx.min(0) + 1
            assert extent.max() >= 31, f"{category} seed {seed}: longest side spans {extent.max()} of 32"
        grids.append(np.packbits(occ).tobytes())
        params.append(repr(sorted(shape.params.items())))
    assert len(set(params)) == len(params), "two seeds drew the same parameters"
    assert len(set(grids)) >= 0.9 * len(grids), "too many seeds give identical voxels at 32³"


@pytest.mark.parametrize("category", category_names())
def test_mesh_is_watertight_and_agrees_with_voxels(category):
    for seed in (0, 1):
        shape = make_shape(category, seed)
        mesh = shape.mesh(64)
        assert mesh.is_watertight, f"{category} seed {seed}: mesh not watertight"
        occ = shape.voxelize(32).occupancy
        again = voxelize_mesh(mesh, 32)
        iou = (occ & again).sum() / (occ | again).sum()
        assert iou >= 0.9, f"{category} seed {seed}: mesh re-voxelized IoU {iou:.3f}"


def test_same_seed_same_shape():
    a, b = make_shape("chair", 7), make_shape("chair", 7)
    assert a.params == b.params
    assert np.array_equal(a.voxelize(16).occupancy, b.voxelize(16).occupancy)
    assert make_shape("chair", 7).params != make_shape("chair", 8).params


def _cavity_reaches_outside(occ: np.ndarray) -> tuple[bool, bool]:
    """(has an empty region enclosed by material, every empty voxel is reachable from outside)."""
    empty = np.pad(~occ, 1, constant_values=True)
    labels, _ = ndimage.label(empty)
    outside = labels == labels[0, 0, 0]
    enclosed = empty & ~outside
    return bool(enclosed.any()), not enclosed.any()


def test_hollow_box_is_closed_and_hollow():
    for seed in range(5):
        occ = make_shape("hollow_box", seed).voxelize(32).occupancy
        enclosed, _ = _cavity_reaches_outside(occ)
        assert enclosed, f"hollow_box seed {seed} has no sealed cavity"


@pytest.mark.parametrize("category", ["bowl", "mug", "bottle", "bathtub"])
def test_open_containers_have_a_visible_cavity(category):
    for seed in range(3):
        shape = make_shape(category, seed)
        occ = shape.voxelize(32).occupancy
        filled = ndimage.binary_fill_holes(occ)
        _, open_ = _cavity_reaches_outside(occ)
        assert open_, f"{category} seed {seed}: the cavity is sealed"
        # the convex hull of the material holds much more than the material itself: a concave object
        hull_volume = voxelize_mesh(shape.mesh(48).convex_hull, 32).sum()
        assert hull_volume > 1.5 * filled.sum(), f"{category} seed {seed} is not concave"


def test_upright_tables_have_their_top_up():
    for seed in range(10):
        occ = make_shape("table", seed).voxelize(32).occupancy
        layers = occ.sum(axis=(0, 1))
        top = np.flatnonzero(layers)[-1]
        assert layers[top - 2: top + 1].max() == layers.max(), f"table seed {seed}: widest layer is not the top"


def test_categories_have_plausible_sizes():
    for name, cat in CATEGORIES.items():
        lo, hi = cat.size_range_m
        sizes = [make_shape(name, s).natural_size_m for s in range(5)]
        assert all(0.5 * lo <= s <= 1.6 * hi for s in sizes), (name, sizes)


def test_parts_roles():
    parts = make_shape("mug", 0).parts()
    roles = {p.role for p in parts}
    assert "solid" in roles and "cut" in roles


def test_unknown_category_and_bad_seed():
    with pytest.raises(UnknownNameError, match="known:"):
        make_shape("chiar", 0)
    for seed in (-1, 1.5, "3", True):
        with pytest.raises(ParameterError):
            make_shape("chair", seed)


def test_seed_streams_are_independent_across_categories():
    from mov3d.shapes.categories import category_stream_key

    names = category_names()
    assert len({category_stream_key(n) for n in names}) == len(names)
    # names that share their first bytes (the old key kept only four) still get their own stream
    assert category_stream_key("hollow_box") != category_stream_key("hollow_cup")
    assert category_stream_key("night_stand") != category_stream_key("night_table")
    assert 0 <= category_stream_key("chair") < 2**64


def test_generic_families_keep_their_defining_form():
    """Balls fill most of their box, rods are long, rings have a hole on their axis, and every generic
    shape (compounds of primitives included) is one connected piece at 32³."""
    from mov3d.shapes.categories import GENERIC

    assert set(GENERIC) <= set(category_names())
    assert category_names().index("ball") == 14  # appended: the heads of older models keep their labels
    for name in GENERIC:
        for seed in range(12):
            occ = make_shape(name, seed).voxelize(32).occupancy
            assert ndimage.label(occ)[1] == 1, f"{name} seed {seed} falls apart"
            idx = np.argwhere(occ)
            ext = np.sort(idx.max(0) - idx.min(0) + 1)
            if name == "ball":  # an ellipsoid fills pi/6 = 0.52 of its box
                assert occ.sum() / np.prod(ext) >= 0.45, f"ball seed {seed}"
            elif name == "rod":
                assert ext[2] >= 1.5 * ext[1], f"rod seed {seed}: {ext}"
            elif name == "ring":  # lying in the xy-plane, centred by the normalisation
                assert not occ[15:17, 15:17, :].any(), f"ring seed {seed}: its hole is filled"
