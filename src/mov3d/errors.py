"""The package's exception types.

Every error caused by the user's input (a file, an argument, a configuration) is a :class:`MovError`,
raised at the boundary with a message that says what was wrong and what would be right. The CLI
prints it as one line and exits non-zero; anything else escaping is a bug.
"""

from __future__ import annotations


class MovError(Exception):
    """Base class of every mov3d error caused by bad input."""


class ParameterError(MovError, ValueError):
    """An argument is out of range or of the wrong kind (a resolution, a material, a seed...)."""


class MeshError(MovError):
    """A mesh file is missing, unreadable, truncated, empty or not closed."""


class VoxelFormatError(MovError):
    """A voxel file (``.npz``, ``.binvox``) is missing, truncated or malformed."""


class UnknownNameError(ParameterError, KeyError):
    """A name (category, material, preset...) that is not registered."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""
