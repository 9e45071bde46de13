"""Log-mel spectrogram patches for the network, and spectrogram pictures for people.

Conventions are librosa's: a periodic Hann window (``scipy.signal.get_window("hann", N, fftbins=True)``'s
numbers, :func:`hann`), the power spectrum ``|X|²`` of an ``n_fft``-point FFT, Slaney mel filters
(``librosa.filters.mel``'s numbers, :func:`mel_filters`), decibels ``10 log10(S / ref)``. Both are made
here in numpy, so that making a patch imports neither scipy.signal nor librosa (~2 s at a process's
first patch). Patches are then mapped to [0, 1]: ``(dB + top_db) / top_db`` clipped, so silence (and
the zero padding to the image size) is 0 and the loudest bin of the reference is 1.

Two patch layouts (the paper's Section III-B):

- :func:`clip_patch`: one patch for a whole clip (single-view data: a 3 s impact sound), 25 STFT
  windows with 25% overlap spanning the clip.
- :func:`frame_patches`: one patch per video frame. Each column is an STFT of a 0.03 s window; the 25
  columns step by 0.0225 s (25% overlap) and are centred on the frame's time, so each patch holds the
  sound around its frame (0.57 s of context) and patches are aligned to frame times exactly.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

import numpy as np

from mov3d.errors import ParameterError

N_MELS = 64
N_STEPS = 25
IMAGE_SIZE = 84


def _check_signal(y: np.ndarray, sr: int) -> np.ndarray:
    y = np.asarray(y)
    if y.ndim != 1:
        raise ParameterError(f"audio must be mono, shape (n_samples,), got {y.shape}")
    if not np.issubdtype(y.dtype, np.floating):
        raise ParameterError(f"audio must be floating point, got {y.dtype}")
    if not np.all(np.isfinite(y)):
        raise ParameterError("audio contains NaN or infinite samples")
    if not isinstance(sr, int | np.integer) or sr <= 0:
        raise ParameterError(f"sr must be a positive integer (Hz), got {sr!r}")
    return y.astype(np.float64)


_F_SP = 200.0 / 3  # Slaney's mel scale: linear below 1 kHz (3 mels per 200 Hz), logarithmic above
_MIN_LOG_HZ, _LOG_STEP = 1000.0, np.log(6.4) / 27.0
_MIN_LOG_MEL = _MIN_LOG_HZ / _F_SP


def hz_to_mel(f):
    """Slaney's (the Auditory Toolbox's) mel scale, as ``librosa.hz_to_mel(f, htk=False)``."""
    f = np.asarray(f, np.float64)
    return np.where(f >= _MIN_LOG_HZ, _MIN_LOG_MEL + np.log(np.maximum(f, 1e-300) / _MIN_LOG_HZ) / _LOG_STEP,
                    f / _F_SP)


def mel_to_hz(m):
    """The inverse of :func:`hz_to_mel`."""
    m = np.asarray(m, np.float64)
    return np.where(m >= _MIN_LOG_MEL, _MIN_LOG_HZ * np.exp(_LOG_STEP * (m - _MIN_LOG_MEL)), _F_SP * m)


def hann(n: int) -> np.ndarray:
    """The periodic Hann window of ``n`` samples, as ``scipy.signal.get_window("hann", n, fftbins=True)``."""
    if n <= 1:
        return np.ones(n)
    return (0.5 + 0.5 * np.cos(np.linspace(-np.pi, np.pi, n + 1)))[:n]


@functools.lru_cache(maxsize=16)
def mel_filters(sr: int, n_fft: int, n_mels: int, fmin: float = 0.0, fmax: float | None = None) -> np.ndarray:
    """(n_mels, 1 + n_fft // 2) float32 triangular filters on Slaney's mel scale with Slaney's area
    normalisation: the same numbers as ``librosa.filters.mel`` (its defaults), in numpy alone, so that
    a process need not import librosa (and compile its numba code, ~1.2 s) to make a patch."""
    fmax = float(sr) / 2 if fmax is None else float(fmax)
    fft_hz = np.fft.rfftfreq(n=n_fft, d=1.0 / sr)
    mel_hz = mel_to_hz(np.linspace(float(hz_to_mel(fmin)), float(hz_to_mel(fmax)), n_mels + 2))
    fdiff = np.diff(mel_hz)
    ramps = np.subtract.outer(mel_hz, fft_hz)
    weights = np.zeros((n_mels, len(fft_hz)), np.float32)
    for i in range(n_mels):
        weights[i] = np.maximum(0, np.minimum(-ramps[i] / fdiff[i], ramps[i + 2] / fdiff[i + 1]))
    weights *= (2.0 / (mel_hz[2:n_mels + 2] - mel_hz[:n_mels]))[:, None]
    weights.setflags(write=False)
    return weights


def _mel_power_at(y: np.ndarray, centres: np.ndarray, *, sr: int, win_length: int, n_fft: int, n_mels: int,
                  fmin: float, fmax: float | None) -> np.ndarray:
    """Mel power of Hann windows centred on sample positions ``centres`` (M,) -> (n_mels, M).
    Samples outside the signal are zeros."""
    window = hann(win_length)
    starts = np.round(np.asarray(centres, dtype=np.float64) - win_length / 2).astype(np.int64)
    # the signal with zeros around it wide enough for every window: a window is then one slice of it
    lo = int(max(0, -starts.min())) if len(starts) else 0
    hi = int(max(0, starts.max() + win_length - len(y))) if len(starts) else 0
    padded = np.concatenate([np.zeros(lo), np.asarray(y, np.float64), np.zeros(hi)])
    frames = np.lib.stride_tricks.sliding_window_view(padded, win_length)[starts + lo] * window
    spectrum = np.fft.rfft(frames, n=n_fft, axis=1)  # (M, 1 + n_fft/2)
    power = spectrum.real ** 2 + spectrum.imag ** 2
    mel = mel_filters(int(sr), int(n_fft), int(n_mels), float(fmin), None if fmax is None else float(fmax))
    return mel @ power.T


def to_unit_db(mel_power: np.ndarray, *, ref: float, top_db: float = 80.0, amin: float = 1e-10) -> np.ndarray:
    """``(10 log10(max(S, amin) / ref) + top_db) / top_db`` clipped to [0, 1]; a silent reference
    (``ref <= amin``: nothing sounds) maps everything to 0, silence, not to the loudest value."""
    if not ref > amin:
        return np.zeros(np.shape(mel_power))
    db = 10.0 * np.log10(np.maximum(mel_power, amin) / ref)
    return np.clip((db + top_db) / top_db, 0.0, 1.0)


def clip_patch(y: np.ndarray, *, sr: int = 44100, n_mels: int = N_MELS, n_steps: int = N_STEPS,
               overlap: float = 0.25, fmin: float = 0.0, fmax: float | None = None, top_db: float = 80.0,
               ref: float | None = None) -> np.ndarray:
    """One log-mel patch for a whole clip.

    The ``n_steps`` windows of length ``w`` and hop ``(1 - overlap) w`` tile the clip exactly:
    ``w = len(y) / (1 + (n_steps - 1)(1 - overlap))``.

    Args:
        y: mono audio [shape=(n_samples,)].
        ref: power mapped to 1 (default: the patch's maximum).

    Returns:
        float32 [shape=(n_mels, n_steps)] in [0, 1].
    """
    y = _check_signal(y, sr)
    if not 0 <= overlap < 1:
        raise ParameterError(f"overlap must be in [0, 1), got {overlap!r}")
    win = int(round(len(y) / (1 + (n_steps - 1) * (1 - overlap))))
    if win < 16:
        raise ParameterError(f"the clip ({len(y)} samples) is too short for {n_steps} windows")
    hop = win * (1 - overlap)
    centres = win / 2 + hop * np.arange(n_steps)
    n_fft = 1 << int(np.ceil(np.log2(win)))
    power = _mel_power_at(y, centres, sr=sr, win_length=win, n_fft=n_fft, n_mels=n_mels, fmin=fmin, fmax=fmax)
    return to_unit_db(power, ref=power.max() if ref is None else ref, top_db=top_db).astype(np.float32)


def frame_patches(y: np.ndarray, frame_times_s: np.ndarray, *, sr: int = 44100, window_s: float = 0.03,
                  overlap: float = 0.25, n_mels: int = N_MELS, n_steps: int = N_STEPS, fmin: float = 0.0,
                  fmax: float | None = None, top_db: float = 80.0, ref: float | None = None) -> np.ndarray:
    """One log-mel patch per video frame, centred on the frame's time.

    Args:
        y: mono audio [shape=(n_samples,)].
        frame_times_s: (F,) frame times in seconds (from the video's timestamps).
        window_s: STFT window length (the paper: 0.03 s); columns step by ``(1 - overlap) window_s``.
        ref: power mapped to 1 (default: the maximum over all patches of this call, so relative
            loudness between frames is kept).

    Returns:
        float32 [shape=(F, n_mels, n_steps)] in [0, 1].
    """
    y = _check_signal(y, sr)
    times = np.asarray(frame_times_s, dtype=np.float64)
    if times.ndim != 1 or not np.all(np.isfinite(times)):
        raise ParameterError("frame_times_s must be a 1-D array of finite times")
    if not 0 <= overlap < 1:
        raise ParameterError(f"overlap must be in [0, 1), got {overlap!r}")
    win = int(round(window_s * sr))
    if win < 16:
        raise ParameterError(f"window_s={window_s} is too short at sr={sr}")
    hop = win * (1 - overlap)
    offsets = (np.arange(n_steps) - (n_steps - 1) / 2) * hop
    centres = (times[:, None] * sr + offsets[None, :]).ravel()
    n_fft = 1 << int(np.ceil(np.log2(win)))
    power = _mel_power_at(y, centres, sr=sr, win_length=win, n_fft=n_fft, n_mels=n_mels, fmin=fmin, fmax=fmax)
    power = power.reshape(n_mels, len(times), n_steps).transpose(1, 0, 2)
    reference = (power.max() if power.size else 1.0) if ref is None else ref
    return to_unit_db(power, ref=reference, top_db=top_db).astype(np.float32)


def pad_to_image(patch: np.ndarray, size: int = IMAGE_SIZE) -> np.ndarray:
    """Zero-pad a patch (..., H, W) at the bottom and right to (..., size, size), so that audio and
    images share an encoder's input shape."""
    patch = np.asarray(patch)
    h, w = patch.shape[-2:]
    if h > size or w > size:
        raise ParameterError(f"patch {h}x{w} is larger than the image size {size}")
    pad = [(0, 0)] * (patch.ndim - 2) + [(0, size - h), (0, size - w)]
    return np.pad(patch, pad)


def mel_spectrogram(y: np.ndarray, *, sr: int = 44100, n_fft: int = 2048, hop_length: int = 512,
                    n_mels: int = 128, chunk: int = 1024) -> np.ndarray:
    """Mel power spectrogram of ``n_fft``-sample Hann frames centred every ``hop_length`` samples (the
    first on sample 0, zeros outside the signal): ``librosa.feature.melspectrogram``'s defaults
    (``center=True``, constant padding, power 2, Slaney mel) in numpy alone.

    Returns:
        float64 [shape=(n_mels, 1 + len(y) // hop_length)].
    """
    y = _check_signal(y, sr)
    if hop_length < 1 or n_fft < 2:
        raise ParameterError(f"hop_length must be >= 1 and n_fft >= 2, got {hop_length}, {n_fft}")
    centres = np.arange(1 + len(y) // hop_length, dtype=np.float64) * hop_length
    parts = [_mel_power_at(y, centres[i:i + chunk], sr=sr, win_length=n_fft, n_fft=n_fft, n_mels=n_mels,
                           fmin=0.0, fmax=None) for i in range(0, len(centres), chunk)]  # bounded memory
    return np.concatenate(parts, axis=1)


def power_to_db(power: np.ndarray, *, ref: float = 1.0, amin: float = 1e-10,
                top_db: float | None = 80.0) -> np.ndarray:
    """``10 log10(max(S, amin) / ref)``, floored ``top_db`` below its maximum (librosa's
    ``power_to_db``; pass ``ref=power.max()`` for its ``ref=np.max``)."""
    db = 10.0 * np.log10(np.maximum(power, amin)) - 10.0 * np.log10(max(float(ref), amin))
    if top_db is not None and db.size:
        db = np.maximum(db, db.max() - top_db)
    return db


def draw_mel(ax, y: np.ndarray, *, sr: int = 44100, n_mels: int = 128, hop_length: int = 512):
    """Draw a log-mel spectrogram (dB against the loudest bin, 80 dB range) on a matplotlib axis,
    time in seconds, frequency in Hz on a mel-spaced axis; returns the image for a colour bar."""
    power = mel_spectrogram(y, sr=sr, hop_length=hop_length, n_mels=n_mels)
    db = power_to_db(power, ref=power.max() if power.size else 1.0)
    t_edges = (np.arange(db.shape[1] + 1) - 0.5) * hop_length / sr
    m_edges = np.linspace(0.0, float(hz_to_mel(sr / 2)), n_mels + 1)  # band edges, evenly in mels
    img = ax.pcolormesh(t_edges, m_edges, db, cmap="magma", shading="flat", rasterized=True)
    ax.set_xlim(0.0, len(y) / sr)
    ticks = np.array([0, 250, 500, 1000, 2000, 4000, 8000, 16000, 32000], float)
    ticks = ticks[ticks <= sr / 2]
    ax.set_yticks(hz_to_mel(ticks), [f"{t / 1000:g}k" if t >= 1000 else f"{t:g}" for t in ticks])
    ax.set_ylim(0.0, m_edges[-1])
    return img


# a perceptual dark-to-light ramp like matplotlib's "magma" (anchors at 0, 1/4, 1/2, 3/4, 1)
_RAMP = np.array([[0, 0, 4], [81, 18, 124], [183, 55, 121], [252, 137, 97], [252, 253, 191]], float)


def colour_ramp(values: np.ndarray) -> np.ndarray:
    """Values in [0, 1] (clipped) -> uint8 RGB along a dark purple-orange-light yellow ramp."""
    v = np.clip(np.asarray(values, float), 0.0, 1.0) * (len(_RAMP) - 1)
    lo = np.minimum(np.floor(v).astype(int), len(_RAMP) - 2)
    w = (v - lo)[..., None]
    return np.round((1 - w) * _RAMP[lo] + w * _RAMP[lo + 1]).astype(np.uint8)


def save_spectrogram_png(path: str | os.PathLike, y: np.ndarray, *, sr: int = 44100, title: str = "",
                         markers_s: list[float] | None = None, n_mels: int = 128, hop_length: int = 512,
                         size: tuple[int, int] = (800, 400)) -> Path:
    """A labelled log-mel spectrogram as PNG: time in s along the bottom, frequency in Hz on a
    mel-spaced axis, colour in dB against the loudest bin (80 dB range, with its scale on the right),
    optional dashed vertical markers (impact times). Drawn with Pillow: importing matplotlib and
    drawing a figure cost ~0.7 s of ``mov3d reconstruct``'s cold start and ~0.13 s a picture."""
    from PIL import Image, ImageDraw

    from mov3d.fileio import atomic_file

    y = _check_signal(y, sr)
    width, height = size
    left, right, top, bottom = 64, 78, 30 if title else 12, 44
    pw, ph = width - left - right, height - top - bottom
    if pw < 16 or ph < 16:
        raise ParameterError(f"size {size} leaves no room for the spectrogram")
    power = mel_spectrogram(y, sr=sr, hop_length=hop_length, n_mels=n_mels)
    db = power_to_db(power, ref=power.max() if power.size else 1.0)  # 0 at the loudest, down to -80
    duration = len(y) / sr
    # each plot column at its time, each row at its mel band (low frequencies at the bottom)
    col_t = (np.arange(pw) + 0.5) / pw * duration
    frames = np.clip(np.round(col_t * sr / hop_length).astype(int), 0, max(db.shape[1] - 1, 0))
    rows = np.clip(((ph - 1 - np.arange(ph)) + 0.5) / ph * n_mels, 0, n_mels - 1).astype(int)
    image = Image.new("RGB", size, "white")
    if db.size:
        image.paste(Image.fromarray(colour_ramp((db[rows][:, frames] + 80.0) / 80.0)), (left, top))
    draw = ImageDraw.Draw(image)
    draw.rectangle([left - 1, top - 1, left + pw, top + ph], outline="black")
    mel_top = float(hz_to_mel(sr / 2))
    for hz in (0, 250, 500, 1000, 2000, 4000, 8000, 16000):
        if hz > sr / 2:
            break
        yy = top + ph - 1 - float(hz_to_mel(hz)) / mel_top * (ph - 1)
        draw.line([left - 5, yy, left - 1, yy], fill="black")
        label = f"{hz / 1000:g}k" if hz >= 1000 else f"{hz}"
        draw.text((left - 8, yy), label, fill="black", anchor="rm")
    step = next(s for s in (0.1, 0.2, 0.25, 0.5, 1, 2, 5, 10, 30, 60, 300) if duration / s <= 10)
    for k in range(int(duration / step + 1e-9) + 1):
        xx = left + k * step / max(duration, 1e-9) * (pw - 1)
        draw.line([xx, top + ph, xx, top + ph + 4], fill="black")
        draw.text((xx, top + ph + 6), f"{k * step:g}", fill="black", anchor="mt")
    draw.text((left + pw / 2, height - 6), "time (s)", fill="black", anchor="md")
    draw.text((4, top + ph / 2), "Hz", fill="black", anchor="lm")
    for t in markers_s or []:
        if 0 <= t <= duration:
            xx = left + t / max(duration, 1e-9) * (pw - 1)
            for y0 in range(top, top + ph, 8):
                draw.line([xx, y0, xx, min(y0 + 4, top + ph - 1)], fill=(0, 255, 255))
    # the colour scale: 0 dB at the top, -80 dB at the bottom
    bx = left + pw + 12
    ramp = colour_ramp(np.linspace(1, 0, ph))[:, None, :].repeat(12, axis=1)
    image.paste(Image.fromarray(ramp), (bx, top))
    draw.rectangle([bx - 1, top - 1, bx + 12, top + ph], outline="black")
    for dbv in (0, -20, -40, -60, -80):
        yy = top + (-dbv / 80.0) * (ph - 1)
        draw.text((bx + 16, yy), f"{dbv:+d} dB", fill="black", anchor="lm")
    if title:
        draw.text((left + pw / 2, 8), title, fill="black", anchor="mt")
    path = Path(path)
    with atomic_file(path) as tmp:
        image.save(tmp, format="PNG", compress_level=1)  # ~4× faster than level 6, files ~10% larger
    return path
