"""Regression guard: the tiny 3D-MOV models, trained for a minute on a small seen-shape set, must
beat the mean shape by a clear margin. If inputs and targets were misaligned (a crop of the wrong
object, a view paired with another shape's voxels, a broken preprocessing cache), the models would
sit at the mean-shape floor, as the scene models once did, and this test fails."""

import pytest

from mov3d.datasets.bank import BankConfig
from mov3d.datasets.synth import synth
from mov3d.evaluate.report import evaluate_checkpoint
from mov3d.scenes.single import SingleConfig
from mov3d.train.trainer import TrainConfig, train

MARGIN = 0.15  # IoU above the mean shape's (0.45 here), at each model's validation-chosen threshold;
# measured on this set: V 0.997, AV 0.94 (a wide margin, not a tuned one)


@pytest.fixture(scope="module")
def seen_set(tmp_path_factory):
    root = tmp_path_factory.mktemp("learning")
    # four shapes of unlike categories, each seen in training from other views and with other sounds
    synth("bank", root / "bank", n=4, seed=2, progress=False,
          config=BankConfig(res=16, mesh_res=24, categories=["table", "bowl", "bottle", "hollow_box"],
                            materials=["wood", "steel"]))
    config = SingleConfig(views=4, hits=2, image_size=64, res=16, mesh_res=24, materials=["wood", "steel"],
                          hit_duration_s=0.5, bank=str(root / "bank"), protocol="seen-shape",
                          split_fractions=(0.6, 0.2, 0.2))
    synth("single", root / "single", n=40, seed=3, config=config, progress=False)
    return root / "single"


def _test_iou(data, out, **kw):
    train(TrainConfig(data=str(data), preset="tiny", batch_size=4, seed=0, **kw), out, progress=False)
    ev = evaluate_checkpoint(out / "checkpoints" / "last.pt", gallery=0)
    return ev["results"]["all"][f"iou@{ev['threshold']:g}"]


def test_tiny_models_clear_the_mean_shape_floor(seen_set, tmp_path):
    from mov3d.errors import ParameterError
    from mov3d.evaluate.baselines import constant_baselines

    floor = _test_iou(seen_set, tmp_path / "mean", model="mean", epochs=(0, 1, 0))
    baselines = constant_baselines(seen_set)
    # two ways to the mean-shape figure: the trained `mean` model through `mov3d eval`, and plain numpy
    assert baselines["mean_shape"]["iou"] == pytest.approx(floor, abs=1e-3)
    # one shape per category, seen in training: the category's mean is the shape itself
    assert baselines["category_mean"]["iou"] == pytest.approx(1.0)
    assert baselines["best_constant"]["iou"] >= baselines["mean_shape"]["iou"] - 1e-9  # an oracle on test
    # the training items taken from a named dataset (a test set without a training split of its own): its
    # own name gives the same figures
    same = constant_baselines(seen_set, train_root=seen_set)
    assert same.pop("train_data") == str(seen_set) and same == baselines
    # in the extents frame (every shape reordered longest along x): the same objects, the category mean still
    # the shape itself, and no constant is a worse fit than in the shapes' own frame's mean-shape
    framed = constant_baselines(seen_set, target_frame="extents")
    assert framed["target_frame"] == "extents" and framed["objects"] == baselines["objects"]
    assert framed["category_mean"]["iou"] == pytest.approx(1.0)
    assert framed["best_constant"]["iou"] >= framed["mean_shape"]["iou"] - 1e-9
    # on the few items `mov3d eval --max-items` scores, the two ways agree again
    few = evaluate_checkpoint(tmp_path / "mean" / "checkpoints" / "last.pt", gallery=0, max_items=3)
    cut = constant_baselines(seen_set, max_items=3)
    assert cut["items"]["test"] == few["results"]["all"]["n"] == 3 < baselines["items"]["test"]
    assert cut["mean_shape"]["iou"] == pytest.approx(few["results"]["all"][f"iou@{few['threshold']:g}"], abs=1e-3)
    with pytest.raises(ParameterError, match="max_items"):
        constant_baselines(seen_set, max_items=-2)
    from mov3d.evaluate.baselines import main

    with pytest.raises(SystemExit) as stop:  # the command line: one line, status 2
        main([str(seen_set), "--max-items", "-2"])
    assert stop.value.code == 2
    for variant in ("v", "av"):
        iou = _test_iou(seen_set, tmp_path / variant, variant=variant, epochs=(8, 16, 8))
        assert iou >= floor + MARGIN, (variant, iou, floor)
