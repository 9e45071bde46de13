import numpy as np
import pytest
from scipy.signal import find_peaks

from mov3d.acoustics.materials import get_material
from mov3d.acoustics.modal import ModalModel, modal_model
from mov3d.acoustics.synthesis import Hit, mode_gains, surface_voxels, synthesize
from mov3d.errors import MovError, ParameterError
from mov3d.shapes.grid import VoxelGrid


@pytest.fixture(scope="module")
def slab():
    occ = np.zeros((16, 16, 16), bool)
    occ[2:14, 4:12, 6:10] = True
    grid = VoxelGrid(occ, 0.16)  # 1 cm voxels: a 12 x 8 x 4 cm ceramic slab
    return grid, modal_model(grid, "ceramic", use_cache=False)


def _one_mode(model: ModalModel, i: int) -> ModalModel:
    keep = [i]  # fancy indexing copies: the module's model stays untouched
    return ModalModel(model.frequencies_hz[keep], model.omega[keep], model.damping[keep], model.shapes[:, :, keep],
                      model.node_positions_m, model.nodes, model.material, model.size_m, model.res, model.occupancy)


TOP = (0.015, 0.012, 0.02)  # on the slab's top face (z = 0.02 m)


def test_single_mode_peak_and_decay(slab):
    _, model = slab
    single = _one_mode(model, 0)
    # a slowly decaying mode at 1 kHz (d = 6 /s), so that many periods are measured
    omega, d = 2 * np.pi * 1000.0, 6.0
    single.omega[:], single.damping[:] = omega, d
    single.frequencies_hz[:] = omega * np.sqrt(1 - (d / omega) ** 2) / (2 * np.pi)
    sr = 44100
    y = synthesize(single, [Hit(0.0, TOP, (0, 0, -1), 0.01)], sr=sr, duration_s=1.0).astype(np.float64)
    spectrum = np.abs(np.fft.rfft(y))
    freqs = np.fft.rfftfreq(len(y), 1 / sr)
    assert abs(freqs[np.argmax(spectrum)] - single.frequencies_hz[0]) <= sr / len(y)
    # decay rate: slope of the log of the waveform's crests (the envelope e^{-d t})
    peaks, _ = find_peaks(np.abs(y))
    slope = np.polyfit(peaks / sr, np.log(np.abs(y[peaks])), 1)[0]
    assert abs(-slope - d) / d < 0.01


def test_waveform_is_the_sum_of_damped_sines_written_out(slab):
    """Against the formula evaluated directly: per hit and mode, a e^{-d t} sin(w t) from the
    first sample at or after the hit until the envelope falls under the threshold."""
    _, model = slab
    sr, threshold = 44100, 1e-3
    hits = [Hit(0.01234, TOP, (0, 0, -1), 0.01), Hit(0.2, (0.0, 0.04, 0.0), (0, 1, 0), 0.03)]
    y = synthesize(model, hits, sr=sr, duration_s=0.5, threshold=threshold)
    n = int(round(0.5 * sr))
    ref = np.zeros(n)
    ok = model.frequencies_hz < sr / 2
    for hit in hits:
        gains = mode_gains(model, hit.point_m, hit.direction)[ok] * hit.impulse_ns
        first = int(np.ceil(hit.time_s * sr - 1e-9))
        for a, d, f in zip(gains, model.damping[ok], model.frequencies_hz[ok], strict=True):
            last = min(n, int(np.floor((hit.time_s + np.log(1 / threshold) / d) * sr)) + 1)
            t = np.arange(first, last) / sr - hit.time_s
            ref[first:last] += a * np.exp(-d * t) * np.sin(2 * np.pi * f * t)
    assert np.abs(ref).max() > 0
    assert np.abs(y - ref).max() <= 1e-6 * np.abs(ref).max()  # float32 output: its rounding, no more


def test_hits_add_linearly_and_scale_with_impulse(slab):
    _, model = slab
    a = Hit(0.1, TOP, (0, 0, -1), 0.01)
    b = Hit(0.37, (0.0, 0.04, 0.0), (0, 1, 0), 0.03)
    ya = synthesize(model, [a], duration_s=1.0)
    yb = synthesize(model, [b], duration_s=1.0)
    both = synthesize(model, [a, b], duration_s=1.0)
    assert np.allclose(both, ya + yb, atol=1e-7 * np.abs(both).max())
    double = synthesize(model, [Hit(0.1, TOP, (0, 0, -1), 0.02)], duration_s=1.0)
    assert np.allclose(double, 2 * ya, rtol=1e-6, atol=1e-9)
    assert np.all(ya[: int(0.1 * 44100)] == 0)  # silence before the hit
    assert ya.dtype == np.float32


def test_modes_stop_below_threshold(slab):
    _, model = slab
    single = _one_mode(model, 0)
    d = single.damping[0]
    y = synthesize(single, [Hit(0.0, TOP, (0, 0, -1), 0.01)], duration_s=np.log(1e5) / d + 0.05, threshold=1e-5)
    stop = int(np.floor(np.log(1e5) / d * 44100)) + 1
    assert np.all(y[stop + 1:] == 0) and np.any(y[:stop] != 0)


