"""The formats' one atomic commit: every file a writer produces reaches the disk through :func:`commit`.

Writers are pure functions returning ``{path: bytes}``; :func:`commit` writes each file to a
temporary sibling and renames them all into place only when every one was written, so a failed
write leaves nothing behind and never touches an existing file.
:func:`mocanet_anim.formats.registry.write`, the ``--embed`` copies of a character
(:mod:`.character`) and the saved USD animation layers (:mod:`.usd_author`) all go through it.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

from mocanet_anim._fsutil import atomic_path
from mocanet_anim.errors import FormatError


def commit(files: dict[Path, bytes]) -> list[Path]:
    """Write every file to a temporary sibling, then rename them all into place.

    Returns:
        The paths written, in the order given.

    Raises:
        OSError: a file could not be written (then none is); callers turn it into their message.
        InputError: an output folder is missing or not writable, or a path is a folder.
    """
    with contextlib.ExitStack() as stack:
        for target, data in files.items():
            tmp = stack.enter_context(atomic_path(target, suffix=target.suffix))
            with open(tmp, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
    return list(files)


def write_files(files: dict[Path, bytes], where: Path) -> list[Path]:
    """:func:`commit`, with a failed write reported as one :class:`FormatError` naming ``where``.

    Raises:
        FormatError: a file could not be written (nothing was).
        InputError: as :func:`commit`.
    """
    try:
        return commit(files)
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise FormatError(
            f"{where}: could not write the file ({reason}); nothing was written: check the folder's permissions "
            "and free space, or choose another output path"
        ) from None
