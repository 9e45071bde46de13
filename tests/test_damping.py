import numpy as np
import pytest

from mov3d.acoustics.damping import (
    RISE_DB,
    ModeDecay,
    classify_material,
    fit_rayleigh,
    impact_decay_sets,
    impact_decays,
    material_misfits,
    mode_decays,
    own_decays,
)
from mov3d.acoustics.materials import get_material
from mov3d.errors import ParameterError
from mov3d.scenes.sample import OBJECT_MATERIALS

SR = 44100


def _ring(material: str, freqs_hz, amps, onset_s: float, duration_s: float = 0.8) -> np.ndarray:
    """Damped sinusoids a e^{-d t} sin(ω t) from ``onset_s``, d = the material's Rayleigh decay: the
    form of mov3d.acoustics.synthesis, written out here."""
    t = np.arange(int(duration_s * SR)) / SR - onset_s
    y = np.zeros_like(t)
    on = t >= 0
    for f, a in zip(freqs_hz, amps, strict=True):
        d = get_material(material).decay_rate(2 * np.pi * f)
        y[on] += a * np.exp(-d * t[on]) * np.sin(2 * np.pi * f * t[on])
    return y


def _modes(rng, n=10):
    # well separated frequencies (≥ 3 FFT bins apart at n_fft 1024, anywhere within a bin), 200 Hz - 6 kHz
    bins = rng.choice(np.arange(10, 280, 6), size=n, replace=False) + rng.uniform(-0.5, 0.5, n)
    return np.sort(bins * SR / 2048), rng.uniform(0.2, 1.0, n)


@pytest.mark.parametrize("material", OBJECT_MATERIALS)
def test_decay_rates_match_the_rayleigh_curve(material):
    rng = np.random.default_rng(3)
    freqs, amps = _modes(rng)
    y = _ring(material, freqs, amps, 0.1)
    decays = mode_decays(y, SR, 0.1, 0.8)
    assert decays
    checked = 0
    for dec in decays:
        f = freqs[np.argmin(np.abs(freqs - dec.frequency_hz))]
        assert abs(f - dec.frequency_hz) <= SR / 1024  # a peak lies on a mode
        true = get_material(material).decay_rate(2 * np.pi * f)
        if true * 20 * np.log10(np.e) < 600:  # measurable: ≥ 5 windows to fall 30 dB
            assert dec.decay_per_s == pytest.approx(true, rel=0.15, abs=0.5)
            checked += 1
    assert checked >= 1


@pytest.mark.parametrize("material", OBJECT_MATERIALS)
def test_every_material_is_named_from_its_ring(material):
    for seed in range(3):
        rng = np.random.default_rng([seed, OBJECT_MATERIALS.index(material)])
        freqs, amps = _modes(rng, 12)
        y = _ring(material, freqs, amps, 0.05) + 1e-6 * rng.standard_normal(int(0.8 * SR))
        assert classify_material(mode_decays(y, SR, 0.05, 0.8), OBJECT_MATERIALS) == material


def test_rayleigh_fit_recovers_alpha_and_beta():
    for material in ("wood", "steel", "plastic"):
        m = get_material(material)
        f = np.geomspace(200, 8000, 9)
        decays = [ModeDecay(float(fi), float(m.decay_rate(2 * np.pi * fi)), 0.0) for fi in f]
        alpha, beta = fit_rayleigh(decays)
        assert alpha == pytest.approx(m.alpha, rel=1e-6)
        assert beta == pytest.approx(m.beta, rel=1e-6)
        # peaks whose level did not fall (mode_decays' floor, 1e-3 /s) and one odd peak do not move the fit
        odd = decays + [ModeDecay(900.0, 1e-3, 0.0), ModeDecay(3000.0, 1e-3, 0.0), ModeDecay(1234.0, 1e4, 0.0)]
        alpha, beta = fit_rayleigh(odd)
        assert alpha == pytest.approx(m.alpha, rel=1e-6) and beta == pytest.approx(m.beta, rel=1e-6)


def test_a_mode_still_ringing_from_before_is_not_the_new_impacts():
    # a slow steel tone from 0 s, a wood impact at 0.3 s at other frequencies
    old = _ring("steel", [1000.0], [1.0], 0.0, 1.0)
    new = _ring("wood", [600.0, 1700.0], [3.0, 3.0], 0.3, 1.0)
    decays = mode_decays(old + new, SR, 0.3, 1.0)
    assert decays and all(abs(d.frequency_hz - 1000.0) > 50 for d in decays)
    # the same tone heard from its own onset is found
    assert any(abs(d.frequency_hz - 1000.0) < 50 for d in mode_decays(old, SR, 0.0, 0.3))


