import numpy as np
import pytest
import torch

from mov3d.metrics.accumulate import THRESHOLDS, Accumulator, cases
from mov3d.metrics.voxel import voxel_iou


def test_accumulator_matches_direct_iou(rng):
    p = torch.from_numpy(rng.random((6, 8, 8, 8))).float()
    t = torch.from_numpy(rng.random((6, 8, 8, 8)) > 0.6).float()
    logits = torch.from_numpy(rng.normal(size=(6, 12))).float()
    materials = torch.tensor([0, 1, 2, 1, 0, 3])
    cats = ["bowl", "chair", "bowl", "mug", "table", "chair"]
    acc = Accumulator()
    acc.update(p[:4], t[:4], logits[:4], materials[:4], cats[:4], [False] * 4)
    acc.update(p[4:], t[4:], logits[4:], materials[4:], cats[4:], [True] * 2)
    direct = voxel_iou(p.numpy(), t.numpy() > 0.5, list(THRESHOLDS))
    s = acc.summary(0.4)
    assert s["all"]["n"] == 6
    assert s["all"]["iou@0.4"] == pytest.approx(direct[:, THRESHOLDS.index(0.4)].mean())
    bowls = [0, 2]
    assert s["category/bowl"]["iou@0.3"] == pytest.approx(direct[bowls, THRESHOLDS.index(0.3)].mean())
    assert s["case/hollow/concave"]["n"] == 3 and s["case/occluded"]["n"] == 2
    expected_acc = float((logits.argmax(1) == materials).float().mean())
    assert s["all"]["material_accuracy"] == pytest.approx(expected_acc)
    assert acc.best_threshold() == THRESHOLDS[int(np.argmax(direct.mean(0)))]
    bce = torch.nn.functional.binary_cross_entropy(p.clamp(1e-7, 1 - 1e-7), t)
    assert s["all"]["bce"] == pytest.approx(float(bce), rel=1e-5)


def test_category_accuracy_counts_argmax_hits():
    from mov3d.shapes.categories import category_names

    names = category_names()
    cats = ["bowl", "chair", "mug"]
    logits = torch.full((3, len(names)), -5.0)
    for i, guess in enumerate(["bowl", "table", "mug"]):  # right, wrong, right
        logits[i, names.index(guess)] = 5.0
    acc = Accumulator()
    acc.update(torch.full((3, 4, 4, 4), 0.5), torch.ones(3, 4, 4, 4), categories=cats, category_logits=logits)
    s = acc.summary(0.4)
    assert s["all"]["category_accuracy"] == pytest.approx(2 / 3)
    assert s["category/chair"]["category_accuracy"] == 0 and s["category/mug"]["category_accuracy"] == 1
    acc2 = Accumulator()
    acc2.update(torch.full((3, 4, 4, 4), 0.5), torch.ones(3, 4, 4, 4), categories=cats)
    assert "category_accuracy" not in acc2.summary(0.4)["all"]  # no head, no figure


def test_shape_accuracy_counts_library_items_only():
    acc = Accumulator()
    acc.update(torch.full((4, 4, 4, 4), 0.5), torch.ones(4, 4, 4, 4), categories=["mug", "mug", "bowl", "bowl"],
               shape_hits=[True, False, None, True])  # None: the target is no library shape
    s = acc.summary(0.4)
    assert s["all"]["shape_accuracy"] == pytest.approx(2 / 3) and s["all"]["n"] == 4
    assert s["category/mug"]["shape_accuracy"] == 0.5 and s["category/bowl"]["shape_accuracy"] == 1
    from mov3d.metrics.accumulate import _Sums

    group = acc.groups["all"]  # what all_reduce sums and rebuilds
    assert np.array_equal(_Sums.from_vector(group.vector()).vector(), group.vector())
    assert "shape_accuracy" not in Accumulator().summary(0.4).get("all", {})


def test_cases():
    assert cases("mug", "glass", True) == ["hollow/concave", "transparent", "occluded"]
    assert cases("chair", "wood", False) == ["solid/convex", "opaque"]


def _rank(rank, world, init, out):
    import torch.distributed as dist

    dist.init_process_group("gloo", init_method=init, rank=rank, world_size=world)
    gen = np.random.default_rng(rank)
    acc = Accumulator()
    cat = ["bowl", "chair"][rank]  # each rank sees a category the other does not
    acc.update(torch.from_numpy(gen.random((3, 8, 8, 8))).float(), torch.ones(3, 8, 8, 8), categories=[cat] * 3)
    acc.all_reduce()
    torch.save({k: v.vector() for k, v in acc.groups.items()}, f"{out}/rank{rank}.pt")
    dist.destroy_process_group()


def test_accumulator_all_reduce_over_two_processes(tmp_path):
    import torch.multiprocessing as mp

    mp.spawn(_rank, args=(2, f"file://{tmp_path}/store", str(tmp_path)), nprocs=2, join=True)
    a, b = (torch.load(tmp_path / f"rank{r}.pt", weights_only=False) for r in (0, 1))
    assert sorted(a) == sorted(b) and {"category/bowl", "category/chair"} <= set(a)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert a["all"][-1] == 6  # three items from each rank


def test_material_confusion_and_per_material_groups():
    names = ["wood", "steel", "glass"]
    truth = torch.tensor([0, 0, 1, 2, 2, 2])
    guess = [0, 1, 1, 2, 0, 2]  # wood 1/2, steel 1/1, glass 2/3
    logits = torch.full((6, 3), -5.0)
    logits[torch.arange(6), torch.tensor(guess)] = 5.0
    acc = Accumulator(names)
    acc.update(torch.full((6, 4, 4, 4), 0.5), torch.ones(6, 4, 4, 4), logits, truth, ["mug"] * 6, [False] * 6)
    c = acc.material_confusion()
    assert c["counts"] == [[1, 1, 0], [0, 1, 0], [1, 0, 2]]
    assert c["accuracy"] == pytest.approx({"wood": 0.5, "steel": 1.0, "glass": 2 / 3})
    s = acc.summary(0.4)
    assert s["material/glass"]["n"] == 3 and s["material/glass"]["material_accuracy"] == pytest.approx(2 / 3)
