"""Atomic output: a reader never sees a half-written file or folder.

Every writer in mov3d writes to a temporary name beside the target and renames it into place
(``os.replace`` is atomic on POSIX within one file system). If anything fails on the way, the
temporary is removed and whatever was at the target before is left as it was.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from struct import error as struct_error

import numpy as np

from mov3d.errors import MovError


def check_writable_dir(path: str | os.PathLike) -> None:
    """Fail early, with a clear :class:`MovError`, when the output folder ``path`` could not be
    written (before minutes of work, not after)."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise MovError(f"cannot write folder {path}: a file of that name exists")
    _check_parent(path)


def _check_parent(path: Path) -> None:
    parent = path.parent if str(path.parent) else Path(".")
    if parent.exists() and not parent.is_dir():
        raise MovError(f"cannot write {path}: {parent} is not a folder")
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise MovError(f"cannot create folder {parent}: {exc.strerror}") from exc
    if not os.access(parent, os.W_OK):
        raise MovError(f"cannot write into {parent}: permission denied")


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path to write; on success it replaces ``path`` in one step."""
    path = Path(path)
    _check_parent(path)
    if path.is_dir():
        raise MovError(f"cannot write file {path}: a folder of that name exists")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.tmp-", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.chmod(tmp_path, 0o644)
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary folder to fill; on success its files land in ``path``.

    A new ``path`` appears in one rename. An existing folder keeps its other files, and each file
    written here replaces its namesake atomically; on failure nothing in ``path`` changes.
    """
    path = Path(path)
    check_writable_dir(path)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.tmp-", dir=path.parent))
    try:
        yield tmp
        os.chmod(tmp, 0o755)
        if not path.exists():
            os.replace(tmp, path)
        else:
            for src in sorted(tmp.rglob("*")):
                dst = path / src.relative_to(tmp)
                if src.is_dir():
                    dst.mkdir(exist_ok=True)
                else:
                    os.replace(src, dst)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def load_torch_file(path: str | os.PathLike, what: str) -> dict:
    """``torch.load(path, weights_only=True)`` of a dict, with one clear :class:`MovError` for a
    missing, truncated, corrupt or foreign file. ``what`` names the file in messages."""
    import pickle
    import zipfile

    import torch

    path = Path(path)
    if not path.is_file():
        raise MovError(f"{what} not found: {path}")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except (RuntimeError, pickle.UnpicklingError, zipfile.BadZipFile, EOFError, ValueError, OSError) as exc:
        first = next((ln.strip() for ln in str(exc).splitlines() if ln.strip()), "")
        raise MovError(f"{path} is not a readable {what} ({type(exc).__name__}: {first[:200]})") from None
    if not isinstance(data, dict):
        raise MovError(f"{path} is not a {what} (no dictionary inside)")
    return data


MAX_PARAMETERS = 200_000_000  # far above any mov3d model (the paper's 3D-MOV has ~6M)


def build_checked(build, args, path, what: str, *, max_parameters: int = MAX_PARAMETERS):
    """``build(**args)`` for the arguments stored in a checkpoint, refused with one clear
    :class:`MovError` when they are not a mapping, do not build (wrong types, out of range) or ask for
    more than ``max_parameters`` parameters: the model is first built on torch's ``meta`` device,
    which allocates nothing, so absurd sizes are refused before any memory is taken."""
    import torch

    if not isinstance(args, dict) or not all(isinstance(k, str) for k in args):
        raise MovError(f"{path}: the {what}'s constructor arguments are not a mapping of names")
    try:
        with torch.device("meta"):
            probe = build(**args)
        n = sum(p.numel() for p in probe.parameters())
    except MovError as exc:
        raise MovError(f"{path}: the stored {what} arguments are invalid ({exc})") from None
    except (TypeError, ValueError, RuntimeError, KeyError, IndexError, AttributeError, OverflowError,
            ZeroDivisionError) as exc:
        raise MovError(f"{path}: the stored {what} arguments {args} do not build a model "
                       f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})") from None
    if n > max_parameters:
        raise MovError(f"{path}: the stored {what} arguments ask for {n} parameters (at most {max_parameters})")
    return build(**args)


def load_weights(model, state_dict, path, what: str) -> None:
    """``model.load_state_dict(state_dict)``, refused with a one-line :class:`MovError` when the
    weights do not fit or are not finite."""
    import torch

    if not isinstance(state_dict, dict) or not all(isinstance(v, torch.Tensor) for v in state_dict.values()):
        raise MovError(f"{path}: the {what}'s weights are not a mapping of tensors")
    for name, tensor in state_dict.items():
        if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
            raise MovError(f"{path}: the {what}'s weight {name} holds NaN or infinite values")
    try:
        model.load_state_dict(state_dict)
    except RuntimeError as exc:
        lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
        detail = "; ".join(lines[1:3]) if len(lines) > 1 else (lines[0] if lines else "")
        raise MovError(f"{path}: the weights do not fit the {what} ({detail[:300]})") from None


MAX_JSON_BYTES = 64 * 2**20  # a manifest of a million samples is ~40 MB
_SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


def read_json(path: str | os.PathLike, what: str, *, max_bytes: int = MAX_JSON_BYTES):
    """The JSON value of a regular file, with one clear :class:`MovError` for a missing or irregular
    file (a folder, a FIFO), one too large, non-UTF-8 text, bad or too deeply nested JSON."""
    path = Path(path)
    if not path.is_file():
        raise MovError(f"{what} not found: {path}")
    size = path.stat().st_size
    if size > max_bytes:
        raise MovError(f"{path} is {size} bytes: larger than any {what} ({max_bytes} at most)")
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError:
        raise MovError(f"{path} is not UTF-8 text, so not a {what}") from None
    except OSError as exc:
        raise MovError(f"{path}: cannot read the {what} ({exc})") from None
    try:
        return json.loads(text)
    except (json.JSONDecodeError, RecursionError) as exc:
        raise MovError(f"{path} is damaged (not JSON: {str(exc)[:80]})") from None


def check_name(name, what: str) -> str:
    """A plain file or folder name (letters, digits, ``_ . -``; no path separator, no ``..``): names
    read from a dataset's own files must not reach outside it."""
    if not isinstance(name, str) or not _SAFE_NAME.match(name) or ".." in name:
        raise MovError(f"{what} {name!r} is not a plain name (letters, digits, _ . -)")
    return name


def read_image(path: str | os.PathLike, *, max_pixels: int = 8192**2) -> np.ndarray:
    """An image file (PNG, JPEG, ...) as RGB ``(H, W, 3)`` uint8, with one clear :class:`MovError` for
    a missing or irregular file, a damaged or truncated image, or one of more than ``max_pixels``
    pixels (refused from its header, before it is decoded)."""
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    if not path.is_file():
        raise MovError(f"image not found (or not a regular file): {path}")
    try:
        with Image.open(path) as img:
            if img.width * img.height > max_pixels or min(img.size) < 1:
                raise MovError(f"{path}: a {img.width}x{img.height} image is larger than {max_pixels} pixels")
            return np.asarray(img.convert("RGB"), dtype=np.uint8)
    except MovError:
        raise
    except (OSError, UnidentifiedImageError, ValueError, SyntaxError, EOFError, Image.DecompressionBombError,
            struct_error) as exc:
        raise MovError(f"{path}: not a readable image ({type(exc).__name__}: {exc})") from None
