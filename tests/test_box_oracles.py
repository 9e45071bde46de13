"""benchmarks box_oracles and prior_blend: the analyses of saved grids, against hand-made shapes."""

from __future__ import annotations

import numpy as np
import pytest
from benchmarks.box_oracles import box_normalised_mean, restretch, score_set
from benchmarks.prior_blend import WEIGHTS, blend_curve, library_prior
from benchmarks.reconstruct_quality import LEVELS

from mov3d.errors import ParameterError
from mov3d.metrics.voxel import voxel_iou
from mov3d.shapes.grid import bounding_box

N = 32


def cuboid(lo, hi, n=N):
    g = np.zeros((n, n, n), bool)
    g[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] = True
    return g


def ball(n=N):
    c = (np.arange(n) + 0.5 - n / 2) / (n / 2)
    x, y, z = np.meshgrid(c, c, c, indexing="ij")
    return (x * x + y * y + z * z) <= 1.0


def random_cuboids(rng, k):
    out = []
    for _ in range(k):
        size = rng.integers(8, N + 1, 3)
        lo = [int(rng.integers(0, N - s + 1)) for s in size]
        out.append(cuboid(lo, [a + s for a, s in zip(lo, size, strict=True)]))
    return np.stack(out)


def test_bounding_box_of_a_cuboid_and_of_nothing():
    assert bounding_box(cuboid((2, 5, 7), (10, 6, 31))) == ((2, 10), (5, 6), (7, 31))
    assert bounding_box(np.zeros((N, N, N), bool)) is None


def test_restretch_fills_exactly_the_target_box_and_round_trips():
    rng = np.random.default_rng(0)
    for g in random_cuboids(rng, 6):
        box = bounding_box(g)
        full = ((0, N), (0, N), (0, N))
        # a filled cube stretched into a box is that box, and nothing outside it
        assert np.array_equal(restretch(np.ones((N, N, N), np.float32), full, box) >= 0.5, g)
        # a cuboid stretched to the cube and back is itself
        assert np.array_equal(restretch(restretch(g.astype(np.float32), box, full), full, box) >= 0.5, g)


def test_a_ball_stretched_into_a_box_keeps_the_inscribed_ellipsoids_volume_ratio():
    """An ellipsoid inscribed in a box fills pi/6 of it, whatever the box's proportions."""
    b = ball().astype(np.float32)
    full = ((0, N), (0, N), (0, N))
    for box in (((0, 32), (4, 28), (10, 26)), ((6, 30), (0, 20), (0, 32)), ((0, 32), (0, 32), (8, 24))):
        e = restretch(b, full, box) >= 0.5
        volume = np.prod([hi - lo for lo, hi in box])
        assert e.sum() / volume == pytest.approx(np.pi / 6, rel=0.06)
        assert not (e & ~cuboid(*zip(*box, strict=True))).any()


def test_box_normalised_mean_of_cuboids_is_the_full_cube():
    shapes = random_cuboids(np.random.default_rng(1), 5)
    assert np.allclose(box_normalised_mean(shapes), 1.0)
    with pytest.raises(ParameterError):
        box_normalised_mean(np.zeros((3, N, N, N), bool))


def test_perfect_predictions_score_one_on_every_row_and_extents_correlate():
    truth = random_cuboids(np.random.default_rng(2), 8)
    figures = score_set(truth.astype(np.float32), truth, np.ones((N, N, N), np.float32), 0.5)
    assert figures["objects"] == 8 and figures["model_empty"] == 0
    for row in ("model", "prior_in_true_box", "prior_in_model_box", "model_in_true_box"):
        assert figures[row] == pytest.approx(1.0)
    assert figures["best_constant_oracle"] < 1.0  # cuboids of different sizes: no one shape fits all
    assert all(a["correlation"] == pytest.approx(1.0) for a in figures["extents"])


def test_a_blind_guess_is_no_better_than_the_constant_and_has_no_extents_correlation():
    """A prediction that ignores the object: the same grid for every object. Its extents never vary, so
    their correlation is undefined (None), and it cannot beat the best constant."""
    truth = random_cuboids(np.random.default_rng(3), 8)
    same = np.broadcast_to(ball().astype(np.float32), truth.shape)
    figures = score_set(np.ascontiguousarray(same), truth, ball().astype(np.float32), 0.5)
    assert all(a["correlation"] is None for a in figures["extents"])
    assert figures["model"] <= figures["best_constant_oracle"] + 1e-9
    # the ball in each true box: an inscribed ellipsoid, pi/6 of a cuboid at its own level (an upper bound:
    # the benchmark picks the best of its levels)
    assert figures["prior_in_true_box"] >= np.pi / 6 - 0.04


