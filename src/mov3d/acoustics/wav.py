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


SOURCE_SUFFIXES = (".flac", ".wav")  # a scene's per-object sources: FLAC since generator 5, float WAV before
_GAIN_TAG = "mov3d-gain="


def write_source(path: str | os.PathLike, y: np.ndarray, sr: int) -> float:
    """Write a scene's source as 24-bit FLAC, scaled by a power-of-two gain ``g`` >= its peak (stored
    in the file's comment tag and undone by :func:`read_wav`), atomically; returns ``g``. Lossless
    compression of 24-bit samples: every sample comes back within ``g * 2**-24`` of ``y`` (3-8x
    smaller than float32 WAV for modal sounds)."""
    import soundfile as sf

    from mov3d.fileio import atomic_file

    y = np.asarray(y, np.float64).reshape(-1)
    if not np.all(np.isfinite(y)):
        raise ParameterError("a source must be finite")
    peak = float(np.abs(y).max(initial=0.0))
    gain = float(2.0 ** np.ceil(np.log2(peak))) if peak > 0 else 1.0
    if peak >= gain * (1 - 2.0**-23):  # the largest 24-bit sample is 1 - 2^-23: leave room
        gain *= 2.0
    with atomic_file(path) as tmp:
        with sf.SoundFile(str(tmp), "w", int(sr), 1, subtype="PCM_24", format="FLAC") as f:
            f.comment = f"{_GAIN_TAG}{gain!r}"
            f.write(y / gain)
    return gain


def source_file(sample: str | os.PathLike, name: str):
    """The file of source ``name`` in a scene sample (``sources/NAME.flac``, or ``.wav`` for samples
    made before generator 5), or None."""
    from pathlib import Path

    for suffix in SOURCE_SUFFIXES:
        path = Path(sample) / "sources" / f"{name}{suffix}"
        if path.is_file():
            return path
    return None


MAX_SECONDS = 3600.0  # an hour of audio: larger files are refused before they are read
SAMPLE_RATES_HZ = (1000, 768000)


def read_wav(path: str | os.PathLike) -> tuple[np.ndarray, int]:
    """Read any audio file soundfile reads (WAV, FLAC, ...), as float32 mono (channels averaged) and its
    sample rate; a source written by :func:`write_source` comes back at its true level.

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
        with sf.SoundFile(str(path)) as f:
            comment = f.comment if f.format == "FLAC" else ""
            y = f.read(dtype="float32", always_2d=True)
            sr = f.samplerate
    except (RuntimeError, sf.LibsndfileError, TypeError, ValueError) as exc:
        raise MovError(f"{path}: not a readable audio file ({exc})") from None
    if comment.startswith(_GAIN_TAG):  # a mov3d source: undo its power-of-two gain
        try:
            gain = float(comment[len(_GAIN_TAG):])
        except ValueError:
            gain = float("nan")
        if not (np.isfinite(gain) and 0 < gain < 2.0**64):
            raise MovError(f"{path}: bad gain tag {comment[:40]!r}")
        y = y * np.float32(gain)
    if not np.all(np.isfinite(y)):
        raise MovError(f"{path} holds NaN or infinite samples")
    return y.mean(axis=1), int(sr)
