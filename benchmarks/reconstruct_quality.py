"""``mov3d reconstruct`` as a user runs it, scored against the truth of generated scenes: each scene's
video alone (its per-object sources are not given, so every object hears the mix, as in a user's
video), tracked with ``--tracker``, each reconstructed object matched to a true one (the tracker's
own match), then per matched object: the material named (``material``: the damping fit where it
decides, else the network), the network's material alone, whether the damping fit decided, and the
voxel IoU; plus the true objects never reconstructed. Baselines on the same objects: the majority
material of the scenes' objects, chance, and for the IoU the best constant shape (the mean of these
very objects' true voxels at the threshold best for them: an upper bound on any guess that ignores
the video).

    python -m benchmarks reconstruct_quality --data SCENES [--splits val,test] [--max-scenes 20] [--frame-step K]
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np

# the levels of iou_by_threshold (benchmarks prior_blend scores the saved grids at the same ones)
LEVELS = tuple(round(float(t), 2) for t in np.arange(0.1, 0.65, 0.05))


# the material rule's three parts (materials_from_sound's keywords: own modes, the rise stop, the 25 dB range),
# each combination of them refitted from the onsets of the same reconstruct run; "session27" has none of them
_OFF = {"own_modes": False, "rise_db": float("inf"), "mix_range_db": 45.0}
RULES = {"session27": _OFF,
         "no_own_modes": {"own_modes": False}, "no_rise": {"rise_db": float("inf")},
         "range_45db": {"mix_range_db": 45.0},
         "own_only": {**_OFF, "own_modes": True}, "rise_only": {**_OFF, "rise_db": None},
         "range_only": {**_OFF, "mix_range_db": None}}


def _other_rules(video: Path, result: dict) -> dict:
    """Each of :data:`RULES`' track materials from the mix (None where the fit does not decide), from the onsets
    ``result`` lists and the video's audio, as reconstruct reads them."""
    from mov3d.reconstruct import materials_from_sound
    from mov3d.scenes.video import VideoReader
    from mov3d.tracking.onsets import OnsetAssignment

    if not result.get("audio"):
        return {name: {} for name in RULES}
    sr = 44100  # the shipped models' input rate (InputSpec.sr), which reconstruct decodes the audio at
    mix = VideoReader(video).audio(sr)
    onsets = [OnsetAssignment(o["time_s"], o["track"], o["confidence"], {}) for o in result["onsets"]]
    tracks = [o["track"] for o in result["objects"]]
    return {name: {t: m.get("material") for t, m in materials_from_sound(tracks, {}, mix, sr, onsets, **kw).items()}
            for name, kw in RULES.items()}