def test_segments_end_at_the_next_onset():
    y = _ring("glass", [800.0, 1900.0], [1.0, 0.7], 0.1, 1.0)
    both = impact_decays(y, SR, [0.1, 0.7], max_impacts=2)
    short = impact_decays(y, SR, [0.1], all_onsets_s=[0.1, 0.12])  # next onset 20 ms later: too short
    assert len(both) >= 2 and short == []


def test_bad_input():
    assert mode_decays(np.zeros(100), SR, 0.0, 1.0) == []  # too short to analyse
    assert mode_decays(np.zeros(SR), SR, 0.5, 0.2) == []  # ends before it starts
    assert classify_material([], OBJECT_MATERIALS) is None
    with pytest.raises(ParameterError):
        material_misfits([], OBJECT_MATERIALS)
    with pytest.raises(ParameterError):
        mode_decays(np.zeros((2, 100)), SR, 0.0, 1.0)
    with pytest.raises(ParameterError):
        mode_decays(np.zeros(SR), SR, float("nan"), 1.0)
    with pytest.raises(ParameterError):
        fit_rayleigh([ModeDecay(100.0, 1.0, 0.0)])


def test_a_late_onset_still_finds_the_new_ring():
    # an onset detector reports an impact a few milliseconds late: the window just before the reported
    # onset already holds the new ring, so the comparison window ends before_gap_s earlier
    y = _ring("glass", [900.0, 2100.0, 3300.0], [1.0, 0.8, 0.6], 0.1, 0.8)
    late = 0.1 + 0.015
    assert len(mode_decays(y, SR, late, 0.8)) == 3
    assert mode_decays(y, SR, late, 0.8, before_gap_s=0.0) == []  # compared with its own ring: nothing new


def test_nnls_two_is_scipys():
    """The two-variable non-negative least squares against scipy's NNLS on random problems, some
    with the unconstrained optimum outside the quadrant."""
    from scipy.optimize import nnls

    from mov3d.acoustics.damping import nnls_two

    rng = np.random.default_rng(0)
    for _ in range(500):
        n = int(rng.integers(2, 9))
        a = rng.standard_normal((n, 2)) * rng.uniform(0.1, 10, 2)
        b = rng.standard_normal(n)
        ref, _ = nnls(a, b)
        ours = nnls_two(a, b)
        assert np.all(ours >= 0)
        assert np.linalg.norm(a @ ours - b) <= np.linalg.norm(a @ ref - b) + 1e-9
        assert np.allclose(ours, ref, atol=1e-7)


def test_near_modes_keeps_the_decays_beside_a_mode():
    """Kept: within the relative tolerance or half a bin (sr / n_fft / 2 = 21.5 Hz here), whichever is wider."""
    from mov3d.acoustics.damping import ModeDecay, near_modes

    decays = [ModeDecay(f, 5.0, 0.0) for f in (200.0, 1000.0, 1030.0, 5000.0, 5055.0, 5070.0)]
    kept = near_modes(decays, [215.0, 1005.0, 5000.0], tolerance=0.012, sr=44100, n_fft=1024)
    # 200 (15 Hz off: inside half a bin), 1000 (5 Hz), 5000 and 5055 (1.1%); not 1030 (25 Hz, 2.5%) nor 5070 (1.4%)
    assert [d.frequency_hz for d in kept] == [200.0, 1000.0, 5000.0, 5055.0]
    assert near_modes(decays, []) == []
    with pytest.raises(ParameterError):
        near_modes(decays, [100.0, -1.0])


def test_a_ring_that_fits_no_material_is_not_named():
    """Decays far faster than any material's (3,000 /s at every frequency): the closest material is still the
    least misfit, but beyond MAX_MISFIT classify_material(max_misfit=) names none; steel's own curve is named."""
    from mov3d.acoustics.damping import MAX_MISFIT, ModeDecay, material_misfits

    far = [ModeDecay(f, 3000.0, 0.0) for f in (500.0, 1500.0, 4000.0, 9000.0)]
    misfits = material_misfits(far, OBJECT_MATERIALS)
    assert min(misfits.values()) > MAX_MISFIT
    assert classify_material(far, OBJECT_MATERIALS) == min(misfits, key=misfits.get)
    assert classify_material(far, OBJECT_MATERIALS, max_misfit=MAX_MISFIT) is None
    near = [ModeDecay(f, float(get_material("steel").decay_rate(2 * np.pi * f)), 0.0) for f in (500.0, 4000.0, 9000.0)]
    assert classify_material(near, OBJECT_MATERIALS, max_misfit=MAX_MISFIT) == "steel"


def _collision_modes():
    # the wood's 5 modes low enough to ring for a few windows (under 1.1 kHz), the steel's 20 apart from them
    rng = np.random.default_rng(5)
    wood = np.sort(rng.choice(np.arange(10, 26, 3), 5, replace=False)) * SR / 1024.0
    steel = np.sort(rng.choice(np.arange(30, 270, 6), 20, replace=False)) * SR / 1024.0
    return wood, steel


