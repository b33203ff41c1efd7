"""The batch's record: the options hash, ``OUT/manifest.jsonl``, the lock, and which inputs a rerun skips."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import socket
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mocanet_anim._fsutil import file_sha256
from mocanet_anim.errors import InputError
from mocanet_anim.export_job import Planned, json_default
from mocanet_anim.types import PoseTrack2D

if TYPE_CHECKING:
    from mocanet_anim.batch.worker import JobSpec

MANIFEST = "manifest.jsonl"
LOCK = "batch.lock"
SCHEMA = 1


def _track_sha256(track: PoseTrack2D) -> str:
    import numpy as np  # noqa: PLC0415

    h = hashlib.sha256()
    for a in (track.keypoints, track.confidence, np.asarray(track.image_size)):
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    h.update(repr(float(track.fps)).encode())
    return h.hexdigest()


def options_doc(spec: JobSpec, fmt: str) -> dict[str, Any]:
    """Everything that changes the bytes of an output of ``spec`` written as ``fmt`` (the options hash's content)."""
    from mocanet_anim import __version__  # noqa: PLC0415
    from mocanet_anim.model.infer import DEFAULT_MODEL  # noqa: PLC0415
    from mocanet_anim.model.lifter import DEFAULT_LIFTER, EXACT_LIFTER  # noqa: PLC0415

    default = DEFAULT_LIFTER if spec.lift == "lifter" else DEFAULT_MODEL
    model = Path(spec.model_path) if spec.model_path is not None else default
    # the packaged lifter hands exact 2D to the packaged exact-2D lifter (NumpyLifter.for_track)
    exact = EXACT_LIFTER if spec.lift == "lifter" and spec.model_path is None and EXACT_LIFTER.is_file() else None
    rig_file = Path(spec.rig)
    return {
        "schema": SCHEMA,
        "mocanet_anim": __version__,
        "model_sha256": file_sha256(model) if model.is_file() else None,
        # only when used, so the hashes of a --model run stay as they were
        **({"exact_lifter_sha256": file_sha256(exact)} if exact is not None else {}),
        "backend": spec.backend,
        "lift": spec.lift,
        "pose_workers": spec.pose_workers,
        "rig": spec.rig if not rig_file.is_file() else rig_file.name,
        "rig_sha256": file_sha256(rig_file) if rig_file.is_file() else None,
        "map_sha256": None if spec.map_file is None else file_sha256(spec.map_file),
        "target_sha256": None if spec.target is None else _track_sha256(spec.target),
        "pipeline": dict(sorted(spec.options.items())),
        "start": spec.start,
        "end": spec.end,
        "fps": spec.fps,
        "mesh": spec.mesh,
        "embed": spec.embed,
        "preset": spec.preset,
        # only when given, so the hashes of batches run before --person existed still hold
        **({"person": spec.person} if spec.person is not None else {}),
        "format": fmt.lower().lstrip("."),
    }


def options_sha256(doc: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=json_default).encode()).hexdigest()


# --------------------------------------------------------------------------------------------
# the manifest and the lock


def read_manifest(path: Path) -> list[dict[str, Any]]:
    """The records of a manifest (a torn last line of a killed batch is ignored)."""
    out: list[dict[str, Any]] = []
    if not path.is_file():
        return out
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        with contextlib.suppress(ValueError):
            rec = json.loads(line)
            if isinstance(rec, dict):
                out.append(rec)
    return out


