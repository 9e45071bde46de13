"""Per-frame audio features for tracking: log-mel patches of the mix at each frame's time, with one
loudness reference for the whole clip (so that loud and quiet moments stay distinguishable, and a
frame's patch does not depend on which other frames are asked for at the same time). The settings
are the default :class:`~mov3d.datasets.inputs.InputSpec`'s (a ``"clip"`` reference)."""

from __future__ import annotations

import numpy as np

from mov3d.datasets.inputs import InputSpec

DETECTOR_SPEC = InputSpec(loudness_ref="clip")


def clip_reference(y: np.ndarray, sr: int) -> float:
    """The largest mel-band power of any 30 ms window of the clip (the 0 dB of its patches)."""
    from mov3d.datasets.inputs import clip_reference as reference
    from mov3d.datasets.inputs import resampled

    return reference(resampled(y, sr, DETECTOR_SPEC), DETECTOR_SPEC)


def patches_at(y: np.ndarray | None, sr: int, times_s, ref: float) -> np.ndarray:
    """(F, 64, 25) float32 patches at ``times_s``; zeros when there is no audio."""
    from mov3d.acoustics.spectrogram import N_MELS, N_STEPS, frame_patches

    times = np.asarray(times_s, np.float64)
    if y is None or len(y) == 0:
        return np.zeros((len(times), N_MELS, N_STEPS), np.float32)
    return frame_patches(y, times, sr=sr, ref=ref).astype(np.float32)
