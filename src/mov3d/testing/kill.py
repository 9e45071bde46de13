"""Kill trials: run a resumable mov3d command, ``kill -9`` it at a random moment, check that nothing it
left is half-written, rerun it to the end, and compare what it made with an uninterrupted run.

Used by ``tests/test_kill.py`` (a few trials) and ``scripts/kill_trials.sh`` (ten per command).
The commands: ``mov3d train`` (digest: the final weights), ``mov3d synth bank`` (every entry's files,
the modal cache entries and the manifest's splits) and ``mov3d train-tracker`` (the detector's weights).
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np


def _state_digest(path: Path, key: str = "state_dict") -> str:
    import torch

    ck = torch.load(path, map_location="cpu", weights_only=True)
    h = hashlib.sha256()
    for name, tensor in sorted(ck[key].items()):
        h.update(name.encode())
        h.update(tensor.detach().contiguous().numpy().tobytes())
    return h.hexdigest()


def digest(kind: str, out: Path) -> str:
    """A hash of everything the finished run ``out`` made that must not depend on interruptions."""
    if kind == "train":
        return _state_digest(out / "checkpoints" / "last.pt")
    if kind == "train-tracker":
        return _state_digest(out / "detector.pt")
    if kind == "bank":
        h = hashlib.sha256()
        h.update(json.dumps(json.loads((out / "manifest.json").read_text())["splits"], sort_keys=True).encode())
        for f in sorted(p for p in out.rglob("*") if p.is_file() and not p.name.startswith(".")
                        and p.name != "manifest.json"):
            h.update(str(f.relative_to(out)).encode())
            h.update(f.read_bytes())
        return h.hexdigest()
    raise ValueError(kind)


def check_intact(kind: str, out: Path) -> list[str]:
    """What a kill left that is not whole: files that do not read (temporary ``.NAME.tmp-*`` files
    are not targets and are only counted)."""
    problems = []
    if kind == "train":
        ckpt = out / "checkpoints" / "last.pt"
        if ckpt.exists():
            from mov3d.models.checkpoint import load_checkpoint

            try:
                load_checkpoint(ckpt)
            except Exception as exc:  # noqa: BLE001 - any failure is a half-written checkpoint
                problems.append(f"{ckpt}: {exc}")
    elif kind == "train-tracker":
        for ckpt in (out / "checkpoints" / "last.pt", out / "detector.pt"):
            if ckpt.exists():
                import torch

                try:
                    torch.load(ckpt, map_location="cpu", weights_only=True)
                except Exception as exc:  # noqa: BLE001
                    problems.append(f"{ckpt}: {exc}")
    elif kind == "bank":
        from mov3d.acoustics.modal import ShapeModes
        from mov3d.shapes.grid import VoxelGrid

        for entry in out.glob("shape_*"):
            if not (entry / "shape.json").is_file() or not (entry / "voxels.npz").is_file():
                problems.append(f"{entry}: an entry folder without its files")
                continue
            try:
                json.loads((entry / "shape.json").read_text())
                VoxelGrid.load(entry / "voxels.npz")
            except Exception as exc:  # noqa: BLE001
                problems.append(f"{entry}: {exc}")
        for f in (out / "modes").glob("*.npz") if (out / "modes").is_dir() else []:
            try:
                ShapeModes.load(f)
            except Exception as exc:  # noqa: BLE001
                problems.append(f"{f}: {exc}")
    return problems


def _run(argv: list[str], env: dict, kill_after: float | None) -> tuple[int, bool, float]:
    """(exit code, killed, seconds) of ``python -m mov3d ARGV``, SIGKILLed after ``kill_after`` s."""
    start = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "mov3d", *argv], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, start_new_session=True)
    try:
        proc.wait(timeout=kill_after)
        killed = False
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        killed = True
    if proc.returncode not in (0, -signal.SIGKILL) and not killed:
        raise RuntimeError(f"mov3d {' '.join(argv)} failed ({proc.returncode}): {proc.stderr.read().decode()[-800:]}")
    proc.stderr.close()
    return proc.returncode, killed, time.perf_counter() - start


def kill_trials(kind: str, argv_for, workdir: Path, n: int, *, seed: int = 0, env: dict | None = None) -> dict:
    """``n`` trials of ``mov3d`` command ``argv_for(out)`` (an ``out`` folder per trial): each is killed
    after a delay drawn uniformly between the CLI's start-up time (``mov3d --version``) and the
    uninterrupted run's duration, checked, rerun to the end, and its :func:`digest` compared with the
    uninterrupted run's. Returns the figures."""
    env = {**os.environ, **(env or {})}
    rng = np.random.default_rng(seed)
    ref = workdir / "uninterrupted"
    _, _, startup = _run(["--version"], env, None)  # interpreter and import time: nothing is written yet
    _, _, seconds = _run(argv_for(ref), env, None)
    expected = digest(kind, ref)
    trials = []
    for i in range(n):
        out = workdir / f"trial{i}"
        delay = float(rng.uniform(min(startup, 0.8 * seconds), seconds))
        _, killed, _ = _run(argv_for(out), env, delay)
        problems = check_intact(kind, out)
        leftovers = sum(1 for p in out.rglob(".*.tmp-*")) if out.exists() else 0
        code, _, _ = _run(argv_for(out), env, None)
        same = digest(kind, out) == expected
        trials.append({"kill_after_s": round(delay, 2), "killed": killed, "half_written": problems,
                       "temporary_leftovers": leftovers, "rerun_exit": code, "identical": same})
    return {"kind": kind, "uninterrupted_s": round(seconds, 1), "startup_s": round(startup, 1), "trials": trials,
            "all_identical": all(t["identical"] for t in trials),
            "none_half_written": not any(t["half_written"] for t in trials),
            "killed": sum(t["killed"] for t in trials)}


