"""Per-frame audio features for tracking: log-mel patches of the mix at each frame's time, with one
loudness reference for the whole clip (so that loud and quiet moments stay distinguishable, and a
frame's patch does not depend on which other frames are asked for at the same time)."""

from __future__ import annotations

import numpy as np


def clip_reference(y: np.ndarray, sr: int, *, window_s: float = 0.03) -> float:
    """The largest mel-band power of any 30 ms window of the clip (the 0 dB of its patches)."""
    from mov3d.acoustics.spectrogram import N_MELS, _mel_power_at

    y = np.asarray(y, np.float32)
    if y.size == 0 or not np.any(y):
        return 1.0
    win = int(round(window_s * sr))
    n_fft = 1 << int(np.ceil(np.log2(win)))
    centres = np.arange(win // 2, len(y), max(win // 2, 1))
    best = 0.0
    for chunk in np.array_split(centres, max(1, len(centres) // 4096)):
        power = _mel_power_at(y, chunk, sr=sr, win_length=win, n_fft=n_fft, n_mels=N_MELS, fmin=0.0, fmax=None)
        best = max(best, float(power.max()))
    return best or 1.0


def patches_at(y: np.ndarray | None, sr: int, times_s, ref: float) -> np.ndarray:
    """(F, 64, 25) float32 patches at ``times_s``; zeros when there is no audio."""
    from mov3d.acoustics.spectrogram import N_MELS, N_STEPS, frame_patches

    times = np.asarray(times_s, np.float64)
    if y is None or len(y) == 0:
        return np.zeros((len(times), N_MELS, N_STEPS), np.float32)
    return frame_patches(y, times, sr=sr, ref=ref).astype(np.float32)
