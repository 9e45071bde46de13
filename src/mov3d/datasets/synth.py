"""``mov3d synth``: generate, extend and resume scene and single-view datasets and shape banks
(:mod:`mov3d.datasets.bank`).

A dataset folder holds ``manifest.json`` (kind, generator version, config, base seed, and the split
of every sample) and one folder per sample, ``scene_000123`` or ``shape_000123``. Sample ``i`` is
drawn from ``sample_seed(seed, i)`` alone, so any worker count and any sharding (``--shard i/N``
takes the samples with ``index % N == i``) give the same bytes for ``audio.wav``, sources, voxels and
meta. Samples are written under a temporary name and renamed, so a killed run leaves no partial
sample, and running the same command again only makes what is missing.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from pathlib import Path

import numpy as np

from mov3d.datasets.parallel import run_parallel
from mov3d.errors import MovError, ParameterError
from mov3d.fileio import atomic_file
from mov3d.scenes.sample import GENERATOR_VERSION, SceneConfig, _scene_split, sample_seed

KINDS = ("scenes", "single", "bank")


def _config_class(kind: str):
    from mov3d.datasets.bank import BankConfig
    from mov3d.scenes.single import SingleConfig

    return {"scenes": SceneConfig, "single": SingleConfig, "bank": BankConfig}[kind]


def sample_name(kind: str, index: int, n: int = 0) -> str:
    """A sample's folder name (a bank's entries ``n`` and after are its mesh files)."""
    if kind == "bank":
        from mov3d.datasets.bank import entry_name

        return entry_name(index, n)
    return f"{'scene' if kind == 'scenes' else 'shape'}_{index:06d}"


def _count(kind: str, n: int, config) -> int:
    """How many samples a dataset of ``n`` lists (a bank: its ``n`` shapes and every mesh file)."""
    return n + len(config.meshes) if kind == "bank" else n


def _split(kind: str, config, seed: int, index: int, n: int) -> str:
    if kind == "bank":
        from mov3d.datasets.bank import draw_entry

        return draw_entry(config, seed, index, n)["split"]
    return _scene_split(np.random.default_rng(sample_seed(seed, index)), config.split_fractions)


def parse_shard(text: str) -> tuple[int, int]:
    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise ParameterError(f"--shard must look like i/N (e.g. 0/4), got {text!r}") from None
    if n < 1 or not 0 <= i < n:
        raise ParameterError(f"--shard i/N needs 0 <= i < N, got {text!r}")
    return i, n


def bank_identity(bank: str | Path) -> str:
    """A fingerprint of a shape bank's content (its manifest's kind, version, seed, size, config and
    splits), the same wherever the bank's folder lies."""
    import hashlib

    from mov3d.datasets.torch_data import read_manifest

    m = read_manifest(Path(bank))
    core = {k: m.get(k) for k in ("kind", "generator_version", "seed", "n", "splits")}
    core["config"] = {k: v for k, v in (m.get("config") or {}).items() if k != "meshes"}
    core["meshes"] = [Path(p).name for p in (m.get("config") or {}).get("meshes", [])]
    return hashlib.sha256(json.dumps(core, sort_keys=True).encode()).hexdigest()[:16]


def _moved_bank(old: dict, new: dict) -> bool:
    """Whether two manifests differ in their bank's path alone, the bank's content being the same (a
    dataset made before banks were fingerprinted: the old path's bank, where it still exists)."""
    a, b = dict(old.get("config") or {}), dict(new.get("config") or {})
    if not a.get("bank") or not b.get("bank") or a["bank"] == b["bank"]:
        return False
    if {k: v for k, v in a.items() if k != "bank"} != json.loads(json.dumps({k: v for k, v in b.items()
                                                                              if k != "bank"})):
        return False
    if old.get("bank_id"):
        return old["bank_id"] == new.get("bank_id")
    try:
        return bank_identity(a["bank"]) == new.get("bank_id")
    except MovError:  # the old path holds no bank any more: nothing to compare with
        return False


def prepare(out: Path, kind: str, n: int, seed: int, config) -> dict:
    """Create or check the dataset folder and its manifest; returns the manifest."""
    if kind not in KINDS:
        raise ParameterError(f"kind must be one of {KINDS}, got {kind!r}")
    if kind == "bank" and getattr(config, "meshes", None):
        if n < 0:  # a bank of mesh files alone: --n 0
            raise ParameterError(f"--n must be at least 0, got {n}")
    elif n < 1:
        raise ParameterError(f"--n must be at least 1, got {n}")
    splits = {sample_name(kind, i, n): _split(kind, config, seed, i, n) for i in range(_count(kind, n, config))}
    from mov3d.datasets.bank import BANK_VERSION

    version = BANK_VERSION if kind == "bank" else GENERATOR_VERSION
    manifest = {"kind": kind, "generator_version": version, "seed": int(seed), "n": int(n),
                "config": config.to_dict(), "splits": splits}
    if getattr(config, "bank", ""):
        manifest["bank_id"] = bank_identity(config.bank)
    path = out / "manifest.json"
    if out.exists() and not out.is_dir():
        raise MovError(f"{out} is a file, not a dataset folder")
    if path.is_file():
        from mov3d.datasets.torch_data import read_manifest

        try:
            old = read_manifest(out)
        except MovError as exc:
            raise MovError(f"{exc}; move the folder away or repair the manifest") from None
        same = {k: old.get(k) for k in ("kind", "generator_version", "seed", "config")}
        want = json.loads(json.dumps({k: manifest[k] for k in same}))
        if _moved_bank(old, manifest):  # the same bank at another path: the dataset follows it
            same["config"] = {**same["config"], "bank": want["config"]["bank"]}
        if same != want:
            diff = [k for k in same if same[k] != want[k]]
            raise MovError(f"{out} holds another dataset (its {', '.join(diff)} differ); choose another --out, "
                           "or repeat that dataset's own command to extend or resume it")
        if old.get("n", 0) > n:  # never shrink: keep the larger listing
            manifest["n"] = old["n"]
            manifest["splits"] = {**splits, **old.get("splits", {})}
    elif out.is_dir() and any(out.iterdir()):
        raise MovError(f"{out} is not empty and has no manifest.json: not a mov3d dataset; choose an empty "
                       "or new folder")
    out.mkdir(parents=True, exist_ok=True)
    import shutil

    for stale in out.glob(".*.tmp-*"):  # what a killed run was writing: never a finished sample
        shutil.rmtree(stale, ignore_errors=True) if stale.is_dir() else stale.unlink(missing_ok=True)
    with atomic_file(path) as tmp:
        tmp.write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    return manifest


