"""Which objects the detector misses, per frame: recall (a box of score >= the threshold at IoU >= 0.5
with the object's visible box) by the object's visible area, by how much of it is hidden, by whether it
is moving or at rest, and by how many objects the scene holds (on a set whose meta has no visible
fraction, such as ``scripts/foreign_scenes.py``'s, the hidden-fraction rows are empty). It says what limits
tracking recall (the tracker cannot follow what the detector does not see; `benchmarks/tracking.py`).

    python -m benchmarks detector_misses --data SCENES [--splits val,test] [--max-scenes 30]
        [--weights W] [--scores 0.5,0.3]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

AREA_BINS = (0, 256, 576, 1024, 2304, 1 << 30)  # visible box area in pixels of the 256² frame: < 16², 24², ...
HIDDEN_BINS = (0.0, 0.1, 0.5, 1.01)  # fraction of the object hidden (1 - visible_fraction)


def _bucket(value: float, edges) -> int:
    return int(np.searchsorted(edges, value, side="right") - 1)


def run(argv: list[str]) -> dict:
    from mov3d.datasets.torch_data import read_manifest
    from mov3d.scenes.video import VideoReader
    from mov3d.tracking.boxes import iou_matrix
    from mov3d.tracking.detector_training import load_detector
    from mov3d.tracking.trackers import _frames_with_audio, default_weights

    parser = argparse.ArgumentParser(prog="python -m benchmarks detector_misses", description=__doc__)
    parser.add_argument("--data", required=True)
    parser.add_argument("--splits", default="val,test")
    parser.add_argument("--max-scenes", type=int, default=30)
    parser.add_argument("--weights", default=None)
    parser.add_argument("--scores", default="0.5,0.3", help="score thresholds to report")
    args = parser.parse_args(argv)
    root = Path(args.data)
    manifest = read_manifest(root)
    names = [n for n, s in sorted(manifest["splits"].items()) if s in args.splits.split(",")
             and (root / n / "meta.json").is_file()][: args.max_scenes or None]
    detector = load_detector(args.weights or default_weights(True))
    thresholds = [float(s) for s in args.scores.split(",")]
    rows = []  # one per visible object-frame: (area, hidden, moving, n_objects, best IoU at each threshold)
    n_detections = {t: 0 for t in thresholds}
    n_frames = 0
    for name in names:
        meta = json.loads((root / name / "meta.json").read_text())
        reader = VideoReader(root / name / "video.mp4")
        audio = reader.audio(44100)
        size = tuple(reader.out_size)
        frame = 0
        for _, _, inputs, patches in _frames_with_audio(reader, audio, detector.input_size, False):
            dets = detector.detect(inputs, patches[:], size, score_threshold=min(thresholds))
            for boxes, scores in dets:
                boxes, scores = np.asarray(boxes, float).reshape(-1, 4), np.asarray(scores, float)
                for t in thresholds:
                    n_detections[t] += int((scores >= t).sum())
                for obj in meta["objects"]:
                    in_view = obj.get("in_view")  # a set without it (foreign_scenes.py): the box's area says
                    if frame >= len(obj["boxes"]) or (in_view is not None and not in_view[frame]):
                        continue
                    box = np.asarray(obj["boxes"][frame], float)
                    area = max(box[2] - box[0], 0) * max(box[3] - box[1], 0)
                    if area <= 0:
                        continue
                    prev = np.asarray(obj["boxes"][max(frame - 1, 0)], float)
                    nxt = np.asarray(obj["boxes"][min(frame + 1, len(obj["boxes"]) - 1)], float)
                    moving = float(np.abs(nxt - prev).max()) > 1.0  # a pixel in two frames
                    ious = iou_matrix(box[None], boxes)[0] if len(boxes) else np.zeros(0)
                    best = [float(ious[scores >= t].max(initial=0.0)) for t in thresholds]
                    # a set without amodal masks (scripts/foreign_scenes.py) does not know what is hidden
                    hidden = 1.0 - float(obj["visible_fraction"][frame]) if "visible_fraction" in obj else np.nan
                    rows.append((area, hidden, moving, len(meta["objects"]), best))
                frame += 1
        n_frames += frame
    found = {t: np.array([r[4][i] >= 0.5 for r in rows]) for i, t in enumerate(thresholds)}

    def recall(mask) -> dict:
        mask = np.asarray(mask, bool)
        return {"object_frames": int(mask.sum()),
                **{f"recall@{t:g}": round(float(found[t][mask].mean()), 4) if mask.any() else None
                   for t in thresholds}}

    area = np.array([r[0] for r in rows])
    hidden = np.array([r[1] for r in rows])
    moving = np.array([r[2] for r in rows])
    count = np.array([r[3] for r in rows])
    edges = [f"{int(np.sqrt(a))}²" for a in AREA_BINS[1:-1]]
    labels = [f"< {edges[0]}"] + [f"{a} – {b}" for a, b in zip(edges, edges[1:], strict=False)] + [f">= {edges[-1]}"]
    return {
        "benchmark": "detector_misses", "data": str(root), "scenes": len(names), "weights": str(
            args.weights or default_weights(True)),
        "all": recall(np.ones(len(rows), bool)),
        "detections_per_frame": {f"@{t:g}": round(n_detections[t] / max(n_frames, 1), 3)
                                 for t in thresholds},
        "by_visible_area_px": {lab: recall([_bucket(a, AREA_BINS) == i for a in area]) for i, lab in enumerate(labels)},
        "by_hidden_fraction": {f"{a:g}-{min(b, 1):g}": recall((hidden >= a) & (hidden < b))
                               for a, b in zip(HIDDEN_BINS, HIDDEN_BINS[1:], strict=False)},
        "by_motion": {"moving": recall(moving), "at rest": recall(~moving)},
        "by_objects_in_scene": {str(k): recall(count == k) for k in sorted(set(count.tolist()))},
    }
