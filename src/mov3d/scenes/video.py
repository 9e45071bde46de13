"""Video files through PyAV: H.264 + AAC for people and for `mov3d reconstruct`.

AAC is lossy and pads its first frame, so training targets come from the WAV files; the AAC track
is for viewing (and for videos that mov3d did not make).
"""

from __future__ import annotations

import os

import numpy as np

from mov3d.errors import MovError


def write_video(path: str | os.PathLike, frames: np.ndarray, fps: int, audio: np.ndarray | None = None,
                sr: int = 44100, crf: int = 20, preset: str = "veryfast") -> None:
    """Write RGB frames (F, H, W, 3) uint8 as H.264 (yuv420p, x264's ``preset``) with optional mono float
    audio as AAC. H and W must be even (H.264 with 4:2:0 chroma)."""
    import av

    f, h, w, _ = frames.shape
    if h % 2 or w % 2:
        raise MovError(f"video size must be even for H.264, got {w}x{h}")
    with av.open(str(path), mode="w", format="mp4") as container:
        vs = container.add_stream("libx264", rate=fps, options={"crf": str(crf), "preset": preset})
        vs.width, vs.height, vs.pix_fmt = w, h, "yuv420p"
        vs.codec_context.thread_count = 1  # one thread: the same input gives the same bytes
        aus = add_audio_stream(container, sr) if audio is not None else None
        for img in frames:
            for packet in vs.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")):
                container.mux(packet)
        for packet in vs.encode():
            container.mux(packet)
        if aus is not None:
            mux_audio(container, aus, audio, sr)


def add_audio_stream(container, sr: int, bit_rate: int | None = None):
    """A mono AAC stream at ``sr`` in an output ``container`` (PyAV), at ``bit_rate`` bits per second (None: the
    encoder's default, as :func:`write_video` writes it)."""
    aus = container.add_stream("aac", rate=sr, layout="mono")
    if bit_rate:
        aus.bit_rate = bit_rate
    return aus


def mux_audio(container, stream, audio: np.ndarray, sr: int) -> None:
    """Mono float ``audio`` encoded into ``stream`` (:func:`add_audio_stream`) and muxed, flushed at the end;
    scaled to [-1, 1] where it peaks above 1 (AAC takes [-1, 1]; the WAV keeps the true level)."""
    import av

    samples = np.asarray(audio, dtype=np.float32)
    peak = float(np.abs(samples).max()) if samples.size else 0.0
    if peak > 1.0:
        samples = samples / peak
    chunk = 1024
    for start in range(0, len(samples), chunk):
        block = samples[start:start + chunk]
        frame = av.AudioFrame.from_ndarray(block[None, :], format="fltp", layout="mono")
        frame.sample_rate = sr
        frame.pts = start
        for packet in stream.encode(frame):
            container.mux(packet)
    for packet in stream.encode():
        container.mux(packet)


def probe_video(path: str | os.PathLike) -> dict:
    """Frame count, size, fps and audio stream facts of a video file (decodes the video)."""
    import av

    try:
        with av.open(str(path)) as container:
            vstreams = container.streams.video
            astreams = container.streams.audio
            info = {"frames": 0, "width": None, "height": None, "fps": None, "audio": bool(astreams),
                    "audio_rate": astreams[0].rate if astreams else None}
            if vstreams:
                vs = vstreams[0]
                info.update(width=vs.codec_context.width, height=vs.codec_context.height,
                            fps=float(vs.average_rate) if vs.average_rate else None)
                info["frames"] = sum(1 for _ in container.decode(video=0))
            return info
    except av.FFmpegError as exc:
        raise MovError(f"{path}: not a readable video ({exc})") from None


class VideoReader:
    """Stream any video PyAV decodes (mp4, mkv, webm, mov, avi; H.264, VP9, MJPEG, ...).

    Frames come with their presentation times (variable frame rate is handled by the timestamps),
    one at a time, downscaled so that the longer side is at most ``max_side`` (a 4K video costs
    the memory of one frame, not of the clip). Audio is mixed to mono and resampled to ``sr``.

    Raises :class:`~mov3d.errors.MovError` for a file that is not a video, has no video stream
    (audio only), or has no decodable frame.
    """

    def __init__(self, path, *, max_side: int = 1024):
        import av

        self.path = str(path)
        self.max_side = max_side
        if not os.path.isfile(self.path):
            raise MovError(f"video not found: {self.path}")
        try:
            with av.open(self.path) as container:
                if not container.streams.video:
                    kind = "audio only" if container.streams.audio else "no streams"
                    raise MovError(f"{self.path} has no video stream ({kind}); mov3d needs frames")
                vs = container.streams.video[0]
                codec = vs.codec_context
                if codec is None:
                    raise MovError(f"{self.path}: the video stream has no decoder (damaged or unknown codec)")
                self.width, self.height = codec.width, codec.height
                self.has_audio = bool(container.streams.audio)
                self.nominal_fps = float(vs.average_rate) if vs.average_rate else None
        except av.FFmpegError as exc:
            raise MovError(f"{self.path}: not a readable video ({exc})") from None
        except (UnicodeDecodeError, ValueError, ZeroDivisionError, OverflowError) as exc:
            raise MovError(f"{self.path}: not a readable video ({type(exc).__name__}: {exc})") from None
        if not self.width or not self.height:
            raise MovError(f"{self.path}: the video stream has no frame size")
        scale = min(1.0, max_side / max(self.width, self.height))
        self.out_size = tuple(max(2, int(round(side * scale)) // 2 * 2) for side in (self.width, self.height))

    def frames(self):
        """Yield ``(time_s, rgb (H, W, 3) uint8)`` in presentation order."""
        import av

        count = 0
        try:
            with av.open(self.path) as container:
                vs = container.streams.video[0]
                vs.thread_type = "AUTO"
                start = None
                for frame in container.decode(video=0):
                    t = float(frame.pts * vs.time_base) if frame.pts is not None else count / (self.nominal_fps or 30.0)
                    start = t if start is None else start
                    w, h = self.out_size
                    img = frame.to_ndarray(format="rgb24", width=w, height=h) if (w, h) != (
                        self.width, self.height) else frame.to_ndarray(format="rgb24")
                    count += 1
                    yield t - start, img
        except av.FFmpegError as exc:
            if count == 0:
                raise MovError(f"{self.path}: cannot decode any frame ({exc})") from None
            return  # a truncated file: keep what decoded
        if count == 0:
            raise MovError(f"{self.path}: the video has no frames")

    def audio(self, sr: int = 44100) -> np.ndarray | None:
        """The soundtrack as mono float32 at ``sr`` Hz, or None when there is none."""
        import av

        if not self.has_audio:
            return None
        chunks = []
        try:
            with av.open(self.path) as container:
                resampler = av.AudioResampler(format="flt", layout="mono", rate=sr)
                for frame in container.decode(audio=0):
                    for out in resampler.resample(frame):
                        chunks.append(out.to_ndarray().reshape(-1))
                for out in resampler.resample(None):
                    chunks.append(out.to_ndarray().reshape(-1))
        except av.FFmpegError:
            if not chunks:
                return None
        return np.concatenate(chunks).astype(np.float32) if chunks else np.zeros(0, np.float32)
