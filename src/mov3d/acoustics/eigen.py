"""The lowest elastic modes of ``K φ = λ M φ`` for free-free voxel solids.

Method: a block Krylov space of the shift-inverted operator ``(K - σM)⁻¹ M`` (σ < 0, so
``K - σM`` is symmetric positive definite and has a sparse Cholesky factor), kept M-orthogonal to the
six rigid-body modes (deflated analytically instead of found), fully reorthogonalised, with
Rayleigh–Ritz on ``(K, M)`` and a residual test. One factorization, about twenty solves with
sixteen right-hand sides each, instead of ARPACK's ~250 single-vector solves.

Factorization: CHOLMOD (``scikit-sparse``) when it is installed, else SciPy's SuperLU; both use the
node numbering of :func:`mov3d.acoustics.fem.hex_mesh` (nested dissection) as it is, which for CHOLMOD
beat its own AMD/METIS orderings on voxel solids (measured in ``benchmarks/modal.py``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp

from mov3d.errors import MovError


def _factor_cholmod(a: sp.csc_matrix) -> Callable[[np.ndarray], np.ndarray]:
    from sksparse.cholmod import cholesky

    factor = cholesky(a, ordering_method="natural")
    return factor


def _factor_superlu(a: sp.csc_matrix) -> Callable[[np.ndarray], np.ndarray]:
    from scipy.sparse.linalg import splu

    lu = splu(a, permc_spec="NATURAL", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    return lu.solve


def _threads(count: int | None):
    import contextlib

    if count is None:
        return contextlib.nullcontext()
    from threadpoolctl import threadpool_limits

    return threadpool_limits(count)


def available_factorizations() -> list[str]:
    names = []
    try:
        import sksparse.cholmod  # noqa: F401

        names.append("cholmod")
    except ImportError:
        pass
    names.append("superlu")
    return names


def factorize(a: sp.spmatrix, method: str = "auto") -> tuple[Callable[[np.ndarray], np.ndarray], str]:
    """A solver ``x = solve(b)`` for the SPD matrix ``a`` (b: (n,) or (n, k)) and the method used."""
    if method == "auto":
        method = available_factorizations()[0]
    a = sp.csc_matrix(a)
    if method == "cholmod":
        return _factor_cholmod(a), method
    if method == "superlu":
        return _factor_superlu(a), method
    raise MovError(f"unknown factorization {method!r}; available: {', '.join(available_factorizations())}")


@dataclass
class EigenResult:
    """Eigenpairs in ascending order: ``values`` (k,), ``vectors`` (n, k) M-orthonormal, plus the
    relative residuals ``||K x - λ M x|| / (λ ||M x||)`` (k,) and solver statistics."""

    values: np.ndarray
    vectors: np.ndarray
    residuals: np.ndarray
    solves: int
    columns: int
    factorization: str
    seconds: dict[str, float]


def _m_orthonormalize(x: np.ndarray, m: sp.spmatrix, drop: float = 1e-10, return_factor: bool = False):
    """Columns Q spanning x, orthonormal in the M inner product (rank-deficient directions dropped).

    With ``return_factor``, also S with ``x ≈ Q S`` (Q: (n, b'), S: (b', b)).
    """
    g = x.T @ (m @ x)
    g = 0.5 * (g + g.T)
    w, u = la.eigh(g)
    keep = w > drop * max(w.max(), 1e-300)
    q = x @ (u[:, keep] / np.sqrt(w[keep]))
    if return_factor:
        return q, np.sqrt(w[keep])[:, None] * u[:, keep].T
    return q


DENSE_LIMIT = 1500  # below this many DOF a dense generalized eigh is faster and exact


def _dense_modes(k: sp.spmatrix, m: sp.spmatrix, n_modes: int, deflate: np.ndarray | None) -> EigenResult:
    """The lowest eigenpairs of a small problem by LAPACK, on the M-orthogonal complement of
    ``span(deflate)`` (the rigid-body modes): with Z an orthonormal basis of ``{x : Rᵀ M x = 0}``,
    ``(Zᵀ K Z) y = λ (Zᵀ M Z) y`` and ``x = Z y``. Exact deflation, so the eigenvalues keep LAPACK's
    backward-stable accuracy (a penalty on the rigid modes instead costs ~log10(penalty) digits)."""
    clock = time.perf_counter()
    kd, md = k.toarray(), m.toarray()
    basis = None
    if deflate is not None:
        rigid = _m_orthonormalize(np.asarray(deflate, dtype=np.float64), m)  # (n, r)
        q, _ = la.qr(md @ rigid, mode="full")  # (n, n); the last n - r columns are ⟂ M R
        basis = q[:, rigid.shape[1]:]  # (n, n - r)
        kd, md = basis.T @ kd @ basis, basis.T @ md @ basis
    theta, y = la.eigh(0.5 * (kd + kd.T), 0.5 * (md + md.T), subset_by_index=(0, n_modes - 1))
    x = y if basis is None else basis @ y  # (n, n_modes), M-orthonormal since Z is orthonormal
    res = np.linalg.norm(k @ x - (m @ x) * theta, axis=0) / (np.abs(theta) * np.linalg.norm(m @ x, axis=0))
    return EigenResult(theta, x, res, 0, len(theta), "dense", {"dense": time.perf_counter() - clock})


def _banded_top(t: np.ndarray, bandwidth: int, count: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``count`` largest eigenpairs of the symmetric band matrix ``t`` (lower bandwidth
    ``bandwidth``; block Lanczos with b-wide blocks gives at most 2b - 1), largest first."""
    size = t.shape[0]
    u = min(bandwidth, size - 1)
    sym = 0.5 * (t + t.T)
    band = np.zeros((u + 1, size))
    for d in range(u + 1):
        band[d, : size - d] = np.diagonal(sym, -d)
    mu, y = la.eig_banded(band, lower=True, select="i", select_range=(size - count, size - 1))
    return mu[::-1], y[:, ::-1]


