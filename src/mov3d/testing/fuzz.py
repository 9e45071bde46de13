"""A seeded mutation fuzzer for mov3d's file readers.

Each :class:`Reader` knows how to write one valid file (``make``), how to read it the way mov3d does
(``read``) and what a read result must satisfy (``check``). :func:`fuzz` mutates the valid file
``n`` times (bytes, text lines, JSON values, ``.npz`` arrays, checkpoint fields, or the path itself:
a folder, a FIFO, a symlink loop, nothing) and classifies what each read does:

- ``"ok"``: returned a value that passes ``check`` (the mutation was harmless or the reader repaired it),
- ``"error"``: raised :class:`~mov3d.errors.MovError` (the promised outcome for bad input),
- ``"escaped"``: raised anything else (a bug: a traceback on the CLI),
- ``"nonsense"``: returned a value that fails ``check`` (accepted bad data silently),
- ``"hang"``: did not return within ``timeout_s`` (e.g. blocked on a FIFO),
- ``"memory"``: tried to allocate beyond the harness's address-space cap (``MemoryError``).

Only the first two are acceptable. The default test suite runs a small slice
(``tests/test_fuzz.py``); ``python -m benchmarks fuzz`` runs ≥ 300 mutations per reader and the
CLI's one-line-error check.

Unix only (``signal.alarm``, ``resource``, FIFOs).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import resource
import signal
import string
import tempfile
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mov3d.errors import MovError

OUTCOMES = ("ok", "error", "escaped", "nonsense", "hang", "memory")
ACCEPTABLE = ("ok", "error")


class _Timeout(BaseException):
    """Raised by the alarm inside a read that hangs (a BaseException so readers cannot swallow it)."""


class Nonsense(AssertionError):
    """Raised by a reader's ``check`` when a returned value is not a valid result."""


def require(condition, message: str) -> None:
    """``check`` helper: fail the check with ``message`` unless ``condition``."""
    if not condition:
        raise Nonsense(message)


@dataclass
class Reader:
    """One file reader under test.

    Args:
        name: short name (``off``, ``modes-npz``...).
        filename: the file's name inside its folder (the suffix matters to some readers).
        make: writes one valid file at the given path.
        read: reads ``path`` as mov3d does; may take the folder (``target="dir"``) instead.
        kind: which structured mutations apply: ``bytes``, ``text``, ``json``, ``npz``, ``torch``.
        check: raises :class:`Nonsense` when a returned value is not valid.
        target: ``"file"`` (``read(file)``) or ``"dir"`` (``read(folder holding the file)``).
    """

    name: str
    filename: str
    make: Callable[[Path], None]
    read: Callable[[Path], object]
    kind: str = "bytes"
    check: Callable[[object], None] | None = None
    target: str = "file"


@dataclass
class Case:
    mutation: str
    outcome: str
    detail: str = ""


@dataclass
class Report:
    reader: str
    cases: list[Case] = field(default_factory=list)

    @property
    def counts(self) -> dict[str, int]:
        c = Counter(case.outcome for case in self.cases)
        return {k: c.get(k, 0) for k in OUTCOMES}

    @property
    def bad(self) -> list[Case]:
        return [c for c in self.cases if c.outcome not in ACCEPTABLE]

    def summary(self) -> str:
        counts = ", ".join(f"{k} {v}" for k, v in self.counts.items() if v)
        return f"{self.reader}: {len(self.cases)} mutations: {counts}"


# -- mutations ------------------------------------------------------------------------------------

HUGE_NUMBERS = ("99999999999999999999", "4294967296", "-1", "0", "nan", "inf", "-inf", "1e308", "9" * 40,
                "18446744073709551616", "2147483648", "-2147483649", "1e-320")


