"""Trivial baselines every learned figure is read against, on the same items (windows or views) as
``mov3d eval``:

- ``mean_shape``: the voxel-wise mean of the training items, thresholded at the validation-chosen
  threshold (what the ``mean`` model predicts);
- ``best_constant``: the one grid that scores best on the *test* items themselves (their own mean,
  thresholded at the test-chosen threshold): an oracle upper bound on any input-blind prediction;
- ``category_mean``: the training mean of the item's own category (told, not recognised), threshold
  chosen on validation: what naming the category alone is worth.

Every figure weighs an object by its number of items, as the evaluation does.

    python -m mov3d.evaluate.baselines DATASET [--window 10] [--max-items N]   (prints JSON)
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from mov3d.metrics.accumulate import THRESHOLDS
from mov3d.shapes.grid import TARGET_FRAMES, to_frame


def _items(data) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """(voxels (n, N, N, N) bool, item counts (n,), categories) per object of a SceneDataset (its
    windows counted) or per item of a SingleViewDataset."""
    grids, weights, cats = [], [], []
    base, picks = (data.dataset, data.indices) if hasattr(data, "indices") else (data, None)  # a spread Subset
    if hasattr(base, "items"):  # scenes: one item per (scene, object, window)
        counts: dict[tuple[str, int], int] = {}
        for name, k, _start, _stride in (base.items if picks is None else [base.items[i] for i in picks]):
            counts[name, k] = counts.get((name, k), 0) + 1
        for (name, k), n in counts.items():
            grids.append(to_frame(base._arrays(name)["voxels"][k], base.spec.target_frame))
            weights.append(n)
            cats.append(base.categories[name, k])
    else:
        for i in range(len(data)):
            item = data[i]
            grids.append(item["voxels"].numpy() > 0.5)
            weights.append(1)
            cats.append(item["category"])
    return np.stack(grids).astype(bool), np.asarray(weights, float), cats


def _iou_curve(pred_prob: np.ndarray, targets: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Weighted mean IoU over ``targets`` of ``pred_prob >= t`` for every t of THRESHOLDS
    (``pred_prob``: one grid for all, or one per target)."""
    out = []
    flat_t = targets.reshape(len(targets), -1)
    for t in THRESHOLDS:
        p = (pred_prob >= t).reshape(-1 if pred_prob.ndim == 4 else 1, flat_t.shape[1])
        inter = (p & flat_t).sum(1)
        union = (p | flat_t).sum(1)
        iou = np.where(union > 0, inter / np.maximum(union, 1), 1.0)
        out.append(float((iou * weights).sum() / weights.sum()))
    return np.asarray(out)


def _weighted_mean(grids: np.ndarray, w: np.ndarray) -> np.ndarray:
    return np.tensordot(w / w.sum(), grids.astype(np.float32), axes=1)


def best_constant(targets: np.ndarray, weights: np.ndarray | None = None) -> dict:
    """The best input-blind guess for ``targets`` (n, N, N, N) bool, fitted on them: their (weighted)
    mean grid at the threshold of THRESHOLDS that scores best; its mean IoU and that threshold."""
    w = np.ones(len(targets)) if weights is None else np.asarray(weights, float)
    curve = _iou_curve(_weighted_mean(targets, w), targets, w)
    k = int(np.argmax(curve))
    return {"iou": float(curve[k]), "threshold": THRESHOLDS[k]}


def constant_baselines(root, *, window: int = 10, target_frame: str = "canonical", max_items: int = 0,
                       train_root=None) -> dict:
    """The baselines above for dataset ``root`` (its train, val and test splits), its shapes in
    ``target_frame`` (``InputSpec.target_frame``: the frame a model is scored in). ``max_items``: the
    validation and test items are those ``mov3d eval --max-items`` scores (spread over each split); the
    means are of every training item — of ``train_root``'s training split where it is given (a test set
    with no training split of its own, read against the model's training data)."""
    from mov3d.datasets.build import build_dataset
    from mov3d.datasets.inputs import InputSpec
    from mov3d.evaluate.report import protocol_of

    spec = InputSpec(target_frame=target_frame)
    splits = {s: build_dataset(train_root if s == "train" and train_root else root, s, window=window, augment=False,
                               required=True, spec=spec, max_items=0 if s == "train" else max_items)
              for s in ("train", "val", "test")}
    (train, w_train, train_c), (val, w_val, val_c), (test, w_test, test_c) = (
        _items(splits[s]) for s in ("train", "val", "test"))

    mean = _weighted_mean(train, w_train)
    t_val = int(np.argmax(_iou_curve(mean, val, w_val)))
    figures = {"protocol": protocol_of(root), "target_frame": target_frame,
               **({"train_data": str(train_root)} if train_root else {}),
               "objects": {"train": len(train), "val": len(val), "test": len(test)},
               "items": {"train": int(w_train.sum()), "val": int(w_val.sum()), "test": int(w_test.sum())}}
    figures["mean_shape"] = {"iou": float(_iou_curve(mean, test, w_test)[t_val]), "threshold": THRESHOLDS[t_val]}
    figures["best_constant"] = {**best_constant(test, w_test),
                                "note": "fitted on the test items themselves (an upper bound on input-blind guesses)"}
    means = {}
    for c in sorted(set(train_c)):
        pick = [i for i, x in enumerate(train_c) if x == c]
        means[c] = _weighted_mean(train[pick], w_train[pick])

    def per_category(cats):
        return np.stack([means.get(c, mean) for c in cats])

    t_cat = int(np.argmax(_iou_curve(per_category(val_c), val, w_val)))
    figures["category_mean"] = {"iou": float(_iou_curve(per_category(test_c), test, w_test)[t_cat]),
                                "threshold": THRESHOLDS[t_cat]}
    for key in ("mean_shape", "best_constant", "category_mean"):
        figures[key]["iou"] = round(figures[key]["iou"], 4)
    return figures


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mov3d.evaluate.baselines", description=__doc__.split("\n\n")[0])
    ap.add_argument("data")
    ap.add_argument("--window", type=int, default=10)
    ap.add_argument("--target-frame", default="canonical", choices=TARGET_FRAMES,
                    help="the frame the shapes are compared in (InputSpec.target_frame)")
    ap.add_argument("--max-items", type=int, default=0, help="validation and test items: those `mov3d eval "
                    "--max-items N` scores (0: all)")
    ap.add_argument("--train-data", metavar="DIR", help="take the training items (the means) from this dataset's "
                    "training split: for a test set made without one (the model's own training data)")
    args = ap.parse_args(argv)
    from mov3d.errors import MovError

    try:  # as python -m mov3d.datasets.preprocess: a bad input is one line, no traceback
        figures = constant_baselines(args.data, window=args.window, target_frame=args.target_frame,
                                     max_items=args.max_items, train_root=args.train_data)
    except MovError as exc:
        ap.exit(2, f"error: {exc}\n")
    print(json.dumps(figures, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
