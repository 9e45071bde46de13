"""Can sight alone name the material? A probe: a small CNN trained on single grayscale object crops.

Sound cannot tell ceramic, iron and glass apart in a mix (their Rayleigh damping and wave speed are nearly the
same in the generator's material table: docs/results.md, session 30), so whatever separates them has to come
from the video. This probe trains a four-layer CNN (batch-normalised, ~60k weights) from scratch on single
crops (the ground-truth boxes' crops of the training cache, ``mov3d.datasets.preprocess.scene_arrays``:
``frames`` visible frames an object, one drawn per step, gain and mirror augmentation) of a scene set's
training objects to classify the material, and scores its test objects with the logits averaged over their
frames: accuracy over every material, per material, and among ceramic / iron / glass (the answer chosen among
those three, for the objects that are one of them). A probe, not a bound: a model that fits better may find
more.

python -m benchmarks visual_material --data ENGINE/unseen2k --epochs 20
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

GROUP = ("ceramic", "iron", "glass")


def object_crops(root: Path, split: str, frames: int, max_scenes: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(n, frames, S, S) uint8 crops and (n,) material ids of the objects of ``split`` seen in at least
    ``frames`` frames (a crop with any pixel above black), those frames spread over its visible ones."""
    from mov3d.datasets.preprocess import scene_arrays
    from mov3d.datasets.torch_data import _manifest, _samples

    crops, materials = [], []
    for name in _samples(root, _manifest(root, "scenes"), split, max_scenes):
        arrays = scene_arrays(root / name)
        for c, m in zip(arrays["crops"], arrays["materials"], strict=True):
            seen = np.flatnonzero(c.reshape(len(c), -1).max(axis=1) > 0)
            if len(seen) >= frames:
                crops.append(c[seen[np.linspace(0, len(seen) - 1, frames).round().astype(int)]])
                materials.append(int(m))
    if not crops:
        from mov3d.errors import MovError

        raise MovError(f"{root}: no object of split {split!r} is seen in {frames} frames")
    return np.stack(crops), np.array(materials)


def probe(n_classes: int):
    import torch.nn as nn

    def block(i: int, o: int, k: int) -> list:
        return [nn.Conv2d(i, o, k, 2, k // 2), nn.BatchNorm2d(o), nn.ReLU()]

    return nn.Sequential(*block(1, 16, 5), *block(16, 32, 3), *block(32, 64, 3), *block(64, 64, 3),
                         nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Linear(64, n_classes))


def run(argv: list[str]) -> dict:
    import torch

    from mov3d.acoustics.materials import MATERIAL_NAMES
    from mov3d.errors import ParameterError

    parser = argparse.ArgumentParser(prog="python -m benchmarks visual_material", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", required=True, help="a scene set (its training cache is made where missing)")
    parser.add_argument("--epochs", type=int, default=20, help="passes over the training objects (default: 20)")
    parser.add_argument("--frames", type=int, default=8, help="crops kept per object (default: 8)")
    parser.add_argument("--max-scenes", type=int, default=0, help="the first N scenes of each split (0: all)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.epochs < 1 or args.frames < 1:
        raise ParameterError("--epochs and --frames must be at least 1")
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    names = list(MATERIAL_NAMES)
    clock = time.perf_counter()
    root = Path(args.data)
    x_train, y_train = object_crops(root, "train", args.frames, args.max_scenes)
    x_test, y_test = object_crops(root, "test", args.frames, args.max_scenes)
    train = torch.from_numpy(x_train).float().div(255) - 0.5
    test = torch.from_numpy(x_test).float().div(255) - 0.5
    labels = torch.from_numpy(y_train)
    net = probe(len(names))
    opt = torch.optim.Adam(net.parameters(), 3e-3)
    group = [names.index(n) for n in GROUP]
    in_group = np.isin(y_test, group)
    curve = []
    for epoch in range(args.epochs):
        net.train()
        order, total = rng.permutation(len(y_train)), 0.0
        for i in range(0, len(order), 64):
            b = order[i:i + 64]
            x = train[b, rng.integers(0, args.frames, len(b))][:, None]
            x = x * torch.empty(len(b), 1, 1, 1).uniform_(0.8, 1.2)
            x = torch.where(torch.rand(len(b), 1, 1, 1) < 0.5, x, x.flip(-1))
            loss = torch.nn.functional.cross_entropy(net(x), labels[b])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(b)
        net.eval()
        with torch.no_grad():
            logits = torch.stack([net(test[:, j][:, None]) for j in range(args.frames)]).mean(0)
        pred = logits.argmax(1).numpy()
        among = np.array(group)[logits[:, group].argmax(1).numpy()]
        curve.append({"epoch": epoch + 1, "train_loss": round(total / len(y_train), 4),
                      "test_accuracy": round(float((pred == y_test).mean()), 4),
                      "among_group_accuracy": round(float((among[in_group] == y_test[in_group]).mean()), 4)
                      if in_group.any() else None,
                      "per_material": {names[m]: round(float((pred[y_test == m] == m).mean()), 3)
                                       for m in range(len(names)) if (y_test == m).any()}})
    present = sorted(set(y_train.tolist()))
    return {"benchmark": "visual_material", "data": str(root), "train_objects": int(len(y_train)),
            "test_objects": int(len(y_test)), "group": list(GROUP), "group_test_objects": int(in_group.sum()),
            "chance": round(1 / len(present), 4), "chance_in_group": round(1 / len(GROUP), 4),
            "majority": round(float(np.mean(y_test == np.bincount(y_train).argmax())), 4),
            "chance_train_loss": round(float(np.log(len(present))), 4), "epochs": curve,
            "seconds": round(time.perf_counter() - clock, 1)}
