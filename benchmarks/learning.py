"""Learning, not just running: train the mean-shape floor and the tiny 3D-MOV A, V and AV models on
one dataset (made by ``mov3d synth single``) and report, per model and averaged over seeds, the
validation IoU at 0.3/0.4/0.5 and the test IoU at the threshold chosen on validation, with the
wall time of each run.

    python -m benchmarks learning --data DIR [--epochs 4 16 16] [--seeds 0,1] [--audio-gate]
                                  [--unimodal-weight W] [--fusions add,concat,mfb] [--only NAMES]
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np


def run(argv: list[str]) -> dict:
    from mov3d.evaluate.report import evaluate_checkpoint
    from mov3d.train.trainer import TrainConfig, train

    parser = argparse.ArgumentParser(prog="python -m benchmarks learning", description=__doc__)
    parser.add_argument("--data", required=True)
    parser.add_argument("--epochs", type=int, nargs=3, default=(4, 16, 16))
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--out", default=None)
    parser.add_argument("--fusions", default="add")
    parser.add_argument("--seeds", default="0")
    parser.add_argument("--modality-dropout", type=float, default=0.0)
    parser.add_argument("--unimodal-weight", type=float, default=0.0)
    parser.add_argument("--audio-gate", action="store_true", help="AV: the zero-initialised audio gate")
    parser.add_argument("--only", default=None, help="comma-separated model names to run")
    args = parser.parse_args(argv)
    out_root = args.out or tempfile.mkdtemp(prefix="mov3d-learning-")
    runs = [("mean", "mean", "av", "add"), ("3d-mov-a", "3d-mov", "a", "add"), ("3d-mov-v", "3d-mov", "v", "add")]
    runs += [(f"3d-mov-av-{f}", "3d-mov", "av", f) for f in args.fusions.split(",")]
    rows = []
    for seed in [int(s) for s in args.seeds.split(",")]:
        for name, model, variant, fusion in runs:
            if args.only and name not in args.only.split(","):
                continue
            config = TrainConfig(data=args.data, preset="tiny", model=model, variant=variant, fusion=fusion,
                                 epochs=tuple(args.epochs), batch_size=args.batch_size, seed=seed,
                                 modality_dropout=args.modality_dropout,
                                 unimodal_weight=args.unimodal_weight if variant == "av" else 0.0,
                                 model_options={"audio_gate": True} if args.audio_gate and variant == "av"
                                 and fusion != "mfb" else {})
            start = time.perf_counter()
            run_dir = f"{out_root}/{name}-seed{seed}"
            metrics = train(config, run_dir, progress=False)
            seconds = time.perf_counter() - start
            test = evaluate_checkpoint(f"{run_dir}/checkpoints/last.pt", gallery=0)
            t = test["threshold"]
            rows.append({"model": name, "seed": seed, **{f"val_{k}": round(v, 4) for k, v in metrics.items()
                                                          if k.startswith("iou") or k == "material_accuracy"},
                         "threshold": t, "test_iou": round(test["results"]["all"][f"iou@{t:g}"], 4),
                         "test_material_accuracy": test["results"]["all"].get("material_accuracy"),
                         "seconds": round(seconds, 1)})
    summary = {}
    for name in dict.fromkeys(r["model"] for r in rows):
        mine = [r for r in rows if r["model"] == name]
        summary[name] = {k: round(float(np.mean([r[k] for r in mine])), 4) for k in mine[0]
                         if k not in ("model", "seed") and mine[0][k] is not None}
    return {"benchmark": "learning", "data": args.data, "epochs": list(args.epochs), "seeds": args.seeds,
            "unimodal_weight": args.unimodal_weight, "audio_gate": args.audio_gate, "runs_in": out_root,
            "mean_over_seeds": summary, "runs": rows}
