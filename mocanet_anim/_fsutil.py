"""Atomic file writing: write to a temporary file in the target folder, then rename into place.

A failed write leaves nothing behind and never touches an existing file at the target path.
Standard library only, so every layer (formats, rigs, core) can use it.

One commit per run: inside :func:`staged_outputs` every :func:`atomic_path` (so every writer of
the package) writes its file, under its own name, into a hidden staging folder beside the target
(``.mocanet-stage-*.tmp``); the files are renamed into place together when the block ends without
an exception, with SIGINT, SIGTERM and SIGHUP held back during the renames. An exception or a
signal anywhere in the block removes every staged file and leaves each target as it was.
"""

from __future__ import annotations

import contextlib
import contextvars
import hashlib
import os
import shutil
import signal
import stat
import tempfile
import threading
from collections.abc import Iterable, Iterator
from pathlib import Path

from mocanet_anim.errors import InputError

STAGE_PREFIX = ".mocanet-stage-"


def cache_root() -> Path:
    """The user's cache folder for mocanet-anim: ``$MOCANET_CACHE``, else ``$XDG_CACHE_HOME/mocanet-anim``,
    else ``~/.cache/mocanet-anim``. Only things that can be made again are kept there."""
    base = os.environ.get("MOCANET_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "mocanet-anim"
    )
    return Path(base)


def check_output_path(path: str | os.PathLike[str], option: str = "-o") -> Path:
    """Check that ``path`` can be written: its folder exists and is writable, it is not a folder.

    ``option`` names the option the path came from (``-o``, ``--preview``, ``--report``) in the message.
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        # the nearest existing ancestor tells a file in the way from a missing folder
        up = folder
        while str(up) not in ("", ".", "/") and not up.exists() and up != up.parent:
            up = up.parent
        if up.exists() and not up.is_dir():
            raise InputError(f"{option} {path}: '{up}' is not a folder (it is a file): choose another {option} path")
        raise InputError(
            f"{option} {path}: the folder '{folder}' does not exist: create it first or choose another {option} path"
        )
    if path.is_dir():
        raise InputError(f"{option} {path}: is a folder: give a file name")
    if path.exists() and not (path.is_file() or path.is_symlink()):
        raise InputError(
            f"{option} {path}: is not a regular file (a device, pipe or socket): choose another {option} path"
        )
    if not os.access(folder, os.W_OK):
        raise InputError(f"{option} {path}: the folder '{folder}' is not writable: choose another {option} path")
    try:  # a real try: os.access says yes to root on /proc, /sys and read-only mounts
        fd, probe = tempfile.mkstemp(prefix=STAGE_PREFIX, suffix=".probe", dir=folder)
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise InputError(
            f"{option} {path}: cannot write in the folder '{folder}' ({reason}): choose another {option} path"
        ) from None
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(probe)
    return path


def _same_file(a: Path, b: Path) -> bool:
    """``a`` and ``b`` are the same file: one resolved path, or one inode (hard links)."""
    try:
        if a.resolve() == b.resolve():
            return True
    except (OSError, RuntimeError):
        pass
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def check_outputs_not_inputs(
    outputs: Iterable[tuple[str, Path | None]], inputs: Iterable[tuple[str, Path | None]]
) -> None:
    """Refuse a run whose outputs name one of its inputs, or one another (before any work).

    Each entry is ``(what, path)``, e.g. ``("--preview", Path("clip.mp4"))``; ``None`` paths are skipped.
    Paths are compared resolved (symbolic links followed) and by inode (hard links).

    Raises:
        InputError: ``--preview clip.mp4 is the input video clip.mp4; choose another --preview path``.
    """
    outs = [(w, Path(p)) for w, p in outputs if p is not None]
    ins = [(w, Path(p)) for w, p in inputs if p is not None]
    for what, out in outs:
        for in_what, src in ins:
            if _same_file(out, src):
                raise InputError(f"{what} {out} is the {in_what} {src}; choose another {what} path")
    for i, (what, out) in enumerate(outs):
        for other, out2 in outs[i + 1 :]:
            if _same_file(out, out2):
                raise InputError(f"{what} {out} and {other} {out2} name the same file; give different paths")


# --------------------------------------------------------------------------------------------
# staged outputs: one commit per run


def _cannot_write(path: Path, exc: OSError) -> InputError:
    folder = path.parent if str(path.parent) else Path(".")
    reason = exc.strerror or type(exc).__name__
    return InputError(f"{path}: cannot write in the folder '{folder}' ({reason}): choose another output path")


_HELD = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class Interrupted(KeyboardInterrupt):
    """SIGINT, SIGTERM or SIGHUP during a command, raised like Ctrl-C's KeyboardInterrupt so every
    cleanup runs (``signum``: the signal)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


_STOPPED: list[int] = []


def note_stop(signum: int | None) -> None:
    """Record that the run was asked to stop (``signum``), or forget it (None: a new command).

    Python can lose the exception a signal handler raises: when the handler runs inside a
    ``__del__`` method, a garbage-collector or weakref callback, or C code that clears errors, the
    exception is dropped ("Exception ignored") and the run goes on. The record outlives it:
    :meth:`StagedOutputs.commit` then refuses to touch any file, and the command still ends with
    the signal's status.
    """
    _STOPPED.clear()
    if signum is not None:
        _STOPPED.append(int(signum))


