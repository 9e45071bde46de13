"""Typed dataclass configs: one way to read them from JSON and to write them back."""

from __future__ import annotations

import dataclasses
import json
import typing

from mov3d.errors import ParameterError


def _check_value(value, hint, where: str):
    """``value`` converted to the field type ``hint`` (lists become tuples for tuple fields), or a
    :class:`ParameterError` naming ``where``. Numbers must be finite; a bool is not a number."""
    import math
    import types

    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        errors = []
        for option in args:
            if option is type(None):
                if value is None:
                    return None
                continue
            try:
                return _check_value(value, option, where)
            except ParameterError as exc:
                errors.append(str(exc))
        raise ParameterError(errors[0] if errors else f"{where} must not be null")
    if hint is typing.Any:
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ParameterError(f"{where} must be true or false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError(f"{where} must be an integer, got {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ParameterError(f"{where} must be a finite number, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ParameterError(f"{where} must be a string, got {value!r}")
        return value
    if hint is dict or origin is dict:
        if not isinstance(value, dict):
            raise ParameterError(f"{where} must be an object, got {value!r}")
        return value
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ParameterError(f"{where} must be a list, got {value!r}")
        if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
            items = [_check_value(v, args[0], f"{where}[{i}]") for i, v in enumerate(value)]
        elif origin is tuple and args:
            if len(value) != len(args):
                raise ParameterError(f"{where} must have {len(args)} entries, got {len(value)}")
            items = [_check_value(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True))]
        else:
            items = [_check_value(v, args[0], f"{where}[{i}]") if args else v for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else list(items)
    return value


def config_from_dict(cls, data: dict):
    """Build dataclass ``cls`` from a JSON-like dict, field by field: unknown keys are an error (a typo
    must not be silently ignored), every value must have its field's type (a finite number, a
    string, a list of the right length...; lists become tuples where the field is a tuple). Calls
    ``validate()`` when the class has one. Every failure is a :class:`ParameterError`."""
    if not isinstance(data, dict):
        raise ParameterError(f"a {cls.__name__} must be a JSON object of fields, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(data) - set(fields)
    if unknown:
        raise ParameterError(f"unknown {cls.__name__} keys: {', '.join(sorted(map(str, unknown)))}; "
                             f"known: {', '.join(fields)}")
    hints = typing.get_type_hints(cls)
    values = {key: _check_value(value, hints.get(key, typing.Any), f"{cls.__name__}.{key}")
              for key, value in data.items()}
    try:
        config = cls(**values)
    except TypeError as exc:
        raise ParameterError(f"bad {cls.__name__}: {exc}") from None
    if not hasattr(config, "validate"):
        return config
    try:
        return config.validate()
    except ParameterError:
        raise
    except (TypeError, ValueError, KeyError, IndexError, OverflowError) as exc:
        raise ParameterError(f"bad {cls.__name__}: {type(exc).__name__}: {exc}") from None


def read_config(cls, path) -> object:
    """A :class:`config_from_dict` config from a JSON file (``--config``): a missing or irregular
    file, non-UTF-8 or bad JSON, or a bad field is one :class:`~mov3d.errors.MovError`."""
    from mov3d.fileio import read_json

    return config_from_dict(cls, read_json(path, f"{cls.__name__} file", max_bytes=2**20))


def run_environment() -> dict:
    """What a run folder's ``env.json`` records: mov3d's version and git commit, Python, torch, numpy."""
    import subprocess
    import sys
    from pathlib import Path

    import numpy

    from mov3d import __version__

    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                                cwd=Path(__file__).resolve().parent, timeout=10).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        commit = None
    try:
        import torch

        torch_version = torch.__version__
    except ImportError:
        torch_version = None
    return {"mov3d": __version__, "git_commit": commit, "python": sys.version.split()[0], "torch": torch_version,
            "numpy": numpy.__version__, "platform": sys.platform}


def key_value(text: str) -> tuple[str, object]:
    """``KEY=VALUE`` from a command line, the value read as JSON (a bare word is a string):
    ``n_mels=32`` -> ("n_mels", 32), ``loudness_ref=frames`` -> ("loudness_ref", "frames")."""
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise ParameterError(f"expected KEY=VALUE, got {text!r}")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value
