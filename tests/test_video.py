import numpy as np
import pytest

from mov3d.errors import MovError
from mov3d.scenes.video import VideoReader, write_video


def _encode(path, codec, fmt, frames, fps=25, audio=None, sr=48000, audio_codec="aac"):
    import av

    with av.open(str(path), "w", format=fmt) as c:
        vs = c.add_stream(codec, rate=fps)
        vs.width, vs.height = frames.shape[2], frames.shape[1]
        vs.pix_fmt = "yuvj420p" if codec == "mjpeg" else "yuv420p"
        aus = c.add_stream(audio_codec, rate=sr, layout="mono") if audio is not None else None
        for img in frames:
            for p in vs.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
                c.mux(p)
        for p in vs.encode():
            c.mux(p)
        if aus is not None:
            n = aus.codec_context.frame_size or 1024
            for start in range(0, len(audio), n):
                f = av.AudioFrame.from_ndarray(audio[None, start:start + n].astype(np.float32), format="fltp",
                                               layout="mono")
                f.sample_rate, f.pts = sr, start
                for p in aus.encode(f):
                    c.mux(p)
            for p in aus.encode():
                c.mux(p)


def _frames(n=12, h=64, w=80):
    rng = np.random.default_rng(0)
    base = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
    return np.stack([np.roll(base, i, axis=1) for i in range(n)])


@pytest.mark.parametrize("codec,fmt,suffix", [("libx264", "mp4", ".mp4"), ("libvpx-vp9", "webm", ".webm"),
                                              ("mjpeg", "matroska", ".mkv"), ("libx264", "mov", ".mov")])
def test_containers_and_codecs(tmp_path, codec, fmt, suffix):
    path = tmp_path / f"v{suffix}"
    tone = np.sin(2 * np.pi * 440 * np.arange(48000) / 48000) * 0.5
    _encode(path, codec, fmt, _frames(), audio=tone if fmt != "webm" else None)
    reader = VideoReader(path)
    got = list(reader.frames())
    assert len(got) == 12 and got[0][1].shape == (64, 80, 3)
    times = np.array([t for t, _ in got])
    assert np.allclose(np.diff(times), 1 / 25, atol=1e-3) and times[0] == 0
    audio = reader.audio(44100)
    if fmt == "webm":
        assert audio is None and not reader.has_audio
    else:  # resampled from 48 kHz: one second, the tone at 440 Hz
        assert abs(len(audio) - 44100) < 3000
        spectrum = np.abs(np.fft.rfft(audio[:44100 // 2]))
        assert abs(np.argmax(spectrum) * 2 - 440) <= 4


def test_large_video_is_downscaled(tmp_path):
    path = tmp_path / "big.mp4"
    write_video(path, np.zeros((2, 2160, 3840, 3), np.uint8), 30)
    reader = VideoReader(path, max_side=1024)
    (_, frame), *_ = list(reader.frames())
    assert frame.shape == (576, 1024, 3)


def test_bad_videos(tmp_path):
    with pytest.raises(MovError, match="not found"):
        VideoReader(tmp_path / "none.mp4")
    (tmp_path / "text.mp4").write_text("hello, I am not a video")
    with pytest.raises(MovError, match="not a readable video"):
        VideoReader(tmp_path / "text.mp4")
    import soundfile as sf

    sf.write(tmp_path / "sound.wav", np.zeros(4410, np.float32), 44100)
    with pytest.raises(MovError, match="no video stream"):
        VideoReader(tmp_path / "sound.wav")
    path = tmp_path / "ok.mp4"
    write_video(path, _frames(30), 30, np.zeros(44100, np.float32), 44100)
    raw = path.read_bytes()
    (tmp_path / "cut.mp4").write_bytes(raw[: len(raw) // 2])  # truncated: an error or fewer frames
    try:
        frames = list(VideoReader(tmp_path / "cut.mp4").frames())
        assert len(frames) <= 30
    except MovError:
        pass
    (tmp_path / "empty.mp4").write_bytes(b"")
    with pytest.raises(MovError):
        VideoReader(tmp_path / "empty.mp4")
