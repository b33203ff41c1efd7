"""What a worker runs: the job spec, one input, the pool worker's functions and the Ray task.

The pool (forkserver) and Ray find these functions by their module path: keep them here.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import socket
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mocanet_anim.batch.manifest import _track_sha256
from mocanet_anim.errors import MocanetError
from mocanet_anim.export_job import ExportJob, Planned, export_one
from mocanet_anim.types import PoseTrack2D

#: ``on_stage(item, name, seconds)`` and ``on_progress(item) -> progress(done, total, elapsed)``
StageHook = Callable[[Planned, str, float], None]
ProgressHook = Callable[[Planned], Callable[[int, int, float], None] | None]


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
    #: "onnx", "torch" or "numpy" (the lifter): the runtime the driver's model loaded with (the bytes depend on it)
    backend: str | None = None
    #: ``export --lift`` as the driver resolved it: "lifter" or "mocanet"
    lift: str = "mocanet"
    #: pose processes per video, as the driver resolved ``--workers`` (the track's chunks, so the bytes,
    #: depend on it): every worker and node poses the same way
    pose_workers: int | None = None
    #: ``export --person``: the person to animate in each video (None: one person)
    person: str | int | None = None

    def build(self) -> ExportJob:
        from mocanet_anim.characters import resolve_rig  # noqa: PLC0415
        from mocanet_anim.model.lifter import load_for_export  # noqa: PLC0415
        from mocanet_anim.pipeline import PipelineOptions  # noqa: PLC0415

        rig = resolve_rig(self.rig, None if self.map_file is None else Path(self.map_file))
        path = None if self.model_path is None else Path(self.model_path)
        model = load_for_export(self.lift, path, backend=None if self.lift == "lifter" else self.backend)
        # the driver's pose processes per video (the bytes depend on the chunks, so every worker poses alike)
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
            workers=self.pose_workers,
            person=self.person,
        )

    def key(self) -> str:
        """A cache key of the spec in a worker (not the options hash: it does not read files)."""
        target = None if self.target is None else _track_sha256(self.target)
        doc = {k: v for k, v in dataclasses.asdict(self).items() if k != "target"}
        return hashlib.sha256(json.dumps([doc, target], sort_keys=True, default=str).encode()).hexdigest()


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
