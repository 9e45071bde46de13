import numpy as np
import pytest
import scipy.sparse.linalg as sla

from eigen_bounds import assert_each_close, dense_rtol
from mov3d.acoustics.fem import assemble, hex_mesh
from mov3d.acoustics.materials import MATERIAL_NAMES, Material, get_material
from mov3d.acoustics.modal import modal_model, shape_modes
from mov3d.errors import MovError, UnknownNameError
from mov3d.shapes.grid import VoxelGrid

STEEL = get_material("steel")


@pytest.fixture(scope="module")
def bar():
    """A free-free steel bar 4 x 4 x 60 voxels of 1 cm (0.04 x 0.04 x 0.6 m) in a 64³ grid."""
    occ = np.zeros((64, 64, 64), bool)
    occ[30:34, 30:34, 2:62] = True
    grid = VoxelGrid(occ, 0.64)
    return grid, modal_model(grid, STEEL, use_cache=False)


def _axial_fraction(model) -> np.ndarray:
    """Share of each mode's (unweighted) displacement along the bar's axis, z."""
    s = model.shapes
    return (s[:, 2, :] ** 2).sum(0) / (s**2).sum(axis=(0, 1))


def test_longitudinal_modes_of_a_bar(bar):
    _, model = bar
    c = np.sqrt(STEEL.youngs_modulus_pa / STEEL.density_kg_m3)
    axial = model.frequencies_hz[_axial_fraction(model) > 0.9]
    for n in (1, 2):
        theory = n / (2 * 0.6) * c  # f_n = n / (2L) sqrt(E / rho)
        assert np.min(np.abs(axial - theory)) / theory < 0.02, (n, theory, axial)


def test_bending_modes_of_a_bar(bar):
    _, model = bar
    e, rho, a, length = STEEL.youngs_modulus_pa, STEEL.density_kg_m3, 0.04, 0.6
    ei_over_rho_a = e * a**4 / 12 / (rho * a * a)
    f = model.frequencies_hz
    for beta_l in (4.730040745, 7.853204624):  # free-free Euler-Bernoulli roots
        theory = beta_l**2 / (2 * np.pi * length**2) * np.sqrt(ei_over_rho_a)
        # bending comes in pairs (x and y) by symmetry
        close = np.abs(f - theory) / theory < 0.05
        assert close.sum() >= 2, (theory, f[:10])


def test_rigid_modes_are_removed_and_match_plain_eigsh():
    occ = np.zeros((12, 12, 12), bool)
    occ[2:10, 3:7, 1:5] = True
    grid = VoxelGrid(occ, 1.0)
    ours = shape_modes(occ, 0.3, max_modes=12, use_cache=False)
    k, m = assemble(hex_mesh(occ), 0.3)
    plain = np.sort(sla.eigsh(k, k=18, M=m, sigma=-1e-4, which="LM", return_eigenvectors=False))
    assert np.all(np.abs(plain[:6]) < 1e-8 * plain[6])
    assert ours.stats["factorization"] == "dense"  # 675 DOF: LAPACK on the rigid-mode complement
    assert_each_close(ours.eigenvalues, plain[6:], dense_rtol(k, m, plain[6:]), "dense vs ARPACK")
    assert modal_model(grid, "glass", use_cache=False).frequencies_hz.min() > 20


def test_frequencies_scale_exactly_with_material_and_size():
    occ = np.zeros((10, 10, 10), bool)
    occ[1:9, 2:7, 2:5] = True
    a = Material("a", 1000.0, 1e9, 0.3, 1.0, 1e-7, "test")
    b = Material("b", 4000.0, 9e9, 0.3, 1.0, 1e-7, "test")  # E/rho 2.25x -> frequencies 1.5x
    wide = (0.0, 1e9)
    fa = modal_model(VoxelGrid(occ, 0.1), a, band_hz=wide, use_cache=False).omega
    fb = modal_model(VoxelGrid(occ, 0.2), b, band_hz=wide, use_cache=False).omega  # twice the size
    assert np.allclose(fb / fa, 1.5 / 2.0, rtol=1e-12, atol=0)
    # against a solve of the physical matrices (K = E h K̂, M = rho h³ M̂) by ARPACK
    h = 0.2 / 10
    k, m = assemble(hex_mesh(occ), 0.3)
    # shift near the lowest eigenvalue, so that ARPACK resolves the elastic modes next to the
    # rigid ones to full precision
    sigma = -0.5 * fb[0] ** 2
    k, m = k * b.youngs_modulus_pa * h, m * b.density_kg_m3 * h**3
    lam = np.sort(sla.eigsh(k, k=16, M=m, sigma=sigma, which="LM", return_eigenvectors=False))[6:]
    assert_each_close(fb[:10] ** 2, lam[:10], dense_rtol(k, m, lam[:10]), "ω² vs ARPACK")


