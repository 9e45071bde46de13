"""mov3d benchmarks: each measures a baseline in the same run and prints JSON figures and ratios.

Run ``python -m benchmarks NAME`` (or ``mov3d bench NAME``) from the repository root;
``python -m benchmarks list`` names them. Benchmarks never fail for being slow: they report.
"""

from __future__ import annotations

import importlib
import json
import pkgutil
import sys
import time
from collections.abc import Callable
from pathlib import Path


def available() -> list[str]:
    here = Path(__file__).parent
    return sorted(m.name for m in pkgutil.iter_modules([str(here)]) if not m.name.startswith("_"))


def best_of(fn: Callable[[], object], repeat: int) -> tuple[float, object]:
    """Smallest wall time of ``repeat`` calls (seconds) and the last result."""
    best = float("inf")
    result = None
    for _ in range(repeat):
        start = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - start)
    return best, result


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    names = available()
    if not argv or argv[0] in ("list", "-h", "--help"):
        print("benchmarks: " + ", ".join(names))
        print("usage: python -m benchmarks NAME [options]   (each NAME takes --help)")
        return 0
    name, rest = argv[0], argv[1:]
    if name not in names:
        print(f"benchmarks: unknown benchmark {name!r}; known: {', '.join(names)}", file=sys.stderr)
        return 2
    from mov3d.errors import MovError

    module = importlib.import_module(f"benchmarks.{name}")
    try:
        figures = module.run(rest)
    except MovError as exc:  # bad input: one line, as the mov3d command prints it
        print(f"benchmarks {name}: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(figures, indent=2))
    return 0
