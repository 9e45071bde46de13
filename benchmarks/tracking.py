"""Tracking quality and speed on held-out generated scenes: CLEAR-MOT (MOTA, IDF1, ID switches, via
``motmetrics``) and matched-box IoU for ``gt`` (the ceiling), ``avot``, ``avot-noaudio``, ``motion`` and
``opencv``; by number of objects (1, 2, 3) and by whether the objects' boxes overlap in some frame
(collisions and occlusions, where the paper says audio helps); onset-to-track association
accuracy on scenes with 2-3 objects; how often a tracker finds as many tracks as there are objects in view (the
object count ``mov3d reconstruct`` reports); frames per second of each tracker against the video's own
frame rate (real-time factor), measured in the same run; where the misses lie in each object's time
(:func:`miss_phases`: never tracked, before its track starts, in gaps, after its track's last frame).

    python -m benchmarks tracking --data SCENES [--splits val,test] [--weights W --weights-noaudio W2]
        [--trackers gt,avot,fused,motion] [--max-scenes N] [--still] [--associator fill_gaps=0]
        [--fused onset_blobs=true] [--score-threshold 0.5]

``--still`` adds the videos where nothing sounds, made from the first scene's first frame: the frame held
for 3 s (nothing moves), and the same with a textured square sliding across it (only a distractor
moves); for each tracker the tracks and boxes it finds there (the right answer: none).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def miss_phases(gt, hyp, iou: float = 0.5) -> dict:
    """Where each object's missed frames lie against the frames some hypothesis box covers it
    (IoU >= ``iou``, any track): ``never`` (the object is never covered), ``before`` its first covered
    frame (a late birth), in a ``gap`` between covered frames, ``after`` its last covered frame (the
    track ended or went astray while the object was still in view). Greedy per frame, so the total
    can differ a little from CLEAR-MOT's one-to-one misses."""
    from mov3d.tracking.boxes import iou_matrix

    by_frame: dict[int, list] = {}
    for t in hyp.tracks:
        for f, b in zip(t.frames, t.boxes, strict=True):
            by_frame.setdefault(f, []).append(b)
    out = {"never": 0, "before": 0, "gap": 0, "after": 0}
    for g in gt.tracks:
        covered = [f for f, b in zip(g.frames, g.boxes, strict=True) if f in by_frame
                   and iou_matrix(np.asarray([b], float), np.asarray(by_frame[f], float))[0].max() >= iou]
        lo, hi = (min(covered), max(covered)) if covered else (None, None)
        hits = set(covered)
        for f in g.frames:
            if f not in hits:
                out["never" if lo is None else "before" if f < lo else "after" if f > hi else "gap"] += 1
    return out


def _occluded(meta: dict) -> bool:
    from mov3d.tracking.boxes import iou_matrix

    boxes = [np.asarray(o["amodal_boxes"], float) for o in meta["objects"]]
    for f in range(meta["n_frames"]):
        frame = np.stack([b[f] for b in boxes])
        iou = iou_matrix(frame, frame)
        np.fill_diagonal(iou, 0)
        if iou.max() > 0.05:
            return True
    return False


