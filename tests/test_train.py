import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from mov3d.datasets.synth import synth
from mov3d.errors import MovError
from mov3d.models.checkpoint import load_checkpoint
from mov3d.scenes.single import SingleConfig
from mov3d.shapes.categories import category_ids, category_names
from mov3d.train.trainer import TrainConfig, Trainer, train


@pytest.fixture(scope="module")
def data_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("train") / "single"
    config = SingleConfig(views=2, hits=2, image_size=48, res=16, mesh_res=24, categories=["mug", "table"],
                          materials=["wood", "steel"], hit_duration_s=1.0, split_fractions=(0.75, 0.25, 0.0))
    synth("single", root, n=8, seed=4, config=config, progress=False)
    return root


def _config(root, **kw):
    base = dict(data=str(root), preset="tiny", epochs=(1, 1, 1), batch_size=4, seed=3)
    base.update(kw)
    return TrainConfig(**base)


def _naive_val_iou(checkpoint, root, threshold):
    """IoU of a saved model on the validation split, by a plain numpy loop (not the trainer's code)."""
    from mov3d.datasets.torch_data import SingleViewDataset

    model, _ = load_checkpoint(checkpoint)
    model.eval()
    ious = []
    for item in SingleViewDataset(root, "val", views=1):
        with torch.no_grad():
            out = model(item["frames"][None], item["audio"][None])["occupancy_logits"]
        pred = torch.sigmoid(out)[0].numpy() >= threshold
        truth = item["voxels"].numpy() > 0.5
        union = np.count_nonzero(pred | truth)
        ious.append(np.count_nonzero(pred & truth) / union if union else 1.0)
    return float(np.mean(ious))


def _weights(model):
    return {k: v.clone() for k, v in model.state_dict().items()}


def test_three_stages_write_a_run_folder(data_root, tmp_path):
    metrics = train(_config(data_root), tmp_path / "run", progress=False)
    run = tmp_path / "run"
    assert {"config.json", "env.json", "log.csv", "checkpoints", "tensorboard"} <= {p.name for p in run.iterdir()}
    assert any((run / "tensorboard").iterdir())  # event files
    assert json.loads((run / "config.json").read_text())["preset"] == "tiny"
    assert [line.split(",")[0] for line in (run / "log.csv").read_text().splitlines()[1:]] == [
        "autoencoder", "decoder", "joint"]
    model, ckpt = load_checkpoint(run / "checkpoints" / "last.pt")
    assert ckpt["model_name"] == "3d-mov" and ckpt["stage"] == 3 and ckpt["step"] > 0
    # the reported figure is the saved model's IoU on the validation split
    expected = _naive_val_iou(run / "checkpoints" / "last.pt", data_root, 0.4)
    assert metrics["iou@0.4"] == pytest.approx(expected, abs=1e-6)
    last = (run / "log.csv").read_text().splitlines()[-1].split(",")
    assert float(last[(run / "log.csv").read_text().splitlines()[0].split(",").index("iou@0.4")]) == pytest.approx(
        expected, abs=1e-5)


def test_decoder_stage_freezes_the_encoders(data_root, tmp_path):
    trainer = Trainer.from_config(_config(data_root), tmp_path / "r", progress=False)
    frozen = {id(p) for e in (trainer.model.visual, trainer.model.audio) for p in e.parameters()}
    assert frozen and not frozen & {id(p) for p in trainer.model.trainable_parameters("decoder")}
    assert frozen <= {id(p) for p in trainer.model.trainable_parameters("autoencoder")}


def test_interrupted_training_resumes_to_the_same_weights(data_root, tmp_path):
    straight = Trainer.from_config(_config(data_root, epochs=(1, 2, 1)), tmp_path / "a", progress=False)
    straight.run()
    # the same run, killed right after the checkpoint of the decoder stage's first epoch, then rerun
    part = Trainer.from_config(_config(data_root, epochs=(1, 2, 1)), tmp_path / "b", progress=False)
    save = part.save

    def save_then_die(*args, **kwargs):
        save(*args, **kwargs)
        if part.state == {"stage": 1, "epoch": 1, "step": part.state["step"]}:
            raise KeyboardInterrupt("killed")

    part.save = save_then_die
    with pytest.raises(KeyboardInterrupt):
        part.run()
    resumed = Trainer.from_config(_config(data_root, epochs=(1, 2, 1)), tmp_path / "b", progress=False)
    resumed.run()
    a, b = _weights(straight.model), _weights(resumed.model)
    assert all(torch.equal(a[k], b[k]) for k in a), "resumed run differs from the uninterrupted one"


