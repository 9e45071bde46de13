"""Video files through PyAV: H.264 + AAC for people and for `mov3d reconstruct`.

AAC is lossy and pads its first frame, so training targets come from the WAV files; the AAC track
is for viewing (and for videos that mov3d did not make).
"""

from __future__ import annotations

import os

import numpy as np

from mov3d.errors import MovError


def write_video(path: str | os.PathLike, frames: np.ndarray, fps: int, audio: np.ndarray | None = None,
                sr: int = 44100, crf: int = 20) -> None:
    """Write RGB frames (F, H, W, 3) uint8 as H.264 (yuv420p) with optional mono float audio as AAC.
    H and W must be even (H.264 with 4:2:0 chroma)."""
    import av

    f, h, w, _ = frames.shape
    if h % 2 or w % 2:
        raise MovError(f"video size must be even for H.264, got {w}x{h}")
    with av.open(str(path), mode="w", format="mp4") as container:
        vs = container.add_stream("libx264", rate=fps, options={"crf": str(crf), "preset": "veryfast"})
        vs.width, vs.height, vs.pix_fmt = w, h, "yuv420p"
        vs.codec_context.thread_count = 1  # one thread: the same input gives the same bytes
        aus = None
        if audio is not None:
            aus = container.add_stream("aac", rate=sr, layout="mono")
        for img in frames:
            for packet in vs.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")):
                container.mux(packet)
        for packet in vs.encode():
            container.mux(packet)
        if aus is not None:
            samples = np.asarray(audio, dtype=np.float32)
            peak = float(np.abs(samples).max()) if samples.size else 0.0
            if peak > 1.0:  # AAC takes [-1, 1]; the WAV keeps the true level
                samples = samples / peak
            chunk = 1024
            for start in range(0, len(samples), chunk):
                block = samples[start:start + chunk]
                frame = av.AudioFrame.from_ndarray(block[None, :], format="fltp", layout="mono")
                frame.sample_rate = sr
                frame.pts = start
                for packet in aus.encode(frame):
                    container.mux(packet)
            for packet in aus.encode():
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
