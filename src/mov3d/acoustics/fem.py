"""Linear elasticity on a voxel grid: 8-node hexahedral elements, assembled sparse K and M.

Every occupied voxel is one trilinear hex element of edge ``h = size_m / N``; the nodes are the
voxel corners, with three displacement DOFs each (x, y, z in the object frame). Element matrices are
integrated with 2×2×2 Gauss points, which is exact for the consistent mass matrix and the standard
full integration for the stiffness.

Scaling (what makes one solve serve every material and size): for a uniform material,
``K = E h · K̂(ν)`` and ``M = ρ h³ · M̂``, so the eigenvalues ``ω² = λ`` of ``K φ = λ M φ`` are
``(E / ρ) / h² · λ̂(ν)``: frequencies scale with ``sqrt(E / ρ)`` and with ``1 / size``. The functions
here assemble the dimensionless ``K̂(ν)`` (E = 1, h = 1) and ``M̂`` (ρ = 1, h = 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
import scipy.sparse as sp

from mov3d.errors import ParameterError

# Corner order of a hex8 element: bit 0 -> +x, bit 1 -> +y, bit 2 -> +z (node n at (n&1, n>>1&1, n>>2&1)).
CORNERS = np.array([[(n >> 0) & 1, (n >> 1) & 1, (n >> 2) & 1] for n in range(8)], dtype=np.int64)


def _shape_gradients(xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Trilinear shape functions N (8,) and their gradients dN/dx (8, 3) on the unit cube at xi in [0,1]³."""
    c = CORNERS.astype(float)
    f = np.where(c == 1, xi, 1 - xi)  # (8, 3): per-axis factor of each corner's function
    df = np.where(c == 1, 1.0, -1.0)
    n = f.prod(axis=1)
    grad = np.stack([df[:, 0] * f[:, 1] * f[:, 2], f[:, 0] * df[:, 1] * f[:, 2], f[:, 0] * f[:, 1] * df[:, 2]], 1)
    return n, grad


def _gauss_points() -> tuple[np.ndarray, np.ndarray]:
    g = 0.5 + np.array([-1.0, 1.0]) / (2 * np.sqrt(3.0))  # 2-point Gauss on [0, 1]
    pts = np.array([[a, b, c] for a in g for b in g for c in g])
    return pts, np.full(8, 1 / 8)