def test_nan_loss_stops_with_a_clear_message(data_root, tmp_path):
    with pytest.raises(MovError, match="the loss became"):
        train(_config(data_root, lr=1e30, epochs=(1, 1, 1)), tmp_path / "nan", progress=False)


def test_bad_input(data_root, tmp_path):
    with pytest.raises(MovError, match="not a mov3d dataset"):
        train(_config(tmp_path), tmp_path / "x", progress=False)
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(MovError, match="not a readable mov3d checkpoint"):
        load_checkpoint(tmp_path / "junk.pt")
    torch.save({"weights": torch.zeros(3)}, tmp_path / "other.pt")
    with pytest.raises(MovError, match="not a mov3d checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    train(_config(data_root, variant="v"), tmp_path / "v", progress=False)
    with pytest.raises(MovError, match="another model"):
        Trainer.from_config(_config(data_root, variant="a"), tmp_path / "v", progress=False).run()


def test_category_ids_follow_the_package_list():
    names = category_names()
    assert category_ids(["mug", "table", "no-such-kind"]).tolist() == [names.index("mug"), names.index("table"), -1]


def test_category_head_is_trained_and_saved(data_root, tmp_path):
    trainer = Trainer.from_config(_config(data_root, variant="v", category_weight=1.0), tmp_path / "c", progress=False)
    head = trainer.model.category_head
    assert head is not None and head.out_features == len(category_names())
    batch = next(iter(trainer._loader(trainer.train_data, 2, 0, shuffle=False)))
    loss, parts = trainer.loss("joint", batch)
    # the term is the cross-entropy of the head's logits against the batch's categories
    with torch.no_grad():
        logits = trainer.model(batch["frames"], batch["audio"])["category_logits"]
    expected = torch.nn.functional.cross_entropy(logits, torch.as_tensor(category_ids(batch["category"])))
    assert torch.allclose(parts["category_ce"], expected, atol=1e-6)
    loss.backward()
    assert head.weight.grad is not None and head.weight.grad.abs().sum() > 0
    metrics = trainer.run()
    model, _ = load_checkpoint(tmp_path / "c" / "checkpoints" / "last.pt")
    assert model.category_head is not None
    # the reported accuracy counts argmax hits of the saved head on the validation split
    from mov3d.datasets.torch_data import SingleViewDataset

    model.eval()
    hits = []
    for item in SingleViewDataset(data_root, "val", views=1):
        with torch.no_grad():
            logits = model(item["frames"][None], item["audio"][None])["category_logits"][0]
        hits.append(int(logits.argmax()) == category_names().index(item["category"]))
    assert metrics["category_accuracy"] == pytest.approx(np.mean(hits))
    assert "category_accuracy" in (tmp_path / "c" / "log.csv").read_text().splitlines()[0]
    # no head unless asked for, and only 3D-MOV has one
    plain = Trainer.from_config(_config(data_root, variant="v"), tmp_path / "n", progress=False)
    assert plain.model.category_head is None
    with pytest.raises(MovError, match="category"):
        TrainConfig(data=str(data_root), model="tl", category_weight=1.0).validate()
    with pytest.raises(MovError, match="mix_audio"):
        TrainConfig(data=str(data_root), mix_audio=1.5).validate()
    with pytest.raises(MovError, match="scene data"):  # data_root is a single-view set: it has no mix
        Trainer.from_config(_config(data_root, mix_audio=0.5), tmp_path / "m", progress=False)


def test_extra_data_joins_the_training_split_only(data_root, tmp_path):
    plain = Trainer.from_config(_config(data_root), tmp_path / "a", progress=False)
    mixed = Trainer.from_config(_config(data_root, extra_data=(str(data_root),)), tmp_path / "b", progress=False)
    assert len(mixed.train_data) == 2 * len(plain.train_data)
    assert len(mixed.val_data) == len(plain.val_data)
    mixed.run()  # set_epoch reaches every part; the run finishes
    other = tmp_path / "coarse"
    config = SingleConfig(views=2, hits=1, image_size=48, res=8, mesh_res=16, categories=["mug"],
                          materials=["wood"], hit_duration_s=0.5, split_fractions=(1.0, 0.0, 0.0))
    synth("single", other, n=1, seed=1, config=config, progress=False)
    with pytest.raises(MovError, match="cannot be trained together"):
        Trainer.from_config(_config(data_root, extra_data=(str(other),)), tmp_path / "c", progress=False)


def test_baselines_train(data_root, tmp_path):
    from mov3d.datasets.torch_data import SingleViewDataset

    for model in ("tl", "mean"):
        metrics = train(_config(data_root, model=model), tmp_path / model, progress=False)
        checkpoint = tmp_path / model / "checkpoints" / "last.pt"
        assert metrics["iou@0.4"] == pytest.approx(_naive_val_iou(checkpoint, data_root, 0.4), abs=1e-6)
    # the mean-shape baseline predicts the voxel-wise mean of the training shapes, whatever its input
    fitted, _ = load_checkpoint(tmp_path / "mean" / "checkpoints" / "last.pt")
    train_items = list(SingleViewDataset(data_root, "train", views=1))
    mean = torch.stack([item["voxels"] for item in train_items]).mean(0)
    noise = torch.rand(2, *train_items[0]["frames"].shape)
    with torch.no_grad():
        out = torch.sigmoid(fitted(noise, noise)["occupancy_logits"])
    assert torch.allclose(out, mean.expand_as(out), atol=2e-4)  # the fit clamps to [1e-4, 1 - 1e-4]


@pytest.mark.slow
def test_two_processes_hold_identical_weights(data_root, tmp_path):
    out = tmp_path / "ddp"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", "29531",
           "-m", "mov3d", "train", "--data", str(data_root), "--out", str(out), "--epochs", "1", "1", "0",
           "--batch-size", "2", "--quiet"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert proc.returncode == 0, proc.stderr[-3000:]
    digests = [(out / f"weights_rank{r}.sha256").read_text() for r in (0, 1)]
    assert digests[0] == digests[1]


def test_checkpoints_carry_their_input_spec_and_labels(data_root, tmp_path):
    from mov3d.acoustics.materials import MATERIAL_NAMES
    from mov3d.datasets.inputs import LEGACY_INPUT_SPEC, InputSpec
    from mov3d.reconstruct import default_model

    train(_config(data_root, epochs=(0, 1, 0), inputs={"n_mels": 32}), tmp_path / "r", progress=False)
    path = tmp_path / "r" / "checkpoints" / "last.pt"
    model, ckpt = load_checkpoint(path)
    assert InputSpec.from_dict(ckpt["input_spec"]) == InputSpec(n_mels=32) and ckpt["notes"] == []
    assert ckpt["labels"]["materials"] == MATERIAL_NAMES and ckpt["labels"]["categories"] == []
    assert json.loads((tmp_path / "r" / "config.json").read_text())["inputs"] == {"n_mels": 32}
    # a checkpoint from before: it loads, with the inputs of that time and a note saying so
    old = {k: v for k, v in torch.load(path, weights_only=True).items() if k not in ("input_spec", "labels")}
    torch.save(old, tmp_path / "old.pt")
    _, loaded = load_checkpoint(tmp_path / "old.pt")
    assert loaded["input_spec"] == LEGACY_INPUT_SPEC.to_dict() and len(loaded["notes"]) == 2
    assert "input spec" in loaded["notes"][0] and loaded["labels"]["materials"] == MATERIAL_NAMES
    # labels that do not fit the heads are an error, not a silent mislabelling
    torch.save({**old, "input_spec": InputSpec().to_dict(), "labels": {"materials": ["wood"], "categories": []}},
               tmp_path / "bad.pt")
    with pytest.raises(MovError, match="1 materials labels"):
        load_checkpoint(tmp_path / "bad.pt")
    # the shipped model carries both
    _, shipped = load_checkpoint(default_model())
    # retrained in session 7; asked for its shapes in the extents frame since session 19
    assert shipped["notes"] == [] and shipped["input_spec"] == InputSpec(target_frame="extents").to_dict()
    assert shipped["labels"]["materials"] == MATERIAL_NAMES[:12]
    # resuming a run with other inputs is refused
    with pytest.raises(MovError, match="other inputs"):
        Trainer.from_config(_config(data_root, epochs=(0, 1, 0)), tmp_path / "r", progress=False).run()


def test_max_samples_nests_subsets_and_val_items_caps_validation(data_root, tmp_path):
    full = Trainer.from_config(_config(data_root), tmp_path / "a", progress=False)
    names = sorted({full.train_data[i]["sample"] for i in range(len(full.train_data))})
    small = Trainer.from_config(_config(data_root, max_samples=2, val_items=1), tmp_path / "b", progress=False)
    assert sorted({small.train_data[i]["sample"] for i in range(len(small.train_data))}) == names[:2]
    assert len(small.val_data) == 1 and len(full.val_data) > 1
    with pytest.raises(MovError):
        _config(data_root, max_samples=-1).validate()


def test_shape_library_is_the_training_shapes(data_root, tmp_path):
    from mov3d.datasets.torch_data import SingleViewDataset, read_manifest, shape_library
    from mov3d.shapes.grid import VoxelGrid

    train_names = sorted(n for n, s in read_manifest(data_root)["splits"].items() if s == "train")
    by_hand = []
    for name in train_names:  # distinct occupancies, first met first
        occ = VoxelGrid.load(data_root / name / "voxels.npz").occupancy
        if not any(np.array_equal(occ, seen) for seen in by_hand):
            by_hand.append(occ)
    library = shape_library(data_root)
    assert library.dtype == bool and len(library) == len(by_hand)
    assert all(np.array_equal(a, b) for a, b in zip(library, by_hand, strict=True))
    trainer = Trainer.from_config(_config(data_root, shape_weight=1.0, epochs=(0, 0, 1)), tmp_path / "s",
                                  progress=False)
    assert torch.equal(trainer.model.library.bool(), torch.as_tensor(library))
    batch = next(iter(trainer._loader(trainer.train_data, 2, 0, shuffle=False)))
    loss, parts = trainer.loss("joint", batch)
    with torch.no_grad():
        logits = trainer.model(batch["frames"], batch["audio"])["shape_logits"]
    # each training item's target is its library entry, found by comparing whole grids
    index = [next(k for k, s in enumerate(library) if np.array_equal(s, v.numpy() > 0.5)) for v in batch["voxels"]]
    assert torch.allclose(parts["shape_ce"], torch.nn.functional.cross_entropy(logits, torch.tensor(index)),
                          atol=1e-6)
    loss.backward()
    assert trainer.model.shape_head.weight.grad.abs().sum() > 0 and trainer.model.library_gate.grad is not None
    trainer.run()
    model, _ = load_checkpoint(tmp_path / "s" / "checkpoints" / "last.pt")
    assert torch.equal(model.library.bool(), torch.as_tensor(library))
    # validation shapes are not in the library: their items have no shape term, only the blend's BCE
    val = SingleViewDataset(data_root, "val")
    assert (model.library_index(torch.stack([val[i]["voxels"] for i in range(len(val))])) == -1).all()
    # mov3d eval's shape accuracy: argmax hits of the head over the items whose target is in the library
    from mov3d.metrics import evaluate_model

    model.eval()
    train_items = SingleViewDataset(data_root, "train")
    acc, _ = evaluate_model(model, train_items)
    hits = []
    for item in train_items:
        with torch.no_grad():
            named = int(model(item["frames"][None], item["audio"][None])["shape_logits"].argmax())
        hits.append(named == int(model.library_index(item["voxels"][None])[0]))
    assert acc.summary(0.3)["all"]["shape_accuracy"] == pytest.approx(np.mean(hits))
    assert "shape_accuracy" not in evaluate_model(model, val)[0].summary(0.3)["all"]
    with pytest.raises(MovError, match="shape_weight"):
        TrainConfig(data=str(data_root), model="tl", shape_weight=1.0).validate()
    with pytest.raises(MovError, match="no shapes|no finished samples"):
        shape_library(data_root, "test")


def test_init_starts_from_a_checkpoints_weights_and_keeps_the_new_library(data_root, tmp_path):
    """--init copies every weight of the same name and shape; a shape library of another size and its head
    start fresh, and the library holds this run's shapes, not the checkpoint's."""
    from mov3d.train.trainer import init_from_checkpoint

    train(_config(data_root, shape_weight=0.5, epochs=(0, 0, 1)), tmp_path / "a", progress=False)
    first, ckpt = load_checkpoint(tmp_path / "a" / "checkpoints" / "last.pt")
    trainer = Trainer.from_config(_config(data_root, shape_weight=0.5, seed=9, init=str(
        tmp_path / "a" / "checkpoints" / "last.pt")), tmp_path / "b", progress=False)
    fresh = Trainer.from_config(_config(data_root, shape_weight=0.5, seed=9), tmp_path / "c", progress=False)
    started, new, old = trainer.model.state_dict(), fresh.model.state_dict(), first.state_dict()
    for key, value in started.items():
        if key == "library":
            assert torch.equal(value, new[key])  # this run's shapes
        else:
            assert torch.equal(value, old[key]), key  # the same library size here: everything else copied
            if value.is_floating_point() and value.numel() > 1:
                assert not torch.equal(value, new[key]), key  # ...and it differs from a fresh draw
    # a model whose library has another size: that head starts fresh, the rest is copied
    from mov3d.models.mov3d_net import build_model

    args = {**ckpt["model_args"], "n_shapes": ckpt["model_args"]["n_shapes"] + 3}
    other = build_model("3d-mov", **args)
    before = _weights(other)
    parts = init_from_checkpoint(other, tmp_path / "a" / "checkpoints" / "last.pt", "3d-mov",
                                 trainer.config.input_spec)
    assert {"library", "shape_head.weight", "shape_head.bias"} <= set(parts["fresh"])
    assert torch.equal(other.state_dict()["library"], before["library"])
    # the head's rows of shapes both libraries hold are the checkpoint's (here: none, the library is empty)
    assert parts["library_rows_kept"] == 0
    for key in parts["fresh"]:
        assert torch.equal(other.state_dict()[key], before[key]), key
    lib = first.state_dict()["library"]
    other.set_library(torch.cat([lib[1:2], torch.zeros(3, *lib.shape[1:], dtype=lib.dtype), lib[:1],
                                 lib[2:]])[: len(before["library"])])
    parts = init_from_checkpoint(other, tmp_path / "a" / "checkpoints" / "last.pt", "3d-mov",
                                 trainer.config.input_spec)
    assert parts["library_rows_kept"] == len(lib)  # zeros match no entry of the checkpoint's library
    head, old_head = other.state_dict()["shape_head.weight"], old["shape_head.weight"]
    assert torch.equal(head[0], old_head[1]) and torch.equal(head[4], old_head[0])
    assert torch.equal(head[1], before["shape_head.weight"][1])  # a shape it did not know: fresh
    assert "decoder" in " ".join(parts["copied"]) and torch.equal(
        other.state_dict()[parts["copied"][0]], old[parts["copied"][0]])
    # another network, or other inputs: clear errors
    with pytest.raises(MovError, match="cannot start"):
        init_from_checkpoint(other, tmp_path / "a" / "checkpoints" / "last.pt", "tl", trainer.config.input_spec)
    from mov3d.datasets.inputs import InputSpec

    with pytest.raises(MovError, match="other inputs"):
        init_from_checkpoint(other, tmp_path / "a" / "checkpoints" / "last.pt", "3d-mov",
                             InputSpec.from_dict({"n_mels": 32}))
    # another target frame on the same inputs: fine-tuning to it is allowed
    init_from_checkpoint(other, tmp_path / "a" / "checkpoints" / "last.pt", "3d-mov",
                         InputSpec(target_frame="extents"))


def test_an_extents_frame_run_reads_its_shapes_in_that_frame(data_root, tmp_path):
    """``--inputs target_frame=extents``: the items' voxels and the shape library are in the extents frame
    (each the stored shape with its axes reordered), and an --init from a canonical-frame run starts it."""
    from mov3d.datasets.build import build_dataset
    from mov3d.datasets.inputs import InputSpec
    from mov3d.datasets.torch_data import shape_library
    from mov3d.shapes.grid import extent_order

    spec = InputSpec(target_frame="extents")
    raw = build_dataset(data_root, "train", window=4, augment=False)
    framed = build_dataset(data_root, "train", window=4, augment=False, spec=spec)
    turned = 0
    for i in range(len(raw)):
        a, b = raw[i]["voxels"].numpy() > 0.5, framed[i]["voxels"].numpy() > 0.5
        assert a.sum() == b.sum() and extent_order(b) == (0, 1, 2)
        assert np.array_equal(b, np.transpose(a, extent_order(a)))
        turned += not np.array_equal(a, b)
    library = shape_library(data_root, frame="extents")
    assert all(extent_order(g) == (0, 1, 2) for g in library)
    assert len(library) == len(shape_library(data_root))
    train(_config(data_root, shape_weight=0.5, epochs=(0, 0, 1)), tmp_path / "a", progress=False)
    trainer = Trainer.from_config(_config(data_root, shape_weight=0.5, inputs={"target_frame": "extents"},
                                          init=str(tmp_path / "a" / "checkpoints" / "last.pt")),
                                  tmp_path / "b", progress=False)
    assert all(extent_order(g) == (0, 1, 2) for g in trainer.model.library.numpy())
    assert turned  # the mugs and tables of this set are not all drawn longest along x
