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

The modules: ``manifest`` (the options hash, the manifest, the lock, what a rerun skips),
``worker`` (the job spec and what a worker process or Ray task runs), ``pool`` (in process and the
local pool), ``cluster`` (Ray); this one runs the batch and re-exports the public names.
"""

from __future__ import annotations

import contextlib
import os
import socket
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from mocanet_anim._fsutil import file_sha256
from mocanet_anim.batch.cluster import (
    CLUSTER_EXTRA,
    RAY_MAX_RETRIES,
    _quiet_stderr,
    _ray,
    connect_ray,
    import_ray,
    parse_cluster,
)
from mocanet_anim.batch.manifest import (
    LOCK,
    MANIFEST,
    QUALITY_KEYS,
    SCHEMA,
    Manifest,
    _files_sha256,
    batch_lock,
    decide,
    options_doc,
    options_sha256,
    read_manifest,
)
from mocanet_anim.batch.pool import POOL_MAX_TRIES, _pool, _serial
from mocanet_anim.batch.worker import JobSpec, ProgressHook, StageHook, ray_task, run_item
from mocanet_anim.errors import InputError
from mocanet_anim.export_job import ExportJob, Planned

__all__ = [
    "CLUSTER_EXTRA",
    "LOCK",
    "MANIFEST",
    "POOL_MAX_TRIES",
    "QUALITY_KEYS",
    "RAY_MAX_RETRIES",
    "SCHEMA",
    "JobSpec",
    "Manifest",
    "ProgressHook",
    "StageHook",
    "batch_lock",
    "connect_ray",
    "decide",
    "import_ray",
    "options_doc",
    "options_sha256",
    "parse_cluster",
    "ray_task",
    "read_manifest",
    "run_batch",
    "run_item",
]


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