def test_own_decays_leave_out_what_rang_with_the_object():
    # a wood object struck at 0.1, 0.8 and 1.5 s; a steel one at 0.45 and 1.15 s and again at 1.5 s, when the
    # two collide (reconstruct gives that onset to one track: here the wood's). The steel's 20 loud modes ring
    # in the wood's third segment and outnumber its own 5 there: every decay together names steel.
    wood_f, steel_f = _collision_modes()
    y = sum(_ring("wood", wood_f, np.full(5, 0.5), t, 2.2) for t in (0.1, 0.8, 1.5))
    y = y + sum(_ring("steel", steel_f, np.full(20, 1.0), t, 2.2) for t in (0.45, 1.15, 1.5))
    every = [0.1, 0.45, 0.8, 1.15, 1.5]
    sets = {"wood": impact_decay_sets(y, SR, [0.1, 0.8, 1.5], all_onsets_s=every, before_gap_s=0.0),
            "steel": impact_decay_sets(y, SR, [0.45, 1.15], all_onsets_s=every, before_gap_s=0.0)}
    plain = [d for impact in sets["wood"] for d in impact]
    assert sum(np.min(np.abs(steel_f - d.frequency_hz)) < 50 for d in plain) >= 10  # the collision's steel
    assert classify_material(plain, OBJECT_MATERIALS) == "steel"
    own = own_decays(sets, sr=SR)
    assert own["wood"] and all(np.min(np.abs(wood_f - d.frequency_hz)) < 50 for d in own["wood"])
    assert classify_material(own["wood"], OBJECT_MATERIALS) == "wood"
    assert classify_material(own["steel"], OBJECT_MATERIALS) == "steel"
    # a lone object keeps every decay; too few left: every decay (the plain fit)
    assert own_decays({"wood": sets["wood"]}, sr=SR)["wood"] == plain
    assert own_decays(sets, sr=SR, min_modes=100)["wood"] == plain
    assert impact_decays(y, SR, [0.1, 0.8, 1.5], all_onsets_s=every, before_gap_s=0.0) == plain
    with pytest.raises(ParameterError):
        own_decays(sets, tolerance_bins=0)


def test_a_second_strike_inside_a_segment_ends_the_line():
    # polycarbonate struck at 0.1 s and again at 0.22 s with no onset between (a missed one; its modes have
    # fallen 13-20 dB by then): each peak's line is fitted up to the second strike with rise_db, across it without
    freqs = [1200.0, 1500.0, 1700.0]
    y = _ring("polycarbonate", freqs, [1.0, 0.8, 0.6], 0.1, 0.8) + _ring("polycarbonate", freqs, [1.0, 0.8, 0.6],
                                                                          0.22, 0.8)
    true = {f: get_material("polycarbonate").decay_rate(2 * np.pi * f) for f in freqs}

    def worst(decays):
        return max(abs(np.log(d.decay_per_s / true[min(freqs, key=lambda f: abs(f - d.frequency_hz))]))
                   for d in decays)

    ended = mode_decays(y, SR, 0.1, 0.8, before_gap_s=0.0, rise_db=RISE_DB)
    assert len(ended) == 3 and worst(ended) < np.log(1.3)
    assert worst(mode_decays(y, SR, 0.1, 0.8, before_gap_s=0.0)) > np.log(1.5)


def test_reconstruct_reads_each_tracks_material_from_the_one_mix():
    # the collision of test_own_decays_... as reconstruct meets it: onsets given to tracks 1 (wood) and 2 (steel)
    from mov3d.reconstruct import materials_from_sound
    from mov3d.tracking.onsets import OnsetAssignment

    wood_f, steel_f = _collision_modes()
    y = sum(_ring("wood", wood_f, np.full(5, 0.5), t, 2.2) for t in (0.1, 0.8, 1.5))
    y = y + sum(_ring("steel", steel_f, np.full(20, 1.0), t, 2.2) for t in (0.45, 1.15, 1.5))
    onsets = [OnsetAssignment(t, k, 1.0, {}) for t, k in ((0.1, 1), (0.45, 2), (0.8, 1), (1.15, 2), (1.5, 1))]
    found = materials_from_sound([1, 2, 3], {}, y, SR, onsets)
    assert found[1]["material"] == "wood" and found[2]["material"] == "steel"
    assert found[3]["material"] is None and "no onset" in found[3]["why"]
    assert materials_from_sound([1], {}, y, SR, onsets, own_modes=False)[1]["material"] == "steel"
    # a track with its own source is heard there alone
    own = materials_from_sound([1], {1: (_ring("glass", wood_f, np.ones(5), 0.1, 2.2), SR)}, y, SR, onsets)
    assert own[1]["material"] == "glass"
