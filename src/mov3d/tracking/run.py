"""``mov3d track``: track a video and write what a person opens — ``tracks.txt`` (MOTChallenge),
``tracks.json``, ``tracks.png`` (frames with boxes) and ``summary.json`` (the tracks, the impact
onsets assigned to them, and CLEAR-MOT figures when the video is a generated sample with
``meta.json``)."""

from __future__ import annotations

import json
import os
from pathlib import Path

from mov3d.tracking.tracks import TrackSet


def track_to_folder(video: str | os.PathLike, out: str | os.PathLike, *, tracker: str = "fused",
                    weights: str | os.PathLike | None = None, use_audio: bool = True, max_side: int = 1024,
                    score_threshold: float = 0.5, progress: bool = True,
                    frame_step: int = 1) -> tuple[TrackSet, dict]:
    """Track ``video`` into the folder ``out`` (written atomically); returns the tracks and the summary.
    ``frame_step``: the fused tracker detects and associates on every k-th frame only
    (:func:`~mov3d.tracking.trackers.track_video`)."""
    from mov3d.datasets.inputs import InputSpec
    from mov3d.fileio import atomic_dir
    from mov3d.scenes.video import VideoReader
    from mov3d.tracking.trackers import find_meta, fused_options, track_video

    video = Path(video)
    sr = InputSpec().sr
    # the soundtrack, decoded once for tracking and onsets (gt tracks need neither)
    y = None if not use_audio or tracker == "gt" else VideoReader(video).audio(sr)
    tracks = track_video(video, tracker, weights=weights, use_audio=use_audio, max_side=max_side,
                         score_threshold=score_threshold, progress=progress, audio=y,
                         fused_options=fused_options(tracker, frame_step))
    summary = {"video": str(video), "tracker": tracks.tracker, "frames": tracks.n_frames, "notes": tracks.notes,
               "tracks": [{"id": t.id, "frames": len(t), "first": t.frames[0], "last": t.frames[-1]}
                          for t in tracks.tracks]}
    meta = find_meta(video)
    with atomic_dir(out) as tmp:
        tracks.write_mot(tmp / "tracks.txt")
        tracks.write_json(tmp / "tracks.json")
        if tracks.n_frames:
            from mov3d.tracking.view import track_sheet

            track_sheet(video, tracks, tmp / "tracks.png", max_side=max_side)
        if y is not None and tracks.tracker != "gt":
            from mov3d.tracking.onsets import assign_onsets, detect_onsets

            onsets = assign_onsets(tracks, detect_onsets(y, sr))
            summary["onsets"] = [{"time_s": round(a.time_s, 4), "track": a.track_id,
                                  "confidence": round(a.confidence, 3)} for a in onsets]
        if meta is not None and tracks.tracker != "gt":
            from mov3d.tracking.mot import accumulate, summarize
            from mov3d.tracking.tracks import from_meta

            summary["vs_ground_truth"] = {k: round(v, 4) for k, v in summarize(
                accumulate(from_meta(meta), tracks)).items()}
        (tmp / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    return tracks, summary
