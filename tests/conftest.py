import os

# librosa (the reference some tests hold our numpy code to) compiles with numba, and numba's code crashed test
# workers (AMD EPYC, numba 0.68.1, llvmlite 0.50), for the host CPU and once more for a generic one. The tests
# therefore read librosa's stored outputs (tests/librosa_refs.py) and import neither by default; when they are
# asked to call librosa live (MOV3D_LIBROSA=live|record), code for a generic x86-64 is the safer choice. Set
# before anything imports numba; a user's own choice is kept.
os.environ.setdefault("NUMBA_CPU_NAME", "generic")

import numpy as np
import pytest


@pytest.fixture
def rng():
    """The only source of randomness in tests: seeded, so failures reproduce."""
    return np.random.default_rng(20261213)


def assert_close(actual, expected, *, atol=1e-12, rtol=0.0, what="value"):
    """np.allclose with a message naming the largest difference and where it is."""
    actual = np.asarray(actual, dtype=np.float64)
    expected = np.asarray(expected, dtype=np.float64)
    assert actual.shape == expected.shape, f"{what}: shape {actual.shape} != {expected.shape}"
    diff = np.abs(actual - expected)
    tol = atol + rtol * np.abs(expected)
    bad = diff > tol
    if bad.any():
        i = np.unravel_index(np.argmax(diff - tol), diff.shape)
        raise AssertionError(f"{what}: {bad.sum()} of {bad.size} differ; worst at {i}: "
                             f"{actual[i]!r} vs {expected[i]!r} (|diff| {diff[i]:.3g} > tol {tol[i]:.3g})")


@pytest.fixture(autouse=True, scope="session")
def _isolated_cache(tmp_path_factory):
    """Modal solves cache to a per-session folder, never to the user's ~/.cache."""
    import os

    old = os.environ.get("MOV3D_CACHE")
    os.environ["MOV3D_CACHE"] = str(tmp_path_factory.mktemp("mov3d-cache"))
    yield
    if old is None:
        os.environ.pop("MOV3D_CACHE", None)
    else:
        os.environ["MOV3D_CACHE"] = old
