"""mov3d eval and mov3d experiments on a tiny single-view dataset."""

import json

import pytest

from mov3d.cli import main
from mov3d.datasets.synth import synth
from mov3d.errors import MovError
from mov3d.evaluate.report import evaluate_checkpoint
from mov3d.experiments import run_experiments
from mov3d.scenes.single import SingleConfig
from mov3d.train.trainer import TrainConfig, train


@pytest.fixture(scope="module")
def data_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("eval") / "single"
    config = SingleConfig(views=2, hits=2, image_size=48, res=16, mesh_res=24, categories=["mug", "table"],
                          materials=["wood", "glass"], hit_duration_s=1.0, split_fractions=(0.5, 0.25, 0.25))
    synth("single", root, n=8, seed=6, config=config, progress=False)
    return root


def test_eval_report(data_root, tmp_path):
    metrics = train(TrainConfig(data=str(data_root), epochs=(1, 1, 1), batch_size=4), tmp_path / "run",
                    progress=False)
    assert main(["eval", "--run", str(tmp_path / "run"), "--out", str(tmp_path / "rep")]) == 0
    results = json.loads((tmp_path / "rep" / "results.json").read_text())
    assert results["protocol"] == "unseen-shape"  # made without a bank: split by shape
    assert "protocol unseen-shape" in (tmp_path / "rep" / "results.md").read_text().splitlines()[0]
    rows = results["results"]
    assert rows["all"]["n"] == sum(v["n"] for k, v in rows.items() if k.startswith("category/"))
    n_case = sum(rows.get(f"case/{c}", {"n": 0})["n"] for c in ("transparent", "opaque"))
    assert n_case == rows["all"]["n"]
    for name in ("results.md", "results.csv", "categories.png", "gallery.png"):
        assert (tmp_path / "rep" / name).is_file()
    # the chosen threshold is the one that maximises the validation IoU
    from mov3d.datasets.build import build_dataset
    from mov3d.metrics import THRESHOLDS, evaluate_model
    from mov3d.models.checkpoint import input_spec_of, load_checkpoint

    ev = evaluate_checkpoint(tmp_path / "run" / "checkpoints" / "last.pt")
    model, ckpt = load_checkpoint(tmp_path / "run" / "checkpoints" / "last.pt")
    val = build_dataset(data_root, "val", window=4, spec=input_spec_of(ckpt))
    val_acc, _ = evaluate_model(model, val)
    s = val_acc.groups["all"]
    assert ev["threshold"] in THRESHOLDS and s.iou[THRESHOLDS.index(ev["threshold"])] == s.iou.max()
    # training's validation figures and the evaluator's are one computation: they agree
    summary = val_acc.summary(0.3, also=(0.3, 0.4, 0.5))["all"]
    for key in ("iou@0.3", "iou@0.4", "iou@0.5", "bce", "material_accuracy"):
        assert metrics[key] == pytest.approx(summary[key], abs=1e-9), key


def test_eval_on_fewer_items_spread_over_each_split(tmp_path):
    from mov3d.errors import ParameterError

    root = tmp_path / "single"
    config = SingleConfig(views=1, hits=1, image_size=48, res=16, mesh_res=24, categories=["mug", "table"],
                          materials=["wood"], hit_duration_s=0.5, split_fractions=(0.34, 0.33, 0.33))
    synth("single", root, n=12, seed=7, config=config, progress=False)
    train(TrainConfig(data=str(root), epochs=(1, 1, 1), batch_size=4), tmp_path / "run", progress=False)
    ckpt = tmp_path / "run" / "checkpoints" / "last.pt"
    every = evaluate_checkpoint(ckpt, gallery=0)
    assert every["results"]["all"]["n"] > 1
    assert main(["eval", "--run", str(tmp_path / "run"), "--out", str(tmp_path / "rep"), "--max-items", "1"]) == 0
    results = json.loads((tmp_path / "rep" / "results.json").read_text())
    assert results["results"]["all"]["n"] == 1 and results["max_items"] == 1
    assert "At most 1 items of each split" in (tmp_path / "rep" / "results.md").read_text()
    again = evaluate_checkpoint(ckpt, gallery=0, max_items=1)  # the same item each time
    assert again["results"]["all"] == pytest.approx(results["results"]["all"])
    with pytest.raises(ParameterError, match="max_items"):
        evaluate_checkpoint(ckpt, max_items=-1)


def test_experiments_table_and_reuse(data_root, tmp_path):
    kw = dict(single=str(data_root), methods=["mean", "3d-mov-v"], settings=["single-1"], epochs=(1, 1, 1),
              progress=False)
    first = run_experiments(tmp_path / "exp", **kw)
    assert [r["method"] for r in first["rows"]] == ["mean", "3d-mov-v"]
    assert first["rows"][1]["paper_iou"] == pytest.approx(0.227)
    md = (tmp_path / "exp" / "results.md").read_text()
    assert "3d-mov-v" in md and (tmp_path / "exp" / "iou_vs_views.png").is_file()
    assert (tmp_path / "exp" / "categories.png").is_file()
    assert (tmp_path / "exp" / "eval" / "single-1" / "3d-mov-v" / "gallery.png").is_file()
    log = tmp_path / "exp" / "runs" / "single-1" / "3d-mov-v" / "log.csv"
    before = log.read_text()
    again = run_experiments(tmp_path / "exp", **kw)  # finished runs are reused, not retrained
    assert log.read_text() == before
    assert again["rows"][1]["iou"] == pytest.approx(first["rows"][1]["iou"])
    # the table grows: another setting run into the same folder keeps the rows already there
    run_experiments(tmp_path / "exp", **{**kw, "methods": ["mean"], "settings": ["single-5"]})
    table = json.loads((tmp_path / "exp" / "results.json").read_text())
    assert [(r["setting"], r["method"]) for r in table["rows"]] == [
        ("single-1", "mean"), ("single-1", "3d-mov-v"), ("single-5", "mean")]
    assert any("2 views per shape" in n for n in table["notes"])  # the data has 2 views, not 5
    assert "single-5" in (tmp_path / "exp" / "results.md").read_text()


def test_experiments_extra_data_reaches_the_runs_config(data_root, tmp_path):
    run_experiments(tmp_path / "exp", single=str(data_root), methods=["mean"], settings=["single-1"],
                    epochs=(1, 1, 1), progress=False, extra_data=(str(data_root),))
    config = json.loads((tmp_path / "exp" / "runs" / "single-1" / "mean" / "config.json").read_text())
    assert config["extra_data"] == [str(data_root)]


def test_experiments_bad_names(tmp_path):
    with pytest.raises(MovError, match="unknown method"):
        run_experiments(tmp_path, methods=["nope"])
    with pytest.raises(MovError, match="unknown setting"):
        run_experiments(tmp_path, settings=["single-9"])