def test_mode_shapes_are_mass_normalised_and_read_by_rows_alike():
    """phi^T M phi = 1 with M the physical mass matrix (rho h³ M̂), the shapes made lazily; shapes_at(rows)
    gives the very numbers of shapes[rows]; a model takes its shapes or unit_shapes, not both or none."""
    from dataclasses import replace

    from mov3d.acoustics.modal import ModalModel
    from mov3d.errors import ParameterError

    occ = np.zeros((10, 10, 10), bool)
    occ[1:9, 2:7, 2:5] = True
    mat = Material("a", 2000.0, 5e9, 0.3, 1.0, 1e-7, "test")
    model = modal_model(VoxelGrid(occ, 0.1), mat, band_hz=(0.0, 1e9), use_cache=False)
    rows = np.array([5, 0, 17, 5])
    before = model.shapes_at(rows)  # read before the whole array exists
    phi = model.shapes.reshape(-1, model.n_modes)  # node-major, xyz: the order of assemble's dofs
    mesh = hex_mesh(occ, order="lexicographic")
    assert np.array_equal(mesh.nodes, model.nodes)
    _, m = assemble(mesh, 0.3)
    h = 0.1 / 10
    gram = phi.T @ (m * mat.density_kg_m3 * h**3) @ phi
    assert np.allclose(np.diag(gram), 1.0, rtol=1e-5)
    assert np.abs(gram - np.diag(np.diag(gram))).max() < 1e-4
    assert np.array_equal(before, model.shapes[rows])
    assert np.array_equal(model.shapes_at(rows), model.shapes[rows])
    with pytest.raises(ParameterError, match="exactly one"):
        replace(model, _shapes=None, unit_shapes=None)
    with pytest.raises(ParameterError, match="exactly one"):
        ModalModel(model.frequencies_hz, model.omega, model.damping, model.shapes, model.node_positions_m,
                   model.nodes, model.material, model.size_m, model.res, model.occupancy,
                   unit_shapes=model.unit_shapes)


def test_damping_convention():
    occ = np.zeros((8, 8, 8), bool)
    occ[1:7, 2:6, 3:5] = True
    model = modal_model(VoxelGrid(occ, 0.05), "wood", use_cache=False)
    wood = get_material("wood")
    # elementwise formulas on the same numbers: a few roundings apart
    assert np.allclose(model.damping, 0.5 * (wood.alpha + wood.beta * model.omega**2), rtol=1e-14, atol=0)
    xi = model.damping / model.omega
    assert np.allclose(2 * np.pi * model.frequencies_hz, model.omega * np.sqrt(1 - xi**2), rtol=1e-12, atol=0)
    assert np.all((model.frequencies_hz >= 20) & (model.frequencies_hz <= 20000))


def first_key(occ):
    from mov3d.acoustics.modal import occupancy_key

    return occupancy_key(occ, 0.25, 10)


