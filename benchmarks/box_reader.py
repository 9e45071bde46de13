"""Can an object's box be read from its crops? A small CNN trained for it alone, and what its box is worth.

``benchmarks box_oracles`` finds that the shape library's box-normalised mean placed in an object's *true*
box beats the best constant shape on every set, and that the same mean in the *model's* box does not: the
model reads the box poorly. This asks whether a network trained only for the box does better. It trains a
small CNN (five stride-2 3x3 convolutions, 16-96 channels, shared over a window's frames, mean- and
max-pooled over them, an MLP) on the training scenes' windows (10 ground-truth-box crops at stride 3, half
resolution, up to 4 windows per object; flips, shifts and brightness as augmentation) to regress the box in
the extents frame (``log(e2 / e1)``, ``log(e3 / e1)``; ``e1`` spans the grid, the shapes are centred), with
an L1 loss. Then, on every scored set's windows, beside a constant guess of the training windows' mean box:

- ``correlation`` and ``median_relative_error`` of the predicted extents ``e2``, ``e3``;
- ``prior_in_predicted_box``: the prior placed in the predicted box, cut at the level chosen on the
  ``--choose`` set (the one method here: it reads the video and no test truth);
- ``pooled``: the same with each object's predictions averaged (in log ratio) over its windows, which are
  spread over the whole time it is in view — does reading more views of one object read its box better?
- ``prior_in_true_box`` (an oracle) and ``best_constant_oracle`` (one shape fitted on the set's windows).

python -m benchmarks box_reader --train ENGINE/seen ENGINE/generic --model M
    --sets generic_val=ENGINE/generic:val real=ENGINE/realmesh:train,val,test ... [--choose generic_val]
    [--steps 4000] [--seed 0]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from benchmarks.box_oracles import Box, box_normalised_mean, restretch
from benchmarks.prior_blend import library_shapes
from mov3d.shapes.grid import bounding_box

WINDOW, STRIDE, PER_OBJECT = 10, 3, 4
LEVELS = (0.3, 0.35, 0.4, 0.45, 0.5)


def centred_box(extents, n: int) -> Box:
    """The box of integer ``extents`` (3,) centred in an n-grid, as the shapes are."""
    out = []
    for e in extents:
        e = int(np.clip(e, 1, n))
        lo = (n - e) // 2
        out.append((lo, lo + e))
    return tuple(out)


def windows(root: Path, splits: set[str], max_scenes: int = 0) -> dict:
    """Every scene's windows of ``splits`` (at most ``max_scenes`` scenes; 0: all): crops (k, WINDOW, S/2,
    S/2) uint8, truth (k, N, N, N) bool in the extents frame, their log box ratios (k, 2) and which object
    each is of (k,)."""
    from mov3d.datasets.preprocess import scene_arrays
    from mov3d.datasets.torch_data import read_manifest, read_meta
    from mov3d.errors import ParameterError
    from mov3d.shapes.grid import to_frame

    manifest = read_manifest(root)
    if manifest.get("kind") != "scenes":
        raise ParameterError(f"{root} is not a scene dataset")
    names = [n for n, s in sorted(manifest["splits"].items()) if s in splits and (root / n).is_dir()]
    if max_scenes:
        names = names[:max_scenes]
    crops, truth, ratios, objects = [], [], [], []
    span = (WINDOW - 1) * STRIDE + 1
    for name in names:
        meta = read_meta(root / name, kind="scenes")
        arrays = scene_arrays(root / name)
        for k, obj in enumerate(meta["objects"]):
            grid = to_frame(arrays["voxels"][k], "extents")
            box = bounding_box(grid)
            if box is None:
                continue
            e = np.array([hi - lo for lo, hi in box], np.float32)
            seen = np.asarray(obj["in_view"], bool)
            starts = [s for s in range(0, meta["n_frames"] - span + 1, 5) if seen[s:s + span:STRIDE].mean() >= 0.5]
            for s in starts[::max(1, len(starts) // PER_OBJECT)][:PER_OBJECT]:
                crops.append(arrays["crops"][k, s:s + span:STRIDE, ::2, ::2])
                truth.append(grid)
                ratios.append(np.log(e[1:] / e[0]))
                objects.append(f"{name}/{k}")
    if not crops:
        raise ParameterError(f"{root}: no windows in splits {sorted(splits)}")
    return {"crops": np.stack(crops), "truth": np.stack(truth), "ratios": np.stack(ratios).astype(np.float32),
            "object": np.unique(objects, return_inverse=True)[1]}


def pooled(pred: np.ndarray, objects: np.ndarray) -> np.ndarray:
    """Each row of ``pred`` (k, d) replaced by the mean of the rows of its object (``objects``, (k,) ids)."""
    sums = np.zeros((objects.max() + 1, pred.shape[1]))
    np.add.at(sums, objects, pred)
    return (sums / np.bincount(objects)[:, None])[objects].astype(pred.dtype)


def box_net():
    """The CNN: (B, F, H, W) uint8 crops -> (B, 2) log box ratios."""
    import torch
    from torch import nn

    def block(i, o):
        return nn.Sequential(nn.Conv2d(i, o, 3, 2, 1), nn.BatchNorm2d(o), nn.ReLU())

    class BoxNet(nn.Module):
        def __init__(self):
            super().__init__()
            self.features = nn.Sequential(block(1, 16), block(16, 32), block(32, 64), block(64, 64), block(64, 96),
                                          nn.AdaptiveAvgPool2d(1), nn.Flatten())
            self.head = nn.Sequential(nn.Linear(192, 64), nn.ReLU(), nn.Linear(64, 2))

        def forward(self, x):
            b, f = x.shape[:2]
            z = self.features(x.reshape(b * f, 1, *x.shape[2:]).float() / 255).reshape(b, f, -1)
            return self.head(torch.cat([z.mean(1), z.max(1).values], 1))

    return BoxNet()


def train(net, crops: np.ndarray, ratios: np.ndarray, steps: int, seed: int, batch: int = 32, log=None) -> None:
    """AdamW (2e-3, cosine to 0), L1 on the log ratios, flips, shifts of up to 2 px and brightness x0.7-1.3."""
    import torch

    g = torch.Generator().manual_seed(seed)
    x_all, y_all = torch.from_numpy(crops), torch.from_numpy(ratios)
    opt = torch.optim.AdamW(net.parameters(), 2e-3, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, steps)
    net.train()
    for step in range(1, steps + 1):
        idx = torch.randint(0, len(x_all), (batch,), generator=g)
        x = x_all[idx]
        flip = torch.rand(batch, generator=g) < 0.5
        x = torch.where(flip[:, None, None, None], x.flip(-1), x)
        dy, dx = (int(v) for v in torch.randint(-2, 3, (2,), generator=g))
        x = torch.roll(x, (dy, dx), (-2, -1)).float() * (0.7 + 0.6 * torch.rand(batch, 1, 1, 1, generator=g))
        loss = (net(x.clamp(0, 255)) - y_all[idx]).abs().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        if log is not None and step % 100 == 0:
            log(step, float(loss))


def predict(net, crops: np.ndarray) -> np.ndarray:
    import torch

    net.eval()
    with torch.no_grad():
        return np.concatenate([net(torch.from_numpy(crops[i:i + 128])).numpy() for i in range(0, len(crops), 128)])


def prior_in_boxes(prior: np.ndarray, ratios: np.ndarray) -> np.ndarray:
    """The prior (N, N, N) placed in the centred box of each row of log ratios (k, 2): (k, N, N, N)."""
    n = prior.shape[0]
    full: Box = ((0, n), (0, n), (0, n))
    return np.stack([restretch(prior, full, centred_box([n, *np.round(n * np.exp(r))], n)) for r in ratios])


def run(argv: list[str]) -> dict:
    import torch

    from mov3d.errors import ParameterError
    from mov3d.evaluate.baselines import best_constant
    from mov3d.metrics.voxel import voxel_iou
    from mov3d.models.checkpoint import load_checkpoint
    from mov3d.shapes.grid import extent_order

    parser = argparse.ArgumentParser(prog="python -m benchmarks box_reader", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--train", nargs="+", required=True, type=Path, help="scene sets whose train split it learns")
    parser.add_argument("--model", required=True, help="a checkpoint whose shape library is the prior")
    parser.add_argument("--sets", nargs="+", required=True, metavar="NAME=DATA:SPLITS", help="the sets scored")
    parser.add_argument("--choose", default=None, help="the set the prior's level is chosen on (default: the first)")
    parser.add_argument("--steps", type=int, default=4000, help="training steps of 32 windows (default 4000)")
    parser.add_argument("--seed", type=int, default=0, help="the network's initialisation and batches")
    parser.add_argument("--max-scenes", type=int, default=0, help="at most this many scenes per set (0: all)")
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    args = parser.parse_args(argv)
    if args.steps < 1:
        raise ParameterError(f"--steps must be at least 1, got {args.steps}")
    sets = {}
    for item in args.sets:
        name, sep, rest = item.partition("=")
        data, sep2, splits = rest.rpartition(":")
        if not (sep and sep2 and name and data and splits):
            raise ParameterError(f"--sets takes NAME=DATA:SPLITS (e.g. real=data/realmesh:train,val,test), "
                                 f"got {item!r}")
        sets[name] = (Path(data), set(splits.split(",")))
    choose = args.choose or next(iter(sets))
    if choose not in sets:
        raise ParameterError(f"--choose {choose!r} is not one of --sets ({', '.join(sets)})")
    library = library_shapes(load_checkpoint(args.model)[1], args.model)
    if not all(bounding_box(shape) is not None and extent_order(shape) == (0, 1, 2) for shape in library):
        raise ParameterError(f"{args.model}'s library is not in the extents frame (train with "
                             "--inputs target_frame=extents)")
    prior = box_normalised_mean(library)
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    start = time.perf_counter()
    parts = [windows(root, {"train"}, args.max_scenes) for root in args.train]
    train_crops = np.concatenate([p["crops"] for p in parts])
    train_ratios = np.concatenate([p["ratios"] for p in parts])
    scored = {name: windows(root, splits, args.max_scenes) for name, (root, splits) in sets.items()}
    loaded = time.perf_counter() - start
    net = box_net()
    train(net, train_crops, train_ratios, args.steps, args.seed)
    trained = time.perf_counter() - start - loaded
    mean_ratio = train_ratios.mean(0)
    out = {"benchmark": "box_reader", "model": args.model, "train": [str(p) for p in args.train],
           "train_windows": len(train_crops), "steps": args.steps, "seed": args.seed, "chosen_on": choose,
           "seconds": {"load": round(loaded, 1), "train": round(trained, 1)}, "sets": {}}
    def curve(ratios, w):  # the prior placed in boxes of these log ratios, IoU at every level
        return voxel_iou(prior_in_boxes(prior, ratios), w["truth"], LEVELS).mean(0)

    def median_error(pred, y):  # median |predicted extent / true extent - 1| per free axis
        return [round(float(v), 3) for v in np.median(np.abs(np.exp(pred - y) - 1), 0)]

    def extent_figures(pred, y):  # how well predicted log ratios match the truth's, per free axis
        return {"correlation": [round(float(np.corrcoef(pred[:, j], y[:, j])[0, 1]), 3) for j in range(2)],
                "median_relative_error": median_error(pred, y)}

    preds = {name: predict(net, w["crops"]) for name, w in scored.items()}
    curves = {name: curve(preds[name], w) for name, w in scored.items()}
    level = LEVELS[int(np.argmax(curves[choose]))]
    out["level"] = level
    pools = {name: pooled(preds[name], w["object"]) for name, w in scored.items()}
    pool_curves = {name: curve(pools[name], w) for name, w in scored.items()}
    pool_level = LEVELS[int(np.argmax(pool_curves[choose]))]
    out["pooled_level"] = pool_level
    for name, w in scored.items():
        y = w["ratios"]
        mean_box = np.broadcast_to(mean_ratio, y.shape)
        out["sets"][name] = {
            "windows": len(y),
            **extent_figures(preds[name], y),
            "median_relative_error_mean_box": median_error(mean_box, y),
            "prior_in_predicted_box": round(float(curves[name][LEVELS.index(level)]), 3),
            "prior_in_mean_box": round(float(curve(mean_box, w)[LEVELS.index(level)]), 3),
            "prior_in_true_box": round(float(curve(y, w).max()), 3),
            "best_constant_oracle": round(float(best_constant(w["truth"])["iou"]), 3),
            "objects": int(w["object"].max() + 1),
            "pooled": {**extent_figures(pools[name], y),
                       "prior_in_predicted_box": round(float(pool_curves[name][LEVELS.index(pool_level)]), 3)}}
    return out
