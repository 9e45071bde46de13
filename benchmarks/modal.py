"""Modal analysis at full size: mov3d's solver against a plain
``scipy.sparse.linalg.eigsh(K, k, M=M, sigma=σ, which="LM")`` on the same K and M, same run.

Objects (32³ grids): a 20³ solid block, a chair, a closed hollow box. For each: DOF, seconds and
peak resident memory of each solver (each run in a fresh process, so that the peaks are its own),
the time ratio, the largest relative difference of the 60 elastic frequencies, and the time of a
second, cached request. Figures are single runs; the machine is shared, so read the ratios.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import resource
import tempfile
import time

import numpy as np


def _objects() -> dict[str, np.ndarray]:
    from mov3d.shapes.categories import make_shape

    block = np.zeros((32, 32, 32), dtype=bool)
    block[6:26, 6:26, 6:26] = True
    return {
        "block_20": block,
        "chair": make_shape("chair", 0).voxelize(32).occupancy,
        "hollow_box": make_shape("hollow_box", 0).voxelize(32).occupancy,
    }


def _plain(occ: np.ndarray, nu: float, k: int, queue) -> None:
    from scipy.sparse.linalg import eigsh

    from mov3d.acoustics.fem import assemble, hex_mesh

    mesh = hex_mesh(occ, order="lexicographic")
    kk, mm = assemble(mesh, nu)
    sigma = -1e-6 * kk.diagonal().sum() / mm.diagonal().sum()
    start = time.perf_counter()
    vals = eigsh(kk, k=k + 6, M=mm, sigma=sigma, which="LM", return_eigenvectors=False)
    seconds = time.perf_counter() - start
    vals = np.sort(vals)[6:]
    queue.put((seconds, vals, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, mesh.n_dof))


def _ours(occ: np.ndarray, nu: float, k: int, cache: str, queue) -> None:
    from mov3d.acoustics.modal import shape_modes

    start = time.perf_counter()
    modes = shape_modes(occ, nu, max_modes=k, cache_dir=cache)
    seconds = time.perf_counter() - start
    queue.put((seconds, modes.eigenvalues, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, modes.stats))


def _idle(queue) -> None:
    import scipy.sparse.linalg  # noqa: F401

    import mov3d.acoustics.modal  # noqa: F401

    queue.put(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)


def _in_child(target, *args):
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=target, args=(*args, queue))
    proc.start()
    result = queue.get()
    proc.join()
    return result


def run(argv: list[str]) -> dict:
    from mov3d.acoustics.eigen import available_factorizations

    parser = argparse.ArgumentParser(prog="python -m benchmarks modal", description=__doc__)
    parser.add_argument("--modes", type=int, default=60)
    parser.add_argument("--nu", type=float, default=0.29)
    parser.add_argument("--skip-plain", action="store_true", help="only time mov3d's solver")
    parser.add_argument("--only", default=None, help="one object: block_20, chair or hollow_box")
    args = parser.parse_args(argv)

    idle_kb = _in_child(_idle)
    out = {"benchmark": "modal", "modes": args.modes, "factorization": available_factorizations()[0],
           "idle_process_rss_mb": round(idle_kb / 1024, 1), "results": []}
    for name, occ in _objects().items():
        if args.only and name != args.only:
            continue
        with tempfile.TemporaryDirectory() as cache:
            t_ours, v_ours, rss_ours, stats = _in_child(_ours, occ, args.nu, args.modes, cache)
            t_cached, _, _, _ = _in_child(_ours, occ, args.nu, args.modes, cache)
        row = {"object": name, "voxels": int(occ.sum()), "mov3d_s": round(t_ours, 2),
               "mov3d_peak_rss_mb": round(rss_ours / 1024, 1), "mov3d_cached_s": round(t_cached, 3),
               "solves": stats["solves"], "krylov_columns": stats["columns"]}
        if not args.skip_plain:
            t_plain, v_plain, rss_plain, dof = _in_child(_plain, occ, args.nu, args.modes)
            f_ours, f_plain = np.sqrt(v_ours), np.sqrt(v_plain)
            row.update({"dof": int(dof), "plain_eigsh_s": round(t_plain, 2),
                        "plain_peak_rss_mb": round(rss_plain / 1024, 1),
                        "speedup_plain_over_mov3d": round(t_plain / t_ours, 1),
                        "max_rel_freq_diff": float(f"{np.max(np.abs(f_ours / f_plain - 1)):.2e}")})
        out["results"].append(row)
    return out