def _bytes_mutation(data: bytes, rng: np.random.Generator) -> tuple[str, bytes]:
    b = bytearray(data)
    op = rng.integers(8)
    n = len(b)
    if n == 0:
        return "insert", bytes(rng.integers(0, 256, 16, dtype=np.uint8))
    if op == 0:  # flip a few bits
        for _ in range(int(rng.integers(1, 9))):
            i = int(rng.integers(n))
            b[i] ^= 1 << int(rng.integers(8))
        return "bitflip", bytes(b)
    if op == 1:
        return "truncate", bytes(b[:int(rng.integers(n))])
    if op == 2:
        i = int(rng.integers(n + 1))
        junk = bytes(rng.integers(0, 256, int(rng.integers(1, 64)), dtype=np.uint8))
        return "insert", bytes(b[:i]) + junk + bytes(b[i:])
    if op == 3:
        i, j = sorted(rng.integers(0, n + 1, 2))
        return "delete", bytes(b[:i] + b[j:])
    if op == 4:
        i, j = sorted(rng.integers(0, n + 1, 2))
        return "duplicate", bytes(b[:j] + b[i:j] + b[j:])
    if op == 5:  # overwrite a run with 0x00 or 0xff
        i = int(rng.integers(n))
        j = min(n, i + int(rng.integers(1, 64)))
        b[i:j] = bytes([0xFF if rng.integers(2) else 0]) * (j - i)
        return "overwrite", bytes(b)
    if op == 6:  # a number somewhere replaced with an absurd one
        text = bytes(b)
        digits = [i for i in range(n) if chr(text[i]) in string.digits]
        if digits:
            i = digits[int(rng.integers(len(digits)))]
            j = i
            while j < n and chr(text[j]) in string.digits + ".-e":
                j += 1
            return "number", text[:i] + HUGE_NUMBERS[int(rng.integers(len(HUGE_NUMBERS)))].encode() + text[j:]
        return "bitflip", bytes(b[:-1])
    return "empty", b""


def _text_mutation(data: bytes, rng: np.random.Generator) -> tuple[str, bytes]:
    lines = data.split(b"\n")
    op = rng.integers(5)
    if op == 0 and len(lines) > 1:
        del lines[int(rng.integers(len(lines)))]
        return "drop-line", b"\n".join(lines)
    if op == 1:
        i = int(rng.integers(len(lines)))
        words = lines[i].split()
        if words:
            words[int(rng.integers(len(words)))] = HUGE_NUMBERS[int(rng.integers(len(HUGE_NUMBERS)))].encode()
            lines[i] = b" ".join(words)
        return "word", b"\n".join(lines)
    if op == 2:
        i = int(rng.integers(len(lines)))
        lines.insert(i, lines[int(rng.integers(len(lines)))])
        return "repeat-line", b"\n".join(lines)
    if op == 3:
        i = int(rng.integers(len(lines)))
        lines[i] = lines[i] + b" " + HUGE_NUMBERS[int(rng.integers(len(HUGE_NUMBERS)))].encode()
        return "extra-word", b"\n".join(lines)
    return _bytes_mutation(data, rng)


JSON_VALUES = (None, True, -1, 0, 10**12, 2**63, 1.5, float("nan"), float("inf"), "", "x", "../../x", [], [None],
               {}, {"a": 1}, [[[[[]]]]], "\u00e9", -1e308)


def _json_paths(value, prefix=()):
    yield prefix
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _json_paths(v, prefix + (k,))
    elif isinstance(value, list):
        for i, v in enumerate(value[:8]):
            yield from _json_paths(v, prefix + (i,))


def _json_mutation(data: bytes, rng: np.random.Generator) -> tuple[str, bytes]:
    try:
        value = json.loads(data)
    except (ValueError, RecursionError):
        return _bytes_mutation(data, rng)
    op = rng.integers(6)
    if op == 5:
        return _bytes_mutation(data, rng)
    if op == 4:
        depth = int(rng.integers(100, 100000))
        return "deep", b"[" * depth + b"]" * depth
    paths = list(_json_paths(value))
    path = paths[int(rng.integers(len(paths)))]
    if not path:
        new = JSON_VALUES[int(rng.integers(len(JSON_VALUES)))]
        return "root", json.dumps(new).encode()
    parent = value
    for k in path[:-1]:
        parent = parent[k]
    last = path[-1]
    if op == 0 and isinstance(parent, dict):
        del parent[last]
        return f"drop {'/'.join(map(str, path))}", json.dumps(value).encode()
    if op == 1 and isinstance(parent, dict):  # a traversal or odd key beside the real ones
        parent[str(JSON_VALUES[int(rng.integers(len(JSON_VALUES)))]) + "/../x"] = parent[last]
        return f"key {'/'.join(map(str, path))}", json.dumps(value).encode()
    if op == 2 and isinstance(parent[last], list) and parent[last]:
        parent[last] = parent[last][:int(rng.integers(len(parent[last])))]
        return f"shorten {'/'.join(map(str, path))}", json.dumps(value).encode()
    parent[last] = JSON_VALUES[int(rng.integers(len(JSON_VALUES)))]
    return f"set {'/'.join(map(str, path))}", json.dumps(value).encode()