class _KrylovBasis:
    """An M-orthonormal basis V (n, cols) with M V beside it, in column-major arrays that grow by half
    when full (to at most ``limit`` columns), and T = Vᵀ M Op V, filled block by block."""

    def __init__(self, n: int, capacity: int, limit: int, block: int):
        self.n, self.limit, self.block, self.cols = n, limit, block, 0
        self.v = np.empty((n, capacity), order="F")
        self.mv = np.empty_like(self.v)
        self.t = np.zeros((capacity + block, capacity + block))

    def append(self, q: np.ndarray, mq: np.ndarray) -> slice:
        """Add the columns q (n, b) and M q; returns their slice."""
        b = q.shape[1]
        if self.cols + b > self.v.shape[1]:
            self._grow(self.cols + b)
        self.v[:, self.cols:self.cols + b] = q
        self.mv[:, self.cols:self.cols + b] = mq
        self.cols += b
        return slice(self.cols - b, self.cols)

    def _grow(self, need: int) -> None:
        size = min(self.limit, max(need, int(1.5 * self.v.shape[1])))
        for name in ("v", "mv"):
            new = np.empty((self.n, size), order="F")
            new[:, :self.cols] = getattr(self, name)[:, :self.cols]
            setattr(self, name, new)
        t = np.zeros((size + self.block, size + self.block))
        t[: self.t.shape[0], : self.t.shape[1]] = self.t
        self.t = t