def test_cache_makes_the_second_request_free(tmp_path):
    occ = np.zeros((10, 10, 10), bool)
    occ[1:9, 1:9, 3:6] = True
    first = shape_modes(occ, 0.25, max_modes=10, cache_dir=tmp_path)
    assert "cached" not in first.stats and len(list((tmp_path / "modes").iterdir())) == 1
    second = shape_modes(occ, 0.25, max_modes=10, cache_dir=tmp_path)
    assert second.stats.get("cached") and np.array_equal(first.eigenvalues, second.eigenvalues)
    other = shape_modes(occ, 0.3, max_modes=10, cache_dir=tmp_path)  # another ν is another solve
    assert "cached" not in other.stats
    entry = next(p for p in (tmp_path / "modes").iterdir() if p.name.startswith(first_key(occ)))
    good = entry.read_bytes()
    entry.write_bytes(b"garbage")  # a damaged entry is recomputed
    again = shape_modes(occ, 0.25, max_modes=10, cache_dir=tmp_path)
    assert "cached" not in again.stats and np.array_equal(again.eigenvalues, first.eigenvalues)
    assert entry.read_bytes() == good  # and replaced
    entry.write_bytes(good[: len(good) // 2])  # truncated
    assert "cached" not in shape_modes(occ, 0.25, max_modes=10, cache_dir=tmp_path).stats
    from mov3d.shapes.grid import write_npz

    write_npz(entry, {"eigenvalues": np.array([np.nan, 1.0]), "shapes": np.zeros((1, 3, 2)),  # wrong structure
                      "nodes": np.zeros((1, 3)), "res": np.int64(10), "poisson_ratio": np.float64(0.25),
                      "piece": np.zeros(2), "dropped_voxels": np.int64(0)})
    assert len(shape_modes(occ, 0.25, max_modes=10, cache_dir=tmp_path).eigenvalues) == 10


def test_a_cache_entry_is_read_once_per_process(tmp_path, monkeypatch):
    """A warm entry is read from disk once; later requests share its (read-only) arrays; a rewritten entry
    (another modification time or size) is read again; memory beyond LOADED_BYTES is given back."""
    from mov3d.acoustics import modal

    occ = np.zeros((10, 10, 10), bool)
    occ[1:9, 2:8, 3:6] = True
    shape_modes(occ, 0.25, max_modes=8, cache_dir=tmp_path)  # solved and written
    reads = []
    load = modal.ShapeModes.load
    monkeypatch.setattr(modal.ShapeModes, "load", classmethod(lambda cls, path: reads.append(path) or load(path)))
    a = shape_modes(occ, 0.25, max_modes=8, cache_dir=tmp_path)
    b = shape_modes(occ, 0.25, max_modes=8, cache_dir=tmp_path)
    assert len(reads) == 1 and a.stats == b.stats == {"cached": True} and a.stats is not b.stats
    assert a.shapes is b.shapes and not a.shapes.flags.writeable
    with pytest.raises(ValueError):
        a.eigenvalues[0] = 1.0
    entry = next((tmp_path / "modes").iterdir())
    a.save(entry)  # rewritten: the same content, another modification time
    import os

    os.utime(entry, ns=(entry.stat().st_atime_ns, entry.stat().st_mtime_ns + 10**9))
    c = shape_modes(occ, 0.25, max_modes=8, cache_dir=tmp_path)
    assert len(reads) == 2 and np.array_equal(c.eigenvalues, a.eigenvalues)
    monkeypatch.setattr(modal, "LOADED_BYTES", 1)  # room for one entry only
    shape_modes(occ, 0.3, max_modes=8, cache_dir=tmp_path)
    shape_modes(occ, 0.3, max_modes=8, cache_dir=tmp_path)  # another entry: read once, the old one evicted
    assert len(reads) == 3 and len(modal._LOADED) == 1


def test_an_entry_with_compressed_shapes_is_read_and_stored_uncompressed_once(tmp_path, monkeypatch):
    """Solves are written with their mode shapes uncompressed; an entry written before (shapes deflated) gives
    the same arrays and is rewritten once as now; where the cache cannot be written it is read all the same."""
    import zipfile

    from mov3d.acoustics import modal
    from mov3d.shapes.grid import write_npz

    occ = np.zeros((10, 10, 10), bool)
    occ[1:9, 2:8, 3:6] = True
    first = shape_modes(occ, 0.25, max_modes=8, cache_dir=tmp_path)
    entry = next((tmp_path / "modes").iterdir())
    with zipfile.ZipFile(entry) as zf:
        kinds = {i.filename: i.compress_type for i in zf.infolist()}
    assert kinds.pop("shapes.npy") == zipfile.ZIP_STORED and set(kinds.values()) == {zipfile.ZIP_DEFLATED}
    old = {"eigenvalues": first.eigenvalues, "shapes": first.shapes, "nodes": first.nodes, "res": np.int64(10),
           "poisson_ratio": np.float64(0.25), "piece": first.piece, "dropped_voxels": np.int64(first.dropped_voxels)}
    monkeypatch.setattr(modal, "_LOADED", type(modal._LOADED)())
    write_npz(entry, old)  # as entries were written before
    assert modal._shapes_deflated(entry)
    again = shape_modes(occ, 0.25, max_modes=8, cache_dir=tmp_path)
    assert again.stats == {"cached": True} and not modal._shapes_deflated(entry)
    for name in ("eigenvalues", "shapes", "nodes", "piece"):
        assert np.array_equal(getattr(again, name), getattr(first, name))
    monkeypatch.setattr(modal, "_LOADED", type(modal._LOADED)())
    write_npz(entry, old)
    monkeypatch.setattr(modal, "_rewrite", lambda modes, path: False)  # a read-only bank
    third = shape_modes(occ, 0.25, max_modes=8, cache_dir=tmp_path)
    assert third.stats == {"cached": True} and np.array_equal(third.shapes, first.shapes)
    assert modal._shapes_deflated(entry)


_SOLVE_SLAB = """
import sys, numpy as np
from mov3d.acoustics.modal import shape_modes
occ = np.zeros((12, 12, 12), bool)
occ[1:11, 3:9, 4:7] = True
np.save(sys.argv[1], shape_modes(occ, 0.28, max_modes=30, use_cache=False).shapes)
"""


def test_mode_signs_are_the_same_whatever_the_thread_count(tmp_path):
    """An eigenvector's sign is arbitrary, and the solver negates some modes with another BLAS thread count
    (seen on this project's 2-core hosts); each mode's sign is fixed against a seeded field
    (canonical_signs), so the same shape gives the same mode shapes, and so the same sound, on any machine."""
    import os
    import subprocess
    import sys

    from mov3d.acoustics.modal import canonical_signs

    shapes = {}
    for threads in ("1", "2"):
        env = {**os.environ, "OMP_NUM_THREADS": threads, "OPENBLAS_NUM_THREADS": threads, "MKL_NUM_THREADS": threads}
        out = tmp_path / f"shapes{threads}.npy"
        subprocess.run([sys.executable, "-c", _SOLVE_SLAB, str(out)], check=True, env=env, timeout=120)
        shapes[threads] = np.load(out)
    scale = np.abs(shapes["1"]).max()
    np.testing.assert_allclose(shapes["1"], shapes["2"], atol=1e-4 * scale)
    # the rule itself: idempotent, and a mode negated comes back as it was
    one = shapes["1"]
    assert canonical_signs(one) is one
    flipped = one.copy()
    flipped[:, :, [0, 3, 7]] *= -1
    np.testing.assert_array_equal(canonical_signs(flipped), one)


def test_disconnected_pieces_are_analysed_separately():
    occ = np.zeros((16, 16, 16), bool)
    occ[1:15, 2:4, 2:4] = True  # a long bar
    occ[4:8, 10:14, 10:13] = True  # a block, not touching it
    occ[12, 12, 12] = True  # a crumb: dropped
    together = shape_modes(occ, 0.3, max_modes=20, use_cache=False)
    one = occ.copy()
    one[4:16, 10:16, 10:16] = False
    bar = shape_modes(one, 0.3, max_modes=20, use_cache=False)
    two = occ.copy()
    two[:, :8, :] = False
    two[12, 12, 12] = False
    block = shape_modes(two, 0.3, max_modes=20, use_cache=False)
    expected = np.sort(np.concatenate([bar.eigenvalues, block.eigenvalues]))[:20]
    # each piece is the same occupancy, so the same matrices and the same deterministic solve
    assert np.allclose(together.eigenvalues, expected, rtol=1e-12, atol=0)
    assert together.dropped_voxels == 1 and together.stats["pieces"] == 2


def test_bad_input():
    with pytest.raises(MovError, match="empty"):
        shape_modes(np.zeros((8, 8, 8), bool), 0.3)
    checker = np.indices((8, 8, 8)).sum(0) % 2 == 0  # voxels touch only along edges
    with pytest.raises(MovError, match="no connected solid"):
        shape_modes(checker, 0.3, use_cache=False)
    with pytest.raises(UnknownNameError, match="known:"):
        modal_model(VoxelGrid(np.ones((4, 4, 4), bool)), "adamantium")


def test_material_table():
    assert {"ceramic", "glass", "wood", "plastic", "iron", "polycarbonate", "steel", "aluminium", "granite",
            "marble", "slate", "oak"} <= set(MATERIAL_NAMES)
    # the KleinPAT rows, as the issue quotes them
    assert get_material("ceramic") == Material("ceramic", 2700, 7.2e10, 0.19, 6.0, 1e-7, get_material("ceramic").source)
    assert get_material("Polycarbonate").beta == 4e-7 and get_material("aluminum").name == "aluminium"
    for name in MATERIAL_NAMES:
        mat = get_material(name)
        assert mat.source and 0 < mat.poisson_ratio < 0.5 and mat.id == MATERIAL_NAMES.index(name)
