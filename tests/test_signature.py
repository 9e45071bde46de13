"""Shape from sound by modal frequency ratios (mov3d.acoustics.signature): peaks where sines are, the
right shape named among others from a synthesized impact whatever the material and size, and the
fitted shift equal to the hand formula sqrt(E / rho) / (2 pi h)."""

import json

import numpy as np
import pytest

from mov3d.acoustics.materials import get_material
from mov3d.acoustics.modal import modal_model, shape_modes
from mov3d.acoustics.signature import ShapeMatcher, comb_fit, spectral_peaks
from mov3d.acoustics.synthesis import Hit, surface_voxels, synthesize
from mov3d.errors import ParameterError
from mov3d.shapes.grid import VoxelGrid

RES, NU, SR = 16, 0.28, 44100


def _shapes() -> dict[str, np.ndarray]:
    slab = np.zeros((RES,) * 3, bool)
    slab[2:14, 4:12, 6:10] = True
    bar = np.zeros((RES,) * 3, bool)
    bar[1:15, 6:10, 6:9] = True
    ell = np.zeros((RES,) * 3, bool)
    ell[2:14, 3:7, 3:12] = True
    ell[2:14, 3:13, 3:6] = True
    plate = np.zeros((RES,) * 3, bool)
    plate[1:15, 2:14, 7:9] = True
    return {"slab": slab, "bar": bar, "ell": ell, "plate": plate}


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    cache = tmp_path_factory.mktemp("modes")
    shapes = _shapes()
    lams = {n: shape_modes(o, NU, cache_dir=cache).eigenvalues for n, o in shapes.items()}
    return shapes, lams, cache


def _impacts(occupancy, material, size_m, cache, seed=0, n_hits=4):
    """A second of ``n_hits`` impacts at random surface points of the shape, synthesized."""
    model = modal_model(VoxelGrid(occupancy, size_m), material, cache_dir=cache, poisson_ratio=NU)
    rng = np.random.default_rng(seed)
    surface = surface_voxels(occupancy)
    hits = []
    for t in np.linspace(0.0, 0.6, n_hits):
        v = surface[rng.integers(len(surface))]
        point = tuple(((v + 0.5) / RES - 0.5) * size_m)
        hits.append(Hit(float(t), point, tuple(rng.normal(size=3)), 0.01))
    return synthesize(model, hits, sr=SR, duration_s=1.0).astype(np.float64), model


def test_peaks_are_where_the_sines_are():
    t = np.arange(SR) / SR
    tones = [(437.3, 1.0), (1210.7, 0.5), (3333.3, 0.25)]
    y = sum(a * np.exp(-3 * t) * np.sin(2 * np.pi * f * t) for f, a in tones)
    peaks = spectral_peaks(y, SR)
    assert len(peaks) == 3
    # loudest first; the parabola puts each within a tenth of a bin (1.35 Hz at 32,768 points)
    np.testing.assert_allclose(peaks, [f for f, _ in tones], atol=0.135)
    assert len(spectral_peaks(y, SR, max_peaks=2)) == 2
    assert spectral_peaks(np.zeros(SR), SR).size == 0  # silence: no peak
    # only the segments are heard: a tone that starts after them is not found
    late = np.where(t >= 0.5, np.sin(2 * np.pi * 900.0 * (t - 0.5)), 0.0) + np.where(
        t < 0.3, np.sin(2 * np.pi * 2500.0 * t), 0.0)
    heard = spectral_peaks(late, SR, segments=[(0.0, 0.3)])
    assert len(heard) >= 1 and abs(heard[0] - 2500.0) < 5 and not np.any(np.abs(heard - 900.0) < 20)
    # new_db: after an onset at 0.5 s, a tone that was already ringing is not the onset's, the new one is
    ringing = np.sin(2 * np.pi * 700.0 * t) + np.where(t >= 0.5, 0.5 * np.sin(2 * np.pi * 1800.0 * (t - 0.5)), 0.0)
    both = spectral_peaks(ringing, SR, segments=[(0.5, 0.8)])
    new = spectral_peaks(ringing, SR, segments=[(0.5, 0.8)], new_db=10.0)
    assert np.any(np.abs(both - 700.0) < 5) and np.any(np.abs(both - 1800.0) < 5)
    assert len(new) == 1 and abs(new[0] - 1800.0) < 5


