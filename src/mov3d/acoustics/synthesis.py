"""Impact sounds: damped sinusoids excited by hits on a modal model.

A hit is an impulse ``J`` (N·s) along a unit direction ``n`` at a surface point ``p`` at time
``t0``. For mass-normalised modes (φᵀ M φ = 1) it sets mode i moving with modal velocity
``g_i J``, ``g_i = φ_i(p) · n``, and mode i then rings as

    q_i(t) = a_i e^{-d_i (t - t0)} sin(ω_d,i (t - t0)),   t >= t0,

with ``a_i = g_i J`` (``radiation="none"``, the default: the paper's and DESIGN.md's form), or
``a_i = g_i J ω_i`` (``radiation="acceleration"``: weights each mode by its surface acceleration,
which is what a small radiator's far-field pressure follows). The sound is ``Σ_i q_i``; a mode is
stopped once its envelope falls under ``threshold`` (1e-5) of its start. Several hits add linearly.

Hit points: ``φ(p)`` is interpolated trilinearly from the eight corner nodes of the surface voxel
nearest to ``p``. A point off the surface is **snapped** to the nearest surface voxel when it lies
within ``snap_distance`` voxel edges of it (default 2; the contact points of a simulator sit on a
smooth surface, not on the voxels); farther away it is an error.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from mov3d.acoustics.modal import ModalModel
from mov3d.errors import ParameterError

DEFAULT_SR = 44100
ENVELOPE_THRESHOLD = 1e-5


def _check_point(point_m) -> np.ndarray:
    p = np.asarray(point_m, dtype=np.float64)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ParameterError(f"hit point must be three finite numbers (metres), got {point_m!r}")
    return p


def _check_direction(direction) -> np.ndarray:
    n = np.asarray(direction, dtype=np.float64)
    if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) == 0:
        raise ParameterError(f"hit direction must be a non-zero finite 3-vector, got {direction!r}")
    return n / np.linalg.norm(n)


@dataclass(frozen=True)
class Hit:
    """One impact on an object, in its own frame.

    Attributes:
        time_s: when, seconds from the start of the clip (>= 0).
        point_m: (3,) where, metres in the object frame.
        direction: (3,) the impulse's direction (normalised here; its sign does not change the
            sound's energy, only its polarity).
        impulse_ns: the impulse's magnitude, N·s (> 0).
    """

    time_s: float
    point_m: tuple[float, float, float]
    direction: tuple[float, float, float]
    impulse_ns: float

    def __post_init__(self):
        _check_point(self.point_m)
        _check_direction(self.direction)
        if not np.isfinite(self.impulse_ns) or self.impulse_ns <= 0:
            raise ParameterError(f"impulse must be a positive number of N·s, got {self.impulse_ns!r}")
        if not np.isfinite(self.time_s) or self.time_s < 0:
            raise ParameterError(f"hit time must be a non-negative number of seconds, got {self.time_s!r}")


def surface_voxels(occupancy: np.ndarray) -> np.ndarray:
    """Occupied voxels with at least one empty (or out-of-grid) face neighbour: (S, 3) indices."""
    occ = np.asarray(occupancy, dtype=bool)
    interior = ndimage.binary_erosion(np.pad(occ, 1), border_value=0)[1:-1, 1:-1, 1:-1]
    return np.argwhere(occ & ~interior)


def _surface_index(model: ModalModel):
    """(surface voxels (S, 3), KD-tree of their centres), built once per model: a scene sounds
    dozens of hits on the same object."""
    cached = model.__dict__.get("_surface_index")
    if cached is None:
        from scipy.spatial import cKDTree

        surf = surface_voxels(model.occupancy)
        centres = ((surf + 0.5) / model.res - 0.5) * model.size_m
        cached = model.__dict__["_surface_index"] = (surf, cKDTree(centres))
    return cached


def _node_index(model: ModalModel):
    """(sorted lattice keys of the nodes, the order that sorts them), built once per model."""
    cached = model.__dict__.get("_node_index")
    if cached is None:
        n1 = model.res + 1
        keys = (model.nodes[:, 0] * n1 + model.nodes[:, 1]) * n1 + model.nodes[:, 2]
        order = np.argsort(keys)
        cached = model.__dict__["_node_index"] = (keys[order], order)
    return cached


def snap_to_surface(model: ModalModel, point_m: np.ndarray, *, snap_distance: float = 2.0) -> tuple[np.ndarray,
                                                                                                     np.ndarray]:
    """The surface voxel nearest ``point_m`` and the point clamped into it.

    Returns:
        ``(voxel (3,) int, point (3,) metres)``. Raises :class:`ParameterError` when the point is
        farther than ``snap_distance`` voxel edges from every surface voxel.
    """
    surf, tree = _surface_index(model)
    h = model.voxel_size_m
    _, idx = tree.query(np.asarray(point_m, dtype=np.float64))
    voxel = surf[idx]
    lo = (voxel / model.res - 0.5) * model.size_m
    clamped = np.clip(point_m, lo, lo + h)
    gap = np.linalg.norm(np.asarray(point_m) - clamped)
    if gap > snap_distance * h:
        raise ParameterError(
            f"hit point {np.round(point_m, 4).tolist()} m is {gap / h:.1f} voxel edges from the object's surface "
            f"(more than {snap_distance}); points are in metres in the object frame, origin at the grid centre")
    return voxel, clamped


def mode_gains(model: ModalModel, point_m, direction, *, snap_distance: float = 2.0) -> np.ndarray:
    """``g_i = φ_i(p) · n̂`` for every mode (n,), kg^-1/2, at the (snapped) hit point."""
    point = _check_point(point_m)
    n = _check_direction(direction)
    voxel, p = snap_to_surface(model, point, snap_distance=snap_distance)
    # Trilinear weights of the voxel's corners at p (local coordinates in [0, 1]³).
    local = (p / model.size_m + 0.5) * model.res - voxel
    from mov3d.acoustics.fem import CORNERS

    weights = np.prod(np.where(CORNERS == 1, local, 1 - local), axis=1)  # (8,)
    n1 = model.res + 1
    sorted_keys, order = _node_index(model)
    corner = voxel + CORNERS
    want = (corner[:, 0] * n1 + corner[:, 1]) * n1 + corner[:, 2]
    rows = order[np.searchsorted(sorted_keys, want)]
    phi = np.einsum("c,cdn->dn", weights, model.shapes_at(rows))  # (3, n)
    return n @ phi


_BLOCK = 256
_GROUP = 32  # blocks summed over the modes in one matrix product


def _hit_waveform(amp: np.ndarray, d: np.ndarray, w: np.ndarray, offset_s: float, n: np.ndarray,
                  sr: int) -> np.ndarray:
    """``Σ_m a_m e^{-d_m t} sin(w_m t)`` at ``t = offset_s + k / sr``, mode m for its first ``n_m`` samples
    (k < n_m; every n_m > 0): (max n,) float64. Each mode is the imaginary part of ``a e^{s t}``, s = -d + iw,
    with ``e^{s k/sr}`` the product of one of 256 powers within a block and the block's own power (complex
    products and a few exponentials instead of an exponential and a sine per sample; the error is a few ulp
    of ``a``). The modes are summed 32 blocks at a time in one real matrix product (the imaginary part of
    block power × power within the block: Re·Im + Im·Re), over the modes that ring through each whole block;
    the last, partial block of each mode is added on its own."""
    s = -d + 1j * w
    first = amp * np.exp(s * offset_s)
    within = np.exp(s[:, None] * (np.arange(_BLOCK) / sr))  # (M, 256)
    full, rest = np.divmod(n, _BLOCK)  # whole blocks of each mode, and the samples of its last one
    n_blocks = int(-(-int(n.max()) // _BLOCK))
    block_t = np.arange(n_blocks) * (_BLOCK / sr)
    out = np.zeros((n_blocks, _BLOCK))
    order = np.argsort(-full, kind="stable")  # the modes that ring longest first: the active ones a prefix
    s_o, first_o, full_o = s[order], first[order], full[order]
    parts = np.stack([within.imag[order], within.real[order]], axis=1)  # (M, 2, 256): [Im, Re] of each
    whole = int(full.max())  # blocks that some mode rings through whole
    for b0 in range(0, whole, _GROUP):
        b1 = min(b0 + _GROUP, whole)
        c = int(np.count_nonzero(full_o > b0))
        starts = first_o[:c, None] * np.exp(s_o[:c, None] * block_t[None, b0:b1])  # (c, blocks)
        starts[full_o[:c, None] <= np.arange(b0, b1)[None, :]] = 0  # past a mode's whole blocks
        both = np.stack([starts.real, starts.imag], axis=1).reshape(2 * c, b1 - b0)
        out[b0:b1] += both.T @ parts[:c].reshape(2 * c, _BLOCK)
    tail = np.flatnonzero(rest)
    if tail.size:
        tail = tail[np.argsort(full[tail], kind="stable")]
        last = (first[tail] * np.exp(s[tail] * block_t[full[tail]]))[:, None] * within[tail]
        last = np.where(np.arange(_BLOCK) < rest[tail, None], last.imag, 0.0)
        rows, at = np.unique(full[tail], return_index=True)  # modes that end in the same block, summed
        out[rows] += np.add.reduceat(last, at, axis=0)
    return out.ravel()[:int(n.max())]


def synthesize(model: ModalModel, hits: Sequence[Hit], *, sr: int = DEFAULT_SR, duration_s: float | None = None,
               radiation: str = "none", normalize: bool = False, threshold: float = ENVELOPE_THRESHOLD,
               snap_distance: float = 2.0) -> np.ndarray:
    """The sound of ``hits`` on ``model``.

    Args:
        model: physical modes (:func:`mov3d.acoustics.modal.modal_model`).
        hits: impacts; several add linearly.
        sr: sample rate, Hz.
        duration_s: clip length (default: until the last mode of the last hit has died out).
        radiation: ``"none"`` or ``"acceleration"`` (see module doc).
        normalize: scale so that the peak is 1 (only when asked; off by default, so loudness
            follows the impulse).
        threshold: a mode stops once its envelope is under this fraction of its start.

    Returns:
        float32 waveform [shape=(n_samples,)].
    """
    if not isinstance(sr, int | np.integer) or sr <= 0:
        raise ParameterError(f"sr must be a positive integer (Hz), got {sr!r}")
    if radiation not in ("none", "acceleration"):
        raise ParameterError(f"radiation must be 'none' or 'acceleration', got {radiation!r}")
    if not 0 < threshold < 1:
        raise ParameterError(f"threshold must be in (0, 1), got {threshold!r}")
    hits = list(hits)
    if not hits:
        raise ParameterError("no hits to synthesize")
    nyquist_ok = model.frequencies_hz < sr / 2
    freq = model.frequencies_hz[nyquist_ok]
    damping = model.damping[nyquist_ok]
    omega_d = 2 * np.pi * freq
    ring_s = np.log(1.0 / threshold) / damping  # envelope e^{-d t} reaches threshold
    if duration_s is None:
        duration_s = max(h.time_s for h in hits) + (ring_s.max() if len(ring_s) else 0.0)
    if not np.isfinite(duration_s) or duration_s <= 0:
        raise ParameterError(f"duration_s must be positive, got {duration_s!r}")
    n_samples = int(round(duration_s * sr))
    out = np.zeros(n_samples, dtype=np.float64)
    with _one_blas_thread():  # small products, many calls: threads only cost here
        for hit in hits:
            _add_hit(out, model, hit, nyquist_ok, damping, omega_d, ring_s, sr, radiation, snap_distance)
    if normalize:
        peak = np.abs(out).max()
        if peak > 0:
            out /= peak
    return out.astype(np.float32)


_CONTROLLER = None


def _one_blas_thread():
    """A context in which BLAS runs on one thread (threadpoolctl's controller made once: entering costs ~25 µs)."""
    global _CONTROLLER
    from threadpoolctl import ThreadpoolController

    if _CONTROLLER is None:
        _CONTROLLER = ThreadpoolController()
    return _CONTROLLER.limit(limits=1, user_api="blas")


def _add_hit(out, model, hit, nyquist_ok, damping, omega_d, ring_s, sr, radiation, snap_distance) -> None:
    """Add one hit's ring to ``out`` (float64, in place)."""
    n_samples = len(out)
    gains = mode_gains(model, hit.point_m, hit.direction, snap_distance=snap_distance)[nyquist_ok]
    amp = gains * hit.impulse_ns
    if radiation == "acceleration":
        amp = amp * model.omega[nyquist_ok]
    start = int(np.ceil(hit.time_s * sr - 1e-9))
    offset = start / sr - hit.time_s  # the first sample's time after the hit, in [0, 1/sr)
    stop = np.minimum(n_samples, np.floor((hit.time_s + ring_s) * sr).astype(np.int64) + 1)
    rings = (stop > start) & (amp != 0)
    if rings.any():
        y = _hit_waveform(amp[rings], damping[rings], omega_d[rings], offset, stop[rings] - start, sr)
        out[start:start + len(y)] += y