def _make_one(job: tuple[str, str, dict, int, int, int]) -> dict:
    kind, out, config_dict, seed, index, n = job
    config = _config_class(kind).from_dict(config_dict)
    target = Path(out) / sample_name(kind, index, n)
    clock = time.perf_counter()
    s = sample_seed(seed, index)
    if kind == "bank":
        from mov3d.datasets.bank import make_entry

        try:
            timings = make_entry(Path(out), config, seed, index, n)
        except MovError as exc:  # a mesh file that cannot be used is skipped, with the reason
            if index < n:
                raise
            return {"skipped": (config.meshes[index - n], str(exc))}
    elif kind == "scenes":
        from mov3d.scenes.sample import generate_scene, write_scene

        result = generate_scene(config, s)
        timings = dict(result.timings)
        timings.update(write_scene(target, result))
    else:
        from mov3d.scenes.single import generate_single, write_single

        write_single(target, generate_single(config, s))
        timings = {}
    timings["total_s"] = time.perf_counter() - clock
    return timings


def synth(kind: str, out: str | Path, *, n: int, seed: int = 0, config=None, workers: int = 1,
          shard: tuple[int, int] = (0, 1), progress: bool = True) -> dict:
    """Generate the missing samples of a dataset; returns counts and per-stage timings."""
    from tqdm import tqdm

    out = Path(out)
    config = (config or _config_class(kind)()).validate()
    prepare(out, kind, n, seed, config)
    i, count = shard
    listed = range(_count(kind, n, config))
    todo = [j for j in listed if j % count == i and not (out / sample_name(kind, j, n)).is_dir()]
    done_before = len([j for j in listed if j % count == i]) - len(todo)
    jobs = [(kind, str(out), config.to_dict(), seed, j, n) for j in todo]
    totals: dict[str, float] = {}
    skipped: dict[str, str] = {}
    if kind == "bank" and i == 0:
        from mov3d.datasets.bank import solve_floor

        totals["modal_solves"] = float(solve_floor(out, config))
    start = time.perf_counter()
    bar = tqdm(total=len(jobs), desc=f"synth {kind}", unit="sample", disable=not progress)
    try:
        if workers > 1 and len(jobs) > 1:
            def finished(timings: dict) -> None:
                _add(totals, timings, skipped)
                bar.update()

            with _one_thread_each():
                deaths = run_parallel(_make_one, jobs, workers, finished, made=_job_made)
            if deaths:
                totals["worker_deaths"] = deaths
        else:
            for job in jobs:
                _add(totals, _make_one(job), skipped)
                bar.update()
    finally:
        bar.close()
        if skipped:
            _record_skipped(out, skipped)
    solves = int(totals.pop("modal_solves", 0))
    deaths = int(totals.pop("worker_deaths", 0))
    return {"made": len(jobs) - len(skipped), "already_there": done_before, "skipped": skipped,
            "modal_solves": solves, "worker_deaths": deaths, "seconds": time.perf_counter() - start,
            "stage_seconds": {k: round(v, 3) for k, v in sorted(totals.items()) if k.endswith("_s")},
            "counts": {k: int(v) for k, v in sorted(totals.items()) if not k.endswith("_s")}}


def _job_made(job: tuple) -> bool:
    """Whether a job's sample is on disk (written whole: a sample folder appears by one rename)."""
    kind, out, _, _, index, n = job
    return (Path(out) / sample_name(kind, index, n)).is_dir()


@contextlib.contextmanager
def _one_thread_each():
    """Workers started inside get one BLAS/OpenMP thread and one llvmpipe (CPU OpenGL) thread each
    unless the user's environment says otherwise: with a thread per core each already, more only
    oversubscribe the cores (the environment is what a spawned process starts with)."""
    names = ("OMP_NUM_THREADS", "LP_NUM_THREADS")
    before = {name: os.environ.get(name) for name in names}
    for name in names:
        os.environ.setdefault(name, "1")
    try:
        yield
    finally:
        for name, value in before.items():
            if value is None:
                os.environ.pop(name, None)


def _add(totals: dict, timings: dict, skipped: dict) -> None:
    if "skipped" in timings:
        path, reason = timings["skipped"]
        skipped[path] = reason
        return
    for k, v in timings.items():
        totals[k] = totals.get(k, 0.0) + v


def _record_skipped(out: Path, skipped: dict[str, str]) -> None:
    """List the mesh files a bank could not use (with the reason) in its manifest."""
    from mov3d.datasets.torch_data import read_manifest

    path = out / "manifest.json"
    manifest = read_manifest(out)
    manifest["skipped"] = {**manifest.get("skipped", {}), **skipped}
    with atomic_file(path) as tmp:
        tmp.write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
