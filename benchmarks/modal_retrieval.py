"""Which shape is it, from its sound alone, by physics: a seen-shape scene set's objects named among the
shapes of its bank by their modal frequency ratios (:mod:`mov3d.acoustics.signature`), no training.

For each object of the chosen splits, its sound in two conditions: ``source`` (its own clean source, the
upper bound, what ``mov3d eval`` gives the network) and ``mix`` (the scene's mix, heard only after each of
the object's audible impacts until the next audible impact of any object, at most ``--segment`` s: the
times are the truth's, so this is the mix with perfect onsets), and ``mix_new`` (the same, each part's bins
heard only where they are ``NEW_DB`` louder than just before the impact); ``source_vote`` and ``mix_vote``:
each impact's part heard alone (the mix's with ``NEW_DB``) and the shapes' scores summed over the impacts,
as ``mov3d reconstruct --known-shapes`` hears a track (:meth:`KnownShapes.match`). The bank's shapes are ranked by
:class:`~mov3d.acoustics.signature.ShapeMatcher`; reported: top-1 and top-3 accuracy (ties split evenly),
per material, against chance (1 / shapes); the IoU of the top shape's voxels against the object's (both
in the ``extents`` frame, as the shipped model is scored) beside the best constant shape fitted on the
same objects; and, per margin (the best score less the second best), the share of objects whose margin
reaches it and their accuracy, and the accuracy of the rest (a gate: where to trust the match).

``--model CKPT`` (a 3D-MOV checkpoint): the network beside it on the same splits' windows (``mov3d eval``'s
windows, every one: ground-truth crops, the object's own sound), IoU at the checkpoint's threshold (or
``--threshold``), and two hybrids that take the matched shape where the match's margin reaches ``--margin``
and the network's voxels elsewhere: the match voted over the object's impacts in its whole sound (what
``mov3d reconstruct --known-shapes`` hears of a whole track) and from the window's own span of it (what the
network hears).

python -m benchmarks modal_retrieval --data SEEN --splits val,test [--max-scenes N] [--model CKPT]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

AUDIBLE = 0.02  # an impact of at least 2% of the scene's strongest is heard (benchmarks/material_audio.py)
MARGINS = (0.5, 1.0, 2.0, 3.0)  # the best score less the second best


def _rank(scores: np.ndarray, truth: int) -> float:
    """The truth's rank (0 = best), ties split evenly."""
    return float(np.sum(scores > scores[truth]) + 0.5 * (np.sum(scores == scores[truth]) - 1))


def run(argv: list[str]) -> dict:
    from tqdm import tqdm

    from mov3d.acoustics.signature import NEW_DB, KnownShapes, impact_peaks, onset_segments, spectral_peaks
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
    parser.add_argument("--model", default=None, help="a 3D-MOV checkpoint to score beside the match, per window")
    parser.add_argument("--threshold", type=float, default=None, help="with --model: its level (default: its own)")
    parser.add_argument("--margin", type=float, default=1.0, help="with --model: the margin the hybrids trust")
    args = parser.parse_args(argv)
    root = Path(args.data)
    manifest = _manifest(root, "scenes")
    bank_root = args.bank or manifest.get("config", {}).get("bank")
    if not bank_root:
        raise MovError(f"{root} was not drawn from a shape bank: give --bank")
    known = KnownShapes.from_bank(bank_root)
    names, grids, matcher = known.names, known.grids, known.matcher
    index = {n: i for i, n in enumerate(names)}
    splits = set(args.splits.split(","))
    scenes = [s for s in _samples(root, manifest, None) if manifest["splits"][s] in splits][: args.max_scenes or None]
    rows = {"source": [], "mix": [], "mix_new": [], "source_vote": [], "mix_vote": []}
    truths, materials, keys = [], [], []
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
            segments = onset_segments(own, every, segment_s=args.segment)
            source, _ = read_wav(source_file(root / name, f"obj{k}"))
            for key, peaks in (("source", spectral_peaks(source, sr)),
                               ("mix", spectral_peaks(mix, sr, segments=segments)),
                               ("mix_new", spectral_peaks(mix, sr, segments=segments, new_db=NEW_DB))):
                scores = matcher.scores(peaks)
                rows[key].append((scores, _rank(scores, index[entry])))
            for key, y, new_db in (("source_vote", source, None), ("mix_vote", mix, NEW_DB)):
                # each impact's part heard alone, the shapes' scores summed over the impacts
                vote = known.scores(impact_peaks(y, sr, own, every, new_db=new_db, segment_s=args.segment))
                rows[key].append((vote, _rank(vote, index[entry])))
            truths.append(index[entry])
            materials.append(obj["material"])
            keys.append((name, k))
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
    if args.model:
        by_object = {key: got for key, got in zip(keys, rows["source_vote"], strict=True)}  # reconstruct's way
        out["windows"] = _windows(args, root, scenes, matcher, grids, by_object)
    return out


