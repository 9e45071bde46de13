"""Material from sound by physics: measure how fast each mode of an impact rings down, and compare
the decay rates with each material's Rayleigh damping.

In a modal model every mode of an object of material m decays at ``d(ω) = (α_m + β_m ω²) / 2``
(:meth:`mov3d.acoustics.materials.Material.decay_rate`) whatever the object's shape, size and the hit:
size and shape move the frequencies, not the curve ``d(ω)``. So a handful of (frequency, decay) pairs
read off a recording names the material without any training:

1. :func:`mode_decays`: after an onset, the short-time spectrum (Hann window ``n_fft``, hop ``hop``)
   of the first full window; its peaks within ``dynamic_range_db`` of the loudest that are ``new_db``
   louder than just before the onset (a mode still ringing from an earlier sound is not this
   impact's); each peak's level (dB) followed over the windows until it has fallen 30 dB or the
   segment ends, and a straight line fitted: an amplitude ``e^{-d t}`` falls ``8.686 d`` dB/s.
2. :func:`material_misfits`: for each candidate material, the median over the measured modes of
   ``(ln d - ln d_m(ω))²``: the median, because in a mix some peaks belong to other sounds.
3. :func:`fit_rayleigh`: the (α, β) of the measured decays (non-negative least squares), for people.

Measured on the seen-shape scene set (``python -m benchmarks material_audio --data SEEN``): see
``docs/results.md``. Limits: materials whose curves nearly coincide (the table's ceramic and iron differ
by ~1 dB over 0.25 s) are told apart only by the low modes' ring; a mode ringing under a louder one of
another object, or an onset shared by two objects (a collision) is read as one sound.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mov3d.errors import ParameterError

DB_PER_NEPER = 20 * np.log10(np.e)  # an amplitude e^{-d t} falls 8.686 d dB/s


@dataclass(frozen=True)
class ModeDecay:
    """One spectral peak after an onset: its frequency (Hz), decay rate d (1/s, amplitude ``e^{-d t}``)
    and level (dB, the first full window after the onset)."""

    frequency_hz: float
    decay_per_s: float
    level_db: float


def _spectra_db(y: np.ndarray, n_fft: int, hop: int) -> np.ndarray | None:
    from mov3d.acoustics.spectrogram import hann

    n = 1 + (len(y) - n_fft) // hop
    if n < 1:
        return None
    idx = np.arange(n_fft)[None] + hop * np.arange(n)[:, None]
    return 20 * np.log10(np.abs(np.fft.rfft(y[idx] * hann(n_fft), axis=1)) + 1e-9)


def mode_decays(y: np.ndarray, sr: int, onset_s: float, end_s: float, *, n_fft: int = 1024, hop: int = 128,
                max_modes: int = 25, dynamic_range_db: float = 45.0, new_db: float = 10.0,
                min_hz: float = 80.0, fall_db: float = 30.0, before_gap_s: float = 0.025,
                rise_db: float | None = None) -> list[ModeDecay]:
    """The decaying modes of the sound between ``onset_s`` and ``end_s`` (e.g. the next onset): at
    most ``max_modes``, loudest first. Fewer than 4 analysis windows in the segment: none. "Before the
    onset" is the window ending ``before_gap_s`` earlier: a detected onset lags the impact by a few
    milliseconds, and the window just before it would already hold the new ring. With ``rise_db``, a peak's
    line also ends where its level rises that many dB above its lowest so far (struck again: an onset
    missed, or another body's impact at that frequency)."""
    y = np.asarray(y, dtype=np.float64)
    if y.ndim != 1 or not isinstance(sr, int | np.integer) or sr <= 0:
        raise ParameterError("mode_decays needs a mono signal and a positive integer sample rate")
    if not (np.isfinite(onset_s) and np.isfinite(end_s)):
        raise ParameterError(f"onset and end must be finite times, got {onset_s!r}, {end_s!r}")
    start = max(int(round(onset_s * sr)), 0)
    spectra = _spectra_db(y[start:max(int(round(end_s * sr)), start)], n_fft, hop)
    if spectra is None or len(spectra) < 4:
        return []
    first = spectra[1]  # window 0 holds the attack; window 1 lies on the ring
    lead = start - max(64, int(before_gap_s * sr))  # before the onset: what was already ringing
    before = _spectra_db(y[lead - n_fft:lead], n_fft, hop) if lead >= n_fft else None
    before = before[-1] if before is not None else np.full_like(first, -np.inf)
    freqs = np.fft.rfftfreq(n_fft, 1 / sr)
    inner = first[1:-1]
    peak = (inner > first[:-2]) & (inner >= first[2:]) & (inner > first.max() - dynamic_range_db) \
        & (inner > before[1:-1] + new_db) & (freqs[1:-1] >= min_hz)
    bins = np.flatnonzero(peak) + 1
    bins = bins[np.argsort(-first[bins])][:max_modes]
    times = np.arange(len(spectra) - 1) * hop / sr
    out = []
    for b in bins:
        level = spectra[1:, b]
        ended = level < level[0] - fall_db
        if rise_db is not None:
            ended |= level > np.minimum.accumulate(level) + rise_db
        below = np.flatnonzero(ended)
        stop = max(int(below[0]) if len(below) else len(level), 3)
        slope = np.polyfit(times[:stop], level[:stop], 1)[0]  # dB/s
        out.append(ModeDecay(float(freqs[b]), float(max(-slope / DB_PER_NEPER, 1e-3)), float(first[b])))
    return out


def impact_decay_sets(y: np.ndarray, sr: int, onsets_s, *, all_onsets_s=None, max_impacts: int = 5,
                      max_ring_s: float = 0.5, n_fft: int = 1024, hop: int = 128,
                      **kwargs) -> list[list[ModeDecay]]:
    """The mode decays after up to ``max_impacts`` of ``onsets_s`` (an object's onsets, the preferred
    first: e.g. the strongest), one list per impact used: each segment ends at the next onset of
    ``all_onsets_s`` (every audible onset of the recording; default ``onsets_s``) or after ``max_ring_s``.
    An onset whose segment is too short to follow a decay (under ``n_fft + 3 hop`` samples) is passed over."""
    every = np.sort(np.asarray(list(all_onsets_s) if all_onsets_s is not None else list(onsets_s), dtype=float))
    shortest = (n_fft + 3 * hop) / sr
    out: list[list[ModeDecay]] = []
    for t in np.asarray(list(onsets_s), dtype=float):
        later = every[every > t + 0.005]
        end = min(later[0] if len(later) else t + max_ring_s, t + max_ring_s)
        if end - t < shortest:
            continue
        out.append(mode_decays(y, sr, float(t), float(end), n_fft=n_fft, hop=hop, **kwargs))
        if len(out) == max_impacts:
            break
    return out


def impact_decays(y: np.ndarray, sr: int, onsets_s, **kwargs) -> list[ModeDecay]:
    """Every mode decay of :func:`impact_decay_sets` (the same arguments), the impacts' lists joined."""
    return [d for impact in impact_decay_sets(y, sr, onsets_s, **kwargs) for d in impact]


def own_decays(sets_by_object: dict, *, sr: int = 44100, n_fft: int = 1024, tolerance_bins: float = 1.5,
               min_modes: int = 3) -> dict:
    """Each object's decays without the peaks of the bodies that rang with it, from the same recording.

    ``sets_by_object`` maps an object (e.g. a track id) to its :func:`impact_decay_sets` (one list per
    impact) read from one mix. A new peak after an object's onset may be another body's: the other object
    of a collision, or the floor struck at every bounce. An object's own modes recur over its own impacts
    (its frequencies do not change; which modes a hit excites does), the other body's over that body's
    impacts, and the floor's over everyone's. So a decay is kept where its frequency (within
    ``tolerance_bins`` bins of ``n_fft`` at ``sr``) is a peak in a larger fraction of this object's impacts
    than of any other object's. Where fewer than ``min_modes`` decays remain, all of the object's are kept
    (the plain fit). A lone object keeps everything."""
    if tolerance_bins <= 0 or sr <= 0 or n_fft <= 0:
        raise ParameterError("own_decays needs a positive tolerance, sample rate and FFT size")
    tol = tolerance_bins * sr / n_fft
    freqs = {k: [np.array([d.frequency_hz for d in impact]) for impact in sets if len(impact)] for k, sets in
             sets_by_object.items()}

    def share(k, f: float) -> float:  # the fraction of k's impacts (those with a peak) with a peak near f
        impacts = freqs[k]
        return sum(bool(np.any(np.abs(v - f) <= tol)) for v in impacts) / len(impacts) if impacts else 0.0

    out = {}
    for k, sets in sets_by_object.items():
        every = [d for impact in sets for d in impact]
        others = [j for j in sets_by_object if j != k]
        mine = [d for d in every if all(share(k, d.frequency_hz) > share(j, d.frequency_hz) for j in others)]
        out[k] = mine if len(mine) >= min_modes else every
    return out


def near_modes(decays: list[ModeDecay], modes_hz, *, tolerance: float = 0.012, sr: int = 44100,
               n_fft: int = 1024) -> list[ModeDecay]:
    """The decays whose frequency lies near one of ``modes_hz`` (e.g. the modes of the shape that the
    sound's comb names, :func:`mov3d.acoustics.signature.comb_modes`): within ``tolerance`` (relative) or
    half a bin of :func:`mode_decays`' spectrum (``sr / n_fft``: it reads a peak's bin, not between bins),
    whichever is wider. In a mix the others are another object's ring, or noise."""
    modes = np.sort(np.asarray(modes_hz, dtype=np.float64).reshape(-1))
    if modes.size and not (np.isfinite(modes).all() and (modes > 0).all()):
        raise ParameterError("mode frequencies must be positive numbers of Hz")
    if not modes.size:
        return []
    half_bin = 0.5 * sr / n_fft
    out = []
    for d in decays:
        i = np.searchsorted(modes, d.frequency_hz)
        gap = min(abs(modes[j] - d.frequency_hz) for j in (i - 1, i) if 0 <= j < modes.size)
        if gap <= max(tolerance * d.frequency_hz, half_bin):
            out.append(d)
    return out


def material_misfits(decays: list[ModeDecay], materials) -> dict[str, float]:
    """Median over the decays of ``(ln d - ln d_m(ω))²`` for each material (lower: fits better)."""
    from mov3d.acoustics.materials import get_material

    if not decays:
        raise ParameterError("no mode decays to compare with the materials")
    omega = 2 * np.pi * np.array([d.frequency_hz for d in decays])
    measured = np.log([d.decay_per_s for d in decays])
    out = {}
    for name in materials:
        m = get_material(name)
        out[m.name] = float(np.median((measured - np.log(m.decay_rate(omega))) ** 2))
    return out


RISE_DB = 6.0
"""Where a followed peak rises this many dB above its lowest level so far, something struck again (an onset
missed between two detected ones): :func:`mode_decays` ends its line there when given ``rise_db``, as ``mov3d
reconstruct`` does. Chosen on the seen-shape set's scenes 80-240, the mix at detected onsets each given to the
right object (with :func:`own_decays`; 69 val/test objects): 0.551 → 0.609 (3 dB: 0.594, 10 dB: 0.565); its first
80 scenes 0.483 either way. Through ``mov3d reconstruct`` on seven sets it moves the material by -0.06 to +0.05
per set (session 29 in docs/results.md)."""

CODEC_RANGE_DB = 25.0
"""``mov3d reconstruct`` reads the mix from the video's audio track, coded lossily (AAC): its peaks within this
many dB of the loudest after the onset (:func:`mode_decays`' ``dynamic_range_db``; 45 for clean sound). A
codec's noise follows the loudest sound of each frame, so a quiet mode's line is noise (the seen-shape set's video
audio against its WAV at the same impacts: a decay off by > 20% for 14% of the peaks within 5 dB of the
loudest, 38% of those 25-50 dB below). Session 29 in docs/results.md."""

MAX_MISFIT = 0.3
"""A fit whose best material's misfit (:func:`material_misfits`) is larger fits none of them well; ``mov3d
reconstruct`` then leaves the material to the network. Chosen on four product sets (seen, unlike, new shapes,
pybullet meshes: the material a user reads 0.530 → 0.554; 0.2: 0.541, 0.5: 0.552) and checked on four others
(robosuite meshes, generic validation and test, unseen test: 0.456 → 0.495), ``benchmarks reconstruct_quality
--save-materials``; session 27 in docs/results.md."""


def classify_material(decays: list[ModeDecay], materials, *, min_modes: int = 3,
                      max_misfit: float | None = None) -> str | None:
    """The material whose damping fits ``decays`` best; None with fewer than ``min_modes`` decays, or where
    ``max_misfit`` is given and the best misfit exceeds it."""
    if len(decays) < min_modes:
        return None
    misfits = material_misfits(decays, materials)
    best = min(misfits, key=misfits.get)
    return None if max_misfit is not None and misfits[best] > max_misfit else best


def nnls_two(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """argmin ||a x - b|| over x >= 0 for a two-column ``a`` (what :func:`scipy.optimize.nnls`
    returns, without importing scipy.optimize, ~0.3 s of a cold ``mov3d reconstruct``): the
    unconstrained least squares when it is non-negative, else the better of the two one-variable
    solutions clipped at 0 (the optimum of a convex problem on the quadrant lies on an edge then)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if a.ndim != 2 or a.shape[1] != 2 or len(a) != len(b):
        raise ParameterError(f"nnls_two needs a (n, 2) matrix and (n,) values, got {a.shape}, {b.shape}")
    x, *_ = np.linalg.lstsq(a, b, rcond=None)
    if np.all(x >= 0):
        return x
    best, best_r = np.zeros(2), float(b @ b)
    for k in range(2):
        col = a[:, k]
        norm = float(col @ col)
        if norm > 0:
            trial = np.zeros(2)
            trial[k] = max(float(col @ b) / norm, 0.0)
            r = float(np.sum((a @ trial - b) ** 2))
            if r < best_r:
                best, best_r = trial, r
    return best


def fit_rayleigh(decays: list[ModeDecay], *, keep: float = 0.8) -> tuple[float, float]:
    """(α 1/s, β s) ≥ 0 minimising Σ (d_i - (α + β ω_i²)/2)² / d_i² (relative errors: every mode
    counts, fast or slow), robustly: decays at :func:`mode_decays`' floor (a level that did not fall: 1e-3 /s)
    are left out where two others remain — with relative errors one of them outweighs every real mode a
    million-fold, and the fit collapsed to α = β = 0 on a recorded plastic ring — and after a first fit only the
    ``keep`` fraction that fits best (in log decay) is fitted again (a mix's or a beat's odd peaks)."""
    if len(decays) < 2:
        raise ParameterError("fitting α and β needs at least two mode decays")
    omega = 2 * np.pi * np.array([d.frequency_hz for d in decays])
    d = np.array([d.decay_per_s for d in decays])
    real = d > 2e-3
    if real.sum() >= 2:
        omega, d = omega[real], d[real]

    def fit(w, rate):
        design = np.stack([0.5 * np.ones_like(w), 0.5 * w**2], 1) / rate[:, None]
        scale = np.abs(design).max(0)
        return nnls_two(design / scale, np.ones_like(rate)) / scale

    alpha, beta = fit(omega, d)
    n = max(2, int(np.ceil(keep * len(d))))
    if n < len(d):
        model = np.maximum(0.5 * (alpha + beta * omega**2), 1e-12)
        best = np.argsort(np.abs(np.log(d) - np.log(model)), kind="stable")[:n]
        alpha, beta = fit(omega[best], d[best])
    return float(alpha), float(beta)


def read_material(decays: list[ModeDecay]) -> dict:
    """What ``decays`` say of the material, as ``mov3d reconstruct`` and ``mov3d sound material`` report it:
    ``modes``, and with 3 or more the fitted Rayleigh α and β (:func:`fit_rayleigh`), every object material's
    misfit, best first (:func:`material_misfits`), and ``material``: the best one, or None beyond
    :data:`MAX_MISFIT` (then ``closest`` and ``why``); with fewer, ``material`` None and ``why``."""
    from mov3d.acoustics.materials import OBJECT_MATERIALS

    if len(decays) < 3:
        return {"material": None, "modes": len(decays), "why": "too few ringing modes after its onsets (under 3)"}
    alpha, beta = fit_rayleigh(decays)
    misfits = {k: round(v, 4) for k, v in sorted(material_misfits(decays, OBJECT_MATERIALS).items(),
                                                 key=lambda kv: kv[1])}
    closest, misfit = next(iter(misfits.items()))
    out = {"material": closest, "modes": len(decays), "rayleigh_alpha_per_s": round(alpha, 4),
           "rayleigh_beta_s": float(f"{beta:.4g}"), "misfit": misfits}
    if misfit > MAX_MISFIT:  # fits no material well
        out.update(material=None, closest=closest,
                   why=f"the ring fits no material well (the closest, {closest}, misfit {misfit:.3g} > {MAX_MISFIT})")
    return out


def named_shape_decays(decays: list[ModeDecay], known, peak_sets, *, sr: int = 44100,
                       min_modes: int = 3) -> tuple[list[ModeDecay] | None, dict | None]:
    """The decays of the shape a sound's modal comb names among ``known``
    (:class:`~mov3d.acoustics.signature.KnownShapes`, matched on ``peak_sets``, one per impact): those near its
    modes (:func:`near_modes` of :func:`~mov3d.acoustics.signature.comb_modes`) where the match is trusted and
    ``min_modes`` or more remain, else None; and the match (None without a peak set)."""
    from mov3d.acoustics.signature import comb_modes

    match = known.match(peak_sets) if peak_sets else None
    if not match or not match["trusted"]:
        return None, match
    mine = near_modes(decays, comb_modes(known.matcher.eigenvalues[match["index"]], peak_sets), sr=sr)
    return (mine if len(mine) >= min_modes else None), match


def material_of_sound(y: np.ndarray, sr: int, onsets_s=None, *, known=None, max_impacts: int = 5) -> dict:
    """The material of one object's impact sound ``y`` (what ``mov3d sound material`` prints): the onsets
    (``onsets_s``, else :func:`mov3d.tracking.onsets.detect_onsets`, refined), the decays after up to
    ``max_impacts`` of them (:func:`impact_decays`, each segment ending at the next onset), and what they say
    (:func:`read_material`). ``known`` (:class:`~mov3d.acoustics.signature.KnownShapes`): where the sound's
    modal comb names one of its shapes clearly, only the decays near that shape's modes count
    (:func:`named_shape_decays`; ``comb`` says whether they did)."""
    y = np.asarray(y, dtype=np.float64)
    if y.ndim != 1 or not y.size or not np.isfinite(y).all():
        raise ParameterError("expected a non-empty mono sound of finite samples")
    if onsets_s is None:
        from mov3d.tracking.onsets import REFINED_GAP_S, detect_onsets, refine_onsets

        onsets = [float(t) for t in refine_onsets(y, sr, detect_onsets(y, sr))]
        gap = REFINED_GAP_S
    else:
        onsets = sorted(float(t) for t in onsets_s)
        gap = 0.0  # given times are the impacts' own
    out = {"onsets_s": [round(t, 4) for t in onsets], "impacts": 0, "modes": 0, "material": None}
    if not onsets:
        return {**out, "why": "no onset heard"}
    decays = impact_decays(y, sr, onsets, all_onsets_s=onsets, max_impacts=max_impacts, before_gap_s=gap,
                           rise_db=RISE_DB)
    out["impacts"] = min(len(onsets), max_impacts)
    if known is not None:
        from mov3d.acoustics.signature import NEW_DB, impact_peaks

        mine, match = named_shape_decays(decays, known, impact_peaks(y, sr, onsets, new_db=NEW_DB), sr=sr)
        out["shape"], out["comb"] = (match["name"] if match else None), mine is not None
        decays = mine if mine is not None else decays
    return {**out, **read_material(decays)}
