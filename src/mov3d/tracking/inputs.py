"""Per-object inputs for the model, from a video and its tracks: for each track the crops
(grayscale, 84×84, aspect kept by padding the box to a square), the frame times and the per-frame
log-mel patches — of the object's own source when the data has one (the paper's setting), else of
the mix. A second streamed pass over the video, so memory stays at one frame plus the crops."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mov3d.tracking.tracks import TrackSet


@dataclass
class ObjectInputs:
    track_id: int
    frames: np.ndarray  # (F,) frame indices
    times: np.ndarray  # (F,) seconds
    crops: np.ndarray  # (F, 84, 84) float32 in [0, 1]
    patches: np.ndarray  # (F, 64, 25) float32 in [0, 1]
    audio_source: str  # "source", "mix" or "none"


def track_inputs(video: str | os.PathLike, tracks: TrackSet, *, sources: dict[int, tuple[np.ndarray, int]] | None
                 = None, mix: tuple[np.ndarray, int] | None = None, max_side: int = 1024) -> list[ObjectInputs]:
    """sources: per track id, its own ``(signal, sr)``; mix: ``(signal, sr)`` for the others."""
    from mov3d.datasets.preprocess import crop_square, to_gray
    from mov3d.scenes.video import VideoReader
    from mov3d.tracking.audio import clip_reference, patches_at

    wanted: dict[int, list[tuple[int, int]]] = {}  # frame -> [(track index, row)]
    for k, t in enumerate(tracks.tracks):
        for row, f in enumerate(t.frames):
            wanted.setdefault(f, []).append((k, row))
    crops = [np.zeros((len(t), 84, 84), np.float32) for t in tracks.tracks]
    reader = VideoReader(Path(video), max_side=max_side)
    for f, (_, rgb) in enumerate(reader.frames()):
        if f in wanted:
            gray = to_gray(rgb)
            for k, row in wanted[f]:
                crops[k][row] = crop_square(gray, np.round(tracks.tracks[k].boxes[row]))
    out = []
    sources = sources or {}
    mix_ref = clip_reference(*mix) if mix is not None else 1.0
    for k, t in enumerate(tracks.tracks):
        frames = np.asarray(t.frames, np.int64)
        times = np.asarray(tracks.times)[frames] if len(frames) else np.zeros(0)
        if t.id in sources:
            y, sr = sources[t.id]
            patches, kind = patches_at(y, sr, times, clip_reference(y, sr)), "source"
        elif mix is not None:
            patches, kind = patches_at(mix[0], mix[1], times, mix_ref), "mix"
        else:
            patches, kind = patches_at(None, 44100, times, 1.0), "none"
        out.append(ObjectInputs(t.id, frames, times, crops[k], patches, kind))
    return out
