"""Peak memory (resident set size) of the long jobs, each in a fresh process: one training epoch at
batch 32 over a scene dataset (preprocessed inputs read through the in-memory cache of
``SceneDataset.cache_bytes``, 3 GiB by default), a full pass of the dataset's preprocessing, and one
generation worker making scenes from a bank. Baseline: the same interpreter after importing mov3d,
torch and numpy and doing nothing (``idle``), so the ratios say what each job adds.

    python -m benchmarks memory --data SCENES [--bank BANK] [--steps 60] [--scenes 200] [--preset tiny]

Targets (issue #16): training ≤ 4 GB at batch 32, ≤ 2 GB per generation worker.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time

_RUNNER = r"""
import json, resource, sys, time
args = json.loads(sys.argv[1])
start = time.perf_counter()
import numpy, torch  # noqa: F401
import mov3d.cli
if args["job"] == "idle":
    pass
elif args["job"] == "cli":
    code = mov3d.cli.main(args["argv"])
    assert code == 0, code
elif args["job"] == "preprocess":
    from mov3d.datasets.build import build_dataset
    data = build_dataset(args["data"], "train", window=10, augment=False)
    names = sorted({item[0] for item in data.items})[: args["scenes"]]
    for name in names:
        data._arrays(name)
print(json.dumps({"peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
                  "seconds": time.perf_counter() - start}))
"""


def _measure(job: dict) -> dict:
    p = subprocess.run([sys.executable, "-c", _RUNNER, json.dumps(job)], capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"{job['job']} failed: {p.stderr[-1500:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def run(argv: list[str]) -> dict:
    ap = argparse.ArgumentParser(prog="python -m benchmarks memory", description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", required=True, help="a scene dataset (e.g. the data engine's seen set)")
    ap.add_argument("--bank", default=None, help="a shape bank for the generation worker (default: none)")
    ap.add_argument("--steps", type=int, default=60, help="training steps of batch 32 (default 60)")
    ap.add_argument("--scenes", type=int, default=200, help="scenes read by the preprocessing pass")
    ap.add_argument("--preset", default="tiny", help="model preset for the training job (tiny or 3d-mov)")
    args = ap.parse_args(argv)
    figures = {"idle": _measure({"job": "idle"})}
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        figures["training"] = _measure({"job": "cli", "argv": [
            "train", "--data", args.data, "--out", f"{tmp}/run", "--preset", args.preset, "--window", "10",
            "--epochs", "0", "1", "0", "--batch-size", "32", "--max-items", str(32 * args.steps), "--quiet"]})
        figures["training"]["steps"] = args.steps
        figures["training"]["wall_s"] = round(time.perf_counter() - t0, 1)
        figures["preprocess_pass"] = _measure({"job": "preprocess", "data": args.data, "scenes": args.scenes})
        figures["preprocess_pass"]["scenes"] = args.scenes
        gen = ["synth", "scenes", "--n", "2", "--seed", "5", "--out", f"{tmp}/gen", "--quiet"]
        if args.bank:
            gen += ["--bank", args.bank]
        figures["generation_worker"] = _measure({"job": "cli", "argv": gen})
    base = figures["idle"]["peak_rss_gb"]
    for key in ("training", "preprocess_pass", "generation_worker"):
        figures[key]["over_idle"] = round(figures[key]["peak_rss_gb"] / base, 2)
    figures["targets_gb"] = {"training": 4.0, "generation_worker": 2.0}
    for v in figures.values():
        for k in ("peak_rss_gb", "seconds"):
            if isinstance(v, dict) and k in v:
                v[k] = round(v[k], 3)
    return figures