def _rayleigh_ritz(k: sp.spmatrix, m: sp.spmatrix, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rayleigh quotients θ (k,) of the Ritz vectors x (n, k) — their error is of the order of the
    residual squared — and the relative residuals ``||K x - θ M x|| / (θ ||M x||)`` (k,)."""
    kx, mx = k @ x, m @ x
    theta = np.einsum("ij,ij->j", x, kx) / np.einsum("ij,ij->j", x, mx)
    res = np.linalg.norm(kx - mx * theta, axis=0) / (np.abs(theta) * np.linalg.norm(mx, axis=0))
    return theta, x, res


def lowest_modes(k: sp.spmatrix, m: sp.spmatrix, n_modes: int, *, deflate: np.ndarray | None = None,
                 sigma: float | None = None, block: int = 16, tol: float = 1e-5, max_columns: int | None = None,
                 factorization: str = "auto", seed: int = 0, factor_threads: int | None = None) -> EigenResult:
    """The ``n_modes`` smallest eigenpairs of ``K x = λ M x`` outside ``span(deflate)``.

    Args:
        k, m: symmetric sparse (n, n); M positive definite, K positive semi-definite.
        n_modes: how many eigenpairs.
        deflate: (n, r) known null-space vectors of K (the rigid-body modes), kept out.
        sigma: the (negative) shift; default ``-1e-6 · tr(K) / tr(M)``.
        block: right-hand sides per solve.
        tol: relative residual at which a pair counts as converged (eigenvalue error ~ tol²).
        max_columns: bound on the Krylov basis size (default: ``max(12 * n_modes, 400)``).
        factor_threads: BLAS threads for the factorization only (default: leave as is). The rest
            runs best single-threaded when CHOLMOD's BLAS and numpy's differ (see modal.py).

    Returns:
        :class:`EigenResult`.
    """
    n = k.shape[0]
    if n_modes <= 0:
        raise MovError("n_modes must be positive")
    r_count = 0 if deflate is None else deflate.shape[1]
    if n_modes > n - r_count:
        raise MovError(f"the mesh has {n - r_count} elastic degrees of freedom, fewer than the {n_modes} "
                       "modes asked for; use a finer grid or fewer modes")
    if n <= DENSE_LIMIT:
        return _dense_modes(k, m, n_modes, deflate)
    rng = np.random.default_rng(seed)
    max_columns = max_columns or max(12 * n_modes, 400)
    max_columns = min(max_columns, n - r_count)
    if deflate is not None:
        rigid = _m_orthonormalize(np.asarray(deflate, dtype=np.float64), m)
        m_rigid = m @ rigid

        def project(x):
            return x - rigid @ (m_rigid.T @ x)
    else:
        def project(x):
            return x

    # Shift: tiny next to the lowest elastic eigenvalue (which keeps the inverted spectrum spread
    # out) yet well away from the rigid-body zeros (which keeps K - σM well conditioned).
    # tr(K)/tr(M) is of the order of the largest eigenvalue.
    solves = 0
    if sigma is None:
        sigma = -1e-6 * k.diagonal().sum() / m.diagonal().sum()
    if sigma >= 0:
        raise MovError("the shift must be negative so that K - σM is positive definite")
    clock = time.perf_counter()
    with _threads(factor_threads):
        solve, used = factorize(k - sigma * m, factorization)
    seconds = {"factor": time.perf_counter() - clock, "solve": 0.0, "orthogonalize": 0.0, "ritz": 0.0}

    # Basis V (M-orthonormal), with M V and K V kept beside it and H = Vᵀ K V grown block by block.
    # Block Lanczos in the M inner product with full reorthogonalisation. The basis V = [Q_1 ... Q_j]
    # is M-orthonormal; T = Vᵀ M Op V (block tridiagonal in exact arithmetic) is filled from the
    # orthogonalisation coefficients, so Rayleigh-Ritz costs no products with K. Op's eigenvalues
    # μ = 1 / (λ - σ), so λ = σ + 1 / μ, and the lowest λ are the largest μ.
    basis = _KrylovBasis(n, min(max_columns + block, 6 * n_modes + 2 * block), max_columns + block, block)
    q0 = _m_orthonormalize(project(rng.standard_normal((n, block))), m)
    last = basis.append(q0, m @ q0)
    while True:
        clock = time.perf_counter()
        w = project(solve(basis.mv[:, last]))
        solves += 1
        seconds["solve"] += time.perf_counter() - clock
        clock = time.perf_counter()
        cols = basis.cols
        v, mv, t = basis.v[:, :cols], basis.mv[:, :cols], basis.t
        coeff = mv.T @ w
        w -= v @ coeff
        again = mv.T @ w  # classical Gram-Schmidt twice ("twice is enough")
        w -= v @ again
        w = project(w)
        q, s_factor = _m_orthonormalize(w, m, return_factor=True)
        b = q.shape[1]
        t[:cols, last] = coeff + again
        t[cols:cols + b, last] = s_factor
        seconds["orthogonalize"] += time.perf_counter() - clock
        clock = time.perf_counter()
        exhausted = cols + b > max_columns or b == 0
        if cols >= min(2 * n_modes + block, max_columns - block):  # no pair converges much earlier
            mu, y = _banded_top(t[:cols, :cols], 2 * block, n_modes)
            mu, y = mu[::-1], y[:, ::-1]  # largest μ first = lowest λ
            # ||Op x - μ x||_M for Ritz vector x = V y is ||S y_last|| (the next block's coupling).
            estimate = np.linalg.norm(s_factor @ y[last, :], axis=0) / np.abs(mu)
            if np.all(estimate < 0.1 * tol) or exhausted:
                theta, x, res = _rayleigh_ritz(k, m, v @ y)
                seconds["ritz"] += time.perf_counter() - clock
                if np.all(res < tol):
                    order = np.argsort(theta)
                    return EigenResult(theta[order], x[:, order], res[order], solves, cols, used, seconds)
                if exhausted:
                    raise MovError(f"modal solve did not converge in {cols} basis vectors (worst residual "
                                   f"{res.max():.2e}); the shape may have many near-zero modes (loose parts)")
        seconds["ritz"] += time.perf_counter() - clock
        if b == 0:
            raise MovError("the Krylov space stopped growing before the modes converged")
        last = basis.append(q, m @ q)
