"""One exception family for the whole toolkit.

Every error a user can cause (bad files, bad options, unknown rigs) is a :class:`MocanetError`
with a one-line, human-readable message that names the problem and what to do. The CLI prints
the message and exits with status 1; anything else is a bug and exits with status 123.
"""

from __future__ import annotations


class MocanetError(Exception):
    """Base class of every error the toolkit raises on bad input."""


class InputError(MocanetError):
    """An input file is missing, unreadable or malformed."""


class RigError(MocanetError):
    """A rig definition is unknown or malformed, or a skeleton cannot be mapped."""


class FormatError(MocanetError):
    """A file format cannot be written or read."""


class ModelError(MocanetError):
    """A model or checkpoint is missing, corrupt or incompatible."""


class ConfigError(MocanetError):
    """A configuration key is unknown or has the wrong type."""