__all__ = ["kill_trials", "digest", "check_intact"]


def main(argv: list[str] | None = None) -> int:
    """``python -m mov3d.testing.kill [--trials 10] [--kinds train,bank,train-tracker] [--work DIR]``:
    make small datasets, run the trials, print the figures as JSON."""
    import argparse
    import tempfile

    from mov3d.datasets.synth import synth
    from mov3d.scenes.sample import SceneConfig
    from mov3d.scenes.single import SingleConfig

    ap = argparse.ArgumentParser(prog="python -m mov3d.testing.kill", description=main.__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--kinds", default="train,bank,train-tracker")
    ap.add_argument("--work", default=None, help="folder for the runs (default: a temporary one)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    work = Path(args.work or tempfile.mkdtemp(prefix="mov3d-kill-"))
    env = {"MOV3D_CACHE": str(work / "cache"), "OMP_NUM_THREADS": "1"}
    os.environ.update(env)
    results = []
    kinds = args.kinds.split(",")
    if "train" in kinds:
        data = work / "single"
        synth("single", data, n=8, seed=4, progress=False, config=SingleConfig(
            views=2, hits=2, image_size=48, res=16, mesh_res=24, categories=["mug", "table"],
            materials=["wood", "steel"], hit_duration_s=1.0, split_fractions=(0.75, 0.25, 0.0)))
        results.append(kill_trials("train", lambda out: ["train", "--data", str(data), "--out", str(out),
                                                         "--epochs", "2", "3", "2", "--batch-size", "4",
                                                         "--seed", "3", "--quiet"],
                                   work / "train", args.trials, seed=args.seed, env=env))
    if "bank" in kinds:
        results.append(kill_trials("bank", lambda out: ["synth", "bank", "--n", "6", "--seed", "0", "--res", "16",
                                                        "--categories", "mug,table,bowl", "--out", str(out),
                                                        "--quiet"],
                                   work / "bank", args.trials, seed=args.seed, env=env))
    if "train-tracker" in kinds:
        scenes = work / "scenes"
        synth("scenes", scenes, n=4, seed=1, progress=False, config=SceneConfig(
            objects=(1, 2), width=64, height=64, duration_s=0.6, fps=15, res=16, materials=["wood", "steel"],
            split_fractions=(0.5, 0.25, 0.25)))
        results.append(kill_trials("train-tracker", lambda out: ["train-tracker", "--data", str(scenes), "--out",
                                                                 str(out), "--epochs", "4", "--width", "4",
                                                                 "--quiet"],
                                   work / "tracker", args.trials, seed=args.seed, env=env))
    print(json.dumps(results, indent=1))
    return 0 if all(r["all_identical"] and r["none_half_written"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
