"""Which object made each sound: impact onsets in the mix associated with the track whose motion
changes at that moment (beyond the paper, which leaves this to future work).

An impact changes an object's velocity abruptly; in the image that is a kink in its box centre's
trajectory. For every onset (spectral-flux peaks of the mix, :func:`librosa.onset.onset_detect`) we
score each track by the largest change of its centre's velocity within ``window_s`` of the onset,
relative to the box size, and assign the onset to the best-scoring track with confidence
``best / sum of scores`` (1: only one track moved; 1/K: K tracks changed equally).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mov3d.tracking.tracks import TrackSet


@dataclass
class OnsetAssignment:
    time_s: float
    track_id: int | None  # None: no track was seen around the onset
    confidence: float
    scores: dict[int, float]


def detect_onsets(y: np.ndarray, sr: int, *, min_gap_s: float = 0.05, delta: float = 0.1) -> np.ndarray:
    """Onset times (s) of the mix: peaks of librosa's onset strength at least ``min_gap_s`` apart and
    ``delta`` above the local mean (of the normalised envelope)."""
    import librosa

    y = np.asarray(y, np.float32)
    if y.size < 2048 or not np.any(y):
        return np.zeros(0)
    hop = 256
    env = librosa.onset.onset_strength(y=y, sr=sr, hop_length=hop)
    frames = librosa.onset.onset_detect(onset_envelope=env, sr=sr, hop_length=hop, backtrack=False,
                                        wait=max(1, int(min_gap_s * sr / hop)), delta=delta)
    return librosa.frames_to_time(frames, sr=sr, hop_length=hop)


def motion_change(track, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(frame times, |Δ velocity| of the box centre / box diagonal) at the track's interior frames."""
    f = np.asarray(track.frames)
    if len(f) < 3:
        return np.zeros(0), np.zeros(0)
    b = np.asarray(track.boxes, np.float64)
    t = np.asarray(times)[f]
    c = (b[:, :2] + b[:, 2:]) / 2
    diag = np.maximum(np.linalg.norm(b[:, 2:] - b[:, :2], axis=1), 1.0)
    v = np.diff(c, axis=0) / np.maximum(np.diff(t), 1e-6)[:, None]
    dv = np.linalg.norm(np.diff(v, axis=0), axis=1) * np.median(np.diff(t)) / diag[1:-1]
    return t[1:-1], dv


def assign_onsets(tracks: TrackSet, onset_times, *, window_s: float = 0.07) -> list[OnsetAssignment]:
    changes = {tr.id: motion_change(tr, np.asarray(tracks.times)) for tr in tracks.tracks}
    out = []
    for t0 in np.asarray(onset_times, np.float64):
        scores = {}
        for tid, (t, dv) in changes.items():
            near = np.abs(t - t0) <= window_s
            if near.any():
                scores[tid] = float(dv[near].max())
        total = sum(scores.values())
        if not scores or total <= 0:
            out.append(OnsetAssignment(float(t0), None, 0.0, scores))
            continue
        best = max(scores, key=scores.get)
        out.append(OnsetAssignment(float(t0), best, scores[best] / total, scores))
    return out


def onset_accuracy(assignments: list[OnsetAssignment], meta: dict, track_to_object: dict[int, str], *,
                   tolerance_s: float = 0.05) -> dict:
    """Against the ground-truth impacts of a scene's ``meta.json``: an onset within ``tolerance_s``
    of an impact is *correct* when its track is one of the objects in that impact. Returns counts,
    the accuracy over matched onsets and the recall of impacts (those strong enough to hear)."""
    impacts = []  # (time, {objects involved})
    for obj in meta["objects"]:
        for imp in obj.get("impacts", []):
            impacts.append((imp["time_s"], {obj["name"], imp.get("other", "")}))
    for imp in meta.get("floor", {}).get("impacts", []):
        impacts.append((imp["time_s"], {imp.get("other", "")}))
    times = np.array([t for t, _ in impacts]) if impacts else np.zeros(0)
    matched = correct = 0
    for a in assignments:
        if not len(times):
            break
        near = np.flatnonzero(np.abs(times - a.time_s) <= tolerance_s)
        if not len(near) or a.track_id is None:
            continue
        matched += 1
        involved = set().union(*(impacts[i][1] for i in near))
        correct += track_to_object.get(a.track_id) in involved
    return {"onsets": len(assignments), "matched": matched, "correct": correct,
            "accuracy": correct / matched if matched else float("nan")}
