"""Batch export that remembers: a manifest, a lock, a local process pool and Ray (``export FOLDER -o OUT``).

With ``-o`` a folder, every input of one ``export`` run is a line of ``OUT/manifest.jsonl`` once
it is finished (JSON lines, appended and fsync'd per input, never rewritten):

* ``{"kind": "batch", ...}`` — one line per run: when, where, how it ran and the options hash;
* ``{"kind": "input", "input", "input_sha256", "options_sha256", "output", "files_sha256",
  "status": "done"|"failed"|"skipped", "quality", "error", "seconds", ...}`` — one line per input.

A rerun reads the manifest: an input whose last ``done`` (or ``skipped``) record has the same
input content hash and options hash, and whose files are still there with the recorded hashes,
is skipped; an input that failed with the same input and options is skipped too (it would fail
the same way) unless ``retry_failed``, which runs *only* those failures; ``force`` redoes all.
A killed batch therefore resumes where it stopped.

The options hash covers everything that changes the bytes of an output: the package version,
the model file's SHA-256, the rig (its name, or the SHA-256 of a rig/character file and of its
mapping), the target body, the pipeline options, span, fps, mesh, embed, preset and the output
format.

Where the inputs run (the results are gathered on the caller's side, in plan order, into the
manifest; the caller prints them):

* in this process (``jobs == 1``);
* a local process pool (``jobs > 1``; forkserver, each worker loads the model once);
* a Ray cluster (``cluster="auto"``, ``"HOST:PORT"`` or ``"ray://HOST:PORT"``): one task per
  input, retried when its worker dies. Inputs and outputs must be on storage every node sees.

A lock file (``OUT/batch.lock``: pid and host) held by a live batch makes a second batch on the
same folder fail at once; a lock left by a killed batch on this host is taken over.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import socket
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mocanet_anim._fsutil import file_sha256
from mocanet_anim.errors import InputError, MocanetError
from mocanet_anim.export_job import ExportJob, Planned, export_one, json_default
from mocanet_anim.types import PoseTrack2D

MANIFEST = "manifest.jsonl"
LOCK = "batch.lock"
SCHEMA = 1
CLUSTER_EXTRA = 'pip install "mocanet-anim[cluster]"'
#: a Ray task whose worker process dies (killed, out of memory, node lost) is run again this often
RAY_MAX_RETRIES = 3
#: a local pool whose worker dies is restarted; an input in flight each time is tried this often
POOL_MAX_TRIES = 3

#: ``on_stage(item, name, seconds)`` and ``on_progress(item) -> progress(done, total, elapsed)``
StageHook = Callable[[Planned, str, float], None]
ProgressHook = Callable[[Planned], Callable[[int, int, float], None] | None]


# --------------------------------------------------------------------------------------------
# what a worker needs


@dataclass(frozen=True)
class JobSpec:
    """What every input of a batch shares, as plain values a worker process can receive.

    :meth:`build` makes the :class:`~mocanet_anim.export_job.ExportJob` (model loaded, rig
    resolved); a worker does it once and keeps it.
    """

    rig: str
    model_path: str | None = None
    map_file: str | None = None
    options: dict[str, Any] = dataclasses.field(default_factory=dict)  # PipelineOptions as a dict
    target: PoseTrack2D | None = None
    start: float | None = None
    end: float | None = None
    fps: float | None = None
    mesh: bool = True
    embed: bool = False
    preset: str | None = None
    #: "onnx" or "torch": the runtime the driver's model loaded with (the bytes depend on it)
    backend: str | None = None

    def build(self) -> ExportJob:
        from mocanet_anim.characters import resolve_rig  # noqa: PLC0415
        from mocanet_anim.model.infer import load_export_model  # noqa: PLC0415
        from mocanet_anim.pipeline import PipelineOptions  # noqa: PLC0415

        rig = resolve_rig(self.rig, None if self.map_file is None else Path(self.map_file))
        model = load_export_model(None if self.model_path is None else Path(self.model_path), backend=self.backend)
        # one pose process per job: the pool (or the cluster's scheduler) already spreads the inputs over the cores
        return ExportJob(
            model=model,
            rig=rig,
            options=PipelineOptions(**self.options),
            target=self.target,
            start=self.start,
            end=self.end,
            fps=self.fps,
            mesh=self.mesh,
            embed=self.embed,
            preset=self.preset,
            workers=1,
        )

    def key(self) -> str:
        """A cache key of the spec in a worker (not the options hash: it does not read files)."""
        target = None if self.target is None else _track_sha256(self.target)
        doc = {k: v for k, v in dataclasses.asdict(self).items() if k != "target"}
        return hashlib.sha256(json.dumps([doc, target], sort_keys=True, default=str).encode()).hexdigest()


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

    model = Path(spec.model_path) if spec.model_path is not None else DEFAULT_MODEL
    rig_file = Path(spec.rig)
    return {
        "schema": SCHEMA,
        "mocanet_anim": __version__,
        "model_sha256": file_sha256(model) if model.is_file() else None,
        "backend": spec.backend,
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
        "format": fmt.lower().lstrip("."),
    }


def options_sha256(doc: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=json_default).encode()).hexdigest()


# --------------------------------------------------------------------------------------------
# one input, wherever it runs


def run_item(
    item: Planned,
    job: ExportJob,
    stage: Callable[[str, float], None] | None = None,
    progress: Callable[[int, int, float], None] | None = None,
) -> dict[str, Any]:
    """Export one input; a bad input gives ``{"event": "failed", "input", "error"}`` instead of raising."""
    t0 = time.perf_counter()
    try:
        return export_one(item, job, stage=stage, progress=progress)
    except MocanetError as exc:
        return {
            "event": "failed",
            "input": str(item.source),
            "error": str(exc),
            "seconds": round(time.perf_counter() - t0, 3),
        }
    except Exception as exc:  # noqa: BLE001 - one input's bug must not end a batch of thousands
        msg = f"{item.source}: unexpected {type(exc).__name__}: {exc} (a bug in mocanet-anim: please report it)"
        return {
            "event": "failed",
            "input": str(item.source),
            "error": " ".join(msg.split()),
            "seconds": round(time.perf_counter() - t0, 3),
        }


def _recorded_run(item: Planned, job: ExportJob) -> dict[str, Any]:
    """:func:`run_item` in a worker: its stage and progress calls travel back with the result."""
    events: list[list[Any]] = []
    last = [-1e9]

    def progress(done: int, total: int, elapsed: float) -> None:
        now = time.monotonic()
        if now - last[0] >= 0.5 or done >= total:
            last[0] = now
            events.append(["progress", done, total, elapsed])

    res = run_item(item, job, stage=lambda n, s: events.append(["stage", n, s]), progress=progress)
    res["_events"] = events
    res["_worker"] = f"{socket.gethostname()}:{os.getpid()}"
    return res


_WORKER_JOBS: dict[str, ExportJob] = {}


def _worker_job(spec: JobSpec) -> ExportJob:
    key = spec.key()
    if key not in _WORKER_JOBS:
        _WORKER_JOBS.clear()
        _WORKER_JOBS[key] = spec.build()
    return _WORKER_JOBS[key]


_INIT_ERROR: list[str] = []


def _limit_threads(threads: int) -> Any:
    """BLAS (and torch) threads of this process capped at ``threads``: with ``jobs`` processes on
    the machine, OpenBLAS's spinning threads would otherwise fight over the cores (3x slower
    measured on 2 cores). Returns the limiter (``restore_original_limits()``) or None."""
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(threads)
    try:
        from threadpoolctl import threadpool_limits  # noqa: PLC0415 - scikit-learn's dependency
    except ImportError:  # pragma: no cover
        return None
    return threadpool_limits(limits=threads)


def _pool_init(spec: JobSpec, threads: int) -> None:
    _limit_threads(threads)
    try:
        _worker_job(spec)
    except Exception as exc:  # noqa: BLE001 - reported by _pool_ready; the driver does the work then
        _INIT_ERROR.append(f"{type(exc).__name__}: {exc}")


def _pool_ready() -> str | None:
    """``None`` once the worker holds the job; else why it could not build it."""
    return _INIT_ERROR[0] if _INIT_ERROR else None


def _pool_task(spec: JobSpec, item: Planned) -> dict[str, Any]:
    return _recorded_run(item, _worker_job(spec))


def ray_task(spec: JobSpec, item: Planned, cwd: str) -> dict[str, Any]:
    """The Ray task of one input (the job is built once per worker process).

    Paths are used as the driver gave them, from the driver's working folder (the same path on
    every node: shared storage), so an output is byte for byte the one a local export writes.
    """
    if os.getcwd() != cwd:
        try:
            os.chdir(cwd)
        except OSError:
            msg = (
                f"{item.source}: the driver's working folder {cwd} is not on node {socket.gethostname()}: "
                "inputs and outputs must be on storage every node sees, at the same path"
            )
            return {"event": "failed", "input": str(item.source), "error": msg, "_worker": socket.gethostname()}
    return _recorded_run(item, _worker_job(spec))


# --------------------------------------------------------------------------------------------
# executors: each yields (item, result) in the order of the items given


def _serial(
    items: list[Planned], job: ExportJob, stage: StageHook | None, progress: ProgressHook | None
) -> Iterator[dict[str, Any]]:
    for item in items:
        yield run_item(
            item,
            job,
            stage=None if stage is None else (lambda n, s, it=item: stage(it, n, s)),
            progress=None if progress is None else progress(item),
        )


def _pool(items: list[Planned], spec: JobSpec, jobs: int, job: ExportJob | None) -> Iterator[dict[str, Any]]:
    """``jobs`` at a time: this process (its model is loaded already) and ``jobs - 1`` worker processes.

    Each takes the next input when it is free, so the workers' start-up (forkserver: torch is
    imported once, then each worker loads the model once) delays nothing; a worker that dies is
    replaced and its input tried again (:data:`POOL_MAX_TRIES` times in all).
    """
    import multiprocessing as mp  # noqa: PLC0415
    import threading  # noqa: PLC0415
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait  # noqa: PLC0415
    from concurrent.futures.process import BrokenProcessPool  # noqa: PLC0415

    threads = max(1, (os.cpu_count() or 1) // jobs)
    results: dict[int, dict[str, Any]] = {}
    cond = threading.Condition()
    state = {"next": 0, "stop": False}
    tries = [0] * len(items)

    def take() -> int | None:
        with cond:
            if state["stop"] or state["next"] >= len(items):
                return None
            i = state["next"]
            state["next"] += 1
            return i

    def put(i: int, res: dict[str, Any]) -> None:
        with cond:
            results[i] = res
            cond.notify_all()

    def local() -> None:
        here = job if job is not None else spec.build()
        while (i := take()) is not None:
            put(i, _recorded_run(items[i], here))

    def workers() -> None:
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(
            ["mocanet_anim.batch", "mocanet_anim.pipeline", "mocanet_anim.formats", "onnxruntime"]
        )
        retry: list[int] = []
        while not state["stop"]:
            pool = ProcessPoolExecutor(jobs - 1, mp_context=ctx, initializer=_pool_init, initargs=(spec, threads))
            running: dict[Any, int] = {}
            # no input waits for a worker's start-up: the workers take inputs once they hold the job
            ready = [pool.submit(_pool_ready) for _ in range(jobs - 1)]
            while not all(f.done() for f in ready):
                wait(ready, timeout=0.1)
                with cond:
                    left = state["next"] < len(items) and not state["stop"]
                if not left and not retry:
                    _terminate(pool)
                    return
            if any(f.exception() is not None or f.result() is not None for f in ready):
                _terminate(pool)
                if not retry:
                    return  # the workers cannot build the job: this process does the rest
                for i in retry:
                    put(i, _recorded_run(items[i], job if job is not None else spec.build()))
                return
            try:
                while True:
                    while len(running) < jobs - 1:
                        i = retry.pop(0) if retry else take()
                        if i is None:
                            break
                        running[pool.submit(_pool_task, spec, items[i])] = i
                    if not running:
                        return
                    done, _ = wait(list(running), return_when=FIRST_COMPLETED)
                    broken = False
                    for f in done:
                        i = running.pop(f)
                        try:
                            put(i, f.result())
                        except BrokenProcessPool:
                            broken = True
                            tries[i] += 1
                            if tries[i] >= POOL_MAX_TRIES:
                                msg = f"{items[i].source}: the worker process died {tries[i]} times while exporting it"
                                put(i, {"event": "failed", "input": str(items[i].source), "error": msg})
                            else:
                                retry.append(i)
                    if broken:  # the other inputs in flight on the broken pool go again as well
                        retry.extend(running.values())
                        break
            finally:
                pool.shutdown(wait=True, cancel_futures=True)

    def _terminate(pool: Any) -> None:
        for proc in list(getattr(pool, "_processes", {}).values()):
            with contextlib.suppress(Exception):
                proc.terminate()
        pool.shutdown(wait=False, cancel_futures=True)

    torch = sys.modules.get("torch")
    saved_threads = torch.get_num_threads() if torch is not None else None
    limiter = _limit_threads(threads)
    errors: list[BaseException] = []

    def guard(fn: Callable[[], None]) -> Callable[[], None]:
        def run() -> None:
            try:
                fn()
            except BaseException as exc:  # noqa: BLE001 - handed to the caller's thread
                with cond:
                    errors.append(exc)
                    state["stop"] = True
                    cond.notify_all()

        return run

    runners = [threading.Thread(target=guard(local), daemon=True), threading.Thread(target=guard(workers), daemon=True)]
    for t in runners:
        t.start()
    try:
        for i in range(len(items)):
            with cond:
                while i not in results and not errors:
                    cond.wait()
                if errors:
                    raise errors[0]
                res = results.pop(i)
            yield res
    finally:
        with cond:
            state["stop"] = True
        for t in runners:
            t.join()
        if torch is not None and saved_threads is not None:
            torch.set_num_threads(saved_threads)
        if limiter is not None:
            limiter.restore_original_limits()


def parse_cluster(address: str) -> tuple[str, tuple[str, int] | None]:
    """``--cluster`` -> (the address for ``ray.init``, the (host, port) to check first or None)."""
    a = address.strip()
    if a in ("auto", "ray"):
        return "auto", None
    client = a.startswith("ray://")
    hostport = a[len("ray://") :] if client else a
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise InputError(
            f"--cluster {address}: give 'auto', HOST:PORT (the head's 'ray start --head --port') "
            "or ray://HOST:PORT (Ray Client, port 10001)"
        )
    return a, (host.strip("[]"), int(port))


def import_ray():
    """The ``ray`` module, or a one-line error naming the extra."""
    try:
        import ray  # noqa: PLC0415
    except ImportError:
        raise InputError(f"--cluster needs Ray, which is not installed: {CLUSTER_EXTRA}") from None
    return ray


def connect_ray(address: str) -> Any:
    """Connect this process to the Ray cluster at ``address`` (see :func:`parse_cluster`); one-line errors."""
    init_address, check = parse_cluster(address)
    ray = import_ray()
    if check is not None:
        try:
            socket.create_connection(check, timeout=5).close()
        except OSError as exc:
            why = exc.strerror or type(exc).__name__
            raise InputError(
                f"--cluster {address}: no Ray cluster answers at {check[0]}:{check[1]} ({why}); "
                "start one with 'ray start --head' or check the address"
            ) from None
    import logging  # noqa: PLC0415

    try:
        with _quiet_stderr():
            ray.init(address=init_address, logging_level=logging.ERROR, log_to_driver=False)
    except Exception as exc:  # noqa: BLE001 - ray raises ConnectionError, RuntimeError, grpc errors...
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise InputError(f"--cluster {address}: could not connect to the Ray cluster: {first}") from None
    return ray


@contextlib.contextmanager
def _quiet_stderr() -> Iterator[None]:
    """Ray's connection banner goes to the C-level stderr; hide it (errors are raised, not printed)."""
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):
        yield
        return
    sys.stderr.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), fd)
        yield
    finally:
        sys.stderr.flush()
        os.dup2(saved, fd)
        os.close(saved)