def raise_if_stopped() -> None:
    """Raise :class:`Interrupted` when :func:`note_stop` recorded a signal."""
    if _STOPPED:
        raise Interrupted(_STOPPED[0])


class StagedOutputs:
    """The files of one run, written into staging folders and renamed into place together."""

    def __init__(self) -> None:
        self._dirs: dict[Path, Path] = {}  # target folder -> its staging folder
        self._files: dict[Path, Path] = {}  # target -> staged file

    def reserve(self, target: Path) -> Path:
        """The staged path of ``target`` (same name, in the staging folder beside it)."""
        folder = target.parent if str(target.parent) else Path(".")
        key = Path(os.path.abspath(folder))
        if key not in self._dirs:
            try:
                self._dirs[key] = Path(tempfile.mkdtemp(prefix=STAGE_PREFIX, suffix=".tmp", dir=folder))
            except OSError as exc:
                raise _cannot_write(target, exc) from None
        return self._dirs[key] / target.name

    def record(self, target: Path, staged: Path) -> None:
        self._files[Path(target)] = staged

    def path(self, target: str | os.PathLike[str]) -> Path:
        """Where ``target``'s new content lies now: its staged file, or ``target`` if not staged."""
        return self._files.get(Path(target), Path(target))

    def commit(self) -> list[Path]:
        """Rename every staged file onto its target (signals held back until the last rename).

        Raises:
            Interrupted: the run was asked to stop (:func:`note_stop`) before the first rename;
                the staged files are removed and no target is touched.
        """
        pending: list[int] = []
        held: dict[int, object] = {}
        if threading.current_thread() is threading.main_thread():
            for s in _HELD:
                with contextlib.suppress(ValueError, OSError):
                    held[s] = signal.signal(s, lambda signum, _frame: pending.append(signum))
        try:
            raise_if_stopped()  # a signal whose exception was lost: nothing may be replaced now
            for target, tmp in self._files.items():
                _copy_mode(tmp, target)
                os.replace(tmp, target)
        finally:
            for s, h in held.items():
                if h is not None:  # None: a handler not set from Python, left as the C level has it
                    signal.signal(s, h)  # type: ignore[arg-type]
            self.discard()
        for s in pending[:1]:
            signal.raise_signal(s)
        return list(self._files)

    def discard(self) -> None:
        """Remove the staging folders and whatever is still in them."""
        for d in self._dirs.values():
            shutil.rmtree(d, ignore_errors=True)
        self._dirs.clear()


_STAGE: contextvars.ContextVar[StagedOutputs | None] = contextvars.ContextVar("mocanet_stage", default=None)


@contextlib.contextmanager
def staged_outputs() -> Iterator[StagedOutputs]:
    """Stage every file written in the block; commit them together when it ends without an exception.

    Nested blocks join the outer one (the outermost commits). On an exception (a signal turned into
    one included) every staged file is removed and no target is touched.
    """
    outer = _STAGE.get()
    if outer is not None:
        yield outer
        return
    stage = StagedOutputs()
    token = _STAGE.set(stage)
    try:
        yield stage
    except BaseException:
        _STAGE.reset(token)
        stage.discard()
        raise
    _STAGE.reset(token)
    stage.commit()


@contextlib.contextmanager
def unstaged() -> Iterator[None]:
    """Write straight to the paths given inside the block, even within :func:`staged_outputs`
    (for scratch files in private temporary folders)."""
    token = _STAGE.set(None)
    try:
        yield
    finally:
        _STAGE.reset(token)


def staged_path(target: str | os.PathLike[str]) -> Path:
    """Where ``target``'s new content is now (its staged file inside :func:`staged_outputs`)."""
    stage = _STAGE.get()
    return Path(target) if stage is None else stage.path(target)


def _copy_mode(tmp: Path, path: Path) -> None:
    """Give ``tmp`` the permissions of the file it replaces (or the umask's for a new file)."""
    with contextlib.suppress(OSError):
        if path.exists():
            os.chmod(tmp, stat.S_IMODE(path.stat().st_mode))
        else:
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str], suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is renamed onto ``path``.

    On any exception the temporary file is removed and ``path`` is left as it was.
    """
    path = check_output_path(path)
    stage = _STAGE.get()
    if stage is not None:
        tmp = stage.reserve(path)
        try:
            yield tmp
        except BaseException:
            with contextlib.suppress(OSError):
                tmp.unlink()
            raise
        stage.record(path, tmp)
        return
    suffix = path.suffix if suffix is None else suffix
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=f".tmp{suffix}", dir=path.parent or ".")
    except OSError as exc:
        raise _cannot_write(path, exc) from None
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        _copy_mode(tmp, path)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
    return Path(path)


def write_text_atomic(path: str | os.PathLike[str], text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically (newline-terminated as given)."""
    return write_bytes_atomic(path, text.encode("utf-8"))


def file_sha256(path: str | os.PathLike[str]) -> str:
    """Hex SHA-256 of a file (read in 1 MiB chunks)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()
