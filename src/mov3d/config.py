"""Typed dataclass configs: one way to read them from JSON and to write them back."""

from __future__ import annotations

import dataclasses
import typing

from mov3d.errors import ParameterError


def config_from_dict(cls, data: dict):
    """Build dataclass ``cls`` from a JSON-like dict: unknown keys are an error (a typo must not be
    silently ignored), and lists become tuples where the field is a tuple. Calls ``validate()``
    when the class has one."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(data) - set(fields)
    if unknown:
        raise ParameterError(f"unknown {cls.__name__} keys: {', '.join(sorted(unknown))}; "
                             f"known: {', '.join(fields)}")
    hints = typing.get_type_hints(cls)
    values = {}
    for key, value in data.items():
        origin = typing.get_origin(hints.get(key))
        values[key] = tuple(value) if origin is tuple and isinstance(value, list) else value
    try:
        config = cls(**values)
    except TypeError as exc:
        raise ParameterError(f"bad {cls.__name__}: {exc}") from None
    return config.validate() if hasattr(config, "validate") else config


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