def _ray(items: list[Planned], spec: JobSpec, ray: Any) -> Iterator[dict[str, Any]]:
    remote = ray.remote(num_cpus=1, max_retries=RAY_MAX_RETRIES, retry_exceptions=False)(ray_task)
    spec_ref = ray.put(spec)
    cwd = os.getcwd()
    refs = [remote.remote(spec_ref, item, cwd) for item in items]
    for item, ref in zip(items, refs):
        try:
            yield ray.get(ref)
        except ray.exceptions.RayError as exc:
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            yield {
                "event": "failed",
                "input": str(item.source),
                "error": f"{item.source}: lost on the cluster after {RAY_MAX_RETRIES} retries ({type(exc).__name__}: {first})",
            }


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


def run_batch(
    plan: list[Planned],
    spec: JobSpec,
    out_dir: Path,
    *,
    job: ExportJob | None = None,
    jobs: int = 1,
    cluster: str | None = None,
    retry_failed: bool = False,
    force: bool = False,
    stage: StageHook | None = None,
    progress: ProgressHook | None = None,
    started: Callable[[dict[str, Any]], None] | None = None,
) -> Iterator[dict[str, Any]]:
    """Export every planned input into ``out_dir`` with a manifest; yields each result in plan order.

    A result is the ``{"event": "done", ...}`` summary of :func:`~mocanet_anim.export_job.export_one`,
    ``{"event": "failed", "input", "error"}`` or ``{"event": "skipped", "input", "output", "reason",
    "status"}`` (the status of the record that made it skip). Everything that can be checked
    (the cluster, the lock) is checked before anything is written. ``stage``/``progress`` are
    called live in this process and replayed from the workers' records with a pool or Ray.
    """
    if retry_failed and force:
        raise InputError("--retry-failed and --force exclude each other: --force redoes every input")
    ray = connect_ray(cluster) if cluster is not None else None
    try:
        with batch_lock(out_dir):
            yield from _run_locked(
                plan, spec, out_dir, job, jobs, ray, cluster, retry_failed, force, stage, progress, started
            )
    finally:
        if ray is not None:
            with contextlib.suppress(Exception), _quiet_stderr():
                ray.shutdown()


