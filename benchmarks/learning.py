"""Learning, not just running: train the mean-shape floor and the tiny 3D-MOV A, V and AV models on
one dataset (made by ``mov3d synth single``) and report validation IoU and wall time of each.

    python -m benchmarks learning --data DIR [--epochs 4 8 4] [--out RUNS]
"""

from __future__ import annotations

import argparse
import tempfile
import time


def run(argv: list[str]) -> dict:
    from mov3d.train.trainer import TrainConfig, train

    parser = argparse.ArgumentParser(prog="python -m benchmarks learning", description=__doc__)
    parser.add_argument("--data", required=True)
    parser.add_argument("--epochs", type=int, nargs=3, default=(4, 8, 4))
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--out", default=None)
    parser.add_argument("--fusions", default="add")
    parser.add_argument("--modality-dropout", type=float, default=0.0)
    parser.add_argument("--only", default=None, help="comma-separated model names to run")
    args = parser.parse_args(argv)
    out_root = args.out or tempfile.mkdtemp(prefix="mov3d-learning-")
    rows = []
    runs = [("mean", "mean", "av", "add"), ("3d-mov-a", "3d-mov", "a", "add"), ("3d-mov-v", "3d-mov", "v", "add")]
    runs += [(f"3d-mov-av-{f}", "3d-mov", "av", f) for f in args.fusions.split(",")]
    for name, model, variant, fusion in runs:
        if args.only and name not in args.only.split(","):
            continue
        config = TrainConfig(data=args.data, preset="tiny", model=model, variant=variant, fusion=fusion,
                             epochs=tuple(args.epochs), batch_size=args.batch_size,
                             modality_dropout=args.modality_dropout)
        start = time.perf_counter()
        metrics = train(config, f"{out_root}/{name}", progress=False)
        rows.append({"model": name, **{k: round(v, 4) for k, v in metrics.items() if k != "seconds"},
                     "seconds": round(time.perf_counter() - start, 1)})
    return {"benchmark": "learning", "data": args.data, "epochs": list(args.epochs), "runs_in": out_root,
            "results": rows}
