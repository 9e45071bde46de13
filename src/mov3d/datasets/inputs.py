"""One input spec, and one way to turn (frames, boxes, audio) into 3D-MOV's inputs.

:class:`InputSpec` is every setting that shapes what the network sees: crop size and channels, the
sample rate, the mel settings, the per-frame window and its overlap, and the loudness reference (and
the frame its target voxels are in). It is
stored in every checkpoint and hashed into the preprocessing cache key, so the dataset cache, the
trainer and ``mov3d reconstruct`` make the same arrays from the same video, and a change of settings
makes a new cache instead of reusing stale arrays.

The pieces, each used by every path:

- :func:`crop_input`: one frame's object crop — the box (rounded to pixels) padded to a square around
  its centre (black outside the frame), resized to ``crop_size``², grayscale in [0, 1], quantized to
  8 bits (the cache stores uint8; inference rounds the same way).
- :func:`frame_audio`: one log-mel patch (``n_mels`` × ``n_steps``) per frame time, of the signal
  resampled to ``sr``, with one loudness reference (``loudness_ref``), rounded to float16 (as cached).
- :func:`object_inputs`: both, for a track held in memory; the streaming reader of
  :mod:`mov3d.tracking.inputs` calls the same two functions frame by frame.
- :func:`view_input`, :func:`hit_input`: single-view samples (a rendered view, a whole impact clip).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, fields

import numpy as np

from mov3d.errors import MovError, ParameterError
from mov3d.shapes.grid import TARGET_FRAMES

LOUDNESS_REFS = ("clip", "frames")


@dataclass(frozen=True)
class InputSpec:
    """What the network's inputs are made of (the paper's settings by default); each field's
    docstring says what it sets."""

    crop_size: int = 84
    """Crops and views are ``crop_size``² pixels (the paper: 84)."""
    channels: int = 1
    """1: grayscale (ITU-R 601 luma), the only layout implemented so far."""
    sr: int = 44100
    """Audio is resampled to this rate, Hz (44.1 kHz, as the data is made)."""
    n_mels: int = 64
    """Mel bands of a patch (the paper's 64 × 25 patches)."""
    n_steps: int = 25
    """STFT windows of a patch."""
    window_s: float = 0.03
    """A frame's patch: windows of ``window_s`` seconds, centred on the frame's time (the paper: 0.03)."""
    overlap: float = 0.25
    """The windows step by ``(1 - overlap) window_s`` (the paper: 25% overlap)."""
    fmin: float = 0.0
    """Lowest mel band edge, Hz."""
    fmax: float | None = None
    """Highest mel band edge, Hz (None: sr / 2)."""
    top_db: float = 80.0
    """Dynamic range mapped to [0, 1]."""
    loudness_ref: str = "clip"
    """The 0 dB of a signal's patches — ``"clip"``: the loudest mel bin of any ``window_s`` window of
    the whole signal (on a half-window grid), so a frame's patch does not depend on which frames are
    asked for; ``"frames"``: the loudest bin of the patches at every frame of the video (what models
    saved before the spec existed were trained with)."""
    target_frame: str = "canonical"
    """The frame the target voxels are asked for in (:func:`mov3d.shapes.grid.to_frame`) —
    ``"canonical"``: the shape's own frame (the generator's or the mesh file's: z up, as the paper's
    canonical pose); ``"extents"``: its axes reordered so that its extents descend (x longest, z
    shortest), a frame a video of an object of any kind determines, where "up" needs the category.
    Not an input, but made in the same place as the inputs for training and ``reconstruct``; it is
    applied when an item is read, so it is not part of the cache key."""

    def __post_init__(self) -> None:
        if not isinstance(self.crop_size, int) or not 16 <= self.crop_size <= 512:
            raise ParameterError(f"crop_size must be an integer in [16, 512], got {self.crop_size!r}")
        if self.channels != 1:
            raise ParameterError(f"only grayscale crops (channels=1) are implemented, got {self.channels!r}")
        if not isinstance(self.sr, int) or not 8000 <= self.sr <= 192000:
            raise ParameterError(f"sr must be an integer in [8000, 192000] Hz, got {self.sr!r}")
        if not 1 <= self.n_mels <= self.crop_size or not 1 <= self.n_steps <= self.crop_size:
            raise ParameterError(f"a {self.n_mels}x{self.n_steps} patch does not fit a {self.crop_size}² image")
        if not 0 <= self.overlap < 1 or not self.window_s * self.sr >= 16 or not self.top_db > 0:
            raise ParameterError("overlap must be in [0, 1), window_s at least 16 samples and top_db positive")
        if self.loudness_ref not in LOUDNESS_REFS:
            raise ParameterError(f"loudness_ref must be one of {', '.join(LOUDNESS_REFS)}, got {self.loudness_ref!r}")
        if self.target_frame not in TARGET_FRAMES:
            raise ParameterError(f"target_frame must be one of {', '.join(TARGET_FRAMES)}, got {self.target_frame!r}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> InputSpec:
        """The spec from a checkpoint's or config's dict; unknown keys are an error, missing ones default."""
        if not isinstance(values, dict):
            raise MovError(f"an input spec must be a mapping, got {type(values).__name__}")
        from mov3d.config import config_from_dict

        unknown = set(values) - {f.name for f in fields(cls)}
        if unknown:
            raise MovError(f"unknown input spec field(s) {', '.join(sorted(map(str, unknown)))}; known: "
                           f"{', '.join(f.name for f in fields(cls))}")
        return config_from_dict(cls, values)  # each field of its type (finite numbers), then the ranges

    def key(self) -> str:
        """A short hash of every field that shapes the inputs: all but ``target_frame``, which is applied
        when an item is read (the preprocessing cache keys on the same fields, with the frame written as
        canonical so that caches made before keep their keys: ``datasets.preprocess._cache_inputs``)."""
        return hashlib.sha256(json.dumps(self.inputs_dict(), sort_keys=True).encode()).hexdigest()[:12]

    def inputs_dict(self) -> dict:
        """:meth:`to_dict` less ``target_frame``: what the network sees (a checkpoint another target
        frame was trained for can start a run on the same inputs, ``mov3d train --init``)."""
        values = self.to_dict()
        values.pop("target_frame")
        return values


# What checkpoints saved before the spec existed were trained with (datasets/preprocess.py of then).
LEGACY_INPUT_SPEC = InputSpec(loudness_ref="frames")


def to_gray(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 -> (H, W) float32 in [0, 1] (ITU-R 601 luma)."""
    return (np.asarray(rgb, np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)) / 255.0


def crop_square(gray: np.ndarray, box, size: int) -> np.ndarray:
    """Crop ``box = [x0, y0, x1, y1]`` (integer pixels, end exclusive) from a (H, W) image, padded to a
    square around the box centre (outside the frame is 0), resized to (size, size), float32 in
    [0, 1]. An empty box gives zeros."""
    from PIL import Image

    x0, y0, x1, y1 = (int(v) for v in box)
    if x1 <= x0 or y1 <= y0:
        return np.zeros((size, size), np.float32)
    side = max(x1 - x0, y1 - y0)
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    sx0, sy0 = int(np.floor(cx - side / 2)), int(np.floor(cy - side / 2))
    h, w = gray.shape
    square = np.zeros((side, side), np.float32)
    ix0, iy0 = max(sx0, 0), max(sy0, 0)
    ix1, iy1 = min(sx0 + side, w), min(sy0 + side, h)
    square[iy0 - sy0:iy1 - sy0, ix0 - sx0:ix1 - sx0] = gray[iy0:iy1, ix0:ix1]
    img = Image.fromarray(square, mode="F").resize((size, size), Image.BILINEAR)
    return np.clip(np.asarray(img, np.float32), 0.0, 1.0)


def crops_to_uint8(crops: np.ndarray) -> np.ndarray:
    """Crops in [0, 1] -> uint8 levels (how the cache stores them)."""
    return np.round(np.clip(crops, 0.0, 1.0) * 255).astype(np.uint8)


def crops_from_uint8(levels: np.ndarray) -> np.ndarray:
    """uint8 levels -> float32 crops in [0, 1] (what the network sees)."""
    return np.asarray(levels).astype(np.float32) / 255.0


def crop_input(gray: np.ndarray, box, spec: InputSpec) -> np.ndarray:
    """One frame's crop for the network: (crop_size, crop_size) float32 on the 8-bit grid.

    Args:
        gray: (H, W) float32 frame in [0, 1] (:func:`to_gray`).
        box: [x0, y0, x1, y1] in pixels; rounded to the nearest pixel.
    """
    return crops_from_uint8(crops_to_uint8(crop_square(gray, np.round(np.asarray(box, np.float64)), spec.crop_size)))


def resampled(y: np.ndarray, sr: int, spec: InputSpec) -> np.ndarray:
    """Mono float audio at ``sr`` Hz resampled to ``spec.sr`` (polyphase; the samples unchanged when
    the rates are equal)."""
    y = np.asarray(y)
    if not np.issubdtype(y.dtype, np.floating):
        y = y.astype(np.float32)
    if int(sr) == spec.sr:
        return y
    from math import gcd

    from scipy.signal import resample_poly

    g = gcd(int(sr), spec.sr)
    return resample_poly(y, spec.sr // g, int(sr) // g).astype(y.dtype)


def clip_reference(y: np.ndarray, spec: InputSpec) -> float:
    """The largest mel-band power of any ``window_s`` window of ``y`` (at ``spec.sr``; windows on a
    half-window grid): the 0 dB of a ``"clip"`` spec. 1.0 for silence."""
    from mov3d.acoustics.spectrogram import _mel_power_at

    y = np.asarray(y, np.float64)
    if y.size == 0 or not np.any(y):
        return 1.0
    win = int(round(spec.window_s * spec.sr))
    n_fft = 1 << int(np.ceil(np.log2(win)))
    centres = np.arange(win // 2, len(y), max(win // 2, 1))
    best = 0.0
    for chunk in np.array_split(centres, max(1, len(centres) // 4096)):
        power = _mel_power_at(y, chunk, sr=spec.sr, win_length=win, n_fft=n_fft, n_mels=spec.n_mels, fmin=spec.fmin,
                              fmax=spec.fmax)
        best = max(best, float(power.max()))
    return best or 1.0


def _patches(y: np.ndarray, times_s: np.ndarray, spec: InputSpec, ref: float | None) -> np.ndarray:
    from mov3d.acoustics.spectrogram import frame_patches

    return frame_patches(y, np.asarray(times_s, np.float64), sr=spec.sr, window_s=spec.window_s, overlap=spec.overlap,
                         n_mels=spec.n_mels, n_steps=spec.n_steps, fmin=spec.fmin, fmax=spec.fmax,
                         top_db=spec.top_db, ref=ref)


def loudness_reference(y: np.ndarray, spec: InputSpec, video_times_s: np.ndarray) -> float:
    """The 0 dB of ``y``'s patches under ``spec.loudness_ref`` (``y`` already at ``spec.sr``);
    ``video_times_s``: the time of every frame of the video (used by ``"frames"``)."""
    if spec.loudness_ref == "clip":
        return clip_reference(y, spec)
    from mov3d.acoustics.spectrogram import _mel_power_at

    win = int(round(spec.window_s * spec.sr))
    hop = win * (1 - spec.overlap)
    offsets = (np.arange(spec.n_steps) - (spec.n_steps - 1) / 2) * hop
    centres = (np.asarray(video_times_s, np.float64)[:, None] * spec.sr + offsets[None, :]).ravel()
    if not centres.size:
        return 1.0
    n_fft = 1 << int(np.ceil(np.log2(win)))
    power = _mel_power_at(np.asarray(y, np.float64), centres, sr=spec.sr, win_length=win, n_fft=n_fft,
                          n_mels=spec.n_mels, fmin=spec.fmin, fmax=spec.fmax)
    return float(power.max())


def frame_audio(audio: tuple[np.ndarray, int] | None, times_s, spec: InputSpec, *,
                video_times_s=None) -> np.ndarray:
    """Per-frame log-mel patches for the network.

    Args:
        audio: ``(signal, sr)``: mono float audio [shape=(n_samples,)] at any rate; None: silence.
        times_s: (F,) the frames' times, seconds.
        video_times_s: (T,) the time of every frame of the video (the ``"frames"`` loudness
            reference); default ``times_s``.

    Returns:
        float32 [shape=(F, n_mels, n_steps)] in [0, 1], on the float16 grid (as cached).
    """
    times = np.asarray(times_s, np.float64)
    if audio is None or len(audio[0]) == 0:
        return np.zeros((len(times), spec.n_mels, spec.n_steps), np.float32)
    y = resampled(audio[0], audio[1], spec)
    ref = loudness_reference(y, spec, times if video_times_s is None else video_times_s)
    return _patches(y, times, spec, ref).astype(np.float16).astype(np.float32)


def object_inputs(frames: np.ndarray, boxes, times_s, audio: tuple[np.ndarray, int] | None, spec: InputSpec, *,
                  video_times_s=None) -> tuple[np.ndarray, np.ndarray]:
    """One object's network inputs from frames held in memory.

    Args:
        frames: (F, H, W) float32 grayscale frames in [0, 1], the object's frames in order.
        boxes: (F, 4) its box in each, pixels.
        times_s: (F,) their times, seconds.
        audio: ``(signal, sr)`` — the object's own sound, or the mix — or None.
        video_times_s: every frame's time in the video (see :func:`frame_audio`).

    Returns:
        crops (F, crop_size, crop_size) float32 and patches (F, n_mels, n_steps) float32, both in [0, 1].
    """
    boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
    if len(boxes) != len(frames) or len(np.asarray(times_s)) != len(frames):
        raise MovError(f"{len(frames)} frames need as many boxes and times, got {len(boxes)} and {len(times_s)}")
    size = spec.crop_size
    crops = np.stack([crop_input(f, b, spec) for f, b in zip(frames, boxes, strict=True)]) if len(frames) else (
        np.zeros((0, size, size), np.float32))
    return crops, frame_audio(audio, times_s, spec, video_times_s=video_times_s)


def view_input(image, spec: InputSpec) -> np.ndarray:
    """A rendered view (a PIL image) as (crop_size, crop_size) uint8 grayscale (bilinear resize)."""
    from PIL import Image

    return np.asarray(image.convert("L").resize((spec.crop_size, spec.crop_size), Image.BILINEAR), np.uint8)


def hit_input(y: np.ndarray, sr: int, spec: InputSpec) -> np.ndarray:
    """One patch for a whole impact clip (single-view data; its own maximum is 0 dB), float16
    [shape=(n_mels, n_steps)]."""
    from mov3d.acoustics.spectrogram import clip_patch

    return clip_patch(resampled(y, sr, spec), sr=spec.sr, n_mels=spec.n_mels, n_steps=spec.n_steps,
                      overlap=spec.overlap, fmin=spec.fmin, fmax=spec.fmax, top_db=spec.top_db).astype(np.float16)