def run(argv: list[str]) -> dict:
    from tqdm import tqdm

    from mov3d.datasets.torch_data import _manifest, _samples
    from mov3d.errors import MovError
    from mov3d.evaluate.baselines import best_constant
    from mov3d.metrics.voxel import voxel_iou
    from mov3d.reconstruct import reconstruct
    from mov3d.scenes.sample import OBJECT_MATERIALS
    from mov3d.shapes.grid import VoxelGrid, to_frame
    from mov3d.tracking.trackers import parse_frame_step

    parser = argparse.ArgumentParser(prog="python -m benchmarks reconstruct_quality", description=__doc__)
    parser.add_argument("--data", required=True)
    parser.add_argument("--splits", default="val,test")
    parser.add_argument("--max-scenes", type=int, default=20)
    parser.add_argument("--tracker", default="fused")
    parser.add_argument("--frame-step", type=parse_frame_step, default=1,
                        help="the fused tracker's frame step (reconstruct's): K or auto")
    parser.add_argument("--model", default=None, help="a 3D-MOV checkpoint (default: the shipped model)")
    parser.add_argument("--save-grids", default=None, metavar="NPZ",
                        help="also write every matched object's predicted probabilities and true voxels here "
                             "(arrays `probability`, `truth` (n, D, D, D)) for analysis without rerunning")
    parser.add_argument("--save-materials", default=None, metavar="JSON",
                        help="write each matched object's material answers (truth, network, damping fit, its best "
                             "misfit and margin) here, for analyses that need no rerun")
    parser.add_argument("--known-shapes", default=None, metavar="BANK",
                        help="reconstruct --known-shapes BANK: objects whose sound clearly fits a known shape take it")
    args = parser.parse_args(argv)
    root = Path(args.data)
    manifest = _manifest(root, "scenes")
    names = [n for split in args.splits.split(",") for n in _samples(root, manifest, split)][: args.max_scenes]
    rows, missed, true_objects = [], 0, 0
    with tempfile.TemporaryDirectory(prefix="mov3d-recq-") as work:
        for name in tqdm(names, desc="reconstruct", leave=False):
            scene = Path(work) / name
            scene.mkdir()
            for part in ("video.mp4", "meta.json"):  # no sources/: the objects hear the mix
                shutil.copy(root / name / part, scene / part)
            shutil.copytree(root / name / "voxels", scene / "voxels")
            meta = json.loads((scene / "meta.json").read_text())
            true_objects += len(meta["objects"])
            try:
                result = reconstruct(scene / "video.mp4", scene / "out", model=args.model, tracker=args.tracker,
                                     progress=False, frame_step=args.frame_step, known_shapes=args.known_shapes)
            except MovError:  # nothing tracked
                missed += len(meta["objects"])
                continue
            # the same onsets read by other material rules, for their comparison in the same run
            others = _other_rules(scene / "video.mp4", result)
            seen = set()
            for obj in result["objects"]:
                gt = obj.get("ground_truth")
                if gt is None or obj["ground_truth_object"] in seen:
                    continue
                seen.add(obj["ground_truth_object"])
                sound = obj.get("material_from_sound") or {}
                # the truth in the frame the model gives its shapes in (as reconstruct scores them)
                voxels = to_frame(VoxelGrid.load(scene / "voxels" / f"{obj['ground_truth_object']}.npz").occupancy,
                                  result.get("target_frame", "canonical"))
                probability = np.load(scene / "out" / f"{obj['name']}.npz")["probability"]
                misfits = sorted((sound.get("misfit") or {}).values())
                rows.append({"truth": gt["material"], "material": obj.get("material"),
                             **{f"material_{name}": (answers.get(obj["track"]) or obj.get("material_network"))
                                for name, answers in others.items()},
                             **{f"sound_{name}": answers.get(obj["track"]) for name, answers in others.items()},
                             "network": obj.get("material_network"), "sound": sound.get("material"),
                             "sound_misfit": misfits[0] if misfits else None,
                             "sound_margin": misfits[1] - misfits[0] if len(misfits) > 1 else None,
                             "sound_modes": sound.get("modes"), "sound_misfits": sound.get("misfit"),
                             "network_probabilities": obj.get("material_probabilities"),
                             "network_p": max((obj.get("material_probabilities") or {0: None}).values()),
                             "iou": gt.get("iou"), "voxels": voxels, "probability": probability,
                             "by_sound": obj.get("shape_by") == "sound",
                             "named": (obj.get("known_shape") or {}).get("name") == meta["objects"][
                                 [o["name"] for o in meta["objects"]].index(obj["ground_truth_object"])].get(
                                 "shape_params", {}).get("bank_entry")})
            missed += len(meta["objects"]) - len(seen)
            shutil.rmtree(scene / "out", ignore_errors=True)
    if args.save_materials:
        keys = ("truth", "material", "network", "network_p", "sound", "sound_misfit", "sound_margin", "sound_modes",
                "sound_misfits", "network_probabilities", *(f"material_{name}" for name in RULES))
        Path(args.save_materials).write_text(json.dumps([{k: r[k] for k in keys} for r in rows], indent=1) + "\n")
    truth = [r["truth"] for r in rows]
    majority = Counter(truth).most_common(1)[0][0] if truth else None
    decided = [r for r in rows if r["sound"]]

    constant, by_threshold = None, None
    if rows:
        truths = np.stack([r["voxels"] for r in rows]).astype(bool)
        constant = best_constant(truths)
        constant["iou"] = round(constant["iou"], 3)
        probabilities = np.stack([r["probability"] for r in rows])
        # the same predictions cut at other levels: what reconstruct's threshold (chosen on the training
        # set's validation scenes) costs on objects of another kind; a level chosen here would be tuned to
        # this set, so it is reported, not used
        ious = voxel_iou(probabilities, truths, LEVELS).mean(axis=0)
        by_threshold = {f"{t:.2f}": round(float(v), 3) for t, v in zip(LEVELS, ious, strict=True)}
        if args.save_grids:
            target = Path(args.save_grids)
            tmp = target.with_name(target.name + ".partial.npz")
            np.savez_compressed(tmp, probability=probabilities.astype(np.float16), truth=truths)
            tmp.replace(target)

    def acc(key, subset):
        return round(float(np.mean([r[key] == r["truth"] for r in subset])), 3) if subset else None

    return {"benchmark": "reconstruct_quality", "data": str(root), "splits": args.splits, "scenes": len(names),
            "tracker": args.tracker, "frame_step": args.frame_step, "true_objects": true_objects,
            "matched_objects": len(rows),
            "objects_not_reconstructed": missed,
            "material_accuracy": acc("material", rows), "network_material_accuracy": acc("network", rows),
            # the same objects with another material rule (RULES; the network where its fit does not decide)
            "material_accuracy_other_rules": {name: acc(f"material_{name}", rows) for name in RULES},
            "damping_decided_fraction_other_rules": {
                name: round(float(np.mean([bool(r.get(f"sound_{name}")) for r in rows])), 3) if rows else None
                for name in RULES},
            "damping_decided_fraction": round(len(decided) / len(rows), 3) if rows else None,
            "damping_accuracy_where_decided": acc("sound", decided),
            "network_accuracy_where_damping_decided": acc("network", decided),
            "majority_material_accuracy": acc("majority", [{**r, "majority": majority} for r in rows]),
            "chance": round(1 / len(OBJECT_MATERIALS), 3),
            "mean_iou": round(float(np.mean([r["iou"] for r in rows if r["iou"] is not None])), 3) if rows else None,
            "iou_by_threshold": by_threshold, "best_constant_shape": constant, "model": args.model or "shipped",
            **({"known_shapes": args.known_shapes, "shape_by_sound_fraction": round(float(np.mean(
                [r["by_sound"] for r in rows])), 3) if rows else None,
                "named_right_where_by_sound": acc_named([r for r in rows if r["by_sound"]]),
                "iou_where_by_sound": mean_iou([r for r in rows if r["by_sound"]]),
                "iou_where_network": mean_iou([r for r in rows if not r["by_sound"]])} if args.known_shapes else {})}


def acc_named(rows: list[dict]):
    """The share of ``rows`` whose known shape is the object's own bank entry."""
    return round(float(np.mean([r["named"] for r in rows])), 3) if rows else None


def mean_iou(rows: list[dict]):
    return round(float(np.mean([r["iou"] for r in rows if r["iou"] is not None])), 3) if rows else None
