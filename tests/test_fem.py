import numpy as np
import pytest
import scipy.sparse.linalg as sla

from eigen_bounds import assert_each_close, dense_rtol, lanczos_rtol
from mov3d.acoustics.eigen import DENSE_LIMIT, available_factorizations, lowest_modes
from mov3d.acoustics.fem import CORNERS, assemble, hex_mesh, lame, rigid_body_modes, unit_element_matrices
from mov3d.errors import ParameterError


def _element_k(nu):
    lam, mu = lame(nu)
    k_lam, k_mu, _ = unit_element_matrices()
    return lam * k_lam + mu * k_mu, lam, mu


def test_element_energy_under_uniform_strain():
    """Strain energy density by hand: uniaxial strain ε_xx = 1 stores (λ + 2μ)/2, shear γ_xy = 1
    stores μ/2; a unit cube so uᵀ K u = λ + 2μ and μ."""
    k, lam, mu = _element_k(0.3)
    x = CORNERS.astype(float)
    stretch = np.zeros((8, 3))
    stretch[:, 0] = x[:, 0]  # u_x = x
    shear = np.zeros((8, 3))
    shear[:, 0] = x[:, 1]  # u_x = y: γ_xy = 1
    assert np.isclose(stretch.ravel() @ k @ stretch.ravel(), lam + 2 * mu, rtol=1e-12)
    assert np.isclose(shear.ravel() @ k @ shear.ravel(), mu, rtol=1e-12)


def test_element_has_six_zero_energy_modes_and_unit_mass():
    k, _, _ = _element_k(0.25)
    w = np.linalg.eigvalsh(k)
    assert np.all(w > -1e-12)
    assert np.sum(w < 1e-10 * w.max()) == 6
    _, _, m = unit_element_matrices()
    assert np.isclose(m.sum(), 3.0)  # unit density, unit volume, three axes
    # consistent mass of a trilinear hex by hand: diagonal 8/216, face neighbour 4/216, ...
    assert np.isclose(m[0, 0], 8 / 216) and np.isclose(m[0, 3], 4 / 216) and np.isclose(m[0, 21], 1 / 216)


def test_assembled_block_patch_test():
    occ = np.zeros((6, 6, 6), bool)
    occ[1:4, 1:3, 1:3] = True  # 3 x 2 x 2 voxels
    mesh = hex_mesh(occ)
    k, m = assemble(mesh, 0.3)
    lam, mu = lame(0.3)
    u = np.zeros((len(mesh.nodes), 3))
    u[:, 0] = mesh.nodes[:, 0]
    assert np.isclose(u.ravel() @ k @ u.ravel(), (lam + 2 * mu) * 12, rtol=1e-12)
    assert np.isclose(m.sum() / 3, 12)
    assert np.abs(k @ rigid_body_modes(mesh)).max() < 1e-12
    assert abs(k - k.T).max() < 1e-14 and abs(m - m.T).max() < 1e-14


def test_node_ordering_does_not_change_the_physics():
    occ = np.zeros((8, 8, 8), bool)
    occ[1:7, 2:5, 1:4] = True
    vals = []
    for order in ("nested", "lexicographic"):
        mesh = hex_mesh(occ, order=order)
        k, m = assemble(mesh, 0.3)
        result = lowest_modes(k, m, 10, deflate=rigid_body_modes(mesh))
        assert result.factorization == "dense"
        vals.append(result.values)
    # a permutation of the same matrices: both within the dense bound of the exact values
    assert_each_close(vals[0], vals[1], 2 * dense_rtol(k, m, vals[1]), "nested vs lexicographic")


def test_dense_path_deflates_the_rigid_modes_exactly(rng):
    occ = np.zeros((8, 8, 8), bool)
    occ[1:7, 2:6, 2:5] = True
    mesh = hex_mesh(occ)
    k, m = assemble(mesh, 0.3)
    rigid = rigid_body_modes(mesh)
    ours = lowest_modes(k, m, 12, deflate=rigid)
    assert ours.factorization == "dense" and mesh.n_dof <= DENSE_LIMIT
    x = ours.vectors
    scale = np.linalg.norm(m @ rigid, axis=0)  # rigid modes are not normalised
    assert np.abs((rigid.T @ (m @ x)) / scale[:, None]).max() < 1e-12
    assert np.allclose(x.T @ (m @ x), np.eye(12), rtol=0, atol=1e-12)
    dense_all = np.linalg.eigvalsh(np.linalg.solve(np.linalg.cholesky(m.toarray()), np.linalg.solve(
        np.linalg.cholesky(m.toarray()), k.toarray()).T))  # L⁻¹ K L⁻ᵀ: the standard form, by numpy
    assert_each_close(ours.values, dense_all[6:18], 2 * dense_rtol(k, m, dense_all[6:18]), "dense vs numpy")


def test_block_lanczos_matches_plain_eigsh(rng):
    """The fast solver against ARPACK on the same matrices (an independent implementation)."""
    occ = rng.random((9, 9, 9)) < 0.75
    from scipy import ndimage

    labels, _ = ndimage.label(occ)
    occ = labels == np.argmax(np.bincount(labels.ravel())[1:]) + 1
    mesh = hex_mesh(occ)
    k, m = assemble(mesh, 0.28)
    tol = 1e-5
    ours = lowest_modes(k, m, 20, deflate=rigid_body_modes(mesh), tol=tol)
    assert ours.factorization != "dense" and ours.solves > 1, "the iterative path must run here"
    assert np.all(ours.residuals < tol)
    plain = np.sort(sla.eigsh(k, k=27, M=m, sigma=-1e-3, which="LM", return_eigenvectors=False))
    assert np.all(np.abs(plain[:6]) < 1e-9 * plain[6]), "rigid-body modes are not ~0"
    assert_each_close(ours.values, plain[6:26], lanczos_rtol(plain[6:], tol=tol), "block Lanczos vs ARPACK")
    # found modes are M-orthonormal and M-orthogonal to the rigid-body modes
    x = ours.vectors
    assert np.allclose(x.T @ (m @ x), np.eye(20), atol=1e-8)
    assert np.abs(rigid_body_modes(mesh).T @ (m @ x)).max() < 1e-8


@pytest.mark.skipif(len(available_factorizations()) < 2, reason="CHOLMOD (scikit-sparse) not installed")
def test_cholmod_and_superlu_agree():
    occ = np.zeros((14, 14, 14), bool)
    occ[1:11, 1:13, 2:8] = True  # 3003 DOF: the iterative path, where the factorization is used
    mesh = hex_mesh(occ)
    k, m = assemble(mesh, 0.33)
    tol = 1e-5
    a = lowest_modes(k, m, 15, deflate=rigid_body_modes(mesh), factorization="cholmod", tol=tol)
    b = lowest_modes(k, m, 15, deflate=rigid_body_modes(mesh), factorization="superlu", tol=tol)
    assert (a.factorization, b.factorization) == ("cholmod", "superlu")
    # each within the Lanczos bound of the exact values, so within twice it of each other; the
    # spectrum's gaps from a converged solve of 16 modes
    reference = lowest_modes(k, m, 16, deflate=rigid_body_modes(mesh), tol=tol).values
    assert_each_close(a.values, b.values, 2 * lanczos_rtol(reference, tol=tol), "CHOLMOD vs SuperLU")


def test_bad_poisson_ratio_and_empty_grid():
    with pytest.raises(ParameterError):
        lame(0.5)
    with pytest.raises(ParameterError):
        hex_mesh(np.zeros((4, 4, 4), bool))
