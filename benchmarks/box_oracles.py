"""How much of a model's voxel error is the object's box: the model beside guesses that are given the box.

On saved grids (``benchmarks reconstruct_quality --save-grids``; ``scripts/product_figures.sh`` writes them
as RUN/rq_*.npz), each object's predicted probabilities beside its true voxels, in the model's frame:

- ``model``: the probabilities cut at the checkpoint's threshold (what reconstruct ships);
- ``best_constant_oracle``: one shape fitted on the set's own objects (``mov3d.evaluate.baselines``);
- ``prior_in_true_box``: the model's shape library with every shape stretched to fill the cube, averaged,
  then stretched into the object's *true* bounding box, cut at the level best on the set: an upper bound
  for a method that gets the box right and guesses the same shape inside every box;
- ``prior_in_model_box``: the same prior in the box of the model's own voxels (what the model's extents
  are worth without its shape);
- ``model_in_true_box``: the model's voxels stretched from their box into the true box (what the model's
  shape is worth once the box is right);
- ``extents``: per axis, the mean true and predicted extent (voxels) and their correlation over objects.

The ``*_in_true_box`` rows read the truth's box: oracles, not methods. They say which part to improve.

python -m benchmarks box_oracles --model RUN/exported.pt --sets real=RUN/rq_real.npz rs=RUN/rq_rs.npz ...
"""

from __future__ import annotations

import argparse

import numpy as np

from benchmarks.prior_blend import library_shapes
from benchmarks.reconstruct_quality import LEVELS
from mov3d.shapes.grid import bounding_box

Box = tuple[tuple[int, int], tuple[int, int], tuple[int, int]]


def restretch(values: np.ndarray, source: Box, target: Box) -> np.ndarray:
    """``values`` (N, N, N) float inside box ``source`` resampled (trilinear) to fill box ``target`` of an
    empty (N, N, N) grid; outside ``target`` is 0."""
    from scipy.ndimage import zoom

    part = values[tuple(slice(lo, hi) for lo, hi in source)].astype(np.float32)
    size = [hi - lo for lo, hi in target]
    scaled = zoom(part, [s / p for s, p in zip(size, part.shape, strict=True)], order=1, mode="nearest",
                  grid_mode=True)
    out = np.zeros(values.shape, np.float32)
    # zoom rounds each output length; the target box is authoritative
    fitted = np.zeros(size, np.float32)
    common = tuple(slice(0, min(a, b)) for a, b in zip(size, scaled.shape, strict=True))
    fitted[common] = scaled[common]
    out[tuple(slice(lo, hi) for lo, hi in target)] = fitted
    return out


def box_normalised_mean(shapes: np.ndarray) -> np.ndarray:
    """The mean (N, N, N) float32 of bool ``shapes`` (n, N, N, N), each first stretched to fill the cube
    (empty shapes are left out)."""
    n = shapes.shape[-1]
    full: Box = ((0, n), (0, n), (0, n))
    stretched = [restretch(s.astype(np.float32), box, full)
                 for s in shapes if (box := bounding_box(s)) is not None]
    if not stretched:
        from mov3d.errors import ParameterError

        raise ParameterError("every shape is empty: no box-normalised mean")
    return np.mean(stretched, axis=0)


def _best_level(grids: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """(mean IoU, level) of the level of LEVELS best for ``grids`` against ``truth``."""
    from mov3d.metrics.voxel import voxel_iou

    curve = voxel_iou(grids, truth, LEVELS).mean(0)
    k = int(np.argmax(curve))
    return float(curve[k]), LEVELS[k]


def score_set(p: np.ndarray, truth: np.ndarray, prior: np.ndarray, threshold: float) -> dict:
    """Every row of the module docstring for one set's probabilities ``p`` and bool ``truth``
    (n, N, N, N), the box-normalised ``prior`` (N, N, N) and the model's ``threshold``."""
    from mov3d.evaluate.baselines import best_constant
    from mov3d.metrics.voxel import voxel_iou

    n = truth.shape[-1]
    full: Box = ((0, n), (0, n), (0, n))
    voxels = p >= threshold
    true_boxes = [bounding_box(t) for t in truth]
    model_boxes = [bounding_box(v) for v in voxels]
    empty = np.zeros(truth.shape[1:], np.float32)

    def placed(values, source, target):
        return empty if source is None or target is None else restretch(values, source, target)

    in_true = np.stack([placed(prior, full, b) for b in true_boxes])
    in_model = np.stack([placed(prior, full, b) for b in model_boxes])
    model_true = np.stack([placed(v.astype(np.float32), mb, tb)
                           for v, mb, tb in zip(voxels, model_boxes, true_boxes, strict=True)])
    true_iou, true_level = _best_level(in_true, truth)
    model_box_iou, model_box_level = _best_level(in_model, truth)

    def extents(boxes):
        return np.array([[hi - lo for lo, hi in b] if b is not None else [0, 0, 0] for b in boxes], float)

    e_true, e_model = extents(true_boxes), extents(model_boxes)
    axes = []
    for a in range(3):
        varies = e_true[:, a].std() > 0 and e_model[:, a].std() > 0
        r = round(float(np.corrcoef(e_true[:, a], e_model[:, a])[0, 1]), 3) if varies else None
        axes.append({"true_mean": round(float(e_true[:, a].mean()), 1),
                     "model_mean": round(float(e_model[:, a].mean()), 1), "correlation": r})
    return {"objects": len(truth), "model": round(float(voxel_iou(voxels, truth, threshold).mean()), 3),
            "best_constant_oracle": round(float(best_constant(truth)["iou"]), 3),
            "prior_in_true_box": round(true_iou, 3), "prior_in_true_box_level": true_level,
            "prior_in_model_box": round(model_box_iou, 3), "prior_in_model_box_level": model_box_level,
            "model_in_true_box": round(float(voxel_iou(model_true, truth, 0.5).mean()), 3),
            "model_empty": int(sum(b is None for b in model_boxes)), "extents": axes}


def run(argv: list[str]) -> dict:
    from mov3d.errors import ParameterError
    from mov3d.models.checkpoint import load_checkpoint

    parser = argparse.ArgumentParser(prog="python -m benchmarks box_oracles", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", required=True, help="the checkpoint whose predictions the grids hold")
    parser.add_argument("--sets", nargs="+", required=True, metavar="NAME=NPZ", help="grids of the sets scored")
    args = parser.parse_args(argv)
    ckpt = load_checkpoint(args.model)[1]
    library = library_shapes(ckpt, args.model)
    prior = box_normalised_mean(library)
    threshold = float(ckpt.get("threshold") or 0.4)
    out = {"benchmark": "box_oracles", "model": args.model, "threshold": threshold,
           "library_shapes": len(library), "sets": {}}
    for item in args.sets:
        if "=" not in item:
            raise ParameterError(f"--sets takes NAME=NPZ, got {item!r}")
        name, path = item.split("=", 1)
        with np.load(path) as d:
            out["sets"][name] = score_set(d["probability"].astype(np.float32), d["truth"].astype(bool), prior,
                                          threshold)
    return out