def _array_mutation(a: np.ndarray, rng: np.random.Generator) -> tuple[str, np.ndarray]:
    op = rng.integers(9)
    if op == 0 and a.size and a.dtype.kind in "biuf":
        b = a.astype(np.float64).copy()
        b.flat[int(rng.integers(b.size))] = [np.nan, np.inf, -np.inf, -1.0, 0.0, 1e300][int(rng.integers(6))]
        return "value", b
    if op == 1 and a.dtype.kind in "biufc":
        return "complex", a.astype(np.complex128)
    if op == 2:
        return "string", np.array(["abc"] * max(1, min(a.size, 4)))
    if op == 3:
        return "empty", a.reshape(-1)[:0]
    if op == 4 and a.size > 1:
        return "shorten", a.reshape(-1)[:int(rng.integers(1, a.size))]
    if op == 5:
        return "scalar", np.array(a.reshape(-1)[0] if a.size else 0)
    if op == 6:
        return "extra-dim", a[None]
    if op == 7 and a.dtype.kind in "iub":
        return "int-range", (a.astype(np.int64) + int(rng.choice([1000, -1000, 2**40]))).astype(np.int64)
    return "float32", a.astype(np.float32) if a.dtype.kind in "fiub" else a


def _npz_mutation(data: bytes, rng: np.random.Generator) -> tuple[str, bytes]:
    if rng.integers(4) == 0:
        return _bytes_mutation(data, rng)
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except Exception:  # noqa: BLE001 - the previous mutation may have left no npz
        return _bytes_mutation(data, rng)
    if not arrays:
        return _bytes_mutation(data, rng)
    key = list(arrays)[int(rng.integers(len(arrays)))]
    if rng.integers(6) == 0:
        del arrays[key]
        label = f"drop {key}"
    else:
        label, arrays[key] = _array_mutation(arrays[key], rng)
        label = f"{label} {key}"
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return label, buf.getvalue()


def _torch_mutation(data: bytes, rng: np.random.Generator) -> tuple[str, bytes]:
    import torch

    if rng.integers(4) == 0:
        return _bytes_mutation(data, rng)
    try:
        ck = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception:  # noqa: BLE001
        return _bytes_mutation(data, rng)
    if not isinstance(ck, dict) or not ck:
        return _bytes_mutation(data, rng)
    # a field of the checkpoint, or of a nested dict (model_args, args, input_spec), or a weight
    holders = [(ck, k) for k in ck] + [(v, k) for v in ck.values() if isinstance(v, dict) and v
                                       for k in v if not isinstance(v[k], torch.Tensor)]
    weights = [(v, k) for v in ck.values() if isinstance(v, dict) for k in v if isinstance(v[k], torch.Tensor)]
    if weights and rng.integers(3) == 0:
        holder, key = weights[int(rng.integers(len(weights)))]
        t = holder[key].clone()
        if t.is_floating_point() and t.numel():
            t.view(-1)[int(rng.integers(t.numel()))] = float(rng.choice([np.nan, np.inf, 1e30]))
            label = f"weight {key}"
        else:
            t = t.reshape(-1)[:max(0, t.numel() - 1)]
            label = f"shape {key}"
        holder[key] = t
    else:
        holder, key = holders[int(rng.integers(len(holders)))]
        if rng.integers(5) == 0:
            del holder[key]
            label = f"drop {key}"
        else:
            holder[key] = [None, "x", -1, 0, 10**6, 2**40, 1.5, float("nan"), [], {}, (1, 2)][int(rng.integers(11))]
            label = f"set {key}"
    buf = io.BytesIO()
    torch.save(ck, buf)
    return label, buf.getvalue()


MUTATORS = {"bytes": _bytes_mutation, "text": _text_mutation, "json": _json_mutation, "npz": _npz_mutation,
            "torch": _torch_mutation}
