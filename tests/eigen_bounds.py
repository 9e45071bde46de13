"""What the modal solvers guarantee, as tolerances for the tests that compare them with ARPACK.

Both bounds are worked out from the method, not from a run, so they hold on any CPU and BLAS:

- **Dense path** (LAPACK's symmetric-definite solver on the rigid-mode complement): backward stable,
  so ``|δλ| ≤ p(n) ε ||K|| ||M⁻¹|| ≤ p(n) ε κ(M) λ_max`` (LAPACK Users' Guide, §4.10); relative to λ_i
  that is ``p(n) ε κ(M) λ_max / λ_i``, taken with p(n) = 10 n.
- **Block Lanczos** (stops when every relative residual ``||K x - θ M x|| / (θ ||M x||) < tol``):
  Kato–Temple, ``|θ - λ| ≤ ||r||²_{M⁻¹} / gap``, and ``||r||_{M⁻¹} ≤ sqrt(κ(M)) tol θ`` for an
  M-normalised x, so the relative error is at most ``κ(M) tol² θ / gap``.

κ(M) of the assembled consistent hex8 mass matrix: each element's is between 1/27 of its row-sum
lumped diagonal and that diagonal (the 1-D factor [[2, 1], [1, 2]] / 6 has eigenvalues 1/2 and 1/6),
and a node's lumped mass varies 8-fold (1 to 8 elements), so κ(M) ≤ 27 · 8 = 216.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse.linalg as sla

MASS_CONDITION_BOUND = 216.0


def largest_eigenvalue(k, m) -> float:
    """λ_max of ``K x = λ M x`` (ARPACK, no shift)."""
    return float(sla.eigsh(k, k=1, M=m, which="LA", return_eigenvectors=False)[0])


def dense_rtol(k, m, reference: np.ndarray) -> np.ndarray:
    """Per-eigenvalue relative error bound of the dense path, for eigenvalues ``reference`` (k,)."""
    n = k.shape[0]
    return 10 * n * np.finfo(np.float64).eps * MASS_CONDITION_BOUND * largest_eigenvalue(k, m) / np.abs(reference)


def lanczos_rtol(reference: np.ndarray, *, tol: float, cluster: float = 1e-6) -> np.ndarray:
    """Per-eigenvalue relative error bound of the block Lanczos path stopped at residual ``tol``.

    ``reference`` (k + 1 or more,) ascending: the gap of the i-th value is its distance to the
    nearest value outside its cluster (values within ``cluster`` relative are one degenerate
    eigenvalue, for which the bound holds for the cluster); the last value only serves as a neighbour.
    """
    lam = np.asarray(reference, np.float64)
    bounds = []
    for i, value in enumerate(lam[:-1]):
        others = np.abs(np.delete(lam, i) - value)
        gap = others[others > cluster * abs(value)].min()
        bounds.append(MASS_CONDITION_BOUND * tol**2 * abs(value) / gap)
    return np.array(bounds)


def assert_each_close(actual: np.ndarray, expected: np.ndarray, rtol: np.ndarray | float, what: str = "") -> None:
    """``|actual - expected| ≤ rtol |expected|`` element by element, reporting the worst offender."""
    actual, expected = np.asarray(actual, np.float64), np.asarray(expected, np.float64)
    assert actual.shape == expected.shape, (what, actual.shape, expected.shape)
    rtol = np.broadcast_to(np.asarray(rtol, np.float64), expected.shape)
    err = np.abs(actual - expected) / np.abs(expected)
    worst = int(np.argmax(err / rtol))
    assert np.all(err <= rtol), (f"{what}: value {worst}: {actual[worst]!r} vs {expected[worst]!r}, relative error "
                                 f"{err[worst]:.2e} > allowed {rtol[worst]:.2e}")