def test_prior_blend_rows_are_the_model_and_the_prior():
    rng = np.random.default_rng(4)
    truth = random_cuboids(rng, 4)
    p = rng.random(truth.shape).astype(np.float32)
    prior = ball().astype(np.float32) * 0.8
    curve = blend_curve(p, truth, prior)
    assert curve.shape == (len(WEIGHTS), len(LEVELS))
    assert np.allclose(curve[-1], voxel_iou(p, truth, LEVELS).mean(0))
    assert np.allclose(curve[0], voxel_iou(np.broadcast_to(prior, truth.shape), truth, LEVELS).mean(0))


def test_library_prior_needs_a_library():
    import torch

    lib = torch.zeros(2, 4, 4, 4, dtype=torch.uint8)
    lib[0] = 1
    assert np.allclose(library_prior({"state_dict": {"library": lib}}, "m.pt"), 0.5)
    with pytest.raises(ParameterError, match="m.pt"):
        library_prior({"state_dict": {}}, "m.pt")


def test_centred_boxes_are_centred_and_clipped():
    from benchmarks.box_reader import centred_box

    assert centred_box([32, 16, 9], 32) == ((0, 32), (8, 24), (11, 20))
    assert centred_box([40, 0, 32], 32) == ((0, 32), (15, 16), (0, 32))


def test_prior_in_boxes_puts_a_full_prior_exactly_in_each_box():
    from benchmarks.box_reader import centred_box, prior_in_boxes

    ratios = np.log(np.array([[16 / 32, 8 / 32], [1.0, 20 / 32]], np.float32))
    placed = prior_in_boxes(np.ones((N, N, N), np.float32), ratios) >= 0.5
    for grid, (e2, e3) in zip(placed, [(16, 8), (32, 20)], strict=True):
        assert np.array_equal(grid, cuboid(*zip(*centred_box([32, e2, e3], N), strict=True)))


def test_pooling_averages_each_objects_windows_and_nothing_else():
    from benchmarks.box_reader import pooled

    pred = np.array([[0.0, 1.0], [2.0, 3.0], [10.0, 10.0], [4.0, -1.0]], np.float32)
    objects = np.array([0, 0, 1, 0])
    out = pooled(pred, objects)
    assert np.allclose(out[[0, 1, 3]], [2.0, 1.0]) and np.allclose(out[2], [10.0, 10.0])
    assert out.dtype == pred.dtype and np.allclose(pooled(pred, np.arange(4)), pred)


def test_the_box_reader_learns_a_box_that_its_crops_show():
    """Crops that draw a rectangle of the box's proportions: a few hundred steps bring the L1 error of the
    log ratios well under that of the mean guess."""
    import torch
    from benchmarks.box_reader import box_net, predict, train

    torch.manual_seed(0)
    rng = np.random.default_rng(5)
    ratios = np.log(rng.uniform(0.25, 1.0, (256, 2))).astype(np.float32)
    crops = np.zeros((256, 2, 16, 16), np.uint8)
    for c, (r2, r3) in zip(crops, np.exp(ratios), strict=True):
        w, h = max(2, round(14 * r2)), max(2, round(14 * r3))
        c[:, 8 - h // 2:8 - h // 2 + h, 8 - w // 2:8 - w // 2 + w] = 220
    net = box_net()
    train(net, crops[:192], ratios[:192], steps=150, seed=0)  # ~0.2 of the guess's error (3 s quiet)
    err = np.abs(predict(net, crops[192:]) - ratios[192:]).mean()
    guess = np.abs(ratios[:192].mean(0) - ratios[192:]).mean()
    assert err < 0.5 * guess


def test_box_reader_refuses_a_misspelt_set_before_loading_anything(tmp_path):
    from benchmarks.box_reader import run

    with pytest.raises(ParameterError, match="NAME=DATA:SPLITS"):
        run(["--train", str(tmp_path), "--model", str(tmp_path / "m.pt"), "--sets", "real"])
    with pytest.raises(ParameterError, match="--choose"):
        run(["--train", str(tmp_path), "--model", str(tmp_path / "m.pt"), "--sets", f"a={tmp_path}:val",
             "--choose", "b"])