@pytest.mark.parametrize("material,size_m", [("steel", 0.4), ("glass", 0.6), ("polycarbonate", 0.15)])
def test_impacts_name_their_shape_and_the_shift_is_the_formula(solved, material, size_m):
    shapes, lams, cache = solved
    matcher = ShapeMatcher(list(lams.values()), list(lams))
    for name, occupancy in shapes.items():
        y, model = _impacts(occupancy, material, size_m, cache)
        peaks = spectral_peaks(y, SR)
        fits = matcher.fits(peaks)
        scores = np.array([f.score for f in fits])
        best = int(np.argmax(scores))
        assert matcher.names[best] == name, (name, dict(zip(matcher.names, scores.round(2), strict=True)))
        assert scores[best] - np.sort(scores)[-2] >= 1.0  # named by a clear margin
        # omega = sqrt(lambda) sqrt(E / rho) / h with h the voxel edge (the modal module's formula, by hand)
        mat = get_material(material)
        expected = np.sqrt(mat.youngs_modulus_pa / mat.density_kg_m3) / (size_m / RES) / (2 * np.pi)
        assert abs(fits[best].hz_per_root_eigenvalue / expected - 1) < 0.015
        assert fits[best].matched >= 3


def test_a_scaled_comb_fits_exactly_and_random_peaks_do_not(solved):
    _, lams, _ = solved
    lam = np.sort(lams["ell"])[:12]
    peaks = 1234.5 * np.sqrt(lam[[3, 0, 5, 1, 8, 2]])  # six of its modes, in some loudness order
    fit = comb_fit(peaks, lam)
    # all six matched; modes 4, 6 and 7 lie inside the peaks' range unheard: 6 - 3 x 0.1, by hand
    assert fit.matched == 6 and fit.score == pytest.approx(5.7)
    assert abs(fit.hz_per_root_eigenvalue / 1234.5 - 1) < 1e-9
    rng = np.random.default_rng(0)
    lo, hi = np.log(peaks.min()), np.log(peaks.max())
    for _ in range(20):  # six peaks drawn log-uniformly over the same range fit worse
        assert comb_fit(np.exp(rng.uniform(lo, hi, 6)), lam).score < fit.score
    assert comb_fit([], lam).score == 0 and comb_fit([], lam).hz_per_root_eigenvalue == 0


def test_bad_input_is_a_clear_error(solved):
    _, lams, _ = solved
    with pytest.raises(ParameterError, match="mono"):
        spectral_peaks(np.zeros((10, 2)), SR)
    with pytest.raises(ParameterError, match="NaN"):
        spectral_peaks(np.array([0.0, np.nan] * 100), SR)
    with pytest.raises(ParameterError, match="sample rate"):
        spectral_peaks(np.ones(100), 0)
    with pytest.raises(ParameterError, match="segment"):
        spectral_peaks(np.ones(SR), SR, segments=[(0.5, 0.2)])
    with pytest.raises(ParameterError, match="positive eigenvalue"):
        comb_fit([100.0], [0.0, -1.0])
    with pytest.raises(ParameterError, match="positive numbers of Hz"):
        comb_fit([100.0, -5.0], lams["bar"])
    with pytest.raises(ParameterError, match="tolerance"):
        comb_fit([100.0], lams["bar"], tolerance=0)
    with pytest.raises(ParameterError, match="names for"):
        ShapeMatcher([lams["bar"]], ["a", "b"])
    with pytest.raises(ParameterError, match="at least one shape"):
        ShapeMatcher([])


def test_eigenvalues_read_alone_from_the_cache(solved, tmp_path):
    from mov3d.acoustics.modal import occupancy_key, shape_eigenvalues

    shapes, lams, cache = solved
    np.testing.assert_array_equal(shape_eigenvalues(shapes["bar"], NU, cache_dir=cache), lams["bar"])
    fresh = shape_eigenvalues(shapes["bar"], NU, cache_dir=tmp_path)  # no entry: solved and cached
    np.testing.assert_allclose(fresh, lams["bar"], rtol=1e-6)
    entry = tmp_path / "modes" / f"{occupancy_key(shapes['bar'], NU, 60)}.npz"
    assert entry.is_file()
    entry.write_bytes(b"not an npz")  # damaged: solved again, the same values
    np.testing.assert_allclose(shape_eigenvalues(shapes["bar"], NU, cache_dir=tmp_path), lams["bar"], rtol=1e-6)


def test_known_shapes_vote_over_impacts(solved):
    from mov3d.acoustics.signature import KnownShapes

    shapes, lams, cache = solved
    known = KnownShapes(list(lams), ["box"] * 4, np.array(list(shapes.values())), ShapeMatcher(list(lams.values())))
    y, _ = _impacts(shapes["ell"], "glass", 0.5, cache, seed=3, n_hits=3)  # hits at 0, 0.3, 0.6 s
    parts = [spectral_peaks(y, SR, segments=[(t, t + 0.3)]) for t in (0.0, 0.3, 0.6)]
    one = known.match(parts[0])
    voted = known.match(parts)
    assert one["impacts"] == 1 and voted["impacts"] == 3
    assert voted["name"] == "ell" and voted["trusted"] and voted["peaks"] == sum(len(p) for p in parts)
    # the vote is the sum of each impact's scores
    expected = sum(known.matcher.scores(p) for p in parts)
    assert voted["score"] == pytest.approx(expected.max(), abs=1e-3)
    assert voted["margin"] == pytest.approx(np.diff(np.sort(expected)[-2:])[0], abs=1e-3)
    assert not known.match([])["trusted"]  # nothing heard: nothing named