PATH_MUTATIONS = ("folder", "fifo", "symlink-loop", "missing")


# -- running ----------------------------------------------------------------------------------------

@contextlib.contextmanager
def _limits(timeout_s: float, memory_gb: float):
    """An alarm after ``timeout_s`` and an address-space cap ``memory_gb`` above the current size."""
    def on_alarm(signum, frame):
        raise _Timeout()

    old_handler = signal.signal(signal.SIGALRM, on_alarm)
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    try:
        with open("/proc/self/statm") as fh:
            vm_bytes = int(fh.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
        cap = vm_bytes + int(memory_gb * 2**30)
        if hard == resource.RLIM_INFINITY or cap < hard:
            resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    except (OSError, ValueError):
        pass
    signal.setitimer(signal.ITIMER_REAL, timeout_s)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old_handler)
        with contextlib.suppress(OSError, ValueError):
            resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def classify(reader: Reader, target: Path, *, timeout_s: float = 10.0, memory_gb: float = 2.0) -> tuple[str, str]:
    """(outcome, detail) of one read of ``target``."""
    try:
        with _limits(timeout_s, memory_gb):
            value = reader.read(target)
            if reader.check is not None:
                reader.check(value)
    except _Timeout:
        return "hang", f"no answer in {timeout_s} s"
    except MemoryError:
        return "memory", "MemoryError"
    except Nonsense as exc:
        return "nonsense", str(exc)[:200]
    except MovError as exc:
        msg = str(exc)
        if "\n" in msg.strip():
            return "escaped", f"MovError over several lines: {msg[:160]!r}"
        return "error", msg[:200]
    except RecursionError:
        return "escaped", "RecursionError"
    except Exception as exc:  # noqa: BLE001 - exactly what the fuzzer looks for
        return "escaped", f"{type(exc).__name__}: {str(exc)[:160]}"
    return "ok", ""


def fuzz(reader: Reader, n: int = 300, *, seed: int = 0, timeout_s: float = 10.0, memory_gb: float = 2.0,
         workdir: str | os.PathLike | None = None) -> Report:
    """Read ``n`` mutations of ``reader``'s valid file; one :class:`Case` each. The valid file itself is
    read first and must come back ``ok`` (else ``reader`` is misconfigured: :class:`AssertionError`)."""
    rng = np.random.default_rng([seed, sum(map(ord, reader.name))])
    report = Report(reader.name)
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        tmp = Path(tmp)
        source = tmp / "source" / reader.filename
        source.parent.mkdir()
        reader.make(source)
        original = source.read_bytes()
        outcome, detail = classify(reader, source if reader.target == "file" else source.parent,
                                   timeout_s=timeout_s, memory_gb=memory_gb)
        if outcome != "ok":
            raise AssertionError(f"{reader.name}: the valid file does not read ({outcome}: {detail})")
        current = original
        mutate = MUTATORS[reader.kind]
        for i in range(n):
            case_dir = tmp / f"case{i}"
            case_dir.mkdir()
            for extra in source.parent.iterdir():  # companions of the file (a dataset's other files)
                if extra.name != reader.filename:
                    os.symlink(extra, case_dir / extra.name, target_is_directory=extra.is_dir())
            path = case_dir / reader.filename
            if rng.random() < 0.04:
                label = PATH_MUTATIONS[int(rng.integers(len(PATH_MUTATIONS)))]
                if label == "folder":
                    path.mkdir()
                elif label == "fifo":
                    os.mkfifo(path)
                elif label == "symlink-loop":
                    os.symlink(path, path)
            else:
                # mostly one mutation of the valid file; sometimes a second on top of the last
                base = current if rng.random() < 0.3 else original
                label, data = mutate(base, rng)
                current = data if len(data) < 4 * len(original) + 4096 else original
                path.write_bytes(data)
            outcome, detail = classify(reader, path if reader.target == "file" else case_dir,
                                       timeout_s=timeout_s, memory_gb=memory_gb)
            report.cases.append(Case(label, outcome, detail))
            if not path.is_symlink() and path.is_dir():
                os.rmdir(path)
    return report


__all__ = ["Reader", "Case", "Report", "fuzz", "classify", "require", "Nonsense", "OUTCOMES", "ACCEPTABLE"]
