"""Which object made each sound: impact onsets in the mix associated with the track whose motion
changes at that moment (beyond the paper, which leaves this to future work).

An impact changes an object's velocity abruptly; in the image that is a kink in its box centre's
trajectory. For every onset (spectral-flux peaks of the mix, :func:`detect_onsets`: librosa's
``onset_detect`` in numpy) we score each track by the largest change of its centre's velocity
within ``window_s`` of the onset, relative to the box size, and assign the onset to the best-scoring
track with confidence ``best / sum of scores`` (1: only one track moved; 1/K: K tracks changed equally).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mov3d.errors import ParameterError
from mov3d.tracking.tracks import TrackSet


@dataclass
class OnsetAssignment:
    time_s: float
    track_id: int | None  # None: no track was seen around the onset
    confidence: float
    scores: dict[int, float]


def onset_strength(y: np.ndarray, sr: int, *, hop_length: int = 256, n_fft: int = 2048, n_mels: int = 128,
                   lag: int = 1) -> np.ndarray:
    """Spectral flux of the log-mel spectrogram: per frame, the mean over mel bands of the positive
    rise in dB since ``lag`` frames before, shifted so that a value sits at the frame where the rise
    happens. The numbers of ``librosa.onset.onset_strength`` with its defaults, in numpy (importing
    librosa cost ~2 s of a cold ``mov3d reconstruct``).

    Returns:
        float64 [shape=(1 + len(y) // hop_length,)].
    """
    from mov3d.acoustics.spectrogram import mel_spectrogram, power_to_db

    if lag < 1:
        raise ParameterError(f"lag must be >= 1, got {lag}")
    db = power_to_db(mel_spectrogram(y, sr=sr, n_fft=n_fft, hop_length=hop_length, n_mels=n_mels))
    n = db.shape[1]
    rise = np.maximum(0.0, db[:, lag:] - db[:, :-lag]).mean(axis=0)
    return np.concatenate([np.zeros(lag + n_fft // (2 * hop_length)), rise])[:n]


def peak_pick(x: np.ndarray, *, pre_max: int, post_max: int, pre_avg: int, post_avg: int, delta: float,
              wait: int) -> np.ndarray:
    """Indices ``n`` where ``x[n]`` is the maximum of ``x[n - pre_max : n + post_max]``, at least
    ``delta`` above the mean of ``x[n - pre_avg : n + post_avg]``, and more than ``wait`` samples after
    the previous peak (Böck et al. 2012's picker, as ``librosa.util.peak_pick``; the first sample is
    compared with what follows it only)."""
    x = np.asarray(x, np.float64)
    if x.ndim != 1:
        raise ParameterError(f"peak_pick needs a 1-D signal, got shape {x.shape}")
    if min(pre_max, pre_avg, wait) < 0 or min(post_max, post_avg) < 1 or delta < 0:
        raise ParameterError("peak_pick needs pre_max, pre_avg, wait >= 0, post_max, post_avg >= 1, delta >= 0")
    peaks = []
    n = 0
    while n < len(x):
        lo_max = 0 if n == 0 else max(0, n - pre_max)
        lo_avg = 0 if n == 0 else max(0, n - pre_avg)
        if x[n] >= x[lo_max:n + post_max].max() and x[n] >= x[lo_avg:n + post_avg].mean() + delta:
            peaks.append(n)
            n += wait + 1
        else:
            n += 1
    return np.asarray(peaks, np.int64)


def detect_onsets(y: np.ndarray, sr: int, *, min_gap_s: float = 0.05, delta: float = 0.1) -> np.ndarray:
    """Onset times (s) of the mix: peaks of the onset strength (:func:`onset_strength`, normalised to
    [0, 1]) at least ``min_gap_s`` apart and ``delta`` above the local mean, with librosa's
    ``onset_detect`` windows (30 ms before for the maximum, 100 ms either side for the mean)."""
    y = np.asarray(y, np.float32)
    if y.size < 2048 or not np.any(y):
        return np.zeros(0)
    hop = 256
    env = onset_strength(y, sr, hop_length=hop)
    env = env - env.min()
    env = env / (env.max() + np.finfo(np.float64).tiny)
    if not env.any():
        return np.zeros(0)
    frames = peak_pick(env, pre_max=int(0.03 * sr // hop), post_max=1, pre_avg=int(0.10 * sr // hop),
                       post_avg=int(0.10 * sr // hop) + 1, delta=delta, wait=max(1, int(min_gap_s * sr / hop)))
    return frames * hop / sr


REFINED_GAP_S = 0.0
"""How long before a refined onset "before the impact" ends (:func:`mov3d.acoustics.damping.mode_decays`'
``before_gap_s``; it keeps 64 samples at least). A detected onset lags, so the damping fit kept 25 ms; after
:func:`refine_onsets` none is needed: the seen-shape set's scenes 80-240 (71 val/test objects, ``python -m
benchmarks material_audio --data SEEN --skip-scenes 80``), the mix at detected onsets 0.465 → 0.577 refined
(0 s; 5 and 15 ms: 0.521)."""


def refine_onsets(y: np.ndarray, sr: int, onsets_s, *, before_s: float = 0.016, after_s: float = 0.004,
                  window: int = 64) -> np.ndarray:
    """Each onset moved to where the sound's energy rises fastest near it: the sample after which the mean
    power over ``window`` samples (1.5 ms at 44.1 kHz) is the most decibels above that of the ``window``
    samples before, searched from ``before_s`` before the onset to ``after_s`` after. :func:`detect_onsets`
    reads 5.8 ms frames of a 46 ms spectrum and lags an impact by a median 6 ms; an impact's attack is sharp,
    and on the seen-shape set's first 80 scenes 74% of the refined onsets lie within 1 ms of the true impact
    (3% before), 80% within 3 ms (searches of 12-30 ms and windows of 16-64 samples tried there). Sorted,
    as given otherwise; an onset too near the ends to search keeps its time."""
    y = np.asarray(y, np.float64)
    if y.ndim != 1:
        raise ParameterError(f"expected a mono sound, got shape {y.shape}")
    if window < 2 or before_s < 0 or after_s < 0:
        raise ParameterError("refine_onsets needs window >= 2 and non-negative search spans")
    kernel = np.ones(window) / window
    out = []
    for t in np.sort(np.asarray(list(onsets_s), np.float64)):
        a, b = max(int(round((t - before_s) * sr)), 0), min(int(round((t + after_s) * sr)), len(y))
        part = y[a:b]
        if part.size < 3 * window:
            out.append(float(t))
            continue
        level = 10 * np.log10(np.convolve(part * part, kernel, mode="valid") + 1e-20)  # level[i]: part[i:i+window]
        rise = level[window:] - level[:-window]  # the window starting at i + window against the one before it
        out.append((a + int(np.argmax(rise)) + window) / sr)
    return np.array(out)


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
