"""Per-object inputs for the model, from a video and its tracks: for each track the crops, the frame
times and the per-frame log-mel patches — of the object's own source when the data has one (the
paper's setting), else of the mix. Made by the same functions as the training cache
(:func:`mov3d.datasets.inputs.crop_input`, :func:`~mov3d.datasets.inputs.frame_audio`) under the
model's :class:`~mov3d.datasets.inputs.InputSpec`, in a second streamed pass over the video, so
memory stays at one frame plus the crops."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mov3d.datasets.inputs import InputSpec
from mov3d.tracking.tracks import TrackSet


@dataclass
class ObjectInputs:
    track_id: int
    frames: np.ndarray  # (F,) frame indices
    times: np.ndarray  # (F,) seconds
    crops: np.ndarray  # (F, S, S) float32 in [0, 1]
    patches: np.ndarray  # (F, n_mels, n_steps) float32 in [0, 1]
    audio_source: str  # "source", "mix" or "none"


def track_inputs(video: str | os.PathLike, tracks: TrackSet, *, spec: InputSpec | None = None,
                 sources: dict[int, tuple[np.ndarray, int]] | None = None, mix: tuple[np.ndarray, int] | None = None,
                 max_side: int = 1024) -> list[ObjectInputs]:
    """sources: per track id, its own ``(signal, sr)``; mix: ``(signal, sr)`` for the others."""
    from mov3d.datasets.inputs import crop_input, frame_audio, to_gray
    from mov3d.scenes.video import VideoReader

    spec = spec or InputSpec()
    wanted: dict[int, list[tuple[int, int]]] = {}  # frame -> [(track index, row)]
    for k, t in enumerate(tracks.tracks):
        for row, f in enumerate(t.frames):
            wanted.setdefault(f, []).append((k, row))
    size = spec.crop_size
    crops = [np.zeros((len(t), size, size), np.float32) for t in tracks.tracks]
    reader = VideoReader(Path(video), max_side=max_side)
    for f, (_, rgb) in enumerate(reader.frames()):
        if f in wanted:
            gray = to_gray(rgb)
            for k, row in wanted[f]:
                crops[k][row] = crop_input(gray, tracks.tracks[k].boxes[row], spec)
    sources = sources or {}
    video_times = np.asarray(tracks.times, np.float64)
    picked = []  # per track: (frames, times, audio, kind)
    for t in tracks.tracks:
        frames = np.asarray(t.frames, np.int64)
        times = video_times[frames] if len(frames) else np.zeros(0)
        audio, kind = (sources[t.id], "source") if t.id in sources else (mix, "mix") if mix is not None else (
            None, "none")
        picked.append((frames, times, audio, kind))
    # a frame's patch depends only on its time and the signal's loudness reference, so the tracks that
    # hear one signal (the mix) share one computation over the union of their frames
    union: dict[int, np.ndarray] = {}
    for frames, _, audio, _ in picked:
        if audio is not None:
            key = id(audio)
            union[key] = np.union1d(union.get(key, np.zeros(0, np.int64)), frames)
    patches_of: dict[int, np.ndarray] = {}
    for _, _, audio, _ in picked:
        if audio is not None and id(audio) not in patches_of:
            patches_of[id(audio)] = frame_audio(audio, video_times[union[id(audio)]], spec, video_times_s=video_times)
    out = []
    for k, (t, (frames, times, audio, kind)) in enumerate(zip(tracks.tracks, picked, strict=True)):
        if audio is None:
            patches = frame_audio(None, times, spec)
        else:
            patches = patches_of[id(audio)][np.searchsorted(union[id(audio)], frames)]
        out.append(ObjectInputs(t.id, frames, times, crops[k], patches, kind))
    return out