def run(argv: list[str]) -> dict:
    from mov3d.datasets.torch_data import read_manifest
    from mov3d.scenes.video import VideoReader
    from mov3d.tracking.mot import accumulate, match_tracks, summarize
    from mov3d.tracking.onsets import assign_onsets, detect_onsets, onset_accuracy
    from mov3d.tracking.trackers import default_weights, track_video
    from mov3d.tracking.tracks import from_meta

    parser = argparse.ArgumentParser(prog="python -m benchmarks tracking", description=__doc__)
    parser.add_argument("--data", required=True)
    parser.add_argument("--splits", default="val,test")
    parser.add_argument("--weights", default=None)
    parser.add_argument("--weights-noaudio", default=None)
    parser.add_argument("--trackers", default="gt,avot,avot-noaudio,opencv")
    parser.add_argument("--max-scenes", type=int, default=0)
    parser.add_argument("--still", action="store_true", help="also the still and distractor-only videos")
    parser.add_argument("--associator", nargs="+", default=[], metavar="KEY=VALUE",
                        help="Associator options other than the defaults, e.g. fill_gaps=0 (the ablation)")
    parser.add_argument("--fused", nargs="+", default=[], metavar="KEY=VALUE",
                        help="fused tracker rules other than the defaults, e.g. onset_blobs=true or min_frames=3")
    parser.add_argument("--score-threshold", type=float, default=0.5,
                        help="the detector score a box needs (fused: to continue a live track; births need 0.6)")
    args = parser.parse_args(argv)
    from mov3d.config import key_value

    options = dict(key_value(item) for item in args.associator) or None
    fused = dict(key_value(item) for item in args.fused) or None
    root = Path(args.data)
    manifest = read_manifest(root)
    names = [n for n, s in sorted(manifest["splits"].items()) if s in args.splits.split(",")
             and (root / n / "meta.json").is_file()]
    if args.max_scenes:
        names = names[: args.max_scenes]
    weights = {"avot": args.weights or default_weights(True), "avot-noaudio": args.weights_noaudio or
               default_weights(False), "opencv": args.weights or default_weights(True), "gt": None, "motion": None,
               "fused": args.weights or default_weights(True)}
    trackers = args.trackers.split(",")
    groups: dict[str, dict[str, object]] = {t: {} for t in trackers}
    seconds = {t: 0.0 for t in trackers}
    frames = 0
    onsets = {t: {"matched": 0, "correct": 0, "onsets": 0} for t in trackers}
    phases = {t: {"never": 0, "before": 0, "gap": 0, "after": 0} for t in trackers}
    counts = {t: {"right": 0, "too_many": 0, "too_few": 0} for t in trackers}  # tracks against objects in view
    decode_s = 0.0
    video_s = 0.0  # the videos' own length (their frame rates may differ)
    for tracker in trackers:  # warm up, untimed: loading the weights, torch's first calls (a cold start is
        # benchmarks/reconstruct.py's business); the speed below is a running process's
        track_video(root / names[0] / "video.mp4", tracker, weights=weights[tracker], associator_options=options,
                    score_threshold=args.score_threshold, fused_options=fused)
    for name in names:
        video = root / name / "video.mp4"
        meta = json.loads((root / name / "meta.json").read_text())
        gt = from_meta(meta)
        frames += meta["n_frames"]
        video_s += meta["n_frames"] / meta["fps"]
        clock = time.perf_counter()
        for _ in VideoReader(video).frames():
            pass
        decode_s += time.perf_counter() - clock
        keys = ["all", f"{len(meta['objects'])} objects", "overlapping" if _occluded(meta) else "apart"]
        y = VideoReader(video).audio(44100)
        onset_times = detect_onsets(y, 44100) if y is not None else np.zeros(0)
        for tracker in trackers:
            clock = time.perf_counter()
            hyp = track_video(video, tracker, weights=weights[tracker], associator_options=options,
                              score_threshold=args.score_threshold, fused_options=fused)
            seconds[tracker] += time.perf_counter() - clock
            scene_acc = accumulate(gt, hyp)  # one accumulator a video: ids restart in each (mot.summarize)
            for key in keys:
                groups[tracker].setdefault(key, []).append(scene_acc)
            n_true, n_found = sum(1 for g in gt.tracks if g.frames), len(hyp.tracks)
            counts[tracker]["right" if n_found == n_true else "too_many" if n_found > n_true else "too_few"] += 1
            for k, v in miss_phases(gt, hyp).items():
                phases[tracker][k] += v
            if len(meta["objects"]) >= 2:
                acc = onset_accuracy(assign_onsets(hyp, onset_times), meta, match_tracks(gt, hyp))
                for k in ("matched", "correct", "onsets"):
                    onsets[tracker][k] += acc[k]
    table = []
    for tracker in trackers:
        for key, acc in sorted(groups[tracker].items()):
            row = summarize(acc)
            table.append({"tracker": tracker, "scenes": key, **{k: round(v, 4) for k, v in row.items()}})
    speed = {t: {"frames_per_s": round(frames / max(seconds[t], 1e-9), 1),
                 "real_time_factor": round(video_s / max(seconds[t], 1e-9), 2)} for t in trackers}
    speed["decode only"] = {"frames_per_s": round(frames / max(decode_s, 1e-9), 1),
                            "real_time_factor": round(video_s / max(decode_s, 1e-9), 2)}
    for t in trackers:
        o = onsets[t]
        o["accuracy"] = round(o["correct"] / o["matched"], 4) if o["matched"] else None
    out = {"benchmark": "tracking", "data": str(root), "scenes": len(names), "frames": frames,
           "score_threshold": args.score_threshold, "fused_options": fused or {},
           "size": list(meta["config"]["width"] for _ in [0]) + [meta["config"]["height"]] if names else None,
           "table": table, "onset_association": onsets, "misses_by_phase": phases,
           "object_count": {t: {**c, "right_share": round(c["right"] / max(len(names), 1), 4)}
                            for t, c in counts.items()},
           "speed": speed}
    if args.still and names:
        out["silent_videos"] = _silent_videos(root / names[0] / "video.mp4", [t for t in trackers if t != "gt"],
                                              weights, options)
    return out


def _silent_videos(video: Path, trackers: list[str], weights: dict, options: dict | None = None) -> dict:
    """Tracks and boxes each tracker finds on a still frame held 3 s and on it with a sliding textured
    square, both with a silent soundtrack (nothing sounds: the right answer is no track)."""
    import tempfile

    from mov3d.scenes.video import VideoReader, write_video
    from mov3d.tracking.trackers import track_video

    _, first = next(iter(VideoReader(video).frames()))
    h, w = first.shape[:2]
    pattern = np.random.default_rng(3).integers(0, 256, (h // 6, w // 6, 3)).astype(np.uint8)
    moving = []
    for i in range(90):
        frame = first.copy()
        x = int(i * (w - pattern.shape[1]) / 89)
        frame[h // 3:h // 3 + pattern.shape[0], x:x + pattern.shape[1]] = pattern
        moving.append(frame)
    result = {}
    with tempfile.TemporaryDirectory() as tmp:
        for kind, frames in (("still", np.stack([first] * 90)), ("distractor moves", np.stack(moving))):
            path = Path(tmp) / f"{kind.replace(' ', '_')}.mp4"
            write_video(path, frames, 30, audio=np.zeros(3 * 44100, np.float32))
            for tracker in trackers:
                tracks = track_video(path, tracker, weights=weights[tracker], associator_options=options)
                result.setdefault(kind, {})[tracker] = {"tracks": len(tracks.tracks),
                                                        "boxes": sum(len(t) for t in tracks.tracks)}
    return result
