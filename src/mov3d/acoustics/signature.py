"""Shape from sound by physics: which of a set of known shapes an impact sound's modal frequencies fit.

A solid's modes ring at ``ω_i = sqrt(λ_i) · sqrt(E / ρ) / h`` (:func:`mov3d.acoustics.modal.modal_model`):
``λ_i`` the dimensionless eigenvalues of its voxel shape at one Poisson ratio, ``E`` and ``ρ`` its
material's Young's modulus and density, ``h`` its voxel edge. Material and size scale every frequency by
one factor; the shape alone sets their ratios. On a log-frequency axis a shape's modes are a fixed comb
shifted by an unknown amount, so the peaks of a recording name the shape among known ones without any
training, whatever the material and size:

1. :func:`spectral_peaks`: the loudest peaks of the sound's spectrum (Hann windows of ``n_fft``, the
   largest magnitude over time per bin, so that every impact's ringing counts; each peak's frequency
   refined by a parabola through the log magnitudes of its bin and its neighbours).
2. :func:`comb_fit`: for one shape, every shift that puts one of its modes on one of the loudest peaks
   (``anchors``), scored as the peaks that then lie within ``tolerance`` (relative) of a mode, less
   ``penalty`` for each mode inside the peaks' range that no peak is near (a mode a hit did not excite
   costs little; a comb dense enough to match anything pays for its density). The best shift gives
   ``hz_per_root_eigenvalue``, ``sqrt(E / ρ) / (2π h)``.
3. :class:`ShapeMatcher`: the scores of a set of shapes (a shape bank, a model's shape library).

The defaults (15 peaks within 30 dB of the loudest, 4 anchors, tolerance 1.2%, penalty 0.1) were chosen
on the seen-shape scene set's validation objects, each heard alone (``python -m benchmarks modal_retrieval``; figures in
``docs/results.md``). Limits: heavily damped materials (wood, plastic) give broad, few peaks, and are named
far less often; a shape bank solved at one Poisson ratio reads another material's ratios ~0.5% off
(5% at worst, ``README``), inside the tolerance; in a mix, other objects' peaks are noise to every shape.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mov3d.errors import ParameterError

TOLERANCE = 0.012  # relative frequency distance within which a peak counts as a mode's
PENALTY = 0.1  # per predicted mode inside the peaks' range with no peak near it
ANCHORS = 4  # the loudest peaks a shift may put a mode on
MAX_PEAKS = 15
RIPPLE_SPAN, RIPPLE_DB = 0.04, 12.0  # a peak this close to a louder one and this much weaker is its ripple


def spectral_peaks(y: np.ndarray, sr: int, *, segments=None, new_db: float | None = None, n_fft: int = 32768,
                   max_peaks: int = MAX_PEAKS,
                   prominence_db: float = 10.0, dynamic_range_db: float = 30.0, min_hz: float = 30.0,
                   min_separation: float = 0.01) -> np.ndarray:
    """The frequencies (Hz, loudest first, at most ``max_peaks``) of the peaks of a mono sound ``y``:
    local maxima of the largest short-time magnitude per bin that stand ``prominence_db`` above their
    surroundings, within ``dynamic_range_db`` of the loudest, at ``min_hz`` or more, each at least
    ``min_separation`` (relative) from every louder one, and not ``RIPPLE_DB`` below a louder one within
    ``RIPPLE_SPAN`` (the ripple an onset inside a window leaves beside a strong mode). ``segments``:
    (start, end) seconds, the only parts heard (e.g. after one object's impacts in a mix); one shorter
    than ``n_fft`` is one window of its own length, zero-padded; with ``new_db``, a segment's bins count only
    where they are ``new_db`` louder than in as long a stretch just before it (what an earlier sound, still
    ringing, already held is not this onset's). A silent sound has none (an empty array)."""
    from scipy.signal import find_peaks

    y = np.asarray(y, dtype=np.float64)
    if y.ndim != 1 or y.size == 0:
        raise ParameterError(f"expected a non-empty mono sound (1-D samples), got shape {y.shape}")
    if not np.isfinite(y).all():
        raise ParameterError("the sound holds NaN or infinite samples")
    if not isinstance(sr, int | np.integer) or sr <= 0:
        raise ParameterError(f"sample rate must be a positive integer, got {sr!r}")
    if not isinstance(n_fft, int | np.integer) or n_fft < 16:
        raise ParameterError(f"n_fft must be an integer >= 16, got {n_fft!r}")
    if not isinstance(max_peaks, int | np.integer) or max_peaks < 1:
        raise ParameterError(f"max_peaks must be a positive integer, got {max_peaks!r}")
    if not np.abs(y).max() > 0:
        return np.zeros(0)
    if segments is None:
        parts = [(y, None)]
    else:
        parts = []
        for seg in segments:
            start, end = (float(v) for v in seg)
            if not (np.isfinite(start) and np.isfinite(end) and 0 <= start < end):
                raise ParameterError(f"a segment must be (start, end) seconds with 0 <= start < end, got {seg!r}")
            a, b = int(round(start * sr)), int(round(end * sr))
            part = y[a:b]
            if part.size >= 16:
                before = y[max(0, a - part.size):a] if new_db is not None else None
                parts.append((part, before))
    spectrum = np.zeros(n_fft // 2 + 1)
    hop, window = n_fft // 4, np.hanning(n_fft)
    for part, before in parts:
        if part.size <= n_fft:  # one window of the part's own length, zero-padded to n_fft
            taper = np.hanning(part.size)
            heard = np.abs(np.fft.rfft(part * taper, n_fft))
            if before is not None and before.size == part.size:  # only what is new at this onset
                earlier = np.abs(np.fft.rfft(before * taper, n_fft))
                heard = np.where(heard >= earlier * 10 ** (new_db / 20), heard, 0.0)
            np.maximum(spectrum, heard, out=spectrum)
            continue
        for start in range(0, part.size - n_fft + 1, hop):
            np.maximum(spectrum, np.abs(np.fft.rfft(part[start:start + n_fft] * window)), out=spectrum)
    if not spectrum.max() > 0:
        return np.zeros(0)
    db = 20 * np.log10(spectrum + 1e-12 * spectrum.max())
    index, _ = find_peaks(db, prominence=prominence_db, distance=3)
    index = index[(index > 0) & (index < db.size - 1)]
    # a parabola through the peak bin and its neighbours (log magnitude): the peak between bins
    left, mid, right = db[index - 1], db[index], db[index + 1]
    curve = left - 2 * mid + right
    offset = np.where(curve < 0, 0.5 * (left - right) / np.where(curve < 0, curve, -1), 0.0)
    hz = (index + np.clip(offset, -0.5, 0.5)) * sr / n_fft
    keep = (hz >= min_hz) & (mid >= mid.max(initial=-np.inf) - dynamic_range_db)
    hz, level = hz[keep], mid[keep]
    chosen: list[tuple[float, float]] = []  # (Hz, dB), loudest first
    for k in np.argsort(-level, kind="stable"):
        f, lv = float(hz[k]), float(level[k])
        # beside a louder peak: the same mode, or the ripple an onset inside a window leaves around it
        if all(abs(f / g - 1) >= min_separation and not (abs(f / g - 1) < RIPPLE_SPAN and gl - lv > RIPPLE_DB)
               for g, gl in chosen):
            chosen.append((f, lv))
            if len(chosen) == max_peaks:
                break
    return np.array([f for f, _ in chosen])


@dataclass(frozen=True)
class CombFit:
    """How one shape's modes fit a sound's peaks: ``score`` (peaks within the tolerance of a mode, less
    the penalty for unmatched modes inside the peaks' range), ``matched`` (those peaks) and
    ``hz_per_root_eigenvalue`` (the best shift: frequency = this × sqrt(eigenvalue); 0 when no peak)."""

    score: float
    matched: int
    hz_per_root_eigenvalue: float


def _check_eigenvalues(eigenvalues) -> np.ndarray:
    lam = np.asarray(eigenvalues, dtype=np.float64).reshape(-1)
    lam = lam[np.isfinite(lam) & (lam > 0)]  # rigid-body (zero) modes do not ring
    if lam.size == 0:
        raise ParameterError("a shape needs at least one positive eigenvalue")
    return np.sort(lam)


def comb_fit(peaks_hz, eigenvalues, *, tolerance: float = TOLERANCE, anchors: int = ANCHORS,
             penalty: float = PENALTY) -> CombFit:
    """The best :class:`CombFit` of one shape (its dimensionless ``eigenvalues``) to ``peaks_hz`` (loudest
    first, :func:`spectral_peaks`), over every shift that puts a mode on one of the ``anchors`` loudest
    peaks."""
    if not 0 < tolerance < 1:
        raise ParameterError(f"tolerance must be a relative distance in (0, 1), got {tolerance!r}")
    if penalty < 0:
        raise ParameterError(f"penalty must be >= 0, got {penalty!r}")
    peaks = np.asarray(peaks_hz, dtype=np.float64).reshape(-1)
    if peaks.size and not (np.isfinite(peaks).all() and (peaks > 0).all()):
        raise ParameterError("peak frequencies must be positive numbers of Hz")
    comb = 0.5 * np.log(_check_eigenvalues(eigenvalues))  # log frequency less the shift
    if peaks.size == 0:
        return CombFit(0.0, 0, 0.0)
    logs = np.log(peaks)
    tol = np.log1p(tolerance)
    shifts = (logs[:max(1, int(anchors)), None] - comb[None, :]).reshape(-1)  # (n_shifts,)
    predicted = comb[None, :] + shifts[:, None]  # (n_shifts, n_modes)
    near = np.abs(logs[None, :, None] - predicted[:, None, :]) < tol  # (n_shifts, n_peaks, n_modes)
    matched = near.any(2).sum(1)
    inside = ((predicted > logs.min() - tol) & (predicted < logs.max() + tol)).sum(1)
    unmatched = np.maximum(inside - near.any(1).sum(1), 0)  # modes in range with no peak near
    score = matched - penalty * unmatched
    best = int(np.argmax(score))
    return CombFit(float(score[best]), int(matched[best]), float(np.exp(shifts[best])))


class ShapeMatcher:
    """Known shapes' modal combs, scored against a sound's peaks (:func:`comb_fit` for each).

    ``eigenvalues``: per shape its dimensionless eigenvalues (:func:`mov3d.acoustics.modal.shape_modes`
    at one Poisson ratio); ``names``: its labels (default ``0..n-1``)."""

    def __init__(self, eigenvalues: Sequence, names: Sequence[str] | None = None, *,
                 tolerance: float = TOLERANCE, anchors: int = ANCHORS, penalty: float = PENALTY):
        self.eigenvalues = [_check_eigenvalues(lam) for lam in eigenvalues]
        if not self.eigenvalues:
            raise ParameterError("a shape matcher needs at least one shape")
        self.names = [str(i) for i in range(len(self.eigenvalues))] if names is None else [str(n) for n in names]
        if len(self.names) != len(self.eigenvalues):
            raise ParameterError(f"{len(self.names)} names for {len(self.eigenvalues)} shapes")
        self.tolerance, self.anchors, self.penalty = tolerance, anchors, penalty

    def __len__(self) -> int:
        return len(self.eigenvalues)

    def fits(self, peaks_hz) -> list[CombFit]:
        """Each shape's :class:`CombFit` to ``peaks_hz``."""
        return [comb_fit(peaks_hz, lam, tolerance=self.tolerance, anchors=self.anchors, penalty=self.penalty)
                for lam in self.eigenvalues]

    def scores(self, peaks_hz) -> np.ndarray:
        """(n_shapes,) each shape's score."""
        return np.array([f.score for f in self.fits(peaks_hz)])

    def ranking(self, peaks_hz) -> np.ndarray:
        """Shape indices, best first (ties in index order)."""
        return np.argsort(-self.scores(peaks_hz), kind="stable")


TRUST_MARGIN = 1.0  # the best score less the second best at which a match is trusted (benchmarks/modal_retrieval:
# on the seen-shape set's validation objects, heard alone, 75% of objects reach it and 98% of those are right)
SEGMENT_S = 0.5  # at most this much sound after an onset belongs to it
NEW_DB = 10.0  # in a mix, a bin is an onset's where it is this much louder than just before it (validation objects
# of the seen-shape set, the mix at true impact times: top-1 0.40 with all bins, 0.44 / 0.46 / 0.46 at 3 / 10 / 15 dB)


def onset_segments(onsets_s, all_onsets_s, *, segment_s: float = SEGMENT_S) -> list[tuple[float, float]]:
    """(start, end) seconds after each of ``onsets_s``, each ending at the next of ``all_onsets_s`` (any
    object's) or after ``segment_s``: the parts of a mix that one object's impacts ring in."""
    every = np.sort(np.asarray(list(all_onsets_s), dtype=np.float64))
    out = []
    for t in sorted(float(v) for v in onsets_s):
        later = every[every > t + 1e-6]
        end = min(t + segment_s, float(later[0])) if later.size else t + segment_s
        if end > t:
            out.append((t, end))
    return out


def impact_peaks(y: np.ndarray, sr: int, onsets_s=None, all_onsets_s=None, *, new_db: float | None = None,
                 segment_s: float = SEGMENT_S) -> list[np.ndarray]:
    """One peak set (:func:`spectral_peaks`) per impact, for :meth:`KnownShapes.match`'s vote: the part of
    ``y`` after each of ``onsets_s`` up to the next of ``all_onsets_s`` (default: ``onsets_s``) or
    ``segment_s`` (:func:`onset_segments`), each heard alone (``new_db``: in a mix); the whole of ``y`` as
    one where no onset is given. Parts with no peak are left out."""
    if onsets_s is None or not len(onsets_s):
        sets = [spectral_peaks(y, sr)]
    else:
        segments = onset_segments(onsets_s, onsets_s if all_onsets_s is None else all_onsets_s, segment_s=segment_s)
        sets = [spectral_peaks(y, sr, segments=[seg], new_db=new_db) for seg in segments]
    return [p for p in sets if len(p)]


def comb_modes(eigenvalues, peak_sets, *, heard: bool = False, tolerance: float = TOLERANCE,
               anchors: int = ANCHORS, penalty: float = PENALTY) -> np.ndarray:
    """The mode frequencies (Hz, ascending) that one shape (its dimensionless ``eigenvalues``) rings at in a
    sound: ``sqrt(λ_i)`` times the median over ``peak_sets`` (one per impact, :func:`impact_peaks`) of each
    set's best shift (:func:`comb_fit`) among those that put two or more peaks on modes; with ``heard`` only
    the modes that a peak of some set lies on (within ``tolerance``; a 60-mode comb covers much of the
    spectrum's top octaves, its heard modes a few narrow lines — yet on the seen set's mixes the damping fit
    near every mode named 0.703 of 101 objects, near the heard ones 0.673: ``benchmarks/material_audio``).
    Empty where no set fits. With the shape a
    :class:`KnownShapes` match names, these are the peaks that are this object's
    (:func:`mov3d.acoustics.damping.near_modes`): its ring apart from another object's in a mix."""
    lam = _check_eigenvalues(eigenvalues)
    sets = [np.asarray(p, np.float64).reshape(-1) for p in peak_sets]
    shifts = []
    for peaks in sets:
        fit = comb_fit(peaks, lam, tolerance=tolerance, anchors=anchors, penalty=penalty)
        if fit.matched >= 2:
            shifts.append(fit.hz_per_root_eigenvalue)
    if not shifts:
        return np.zeros(0)
    modes = float(np.median(shifts)) * np.sqrt(lam)
    if heard:
        peaks = np.concatenate(sets)
        near = np.abs(np.log(peaks)[None, :] - np.log(modes)[:, None]) < np.log1p(tolerance)
        modes = modes[near.any(1)]
    return modes


_FROM_BANK: dict = {}  # Bank (mov3d.datasets.bank.open_bank's, kept for the process) -> its KnownShapes


@dataclass(frozen=True)
class KnownShapes:
    """A set of known shapes to name objects among by their sound: each shape's ``name``, ``category``,
    voxels (``grids``, (n, N, N, N) bool, the bank's canonical frame) and modal comb (``matcher``)."""

    names: list[str]
    categories: list[str]
    grids: np.ndarray
    matcher: ShapeMatcher
    source: str = ""

    @classmethod
    def from_bank(cls, root) -> KnownShapes:
        """The shapes of a shape bank (``mov3d synth bank``), their eigenvalues read from its own solves at
        its one Poisson ratio (a bank solved at each material's ratio has no single comb: refused). Read
        once per process and bank version (:func:`~mov3d.datasets.bank.open_bank`'s key): a benchmark
        reconstructs video after video with the same bank."""
        from mov3d.datasets.bank import open_bank

        bank = open_bank(root)  # the same Bank object while its manifest is unchanged
        if bank not in _FROM_BANK:
            _FROM_BANK[bank] = cls._read_bank(bank, root)
        return _FROM_BANK[bank]

    @classmethod
    def _read_bank(cls, bank, root) -> KnownShapes:
        from mov3d.acoustics.modal import shape_eigenvalues
        from mov3d.errors import MovError
        from mov3d.shapes.grid import VoxelGrid

        ratio = bank.config.solve_ratio()
        if ratio is None:
            raise MovError(f"{root}: a bank solved at each material's own Poisson ratio has no one modal comb "
                           "per shape; make the known shapes' bank without --each-ratio")
        names, categories, grids, lams = [], [], [], []
        for entry in bank.entries:
            occupancy = VoxelGrid.load(bank.root / entry["name"] / "voxels.npz").occupancy  # not its mesh
            names.append(entry["name"])
            categories.append(str(entry.get("category", "")))
            grids.append(np.asarray(occupancy, bool))
            lams.append(shape_eigenvalues(occupancy, ratio, max_modes=bank.config.max_modes, cache_dir=bank.root))
        grids = np.array(grids)
        grids.setflags(write=False)  # shared by every caller of from_bank
        return cls(names, categories, grids, ShapeMatcher(lams, names), str(bank.root))

    def _fits(self, peak_sets) -> tuple[list[np.ndarray], list[list[CombFit]], np.ndarray]:
        """(the peak sets — an empty list is one empty set —, each set's fit of every shape, each shape's
        score summed over the sets)."""
        one = isinstance(peak_sets, np.ndarray) or all(np.isscalar(p) for p in peak_sets)
        sets = [np.asarray(peak_sets, np.float64)] if one else [np.asarray(p, np.float64) for p in peak_sets]
        fits = [self.matcher.fits(p) for p in sets]
        return sets, fits, np.sum([[f.score for f in row] for row in fits], axis=0)

    def scores(self, peak_sets) -> np.ndarray:
        """(n_shapes,) each shape's score summed over ``peak_sets`` (as :meth:`match` takes them)."""
        return self._fits(peak_sets)[2]

    def match(self, peak_sets, *, margin: float = TRUST_MARGIN, top: int = 0) -> dict:
        """The best-fitting shape for ``peak_sets`` (one array of peak frequencies, or a list of them: one
        per impact, :func:`impact_peaks`, each shape's scores summed over them — a vote, which ~halves the
        misses of one spectrum of every impact at once, ``benchmarks/modal_retrieval``): its index, name,
        category, summed score, the margin over the second best, the peaks (and those it explains), the
        impacts, whether the margin reaches ``margin`` (``trusted``), and with ``top`` the ``ranking`` of
        that many shapes (name, category, score), best first."""
        sets, fits, scores = self._fits(peak_sets)
        best = int(np.argmax(scores))
        second = float(np.sort(scores)[-2]) if len(scores) > 1 else 0.0
        gap = float(scores[best] - second) if len(scores) > 1 else float(scores[best])
        found = {"index": best, "name": self.names[best], "category": self.categories[best],
                 "score": round(float(scores[best]), 3), "margin": round(gap, 3),
                 "peaks": int(sum(len(p) for p in sets)),
                 "matched_peaks": int(sum(row[best].matched for row in fits)),
                 "impacts": len(sets), "trusted": bool(gap >= margin and scores[best] > 0)}
        if top:
            found["ranking"] = [{"name": self.names[i], "category": self.categories[i],
                                 "score": round(float(scores[i]), 3)} for i in np.argsort(-scores, kind="stable")[:top]]
        return found
