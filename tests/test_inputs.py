"""The input spec and the one way inputs are made: its pieces against independent references, and
the training cache and `mov3d reconstruct` giving identical inputs for the same generated scene."""

import json

import numpy as np
import pytest

from mov3d.acoustics.spectrogram import frame_patches
from mov3d.datasets.inputs import (
    LEGACY_INPUT_SPEC,
    InputSpec,
    crop_input,
    crops_from_uint8,
    frame_audio,
    object_inputs,
)
from mov3d.errors import MovError, ParameterError

SR = 44100


def test_spec_round_trip_and_bad_values():
    spec = InputSpec(n_mels=32, loudness_ref="frames")
    assert InputSpec.from_dict(json.loads(json.dumps(spec.to_dict()))) == spec
    assert spec.key() != InputSpec().key() and InputSpec().key() == InputSpec().key()
    with pytest.raises(MovError, match="unknown input spec field"):
        InputSpec.from_dict({"crop": 84})
    # the target frame is applied when an item is read: the cached arrays, and their key, are the same
    framed = InputSpec(target_frame="extents")
    assert framed.key() == InputSpec().key() and framed != InputSpec() and "target_frame" not in framed.inputs_dict()
    assert InputSpec.from_dict(framed.to_dict()) == framed
    for bad in (dict(channels=3), dict(sr=100), dict(n_mels=100), dict(loudness_ref="peak"), dict(overlap=1.0),
                dict(target_frame="upright")):
        with pytest.raises(ParameterError):
            InputSpec(**bad)


def test_crops_lie_on_the_8_bit_grid(rng):
    gray = rng.random((50, 70)).astype(np.float32)
    crop = crop_input(gray, [10.4, 5.6, 40.2, 30.0], InputSpec())
    assert crop.shape == (84, 84) and crop.dtype == np.float32
    levels = crop * 255
    assert np.array_equal(levels, np.round(levels))  # k / 255 exactly, as the cache stores them
    # the box is rounded to the nearest pixel
    assert np.array_equal(crop, crop_input(gray, [10, 6, 40, 30], InputSpec()))
    assert np.array_equal(crops_from_uint8(np.array([0, 255], np.uint8)), [0.0, 1.0])


def _hit(duration_s=1.0, sr=SR, f=1000.0, at_s=0.3):
    t = np.arange(int(duration_s * sr)) / sr
    return np.where(t >= at_s, np.sin(2 * np.pi * f * t) * np.exp(-8 * np.clip(t - at_s, 0, None)), 0.0)


def test_clip_reference_does_not_depend_on_the_frames_asked_for():
    y, spec = _hit(), InputSpec()
    times = np.arange(30) / 30
    whole = frame_audio((y, SR), times, spec)
    part = frame_audio((y, SR), times[10:20], spec)
    assert np.array_equal(whole[10:20], part)
    assert whole[0].max() == 0  # frame 0 hears 0.28 s around it: silence before the hit at 0.3 s
    assert whole.max() > 0.95  # the loudest window of the clip is 0 dB, and a frame sees it


def test_frames_reference_is_the_legacy_patches():
    """LEGACY (what old models were trained with): 0 dB is the loudest bin of the patches at every
    frame, which is frame_patches' own default reference."""
    y = _hit()
    times = np.arange(30) / 30
    legacy = frame_patches(y, times, sr=SR).astype(np.float16).astype(np.float32)
    assert np.array_equal(frame_audio((y, SR), times, LEGACY_INPUT_SPEC), legacy)
    # a subset of the frames keeps the reference of all of them
    assert np.array_equal(frame_audio((y, SR), times[:8], LEGACY_INPUT_SPEC, video_times_s=times), legacy[:8])


def test_audio_at_another_rate_is_resampled():
    """A 1 kHz tone recorded at 48 kHz lands in the same mel bands as at 44.1 kHz (librosa's mel
    frequencies say which band holds 1 kHz)."""
    from librosa_refs import librosa, reference

    spec = InputSpec()
    times = np.array([0.5])
    at_44 = frame_audio((_hit(sr=SR), SR), times, spec)[0]
    at_48 = frame_audio((_hit(sr=48000), 48000), times, spec)[0]
    edges = reference(f"mel_frequencies_{spec.n_mels + 2}", lambda: librosa().mel_frequencies(
        n_mels=spec.n_mels + 2, fmin=0.0, fmax=SR / 2))
    band = int(np.searchsorted(edges, 1000.0)) - 1
    assert abs(int(at_44.mean(1).argmax()) - band) <= 1 and at_48.mean(1).argmax() == at_44.mean(1).argmax()
    assert np.abs(at_44 - at_48).max() < 0.05  # a resampled signal, not the same samples


def test_no_audio_gives_silence_and_lengths_must_agree():
    spec = InputSpec()
    assert not frame_audio(None, np.arange(3) / 30, spec).any()
    with pytest.raises(MovError, match="boxes"):
        object_inputs(np.zeros((2, 10, 10), np.float32), [[0, 0, 5, 5]], [0.0, 0.1], None, spec)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    from mov3d.datasets.synth import synth
    from mov3d.scenes.sample import SceneConfig

    root = tmp_path_factory.mktemp("inputs") / "ds"
    config = SceneConfig(objects=(2, 2), width=96, height=96, duration_s=1.0, fps=15, res=16, mesh_res=24,
                         categories=["table", "mug", "hollow_box"], split_fractions=(1.0, 0.0, 0.0))
    synth("scenes", root, n=1, seed=5, config=config, progress=False)
    return root / "scene_000000"


@pytest.mark.parametrize("spec", [InputSpec(), LEGACY_INPUT_SPEC], ids=["clip", "frames"])
def test_training_cache_and_reconstruct_make_identical_inputs(scene, spec):
    from mov3d.acoustics.wav import read_wav, source_file
    from mov3d.datasets.inputs import crops_from_uint8
    from mov3d.datasets.preprocess import scene_arrays
    from mov3d.tracking.inputs import track_inputs
    from mov3d.tracking.tracks import from_meta

    meta = json.loads((scene / "meta.json").read_text())
    cached = scene_arrays(scene, spec=spec)  # what training reads
    tracks = from_meta(meta)  # reconstruct --tracker gt
    sources = {t.id: read_wav(source_file(scene, t.label)) for t in tracks.tracks}
    objects = track_inputs(scene / "video.mp4", tracks, spec=spec, sources=sources)
    assert len(objects) == len(meta["objects"]) == 2
    for k, obj in enumerate(objects):
        assert len(obj.frames) > 0 and obj.audio_source == "source"
        assert np.array_equal(obj.crops, crops_from_uint8(cached["crops"][k][obj.frames]))
        assert np.array_equal(obj.patches, cached["patches"][k][obj.frames].astype(np.float32))
