"""Running the inputs on this machine: in this process, or a local process pool (forkserver)."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Callable, Iterator
from typing import Any

from mocanet_anim.batch.worker import (
    JobSpec,
    ProgressHook,
    StageHook,
    _limit_threads,
    _pool_init,
    _pool_ready,
    _pool_task,
    _recorded_run,
    run_item,
)
from mocanet_anim.export_job import ExportJob, Planned

#: a local pool whose worker dies is restarted; an input in flight each time is tried this often
POOL_MAX_TRIES = 3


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
            ["mocanet_anim.batch.worker", "mocanet_anim.pipeline", "mocanet_anim.formats", "onnxruntime"]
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
