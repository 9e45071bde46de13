"""Shrinking a model's voxels toward its training prior, chosen on one set and scored on others.

A model that has seen few shapes is confidently wrong on shapes of another kind; the classical remedy is
shrinkage: ``p' = a p + (1 - a) m``, where ``m`` is the prior, the mean occupancy of the model's shape
library (its training shapes; no test object enters it), and a threshold ``t`` cuts ``p'``. ``(a, t)``
are chosen on one set (``--choose``, a validation set of shapes the model never trained on) and the same
pair is scored on every other set, beside the model as shipped (a = 1 at its own threshold), the prior
alone (a = 0 at the chosen set's best level for it) and the best constant shape fitted on each set's own
objects (an upper bound on any guess that ignores the video). The grids come from
``benchmarks reconstruct_quality --save-grids`` (``scripts/product_figures.sh`` writes them as
RUN/rq_*.npz), so nothing is rerun.

python -m benchmarks prior_blend --model RUN/exported.pt --choose RUN/rq_generic.npz
    [--sets seen=RUN/rq_seen.npz real=RUN/rq_real.npz ...]
"""

from __future__ import annotations

import argparse

import numpy as np

from benchmarks.reconstruct_quality import LEVELS

WEIGHTS = tuple(round(a, 2) for a in np.arange(0.0, 1.01, 0.1))


def library_shapes(ckpt: dict, name) -> np.ndarray:
    """The shapes (K, N, N, N) bool of a loaded checkpoint's shape library (``name``: its file, for the
    error)."""
    from mov3d.errors import ParameterError

    state = ckpt["state_dict"]
    if "library" not in state:
        raise ParameterError(f"{name} has no shape library: its prior is not defined")
    return state["library"].numpy().astype(bool)


def library_prior(ckpt: dict, name) -> np.ndarray:
    """The mean occupancy (N, N, N) of a loaded checkpoint's shape library, float32."""
    return library_shapes(ckpt, name).mean(0, dtype=np.float32)


def blend_curve(p: np.ndarray, truth: np.ndarray, prior: np.ndarray) -> np.ndarray:
    """Mean IoU (len(WEIGHTS), len(LEVELS)) of ``a p + (1 - a) prior`` over the objects."""
    from mov3d.metrics.voxel import voxel_iou

    return np.stack([voxel_iou(a * p + (1 - a) * prior[None], truth, LEVELS).mean(0) for a in WEIGHTS])


def run(argv: list[str]) -> dict:
    from mov3d.evaluate.baselines import best_constant
    from mov3d.models.checkpoint import load_checkpoint

    parser = argparse.ArgumentParser(prog="python -m benchmarks prior_blend", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", required=True, help="the checkpoint whose predictions the grids hold")
    parser.add_argument("--choose", required=True, help="grids of the set (a, t) are chosen on")
    parser.add_argument("--sets", nargs="*", default=[], metavar="NAME=NPZ", help="grids of the sets scored")
    args = parser.parse_args(argv)
    ckpt = load_checkpoint(args.model)[1]
    prior = library_prior(ckpt, args.model)
    shipped_level = float(ckpt.get("threshold") or 0.4)

    def load(path):
        with np.load(path) as d:
            return d["probability"].astype(np.float32), d["truth"].astype(bool)

    p, truth = load(args.choose)
    curve = blend_curve(p, truth, prior)
    i, j = np.unravel_index(int(np.argmax(curve)), curve.shape)
    a, t = WEIGHTS[i], LEVELS[j]
    t_prior = LEVELS[int(np.argmax(curve[0]))]
    t_model = LEVELS[int(np.argmax(curve[-1]))]
    k_shipped = int(np.argmin(np.abs(np.array(LEVELS) - shipped_level)))
    out = {"benchmark": "prior_blend", "model": args.model, "chosen_on": args.choose, "weight": a, "threshold": t,
           "prior_threshold": t_prior, "model_threshold_chosen": t_model, "shipped_threshold": shipped_level,
           "chooser_curve": {f"{w:.1f}": [round(float(v), 3) for v in row]
                             for w, row in zip(WEIGHTS, curve, strict=True)},
           "levels": list(LEVELS), "sets": {}}
    scored = [("chosen", (p, truth, curve))] + [(name, (*load(path), None))
                                               for name, path in (s.split("=", 1) for s in args.sets)]
    for name, (p, truth, c) in scored:
        c = blend_curve(p, truth, prior) if c is None else c
        out["sets"][name] = {"objects": len(p), "shipped": round(float(c[-1, k_shipped]), 3),
                             "model_at_chosen_threshold": round(float(c[-1, LEVELS.index(t_model)]), 3),
                             "blend": round(float(c[i, j]), 3), "prior": round(float(c[0, LEVELS.index(t_prior)]), 3),
                             "best_constant_oracle": round(float(best_constant(truth)["iou"]), 3),
                             "best_blend_oracle": round(float(c.max()), 3)}
    return out