def _run_locked(plan, spec, out_dir, job, jobs, ray, cluster, retry_failed, force, stage, progress, started):  # noqa: PLR0913
    manifest = Manifest(out_dir / MANIFEST)
    try:
        by_fmt: dict[str, str] = {}
        docs: dict[str, dict[str, Any]] = {}
        for item in plan:
            ext = item.output.suffix.lower()
            if ext not in by_fmt:
                docs[ext] = options_doc(spec, ext)
                by_fmt[ext] = options_sha256(docs[ext])
        how = f"ray {cluster}" if ray is not None else ("local pool" if jobs > 1 else "in process")
        header = {
            "kind": "batch",
            "schema": SCHEMA,
            "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "host": socket.gethostname(),
            "pid": os.getpid(),
            "run": how,
            "jobs": jobs,
            "inputs": len(plan),
            "retry_failed": retry_failed,
            "force": force,
            "options_sha256": by_fmt[plan[0].output.suffix.lower()] if plan else None,
            "options": docs[plan[0].output.suffix.lower()] if plan else None,
        }
        manifest.append(header)
        if started is not None:
            started(header)
        todo: list[Planned] = []
        plan_state: list[tuple[Planned, str, str, str | None, dict[str, Any] | None]] = []
        for item in plan:
            try:
                input_sha = file_sha256(item.source)
            except OSError:
                input_sha = ""  # a missing/unreadable input: its export says why
            opts_sha = by_fmt[item.output.suffix.lower()]
            rec = manifest.last(item.output)
            reason = decide(item, rec, input_sha, opts_sha, retry_failed, force) if input_sha else None
            plan_state.append((item, input_sha, opts_sha, reason, rec))
            if reason is None:
                todo.append(item)
        if not todo:
            results: Iterator[dict[str, Any]] = iter(())
        elif ray is not None:
            results = _ray(todo, spec, ray)
        elif jobs > 1 and len(todo) > 1:
            results = _pool(todo, spec, jobs, job)
        else:
            results = _serial(todo, job if job is not None else spec.build(), stage, progress)
        replay = ray is not None or (jobs > 1 and len(todo) > 1)
        for item, input_sha, opts_sha, reason, rec in plan_state:
            base = {
                "kind": "input",
                "input": str(item.source),
                "input_sha256": input_sha,
                "options_sha256": opts_sha,
                "output": str(item.output),
            }
            if reason is not None:
                rec = rec or {}
                was = rec.get("was") if rec.get("status") == "skipped" else rec.get("status")
                keep = {k: rec.get(k) for k in ("files_sha256", "preview", "report", "quality", "error")}
                manifest.append(
                    {**base, "status": "skipped", "reason": reason, "was": was, **keep, "seconds": 0.0, "time": _now()}
                )
                yield {
                    "event": "skipped",
                    "input": str(item.source),
                    "output": str(item.output),
                    "reason": reason,
                    "status": was,
                    "error": rec.get("error"),
                }
                continue
            res = next(results)
            events, worker = res.pop("_events", []), res.pop("_worker", None)
            if replay:
                _replay(item, events, stage, progress)
            if res["event"] == "done":
                q = res.get("quality", {})
                manifest.append(
                    {
                        **base,
                        "status": "done",
                        "files_sha256": _files_sha256(res["files"]),
                        "preview": res.get("preview"),
                        "report": res.get("report"),
                        "quality": {k: q.get(k) for k in QUALITY_KEYS if k in q} | {"warnings": q.get("warnings", [])},
                        "error": None,
                        "seconds": res.get("seconds"),
                        "worker": worker,
                        "time": _now(),
                    }
                )
            else:
                manifest.append(
                    {
                        **base,
                        "status": "failed",
                        "quality": None,
                        "error": res["error"],
                        "seconds": res.get("seconds"),
                        "worker": worker,
                        "time": _now(),
                    }
                )
            yield res
    finally:
        manifest.close()


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def _replay(item: Planned, events: list[list[Any]], stage: StageHook | None, progress: ProgressHook | None) -> None:
    bar = None
    for ev in events:
        if ev[0] == "progress" and progress is not None:
            if bar is None:
                bar = progress(item)
            if bar is not None:
                bar(ev[1], ev[2], ev[3])
        elif ev[0] == "stage" and stage is not None:
            stage(item, ev[1], ev[2])
