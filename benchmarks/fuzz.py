"""Fuzz every file reader (``mov3d.testing.fuzz``): ≥ 300 seeded mutations per reader in process, then
a sample of mutated files through the CLI, where every failure must be one line ``mov3d: error: ...``
with exit code 2 (never a traceback).

    python -m benchmarks fuzz [--n 300] [--cli 12] [--readers off,wav,...] [--seed 0]

Prints per reader the count of each outcome (``ok`` and ``error`` are the acceptable ones) and, for the
CLI, the runs that broke the one-line rule.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

# reader -> the CLI command that reads its file (FILE: the mutated file, OUT: a fresh folder)
CLI = {
    "off": ["voxelize", "FILE", "--res", "16", "--out", "OUT/v.npz"],
    "obj": ["voxelize", "FILE", "--res", "16", "--out", "OUT/v.npz"],
    "ply": ["voxelize", "FILE", "--res", "16", "--out", "OUT/v.npz"],
    "stl": ["voxelize", "FILE", "--res", "16", "--out", "OUT/v.npz"],
    "binvox": ["sound", "modes", "FILE", "--material", "steel", "--out", "OUT/m.npz"],
    "voxels-npz": ["sound", "modes", "FILE", "--material", "steel", "--out", "OUT/m.npz"],
    "modes-npz": ["sound", "hit", "FILE", "--point", "0,0,0", "--direction", "0,0,1", "--out", "OUT/h.wav"],
    "video": ["track", "FILE", "--tracker", "motion", "--quiet", "--out", "OUT/t"],
    "detector": ["track", "VIDEO", "--weights", "FILE", "--quiet", "--out", "OUT/t"],
}


def _cli_run(argv: list[str], env: dict) -> tuple[str, str]:
    """(outcome, detail): ``ok`` (exit 0), ``error`` (exit 2, one ``mov3d: error:`` line), else ``bad``."""
    try:
        p = subprocess.run([sys.executable, "-m", "mov3d", *argv], capture_output=True, text=True, timeout=120,
                           env=env)
    except subprocess.TimeoutExpired:
        return "bad", "hang (120 s)"
    err = [ln for ln in p.stderr.splitlines() if ln.strip()]
    if p.returncode == 0:
        return "ok", ""
    if p.returncode == 2 and len(err) == 1 and err[0].startswith("mov3d: error:"):
        return "error", err[0][:160]
    return "bad", f"exit {p.returncode}: {' | '.join(err[-3:])[:300]}"


def run(argv: list[str]) -> dict:
    from mov3d.testing.fuzz import MUTATORS, fuzz
    from mov3d.testing.readers import READERS, reader

    ap = argparse.ArgumentParser(prog="python -m benchmarks fuzz", description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=300, help="in-process mutations per reader")
    ap.add_argument("--cli", type=int, default=12, help="CLI runs per reader that has a CLI command (0: none)")
    ap.add_argument("--readers", default=",".join(READERS), help="comma-separated reader names")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    names = [n for n in args.readers.split(",") if n]
    figures: dict = {"mutations_per_reader": args.n, "readers": {}, "cli": {}}
    for name in names:
        start = time.perf_counter()
        report = fuzz(reader(name), args.n, seed=args.seed)
        bad = sorted({f"{c.outcome}: {c.mutation}: {c.detail[:120]}" for c in report.bad})
        figures["readers"][name] = {**report.counts, "seconds": round(time.perf_counter() - start, 2),
                                    "bad": bad[:10]}
        print(report.summary(), file=sys.stderr, flush=True)
    if args.cli:
        env = {**os.environ, "MOV3D_CACHE": tempfile.mkdtemp(prefix="mov3d-fuzz-cache-")}
        rng = np.random.default_rng(args.seed)
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            video = tmp / "video.mp4"
            reader("video").make(video)
            for name in [n for n in names if n in CLI]:
                r = reader(name)
                source = tmp / f"{name}-{r.filename}"
                r.make(source)
                original = source.read_bytes()
                counts = {"ok": 0, "error": 0, "bad": 0}
                bad = []
                for i in range(args.cli):
                    label, data = MUTATORS[r.kind](original, rng)
                    case = tmp / f"{name}-{i}"
                    case.mkdir()
                    path = case / r.filename
                    path.write_bytes(data)
                    cmd = [str(path) if a == "FILE" else str(video) if a == "VIDEO" else a.replace("OUT", str(case))
                           for a in CLI[name]]
                    outcome, detail = _cli_run(cmd, env)
                    counts[outcome] += 1
                    if outcome == "bad":
                        bad.append(f"{label}: {detail}")
                figures["cli"][name] = {**counts, "bad_runs": bad[:5]}
                print(f"cli {name}: {counts}", file=sys.stderr, flush=True)
    figures["total_bad_in_process"] = sum(sum(v[k] for k in ("escaped", "nonsense", "hang", "memory"))
                                          for v in figures["readers"].values())
    figures["total_bad_cli"] = sum(v["bad"] for v in figures["cli"].values())
    return figures