@cache
def unit_element_matrices() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Element matrices of the unit cube (h = 1), DOF order ``3 * node + axis``.

    Returns:
        ``(K_lambda, K_mu, M)``, each (24, 24): the stiffness is ``λ K_lambda + μ K_mu`` for Lamé
        parameters λ, μ; ``M`` is the consistent mass for density 1.
    """
    k_lam = np.zeros((24, 24))
    k_mu = np.zeros((24, 24))
    m = np.zeros((24, 24))
    pts, weights = _gauss_points()
    for xi, w in zip(pts, weights, strict=True):
        n, grad = _shape_gradients(xi)
        # Strain-displacement matrix B (6, 24), Voigt order xx, yy, zz, yz, xz, xy (engineering shear).
        b = np.zeros((6, 24))
        for a in range(8):
            gx, gy, gz = grad[a]
            b[:, 3 * a:3 * a + 3] = [[gx, 0, 0], [0, gy, 0], [0, 0, gz], [0, gz, gy], [gz, 0, gx], [gy, gx, 0]]
        d_lam = np.zeros((6, 6))
        d_lam[:3, :3] = 1.0
        d_mu = np.diag([2.0, 2.0, 2.0, 1.0, 1.0, 1.0])
        k_lam += w * b.T @ d_lam @ b
        k_mu += w * b.T @ d_mu @ b
        nn = np.zeros((3, 24))
        for a in range(8):
            nn[:, 3 * a:3 * a + 3] = n[a] * np.eye(3)
        m += w * nn.T @ nn
    return k_lam, k_mu, m


def lame(poisson_ratio: float, youngs_modulus_pa: float = 1.0) -> tuple[float, float]:
    """Lamé parameters (λ, μ) from E and ν."""
    nu = float(poisson_ratio)
    if not -1.0 < nu < 0.5:
        raise ParameterError(f"Poisson's ratio must be in (-1, 0.5), got {nu}")
    e = float(youngs_modulus_pa)
    return e * nu / ((1 + nu) * (1 - 2 * nu)), e / (2 * (1 + nu))


@dataclass(frozen=True)
class HexMesh:
    """The FEM mesh of a voxel grid.

    Attributes:
        elements: (E, 8) node indices of each occupied voxel, corner order :data:`CORNERS`.
        nodes: (V, 3) integer lattice coordinates of the nodes (0..N along each axis).
        voxels: (E, 3) voxel indices (i, j, k) of the elements.
        res: N, the grid's voxels per side.
    """

    elements: np.ndarray
    nodes: np.ndarray
    voxels: np.ndarray
    res: int

    @property
    def n_dof(self) -> int:
        return 3 * len(self.nodes)

    def node_positions(self, size_m: float) -> np.ndarray:
        """Node coordinates in metres in the object frame, (V, 3)."""
        return (self.nodes / self.res - 0.5) * size_m


def hex_mesh(occupancy: np.ndarray, *, order: str = "nested") -> HexMesh:
    """Elements and nodes of the occupied voxels.

    Args:
        occupancy: bool (N, N, N).
        order: node numbering. ``"nested"`` (default) numbers nodes by recursive coordinate
            bisection (a geometric nested dissection of the lattice), which keeps the Cholesky
            factor sparse even for solvers that do no ordering of their own; ``"lexicographic"``
            numbers them i-major.
    """
    occ = np.asarray(occupancy, dtype=bool)
    voxels = np.argwhere(occ)
    if len(voxels) == 0:
        raise ParameterError("the voxel grid is empty: nothing to analyse")
    corners = (voxels[:, None, :] + CORNERS[None, :, :]).reshape(-1, 3)  # (E * 8, 3)
    n1 = occ.shape[0] + 1
    keys = (corners[:, 0] * n1 + corners[:, 1]) * n1 + corners[:, 2]
    unique, inverse = np.unique(keys, return_inverse=True)
    nodes = np.stack([unique // (n1 * n1), (unique // n1) % n1, unique % n1], axis=1)
    elements = inverse.reshape(-1, 8)
    if order == "nested":
        perm = _bisection_order(nodes)  # perm[new] = old
        rank = np.empty_like(perm)
        rank[perm] = np.arange(len(perm))
        nodes = nodes[perm]
        elements = rank[elements]
    elif order != "lexicographic":
        raise ParameterError(f"order must be 'nested' or 'lexicographic', got {order!r}")
    return HexMesh(elements, nodes, voxels, occ.shape[0])


def _bisection_order(points: np.ndarray, leaf: int = 64) -> np.ndarray:
    """Nested-dissection numbering of lattice points: split along the longest extent at the median
    plane, number each half recursively, and the separator plane last."""
    out: list[np.ndarray] = []

    def recurse(idx: np.ndarray) -> None:
        if len(idx) <= leaf:
            out.append(idx)
            return
        pts = points[idx]
        axis = int(np.argmax(np.ptp(pts, axis=0)))
        coords = pts[:, axis]
        lo_c, hi_c = coords.min(), coords.max()
        if hi_c == lo_c:
            out.append(idx)
            return
        cut = int(np.round(np.median(coords)))
        cut = min(max(cut, lo_c + 1), hi_c - 1) if hi_c - lo_c >= 2 else lo_c
        if hi_c - lo_c < 2:  # two layers: no interior separator, split them
            recurse(idx[coords == lo_c])
            recurse(idx[coords == hi_c])
            return
        recurse(idx[coords < cut])
        recurse(idx[coords > cut])
        out.append(idx[coords == cut])

    recurse(np.arange(len(points)))
    return np.concatenate(out)


def assemble(mesh: HexMesh, poisson_ratio: float) -> tuple[sp.csc_matrix, sp.csc_matrix]:
    """Dimensionless global matrices ``K̂(ν)`` (E = 1, h = 1) and ``M̂`` (ρ = 1, h = 1).

    Assembled by 3×3 node blocks: each element adds its 64 (node, node) blocks; blocks of the same
    node pair are summed once for K and M together.

    Returns:
        ``(K, M)``, symmetric sparse (3V, 3V) CSC matrices; DOF ``3 * node + axis``.
    """
    lam, mu = lame(poisson_ratio)
    k_lam, k_mu, m_e = unit_element_matrices()
    k_e = (lam * k_lam + mu * k_mu).reshape(8, 3, 8, 3).transpose(0, 2, 1, 3).reshape(64, 9)
    m_e = m_e.reshape(8, 3, 8, 3).transpose(0, 2, 1, 3).reshape(64, 9)
    v = len(mesh.nodes)
    el = mesh.elements
    rows = np.repeat(el, 8, axis=1).ravel()  # (E * 64,) node of the block row
    cols = np.tile(el, (1, 8)).ravel()
    keys = rows * v + cols
    pairs, inverse = np.unique(keys, return_inverse=True)
    n_el = len(el)
    blocks_k = np.empty((len(pairs), 9))
    blocks_m = np.empty((len(pairs), 9))
    for c in range(9):  # sum each block entry over the elements sharing the node pair
        blocks_k[:, c] = np.bincount(inverse, weights=np.tile(k_e[:, c], n_el), minlength=len(pairs))
        blocks_m[:, c] = np.bincount(inverse, weights=np.tile(m_e[:, c], n_el), minlength=len(pairs))
    brow = pairs // v
    indices = (pairs % v).astype(np.int32)
    indptr = np.searchsorted(brow, np.arange(v + 1)).astype(np.int32)
    shape = (3 * v, 3 * v)
    stiffness = sp.bsr_matrix((blocks_k.reshape(-1, 3, 3), indices, indptr), shape=shape).tocsc()
    mass = sp.bsr_matrix((blocks_m.reshape(-1, 3, 3), indices, indptr), shape=shape).tocsc()
    return stiffness, mass


def rigid_body_modes(mesh: HexMesh) -> np.ndarray:
    """The six rigid-body displacement fields (three translations, three rotations about the
    lattice centre), as columns of a (3V, 6) array."""
    x = mesh.nodes.astype(float) - mesh.nodes.mean(axis=0)
    v = len(x)
    modes = np.zeros((v, 3, 6))
    for a in range(3):
        modes[:, a, a] = 1.0
    # rotation about axis a: u = e_a × x
    modes[:, 1, 3], modes[:, 2, 3] = -x[:, 2], x[:, 1]
    modes[:, 0, 4], modes[:, 2, 4] = x[:, 2], -x[:, 0]
    modes[:, 0, 5], modes[:, 1, 5] = -x[:, 1], x[:, 0]
    return modes.reshape(3 * v, 6)
