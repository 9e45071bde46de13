"""Lossless audio files: 32-bit float WAV, written byte for byte reproducibly.

libsndfile (behind ``soundfile``) adds a PEAK chunk with a timestamp to float WAV files, so two
writes of the same samples differ; datasets must not. :func:`write_wav` writes the plain RIFF
layout (``fmt `` chunk, IEEE float format 3, then ``data``) that every reader understands.
"""

from __future__ import annotations

import os
import struct

import numpy as np

from mov3d.errors import MovError, ParameterError


def wav_bytes(y: np.ndarray, sr: int) -> bytes:
    """The bytes of a mono or (n, channels) float32 WAV file."""
    y = np.asarray(y, dtype="<f4")
    if y.ndim == 1:
        y = y[:, None]
    if y.ndim != 2:
        raise ParameterError(f"audio must be (n,) or (n, channels), got {y.shape}")
    if not isinstance(sr, int | np.integer) or sr <= 0:
        raise ParameterError(f"sr must be a positive integer, got {sr!r}")
    channels = y.shape[1]
    data = np.ascontiguousarray(y).tobytes()
    fmt = struct.pack("<HHIIHH", 3, channels, int(sr), int(sr) * 4 * channels, 4 * channels, 32)
    body = b"WAVE" + b"fmt " + struct.pack("<I", len(fmt)) + fmt + b"data" + struct.pack("<I", len(data)) + data
    return b"RIFF" + struct.pack("<I", len(body)) + body


def write_wav(path: str | os.PathLike, y: np.ndarray, sr: int) -> None:
    """Write float32 samples as WAV, atomically."""
    from mov3d.fileio import atomic_file

    with atomic_file(path) as tmp:
        tmp.write_bytes(wav_bytes(y, sr))


MAX_SECONDS = 3600.0  # an hour of audio: larger files are refused before they are read
SAMPLE_RATES_HZ = (1000, 768000)


def read_wav(path: str | os.PathLike) -> tuple[np.ndarray, int]:
    """Read any WAV soundfile reads, as float32 mono (channels averaged) and its sample rate.

    Refused with :class:`~mov3d.errors.MovError`: a path that is not a regular file (a folder, a FIFO
    that would block), an unreadable file, a sample rate outside 1 kHz - 768 kHz, more than an hour
    of audio, NaN or infinite samples."""
    from pathlib import Path

    import soundfile as sf

    if not Path(path).is_file():
        raise MovError(f"audio file not found (or not a regular file): {path}")
    try:
        info = sf.info(str(path))
        if not SAMPLE_RATES_HZ[0] <= info.samplerate <= SAMPLE_RATES_HZ[1]:
            raise MovError(f"{path}: sample rate {info.samplerate} Hz is not a sound's "
                           f"({SAMPLE_RATES_HZ[0]}-{SAMPLE_RATES_HZ[1]} Hz)")
        if info.frames > MAX_SECONDS * info.samplerate:
            raise MovError(f"{path}: {info.frames / info.samplerate:.0f} s of audio, more than {MAX_SECONDS:.0f} s")
        y, sr = sf.read(str(path), dtype="float32", always_2d=True)
    except (RuntimeError, sf.LibsndfileError, TypeError, ValueError) as exc:
        raise MovError(f"{path}: not a readable audio file ({exc})") from None
    if not np.all(np.isfinite(y)):
        raise MovError(f"{path} holds NaN or infinite samples")
    return y.mean(axis=1), int(sr)