def _windows(args, root: Path, scenes: list[str], matcher, grids, by_object: dict) -> dict:
    """Per window: the network's IoU and the two hybrids' (module docstring)."""
    import torch
    from tqdm import tqdm

    from mov3d.acoustics.signature import spectral_peaks
    from mov3d.acoustics.wav import read_wav, source_file
    from mov3d.datasets.torch_data import SceneDataset, read_meta
    from mov3d.metrics.voxel import voxel_iou
    from mov3d.models.checkpoint import input_spec_of, load_checkpoint
    from mov3d.models.presets import frames_per_window
    from mov3d.shapes.grid import to_frame

    model, ckpt = load_checkpoint(args.model)
    model = model.float().eval()
    spec = input_spec_of(ckpt)
    level = float(args.threshold if args.threshold is not None else ckpt.get("threshold", 0.4))
    window = frames_per_window(ckpt["config"]["preset"], ckpt["config"].get("window") or 0)
    shapes = np.array([to_frame(g, spec.target_frame) for g in grids]).astype(np.float32)
    wanted = set(scenes)
    rows = {"network": [], "match_object": [], "hybrid_object": [], "hybrid_window": []}
    trusted = {"object": [], "window": []}
    sounds: dict = {}
    for split in sorted(set(args.splits.split(","))):
        data = SceneDataset(root, split, window=window, spec=spec)
        items = [i for i, (name, _, _, _) in enumerate(data.items) if name in wanted]
        for lo in tqdm(range(0, len(items), 32), desc=f"{split} windows", leave=False):
            batch = [data[i] for i in items[lo:lo + 32]]
            with torch.no_grad():
                out = model(torch.stack([b["frames"] for b in batch]), torch.stack([b["audio"] for b in batch]))
            probs = torch.sigmoid(out["occupancy_logits"]).numpy()
            target = np.array([b["voxels"].numpy() > 0.5 for b in batch])
            net = voxel_iou(probs, target, [level])[:, 0]
            for j, i in enumerate(items[lo:lo + 32]):
                name, k, start, stride = data.items[i]
                scores = by_object[name, k][0] if (name, k) in by_object else np.zeros(len(shapes))  # never heard
                if (name, k) not in sounds:
                    meta = read_meta(root / name, kind="scenes")
                    y, sr = read_wav(source_file(root / name, f"obj{k}"))
                    sounds[name, k] = (y, sr, meta["fps"])
                y, sr, fps = sounds[name, k]
                span = ((start / fps), (start + (window - 1) * stride + 1) / fps)
                heard = matcher.scores(spectral_peaks(y, sr, segments=[span]))
                got = {}
                for key, sc in (("object", scores), ("window", heard)):
                    top = np.sort(sc)[-2:]
                    best = int(np.argmax(sc))
                    trust = bool(top[-1] - top[0] >= args.margin and top[-1] > 0)  # silence: all 0, never
                    trusted[key].append(trust)
                    got[key] = (best, trust)
                match = {key: float(voxel_iou(shapes[b][None], target[j][None], [0.5])[0, 0])
                         for key, (b, _) in got.items()}
                rows["network"].append(float(net[j]))
                rows["match_object"].append(match["object"])
                rows["hybrid_object"].append(match["object"] if got["object"][1] else float(net[j]))
                rows["hybrid_window"].append(match["window"] if got["window"][1] else float(net[j]))

    return {"model": str(args.model), "threshold": level, "margin": args.margin, "windows": len(rows["network"]),
            **{k: round(float(np.mean(v)), 4) for k, v in rows.items()},
            "trusted_share": {k: round(float(np.mean(v)), 3) for k, v in trusted.items()}}
