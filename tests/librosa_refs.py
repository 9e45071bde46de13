"""librosa's numbers, the reference our numpy spectrograms and onsets are held to, stored once.

librosa compiles its helpers with numba when it is imported, and numba's machine code crashed a test
worker on more than one machine (a segfault in ``librosa.util.localmax`` and, with ``NUMBA_CPU_NAME=generic``,
again in the onset test on a fresh CI machine). A reference that can crash the suite is no reference, so the
tests read librosa's outputs from ``tests/fixtures/librosa/`` and never import librosa by default.

Each stored output is keyed by name; the inputs are made in the test itself (seeded), so the stored file holds
only what librosa returned. Modes, chosen with ``MOV3D_LIBROSA``:

- unset or ``stored``: read the stored output (librosa need not be installed);
- ``live``: call librosa now and compare against that (``pip install librosa``);
- ``record``: call librosa now, compare, and (re)write the stored output. After a change to an input or a
  call, rerun the tests that use it with ``MOV3D_LIBROSA=record`` and commit ``tests/fixtures/librosa/``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

FIXTURES = Path(__file__).parent / "fixtures" / "librosa"
MODES = ("stored", "live", "record")


def mode() -> str:
    m = os.environ.get("MOV3D_LIBROSA", "stored") or "stored"
    if m not in MODES:
        raise pytest.UsageError(f"MOV3D_LIBROSA={m!r}: use one of {', '.join(MODES)}")
    return m


def reference(key: str, call: Callable[[], np.ndarray]) -> np.ndarray:
    """librosa's output for ``key``: ``call()`` (a librosa call) in live and record modes, else the stored one.

    ``call`` is never run in stored mode, so it may import librosa inside itself.
    """
    path = FIXTURES / f"{key}.npz"
    m = mode()
    if m == "stored":
        if not path.is_file():
            pytest.fail(f"no stored librosa output {path.name}: run the test with MOV3D_LIBROSA=record "
                        "(needs `pip install librosa`) and commit tests/fixtures/librosa/")
        with np.load(path) as z:
            return z["value"]
    value = np.asarray(call())
    if m == "record":
        import librosa

        FIXTURES.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        np.savez_compressed(tmp, value=value)
        os.replace(tmp, path)  # never a half-written reference
        (FIXTURES / "VERSION.json").write_text(json.dumps({"librosa": librosa.__version__}) + "\n")
    return value


def librosa():
    """The librosa module, imported only when a reference is computed (live and record modes)."""
    import librosa as module

    return module