def test_gains_follow_the_mode_shape(slab):
    grid, model = slab
    g_top = mode_gains(model, TOP, (0, 0, 1))
    assert np.allclose(mode_gains(model, TOP, (0, 0, -1)), -g_top)  # direction flips the polarity
    # a hit exactly on a surface node takes that node's mode shape
    node = np.flatnonzero((model.nodes == [8, 8, 10]).all(axis=1))[0]
    assert np.allclose(mode_gains(model, model.node_positions_m[node], (0, 0, 1)), model.shapes[node, 2, :])
    # a point a little above the surface snaps to it
    above = (TOP[0], TOP[1], TOP[2] + 0.005)
    assert np.allclose(mode_gains(model, above, (0, 0, 1)), g_top)


def test_radiation_weighting(slab):
    _, model = slab
    single = _one_mode(model, 2)
    plain = synthesize(single, [Hit(0.0, TOP, (0, 0, -1), 0.01)], duration_s=0.2)
    weighted = synthesize(single, [Hit(0.0, TOP, (0, 0, -1), 0.01)], duration_s=0.2, radiation="acceleration")
    assert np.allclose(weighted, plain * single.omega[0], rtol=1e-5, atol=1e-9)
    norm = synthesize(model, [Hit(0.0, TOP, (0, 0, -1), 0.01)], duration_s=0.2, normalize=True)
    assert np.isclose(np.abs(norm).max(), 1.0)


def test_surface_voxels_of_a_box():
    occ = np.zeros((6, 6, 6), bool)
    occ[1:5, 1:5, 1:5] = True
    assert len(surface_voxels(occ)) == 4**3 - 2**3


@pytest.mark.parametrize("kwargs,match", [
    (dict(time_s=0.0, point_m=(np.nan, 0, 0), direction=(0, 0, 1), impulse_ns=0.01), "finite"),
    (dict(time_s=0.0, point_m=(0, 0, 0.04), direction=(0, 0, 0), impulse_ns=0.01), "direction"),
    (dict(time_s=0.0, point_m=(0, 0, 0.04), direction=(0, 0, 1), impulse_ns=0.0), "impulse"),
    (dict(time_s=0.0, point_m=(0, 0, 0.04), direction=(0, 0, 1), impulse_ns=-1.0), "impulse"),
    (dict(time_s=-1.0, point_m=(0, 0, 0.04), direction=(0, 0, 1), impulse_ns=0.01), "time"),
])
def test_bad_hits(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        Hit(**kwargs)


def test_point_far_from_surface_is_an_error(slab):
    _, model = slab
    with pytest.raises(ParameterError, match="voxel edges from the object's surface"):
        mode_gains(model, (0.0, 0.0, 0.5), (0, 0, 1))
    with pytest.raises(ParameterError, match="no hits"):
        synthesize(model, [])
    with pytest.raises(ParameterError, match="sr"):
        synthesize(model, [Hit(0.0, TOP, (0, 0, 1), 0.01)], sr=0)


def test_material_changes_the_sound(slab):
    grid, ceramic = slab
    wood = modal_model(grid, get_material("wood"), use_cache=False)
    # wood is softer and lighter: lower ringing, and far more damped
    assert wood.frequencies_hz[0] < ceramic.frequencies_hz[0]
    assert wood.damping[0] > 3 * ceramic.damping[0]


def test_wav_files_are_reproducible_and_lossless(tmp_path, rng):
    import soundfile as sf

    from mov3d.acoustics.wav import read_wav, wav_bytes, write_wav

    y = rng.standard_normal(1000).astype(np.float32)
    write_wav(tmp_path / "a.wav", y, 44100)
    write_wav(tmp_path / "b.wav", y, 44100)
    assert (tmp_path / "a.wav").read_bytes() == (tmp_path / "b.wav").read_bytes() == wav_bytes(y, 44100)
    back, sr = sf.read(tmp_path / "a.wav", dtype="float32")  # another reader (libsndfile)
    assert sr == 44100 and np.array_equal(back, y)
    assert np.array_equal(read_wav(tmp_path / "a.wav")[0], y)


def test_bad_wav_files_are_one_clear_error(tmp_path, rng):
    import os

    from mov3d.acoustics.wav import read_wav, wav_bytes

    y = rng.standard_normal(100).astype(np.float32)
    cases = {"nan.wav": wav_bytes(np.where(np.arange(100) == 7, np.nan, y).astype(np.float32), 44100),
             "slow.wav": wav_bytes(y, 10), "short.wav": wav_bytes(y, 44100)[:30], "text.wav": b"not audio at all"}
    for name, blob in cases.items():
        (tmp_path / name).write_bytes(blob)
    with pytest.raises(MovError, match="NaN"):
        read_wav(tmp_path / "nan.wav")
    with pytest.raises(MovError, match="sample rate"):
        read_wav(tmp_path / "slow.wav")
    for name in ("short.wav", "text.wav"):
        with pytest.raises(MovError, match="not a readable"):
            read_wav(tmp_path / name)
    os.mkfifo(tmp_path / "pipe.wav")  # reading it would block forever
    (tmp_path / "folder.wav").mkdir()
    for name in ("pipe.wav", "folder.wav", "missing.wav"):
        with pytest.raises(MovError, match="not a regular file"):
            read_wav(tmp_path / name)
    empty, sr = read_wav(_write(tmp_path / "empty.wav", wav_bytes(np.zeros(0, np.float32), 44100)))
    assert len(empty) == 0 and sr == 44100  # an empty clip is a valid, silent one


def _write(path, blob):
    path.write_bytes(blob)
    return path
