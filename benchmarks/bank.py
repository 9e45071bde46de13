"""What a shape bank may simplify, measured, and what it costs.

1. **One Poisson ratio for all materials?** Each object material has its own ν (0.19-0.37). For a few
   shapes at 32³, the modes are solved at every material's ν and at one reference ν; reported: how far
   the audible frequencies of a material move if its solve is replaced by the reference one scaled by
   sqrt(E/ρ) — the relative error of the k-th lowest frequency, median and worst over the 60 modes.
2. **A coarser modal grid?** The same shapes voxelized at 20³ and 24³ (voxels stay 32³ for the ground
   truth): the relative error of the first 20 frequencies (at the same physical size) against 32³.
3. **Cost**: seconds per bank shape (make + voxelize + solve at every ratio), and seconds per scene
   drawn from the warm bank against the same scenes with new shapes (no bank, cold cache), same run.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

SHAPES = (("chair", 0), ("mug", 1), ("bowl", 2), ("hollow_box", 3), ("table", 4))


def _frequencies(occ: np.ndarray, nu: float, res: int, n: int = 60) -> np.ndarray:
    """sqrt(λ̂)·N: proportional to the physical frequencies of a shape of fixed size (h = size / N)."""
    from mov3d.acoustics.modal import shape_modes

    modes = shape_modes(occ, nu, max_modes=n, use_cache=False)
    return np.sqrt(modes.eigenvalues) * res


def poisson_ratio_error(shapes=SHAPES, reference: float | None = None) -> dict:
    from mov3d.acoustics.materials import get_material
    from mov3d.scenes.sample import OBJECT_MATERIALS
    from mov3d.shapes.categories import make_shape

    ratios = sorted({get_material(m).poisson_ratio for m in OBJECT_MATERIALS})
    reference = reference if reference is not None else float(np.median(ratios))
    rows = []
    for category, seed in shapes:
        occ = make_shape(category, seed).voxelize(32).occupancy
        ref = _frequencies(occ, reference, 32)
        for nu in ratios:
            f = _frequencies(occ, nu, 32)
            k = min(len(f), len(ref))
            err = np.abs(ref[:k] / f[:k] - 1)  # the reference solve's k-th frequency vs the true one
            rows.append({"shape": category, "nu": nu, "median_rel_error": float(np.median(err)),
                         "max_rel_error": float(err.max()), "first_mode_rel_error": float(err[0])})
    worst = max(r["max_rel_error"] for r in rows)
    return {"reference_nu": reference, "ratios": ratios, "rows": rows, "worst_rel_error": worst,
            "median_of_medians": float(np.median([r["median_rel_error"] for r in rows]))}


def modal_grid_error(shapes=SHAPES, grids=(20, 24), n: int = 20, nu: float = 0.3) -> dict:
    from mov3d.shapes.categories import make_shape

    rows = []
    for category, seed in shapes:
        shape = make_shape(category, seed)
        start = time.perf_counter()
        fine = _frequencies(shape.voxelize(32).occupancy, nu, 32, n)
        fine_s = time.perf_counter() - start
        for res in grids:
            start = time.perf_counter()
            coarse = _frequencies(shape.voxelize(res).occupancy, nu, res, n)
            seconds = time.perf_counter() - start
            k = min(len(fine), len(coarse))
            err = np.abs(coarse[:k] / fine[:k] - 1)
            rows.append({"shape": category, "res": res, "median_rel_error": float(np.median(err)),
                         "max_rel_error": float(err.max()), "seconds": round(seconds, 2),
                         "seconds_32": round(fine_s, 2)})
    return {"rows": rows}


def costs(n_shapes: int = 6, n_scenes: int = 3) -> dict:
    from mov3d.datasets.bank import BankConfig
    from mov3d.datasets.synth import synth
    from mov3d.scenes.sample import SceneConfig

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cats = ["chair", "mug", "bowl", "table", "hollow_box", "bottle"]
        start = time.perf_counter()
        bank = synth("bank", tmp / "bank", n=n_shapes, seed=0, config=BankConfig(categories=cats),
                     progress=False)
        per_shape = (time.perf_counter() - start) / n_shapes
        scene = dict(objects=(3, 3), duration_s=3.0, categories=cats, split_fractions=(1.0, 0.0, 0.0))
        warm = synth("scenes", tmp / "warm", n=n_scenes, seed=1, config=SceneConfig(**scene, bank=str(tmp / "bank")),
                     progress=False)
        import os

        os.environ["MOV3D_CACHE"] = str(tmp / "empty-cache")  # new shapes, nothing cached
        cold = synth("scenes", tmp / "cold", n=n_scenes, seed=1, config=SceneConfig(**scene), progress=False)
    return {"bank_seconds_per_shape": round(per_shape, 2), "bank_solves": bank["modal_solves"],
            "warm_bank_seconds_per_scene": round(warm["seconds"] / n_scenes, 2),
            "warm_bank_modal_solves": warm["modal_solves"], "warm_stages_s": warm["stage_seconds"],
            "no_bank_seconds_per_scene": round(cold["seconds"] / n_scenes, 2),
            "no_bank_modal_solves": cold["modal_solves"], "no_bank_stages_s": cold["stage_seconds"],
            "speedup": round(cold["seconds"] / max(warm["seconds"], 1e-9), 2)}


def run(argv: list[str]) -> dict:
    parser = argparse.ArgumentParser(prog="python -m benchmarks bank", description=__doc__)
    parser.add_argument("--part", choices=["all", "poisson", "grid", "cost"], default="all")
    args = parser.parse_args(argv)
    out = {}
    if args.part in ("all", "poisson"):
        out["poisson_ratio"] = poisson_ratio_error()
    if args.part in ("all", "grid"):
        out["modal_grid"] = modal_grid_error()
    if args.part in ("all", "cost"):
        out["cost"] = costs()
    return out
