import numpy as np
import pytest

from librosa_refs import librosa, reference
from mov3d.acoustics.spectrogram import (
    _mel_power_at,
    clip_patch,
    frame_patches,
    pad_to_image,
    save_spectrogram_png,
)
from mov3d.errors import ParameterError

SR = 44100


def test_matches_librosa_melspectrogram(rng):
    """Our windows at chosen centres against librosa's own centred STFT (zero padding)."""
    y = rng.standard_normal(SR // 2)
    n_fft, hop = 2048, 512
    ref = reference("melspectrogram_constant_pad", lambda: librosa().feature.melspectrogram(
        y=y, sr=SR, n_fft=n_fft, hop_length=hop, n_mels=64, window="hann", center=True, pad_mode="constant",
        power=2.0))
    ours = _mel_power_at(y, hop * np.arange(ref.shape[1]), sr=SR, win_length=n_fft, n_fft=n_fft, n_mels=64,
                         fmin=0.0, fmax=None)
    assert np.allclose(ours, ref, rtol=1e-6, atol=1e-10 * ref.max())


def test_clip_patch_of_a_tone():
    t = np.arange(3 * SR) / SR
    y = np.sin(2 * np.pi * 1000.0 * t)
    patch = clip_patch(y, sr=SR)
    assert patch.shape == (64, 25) and patch.dtype == np.float32
    assert 0.0 <= patch.min() and patch.max() == pytest.approx(1.0)
    centres = reference("mel_frequencies_66", lambda: librosa().mel_frequencies(
        n_mels=66, fmin=0.0, fmax=SR / 2))[1:-1]
    assert abs(centres[np.argmax(patch.mean(axis=1))] - 1000.0) < 150.0


def test_frame_patches_are_aligned_to_frame_times():
    y = np.zeros(2 * SR)
    click = int(1.0 * SR)
    y[click] = 1.0
    times = np.arange(60) / 30.0
    patches = frame_patches(y, times, sr=SR)
    assert patches.shape == (60, 64, 25)
    at_click = patches[30]  # the frame at t = 1.0 s
    assert np.argmax(at_click.sum(axis=0)) == 12  # the click sits in the centre column
    assert not patches[:10].any() and not patches[-10:].any()  # 0.33 s away: silence


def test_pad_to_image():
    patch = np.ones((64, 25), np.float32)
    img = pad_to_image(patch)
    assert img.shape == (84, 84) and img[:64, :25].all() and img.sum() == 64 * 25
    assert pad_to_image(np.ones((5, 64, 25))).shape == (5, 84, 84)
    with pytest.raises(ParameterError):
        pad_to_image(np.ones((90, 25)))


@pytest.mark.parametrize("y", [np.zeros((2, 100)), np.array([0.0, np.nan] * 1000), np.zeros(1000, np.int16)])
def test_bad_audio(y):
    with pytest.raises(ParameterError):
        clip_patch(y)


def test_png(tmp_path, rng):
    from PIL import Image

    path = save_spectrogram_png(tmp_path / "s.png", rng.standard_normal(SR) * 0.1, title="noise", markers_s=[0.5])
    img = Image.open(path)
    assert img.size[0] >= 600 and np.asarray(img.convert("L")).std() > 5


def test_png_puts_a_tone_at_its_frequency_and_a_marker_at_its_time(tmp_path):
    """A 2 kHz tone from 1 s on: the brightest row of the plot lies at 2 kHz on the mel axis, the
    left part (silence) is dark, and the marker's cyan column is at 1 s."""
    from PIL import Image

    from mov3d.acoustics.spectrogram import hz_to_mel

    t = np.arange(2 * SR) / SR
    y = np.sin(2 * np.pi * 2000 * t) * (t >= 1.0)
    img = np.asarray(Image.open(save_spectrogram_png(tmp_path / "t.png", y, sr=SR, markers_s=[1.0],
                                                     size=(800, 400))).convert("RGB")).astype(int)
    left, top, pw, ph = 64, 12, 800 - 64 - 78, 400 - 12 - 44  # the plot's margins (no title)
    plot = img[top:top + ph, left:left + pw]
    late = plot[:, int(0.75 * pw)].sum(axis=1)  # a column at 1.5 s
    row = int(np.argmax(late))
    expected = ph - 1 - hz_to_mel(2000.0) / hz_to_mel(SR / 2) * (ph - 1)
    assert abs(row - expected) <= 3
    assert plot[:, : int(0.4 * pw)].mean() < 30  # silence: the darkest colour
    cyan = np.flatnonzero(((plot[..., 0] < 50) & (plot[..., 1] > 200) & (plot[..., 2] > 200)).any(axis=0))
    assert len(cyan) and abs(np.median(cyan) - 0.5 * (pw - 1)) <= 2


@pytest.mark.parametrize("sr,n_fft,n_mels,fmin,fmax", [(44100, 2048, 64, 0.0, None), (44100, 1323, 64, 0.0, None),
                                                        (22050, 512, 40, 50.0, 8000.0), (16000, 400, 80, 0.0, 7600.0)])
def test_mel_filters_are_librosas(sr, n_fft, n_mels, fmin, fmax):
    """Made in numpy (no librosa import, no numba compile at a process's first patch), the filters are
    librosa's own numbers (the reference), bit for bit."""
    from mov3d.acoustics.spectrogram import hz_to_mel, mel_filters, mel_to_hz

    ours = mel_filters(sr, n_fft, n_mels, fmin, fmax)
    ref = reference(f"mel_filters_{sr}_{n_fft}_{n_mels}_{fmin:g}_{fmax or 0:g}", lambda: librosa().filters.mel(
        sr=sr, n_fft=n_fft, n_mels=n_mels, fmin=fmin, fmax=fmax))
    assert ours.dtype == ref.dtype and np.array_equal(ours, ref)
    f = np.array([0.0, 440.0, 999.0, 1000.0, 4000.0, 16000.0])
    assert np.allclose(hz_to_mel(f), reference("hz_to_mel", lambda: librosa().hz_to_mel(f)), rtol=1e-12,
                       atol=0)
    assert np.allclose(mel_to_hz(hz_to_mel(f)), f, rtol=1e-12, atol=1e-9)


def test_hann_is_scipys():
    from scipy.signal import get_window

    from mov3d.acoustics.spectrogram import hann

    for n in (1, 2, 25, 400, 1323, 2048):
        assert np.array_equal(hann(n), get_window("hann", n, fftbins=True))


def test_silence_is_zero_not_loudest():
    from mov3d.acoustics.spectrogram import frame_patches

    for y in (np.zeros(0, np.float32), np.zeros(44100, np.float32)):  # an empty clip, a silent one
        p = frame_patches(y, np.array([0.0, 0.5]), sr=44100)
        assert p.shape == (2, 64, 25) and not p.any()


def test_mel_spectrogram_and_db_are_librosas(rng):
    """The picture's spectrogram (centred frames, every hop) and dB against librosa's."""
    from mov3d.acoustics.spectrogram import mel_spectrogram, power_to_db

    y = rng.standard_normal(SR // 3) * np.linspace(0, 1, SR // 3)
    ref = reference("melspectrogram_reflect_pad", lambda: librosa().feature.melspectrogram(
        y=y, sr=SR, n_fft=2048, hop_length=512, n_mels=128))
    ours = mel_spectrogram(y, sr=SR, hop_length=512, n_mels=128, chunk=7)  # chunks join seamlessly
    assert ours.shape == ref.shape and np.allclose(ours, ref, rtol=1e-6, atol=1e-10 * ref.max())
    # dB of librosa's own spectrogram, so these compare the conversion alone
    db_max = reference("power_to_db_max_80", lambda: librosa().power_to_db(ref, ref=np.max, top_db=80))
    db_none = reference("power_to_db_none", lambda: librosa().power_to_db(ref, top_db=None))
    assert np.allclose(power_to_db(ours, ref=ours.max()), db_max, atol=1e-6)
    assert np.allclose(power_to_db(ours, top_db=None), db_none, atol=1e-6)