class Manifest:
    """``OUT/manifest.jsonl``, appended one fsync'd line at a time."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.records = read_manifest(path)
        self._fh = None

    def last(self, output: Path) -> dict[str, Any] | None:
        """The last input record of ``output`` (by file name: the folder may be reached by another path)."""
        name = output.name
        for rec in reversed(self.records):
            if rec.get("kind") == "input" and Path(str(rec.get("output", ""))).name == name:
                return rec
        return None

    def append(self, rec: dict[str, Any]) -> None:
        new = not self.path.exists()
        if self._fh is None:
            self._fh = open(self.path, "ab")  # noqa: SIM115 - kept open for the batch
            if self._fh.tell() > 0:
                with open(self.path, "rb") as fh:
                    fh.seek(-1, os.SEEK_END)
                    if fh.read(1) != b"\n":  # a torn line of a killed batch: start on a new line
                        self._fh.write(b"\n")
        self._fh.write((json.dumps(rec, default=json_default, sort_keys=False) + "\n").encode("utf-8"))
        self._fh.flush()
        os.fsync(self._fh.fileno())
        if new:
            with contextlib.suppress(OSError):
                dfd = os.open(self.path.parent, os.O_RDONLY)
                try:
                    os.fsync(dfd)
                finally:
                    os.close(dfd)
        self.records.append(rec)

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None


@contextlib.contextmanager
def batch_lock(folder: Path) -> Iterator[Path]:
    """Hold ``folder/batch.lock`` for this process; another live batch holding it is a one-line error."""
    lock = folder / LOCK
    me = f"{os.getpid()} {socket.gethostname()}\n"
    for _ in range(3):
        try:
            fd = os.open(lock, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            try:
                pid_s, _, host = lock.read_text().strip().partition(" ")
                pid = int(pid_s)
            except (OSError, ValueError):
                pid, host = None, ""
            if pid is not None and not _dead(pid, host):
                raise InputError(
                    f"output folder '{folder}' is in use by another batch (process {pid} on {host or 'this host'}, "
                    f"{lock}); wait for it, or delete the lock if that batch is gone"
                ) from None
            with contextlib.suppress(FileNotFoundError):
                lock.unlink()  # the lock of a killed batch
            continue
        with os.fdopen(fd, "w") as fh:
            fh.write(me)
        break
    else:  # pragma: no cover - three batches racing for a stale lock
        raise InputError(f"output folder '{folder}' is being taken by another batch ({lock}); try again")
    try:
        yield lock
    finally:
        with contextlib.suppress(OSError):
            if lock.read_text() == me:
                lock.unlink()


def _dead(pid: int, host: str) -> bool:
    if host and host != socket.gethostname():
        return False  # another machine's batch on a shared folder: it cannot be checked from here
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        return False
    return False


# --------------------------------------------------------------------------------------------
# the batch


QUALITY_KEYS = (
    "frames",
    "fps",
    "detection_coverage",
    "foot_skate_cm",
    "jitter_cm",
    "jitter_2d_px",
    "upright",
    "nan_free",
)


def _files_sha256(files: list[str]) -> dict[str, str]:
    return {Path(f).name: file_sha256(f) for f in files}


def _still_there(rec: dict[str, Any], item: Planned) -> bool:
    folder = item.output.parent
    files = rec.get("files_sha256") or {}
    if item.output.name not in files:
        return False
    for name, sha in files.items():
        p = folder / name
        if not p.is_file() or file_sha256(p) != sha:
            return False
    for kind, path in (("preview", item.preview), ("report", item.report)):
        if path is not None and (not path.is_file() or rec.get(kind) is None or Path(rec[kind]).name != path.name):
            return False
    return True


def decide(
    item: Planned, rec: dict[str, Any] | None, input_sha: str, opts_sha: str, retry_failed: bool, force: bool
) -> str | None:
    """Why ``item`` is skipped (``None``: it runs)."""
    if force:
        return None
    same = rec is not None and rec.get("input_sha256") == input_sha and rec.get("options_sha256") == opts_sha
    status = None if rec is None else rec.get("status")
    if status == "skipped":
        status = rec.get("was")  # a skip carries the status of the try it kept
    if retry_failed:
        if status == "failed":
            return None
        if status in ("done", "skipped") and same and _still_there(rec, item):
            return "done before"
        return "not a recorded failure (--retry-failed runs only the failures)"
    if status in ("done", "skipped") and same and _still_there(rec, item):
        return "done before"
    if status == "failed" and same:
        return "failed before with the same input and options (--retry-failed runs it again)"
    return None
