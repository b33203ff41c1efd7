"""File formats: BVH, glTF/GLB and USD writers and readers (never imports torch).

Every writer takes a :class:`mocanet_anim.types.Animation` (metres, world frame Y up, character
facing +Z, local rotations as (w, x, y, z) quaternions) and converts to the file's own units and
axes at its edge only. :func:`write` picks the format from the output extension and writes
atomically; :func:`read` gives an ``Animation`` back; :func:`inspect` summarises a file;
:func:`extensions` lists the extensions of the registered formats (the toolkit's ``.npz`` included).
"""

from mocanet_anim.formats.registry import (
    FORMATS,
    READABLE_EXTENSIONS,
    SUPPORTED_EXTENSIONS,
    extensions,
    format_for,
    inspect,
    read,
    write,
)

__all__ = [
    "FORMATS",
    "READABLE_EXTENSIONS",
    "SUPPORTED_EXTENSIONS",
    "extensions",
    "format_for",
    "inspect",
    "read",
    "write",
]
