"""Which shape is it, from its sound alone, by physics: a seen-shape scene set's objects named among the
shapes of its bank by their modal frequency ratios (:mod:`mov3d.acoustics.signature`), no training.

For each object of the chosen splits, its sound in two conditions: ``source`` (its own clean source, the
upper bound, what ``mov3d eval`` gives the network) and ``mix`` (the scene's mix, heard only after each of
the object's audible impacts until the next audible impact of any object, at most ``--segment`` s: the
times are the truth's, so this is the mix with perfect onsets). The bank's shapes are ranked by
:class:`~mov3d.acoustics.signature.ShapeMatcher`; reported: top-1 and top-3 accuracy (ties split evenly),
per material, against chance (1 / shapes); the IoU of the top shape's voxels against the object's (both
in the ``extents`` frame, as the shipped model is scored) beside the best constant shape fitted on the
same objects; and, per margin (the best score less the second best), the share of objects whose margin
reaches it and their accuracy, and the accuracy of the rest (a gate: where to trust the match).

python -m benchmarks modal_retrieval --data SEEN --splits val,test [--max-scenes N]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

AUDIBLE = 0.02  # an impact of at least 2% of the scene's strongest is heard (benchmarks/material_audio.py)
MARGINS = (0.5, 1.0, 2.0, 3.0)  # the best score less the second best


def bank_eigenvalues(bank_root: str | Path) -> tuple[list[str], list[np.ndarray], list[np.ndarray]]:
    """(entry names, eigenvalues at the bank's solve ratio, voxels) of every finished shape of a bank."""
    from mov3d.acoustics.modal import shape_modes
    from mov3d.datasets.bank import open_bank
    from mov3d.errors import MovError

    bank = open_bank(bank_root)
    ratio = bank.config.solve_ratio()
    if ratio is None:
        raise MovError(f"{bank_root} solves each material at its own Poisson ratio: its shapes have no one comb")
    names, lams, grids = [], [], []
    for entry in bank.entries:
        occupancy, _ = bank.shape(entry["name"])
        names.append(entry["name"])
        lams.append(shape_modes(occupancy, ratio, cache_dir=bank.root).eigenvalues)  # the bank's own solves
        grids.append(occupancy)
    return names, lams, grids


def _rank(scores: np.ndarray, truth: int) -> float:
    """The truth's rank (0 = best), ties split evenly."""
    return float(np.sum(scores > scores[truth]) + 0.5 * (np.sum(scores == scores[truth]) - 1))


def run(argv: list[str]) -> dict:
    from tqdm import tqdm

    from mov3d.acoustics.signature import ShapeMatcher, spectral_peaks
    from mov3d.acoustics.wav import read_wav, source_file
    from mov3d.datasets.torch_data import _manifest, _samples, read_meta
    from mov3d.errors import MovError
    from mov3d.evaluate.baselines import best_constant
    from mov3d.metrics.voxel import voxel_iou
    from mov3d.shapes.grid import to_frame

    parser = argparse.ArgumentParser(prog="python -m benchmarks modal_retrieval", description=__doc__)
    parser.add_argument("--data", required=True, help="a seen-shape scene set made from a shape bank")
    parser.add_argument("--bank", default=None, help="its bank (default: the one its manifest names)")
    parser.add_argument("--splits", default="val,test")
    parser.add_argument("--max-scenes", type=int, default=0, help="at most this many scenes (0: all)")
    parser.add_argument("--segment", type=float, default=0.5, help="seconds of mix heard after an impact at most")
    args = parser.parse_args(argv)
    root = Path(args.data)
    manifest = _manifest(root, "scenes")
    bank_root = args.bank or manifest.get("config", {}).get("bank")
    if not bank_root:
        raise MovError(f"{root} was not drawn from a shape bank: give --bank")
    names, lams, grids = bank_eigenvalues(bank_root)
    matcher = ShapeMatcher(lams, names)
    index = {n: i for i, n in enumerate(names)}
    splits = set(args.splits.split(","))
    scenes = [s for s in _samples(root, manifest, None) if manifest["splits"][s] in splits][: args.max_scenes or None]
    rows = {"source": [], "mix": []}
    truths, materials = [], []
    for name in tqdm(scenes, desc="modal retrieval", leave=False):
        meta = read_meta(root / name, kind="scenes")
        mix, sr = read_wav(root / name / "audio.wav")
        impacts = [i for o in meta["objects"] for i in o.get("impacts", [])]
        loud = AUDIBLE * max((i["impulse_ns"] for i in impacts), default=0.0)
        every = sorted(i["time_s"] for i in impacts if i["impulse_ns"] >= loud)
        for k, obj in enumerate(meta["objects"]):
            entry = obj.get("shape_params", {}).get("bank_entry")
            if entry not in index:
                raise MovError(f"{name} object {k} is not a shape of {bank_root} (a seen-shape set of this bank?)")
            own = sorted(i["time_s"] for i in obj.get("impacts", []) if i["impulse_ns"] >= loud)
            if not own:
                continue  # never heard
            segments = []
            for t in own:
                later = [u for u in every if u > t + 1e-6]
                segments.append((t, min(t + args.segment, later[0] if later else t + args.segment)))
            source, _ = read_wav(source_file(root / name, f"obj{k}"))
            for key, peaks in (("source", spectral_peaks(source, sr)),
                               ("mix", spectral_peaks(mix, sr, segments=segments))):
                scores = matcher.scores(peaks)
                rows[key].append((scores, _rank(scores, index[entry])))
            truths.append(index[entry])
            materials.append(obj["material"])
    if not truths:
        raise MovError(f"no heard object in the {args.splits} scenes of {root}")
    truth = np.array(truths)
    extents = np.array([to_frame(g, "extents") for g in grids])
    target = extents[truth]
    constant = best_constant(target)
    out = {"benchmark": "modal_retrieval", "data": str(root), "bank": str(bank_root), "splits": args.splits,
           "scenes": len(scenes), "objects": len(truth), "shapes": len(names), "chance": round(1 / len(names), 4),
           "best_constant_iou": round(constant["iou"], 4)}
    material = np.array(materials)
    for key, got in rows.items():
        ranks = np.array([r for _, r in got])
        best = np.array([int(np.argmax(s)) for s, _ in got])
        margin = np.array([float(np.diff(np.sort(s)[-2:])[0]) if len(s) > 1 else np.inf for s, _ in got])
        iou = voxel_iou(extents[best].astype(np.float32), target, [0.5])[:, 0]
        top1 = (ranks == 0) + 0.5 * (ranks == 0.5)
        out[key] = {
            "top1": round(float(top1.mean()), 4), "top3": round(float(np.mean(ranks < 3)), 4),
            "median_rank": float(np.median(ranks)), "retrieved_iou": round(float(iou.mean()), 4),
            "per_material_top1": {m: [int((material == m).sum()), round(float(top1[material == m].mean()), 3)]
                                  for m in sorted(set(materials))},
            "margins": {str(g): {"share": round(float(np.mean(margin >= g)), 3),
                                 "top1": round(float(top1[margin >= g].mean()), 3) if np.any(margin >= g) else None,
                                 "top1_below": round(float(top1[margin < g].mean()), 3) if np.any(margin < g) else None}
                        for g in MARGINS}}
    return out