def test_the_named_shapes_comb_keeps_its_own_ring_in_a_collision(solved):
    """Two objects struck at the same instants (a glass slab and a steel bar colliding, four times): the comb
    of each shape lies on its own modes (the modal model's frequencies within the matcher's tolerance), and the
    damping fit of only the decays near it names each one's material from the one mix (one fit of every decay
    names one material for both)."""
    from mov3d.acoustics.damping import classify_material, impact_decays, near_modes
    from mov3d.acoustics.signature import comb_modes, impact_peaks
    from mov3d.scenes.sample import OBJECT_MATERIALS

    shapes, lams, cache = solved
    glass, model_g = _impacts(shapes["slab"], get_material("glass"), 0.6, cache, seed=1)
    steel, model_s = _impacts(shapes["bar"], get_material("steel"), 0.4, cache, seed=2)
    mix = glass / np.abs(glass).max() + steel / np.abs(steel).max()
    onsets = [float(t) for t in np.linspace(0.0, 0.6, 4)]
    sets = impact_peaks(mix, SR, onsets)
    decays = impact_decays(mix, SR, onsets, before_gap_s=0.0)
    for name, truth, model in (("slab", "glass", model_g), ("bar", "steel", model_s)):
        modes = comb_modes(lams[name], sets)
        np.testing.assert_allclose(modes[:6], np.sort(model.frequencies_hz)[:6], rtol=0.012)
        mine = near_modes(decays, modes)
        assert len(mine) >= 3 and classify_material(mine, OBJECT_MATERIALS) == truth
    assert comb_modes(lams["slab"], []).size == 0


def test_sound_material_names_the_object_and_with_known_shapes_the_one_its_comb_names(solved, tmp_path, capsys):
    """`mov3d sound material`: a glass object's impacts named glass from the detected onsets and from given ones;
    the glass-and-steel collision mix read with the known shapes gives the material of the shape its comb names
    (read from that shape's modes only); bad input is one clear error."""
    from mov3d.acoustics.damping import material_of_sound
    from mov3d.acoustics.signature import KnownShapes
    from mov3d.acoustics.wav import write_wav
    from mov3d.cli import main

    shapes, lams, cache = solved
    glass, _ = _impacts(shapes["slab"], get_material("glass"), 0.6, cache, seed=1)
    steel, _ = _impacts(shapes["bar"], get_material("steel"), 0.4, cache, seed=2)
    write_wav(tmp_path / "glass.wav", (glass / np.abs(glass).max() * 0.5).astype(np.float32), SR)
    assert main(["sound", "material", str(tmp_path / "glass.wav"), "--json"]) == 0
    found = json.loads(capsys.readouterr().out)
    assert found["material"] == "glass" and found["modes"] >= 3
    hits = np.linspace(0.0, 0.6, 4)  # the first, at 0 s, has no sound before it to rise from: not detected
    assert len(found["onsets_s"]) >= 3 and all(np.abs(hits - t).min() < 0.03 for t in found["onsets_s"])
    assert list(found["misfit"])[0] == "glass" and found["rayleigh_alpha_per_s"] < 3  # glass: alpha 1 /s
    assert main(["sound", "material", str(tmp_path / "glass.wav"), "--onsets", "0,0.2,0.4,0.6"]) == 0
    assert "glass" in capsys.readouterr().out.splitlines()[0]
    known = KnownShapes(list(lams), ["box"] * 4, np.array(list(shapes.values())), ShapeMatcher(list(lams.values())))
    mix = glass / np.abs(glass).max() + steel / np.abs(steel).max()
    onsets = [float(t) for t in np.linspace(0.0, 0.6, 4)]
    found = material_of_sound(mix, SR, onsets, known=known)
    assert found["comb"] and found["shape"] in ("slab", "bar")
    assert found["material"] == {"slab": "glass", "bar": "steel"}[found["shape"]]
    assert material_of_sound(np.zeros(SR), SR)["material"] is None  # silence: no onset, no material
    assert main(["sound", "material", str(tmp_path / "missing.wav")]) == 2
    assert "not found" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["sound", "material", str(tmp_path / "glass.wav"), "--onsets", "x"])
