"""Posing frames: one sequential pass, or chunks of the range posed side by side in worker processes and stitched.

A worker is a forked process (Linux, while MediaPipe and torch are not loaded here) or a fresh
interpreter, ``python -m mocanet_anim.pose.chunks PROGRESS_FD`` (:class:`_SubprocessWorker`).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim.errors import InputError
from mocanet_anim.pose.detect import PoseDetector, landmarks_to_canonical
from mocanet_anim.pose.video import DecodeStats, VideoInfo, iter_frames, output_size

if TYPE_CHECKING:
    from mocanet_anim.pose.extract import ExtractOptions

#: ``progress(frames_done, frames_expected, seconds_elapsed)``.
ProgressFn = Callable[[int, int, float], None]

#: Seconds each chunk after the first starts early (posed and dropped), so MediaPipe's tracker has
#: found the person and settled by the chunk's first kept frame.
SETTLE = 0.5
#: A worker gets at least this many frames; shorter videos use fewer workers.
MIN_CHUNK_FRAMES = 45


def default_workers() -> int:
    """The cores this process may run on (``os.sched_getaffinity``), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _pose_frames(
    info: VideoInfo,
    start: float | None,
    end: float | None,
    opts: ExtractOptions,
    fps: float | None,
    scale: tuple[float, float],
    stats: DecodeStats,
    tick: Callable[[int], None] | None = None,
    relative: bool = True,
) -> dict[str, Any]:
    """Decode ``[start, end)`` and pose every frame: times (s from the first frame, or ffmpeg's own
    with ``relative=False``), points ``(N, 15, 2)`` full-resolution pixels, conf, world, found."""
    times: list[float] = []
    pts: list[np.ndarray] = []
    conf: list[np.ndarray] = []
    found: list[bool] = []
    world: list[np.ndarray] = []
    empty_p = np.zeros((skeleton.NUM_JOINTS, 2))
    empty_w = np.zeros((skeleton.NUM_JOINTS, 3))
    empty_c = np.zeros(skeleton.NUM_JOINTS)
    with PoseDetector(opts.min_detection_confidence, opts.min_tracking_confidence, opts.pose_backend) as detector:
        for frame in iter_frames(info, start, end, opts.max_side, stats, fps=fps):
            res = detector.process(frame.image)
            times.append(frame.time if relative else frame.pts)
            if res is None or detector.world is None:
                pts.append(empty_p)
                conf.append(empty_c)
                world.append(empty_w)
                found.append(False)
            else:
                p, c = landmarks_to_canonical(res[0], res[1])
                pts.append(p * scale)
                conf.append(c)
                world.append(landmarks_to_canonical(detector.world, res[1])[0])
                found.append(True)
            if tick is not None:
                tick(frame.index + 1)
    n = len(times)
    return {
        "times": np.array(times, dtype=np.float64),
        "points": np.stack(pts) if n else np.zeros((0, skeleton.NUM_JOINTS, 2)),
        "conf": np.stack(conf) if n else np.zeros((0, skeleton.NUM_JOINTS)),
        "world": np.stack(world) if n else np.zeros((0, skeleton.NUM_JOINTS, 3)),
        "found": np.array(found, dtype=bool),
    }


def _chunk_worker(info, seek, end, opts, fps, scale, counts, i, results) -> None:
    """One chunk in a worker process: its frames (times from the seek point) onto ``results``."""
    _quiet_signals()
    try:

        def tick(n: int) -> None:
            counts[i] = n

        stats = DecodeStats()
        out = _pose_frames(info, seek, end, opts, fps, scale, stats, tick, relative=False)
        out["truncated"], out["problem"] = stats.truncated, stats.problem
        results.put((i, out))
    except BaseException as exc:  # noqa: BLE001 - reported to the parent, which falls back
        results.put((i, exc))


def _quiet_signals() -> None:
    """A forked worker keeps the parent's signal handlers, and the CLI's raise an exception, which
    printed a traceback when the parent stopped its workers (Ctrl-C, a failed run, an unused
    prefetch). A worker has nothing to clean up: SIGINT, SIGTERM and SIGHUP end it at once, quietly."""
    import signal  # noqa: PLC0415

    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_DFL)


def _fork_is_safe() -> bool:
    """fork (Linux) is the cheapest start (nothing re-imported) but only while this process has not
    loaded MediaPipe (a forked copy of its runtime aborts) or torch (its thread pools)."""
    import sys  # noqa: PLC0415

    return sys.platform.startswith("linux") and not any(m in sys.modules for m in ("mediapipe", "torch"))


class _SubprocessWorker:
    """A chunk in a fresh interpreter (``python -m mocanet_anim.pose.chunks``): arguments pickled on
    its stdin, frames done on a progress pipe, the result pickled on its stdout. Unlike
    multiprocessing's spawn it never re-imports the caller's ``__main__``."""

    def __init__(self, args: tuple, counts: list[int], i: int, results: Any) -> None:
        import pickle  # noqa: PLC0415
        import subprocess  # noqa: PLC0415
        import sys  # noqa: PLC0415
        import threading  # noqa: PLC0415

        r, w = os.pipe()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "mocanet_anim.pose.chunks", str(w)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            pass_fds=(w,),
        )
        os.close(w)
        assert self.proc.stdin is not None
        self.proc.stdin.write(pickle.dumps(args))
        self.proc.stdin.close()

        def watch_progress() -> None:
            with os.fdopen(r, "rb") as fh:
                for line in fh:
                    counts[i] = int(line)

        def collect() -> None:
            assert self.proc.stdout is not None
            data = self.proc.stdout.read()
            self.proc.wait()
            try:
                results.put((i, pickle.loads(data)))
            except Exception as exc:  # noqa: BLE001 - a crashed worker: the parent falls back
                results.put((i, exc))

        self._threads = [threading.Thread(target=f, daemon=True) for f in (watch_progress, collect)]
        for t in self._threads:
            t.start()

    def is_alive(self) -> bool:
        return self._threads[1].is_alive()

    def join(self, timeout: float | None = None) -> None:
        self._threads[1].join(timeout)

    def terminate(self) -> None:
        self.proc.kill()


def _subprocess_main(progress_fd: int) -> None:
    import pickle  # noqa: PLC0415
    import sys  # noqa: PLC0415

    _quiet_signals()
    info, seek, end, opts, fps, scale = pickle.loads(sys.stdin.buffer.read())
    with os.fdopen(progress_fd, "w", buffering=1) as prog:

        def tick(n: int) -> None:
            prog.write(f"{n}\n")

        try:
            stats = DecodeStats()
            out: Any = _pose_frames(info, seek, end, opts, fps, scale, stats, tick, relative=False)
            out["truncated"], out["problem"] = stats.truncated, stats.problem
        except Exception as exc:  # noqa: BLE001 - reported to the parent
            out = exc
    sys.stdout.buffer.write(pickle.dumps(out))
    sys.stdout.flush()


def _layout(info: VideoInfo, opts: ExtractOptions):
    """(rate posed at, fps filter or None, frames expected, workers, full-resolution scale) of an extraction."""
    proc_w, proc_h = output_size(info, opts.max_side)
    span = (
        min(opts.end, info.duration) if (opts.end is not None and info.duration > 0) else (opts.end or info.duration)
    ) - (opts.start or 0.0)
    rate = info.fps
    if opts.pose_fps is not None and info.fps > 1.25 * opts.pose_fps:
        rate = float(opts.pose_fps)
    subsample = rate if rate != info.fps else None
    expected = max(int(round(span * rate)), 0)
    workers = default_workers() if opts.workers is None else max(1, int(opts.workers))
    workers = min(workers, max(1, expected // MIN_CHUNK_FRAMES)) if info.duration > 0 else 1
    return rate, subsample, expected, workers, (info.size[0] / proc_w, info.size[1] / proc_h)


@dataclass
class _Workers:
    """Pose worker processes under way: chunk ``i`` from ``seeks[i]`` to ``ends[i]``, from ``first`` on."""

    info: VideoInfo
    seeks: list[float]
    ends: list[float | None]
    first: int
    procs: list[Any]
    counts: Any
    results: Any


def chunk_layout(s0: float, e0: float, workers: int, rate: float) -> tuple[list[float], list[float]]:
    """Where each of ``workers`` chunks of ``[s0, e0)`` (seconds) starts decoding and stops.

    Chunk ``i > 0`` starts :data:`SETTLE` s before its share so the tracker has settled when the
    share begins (the stitch drops those frames); the shares are set so that every chunk decodes
    the same span, so the workers finish together. Seek points are on the range's frame grid at
    ``rate``; each chunk but the last runs 2 frames past its share (the last one to ``e0``).
    """
    span = ((e0 - s0) + (workers - 1) * SETTLE) / workers
    bounds = [s0] + [s0 + span + k * (span - SETTLE) for k in range(workers - 1)] + [e0]
    seeks = [s0] + [s0 + max(0.0, np.floor((b - SETTLE - s0) * rate + 1e-6) / rate) for b in bounds[1:-1]]
    ends = [bounds[i + 1] + 2.0 / rate for i in range(workers - 1)] + [e0]
    return seeks, ends


def _start_workers(info, opts, fps, scale, workers: int, first: int) -> _Workers:
    rate = fps or info.fps
    s0 = float(opts.start or 0.0)
    e0 = min(opts.end, info.duration) if opts.end is not None else info.duration
    seeks, shares_end = chunk_layout(s0, e0, workers, rate)
    ends: list[float | None] = [*shares_end[:-1], opts.end]
    procs: list[Any] = []
    if _fork_is_safe():
        import multiprocessing as mp  # noqa: PLC0415

        ctx = mp.get_context("fork")
        counts: Any = ctx.Array("i", workers, lock=False)
        results: Any = ctx.Queue()
        for i in range(first, workers):
            seek = seeks[i] if i else opts.start
            p = ctx.Process(
                target=_chunk_worker, args=(info, seek, ends[i], opts, fps, scale, counts, i, results), daemon=True
            )
            p.start()
            procs.append(p)
    else:
        import queue  # noqa: PLC0415

        counts, results = [0] * workers, queue.Queue()
        for i in range(first, workers):
            seek = seeks[i] if i else opts.start
            procs.append(_SubprocessWorker((info, seek, ends[i], opts, fps, scale), counts, i, results))
    return _Workers(info, seeks, ends, first, procs, counts, results)


def _pose_parallel(
    info: VideoInfo,
    opts: ExtractOptions,
    fps: float | None,
    scale: tuple[float, float],
    workers: int,
    expected: int,
    progress: ProgressFn | None,
    t0: float,
    pending: _Workers | None = None,
) -> dict[str, Any] | None:
    """Pose ``workers`` chunks of the range side by side (this process takes the first) and stitch them.

    With ``pending`` (from :func:`prefetch`) the workers are already running every chunk.
    Returns None (the caller then makes one sequential pass) when a chunk failed or found the file
    damaged, so damaged files are reported exactly as a single pass reports them.
    """
    rate = fps or info.fps
    s0 = float(opts.start or 0.0)
    run = pending if pending is not None else _start_workers(info, opts, fps, scale, workers, first=1)
    workers = len(run.seeks)
    seeks, ends, procs, counts, results = run.seeks, run.ends, run.procs, run.counts, run.results
    got: dict[int, Any] = {}
    try:
        stats0 = DecodeStats()

        def tick(n: int) -> None:
            counts[0] = n
            if progress is not None:
                done = min(sum(counts), expected) if expected else sum(counts)
                progress(done, max(expected, done), time.perf_counter() - t0)

        if run.first == 0:
            pass  # every chunk is a worker's
        else:
            try:
                first = _pose_frames(info, opts.start, ends[0], opts, fps, scale, stats0, tick, relative=False)
                first["truncated"], first["problem"] = stats0.truncated, stats0.problem
                got[0] = first
            except InputError:
                got[0] = None
        shown = 0
        while len(got) < workers:
            try:
                i, out = results.get(timeout=0.05)
                got[i] = out
                continue
            except Exception:  # queue.Empty
                pass
            done = sum(counts)
            if progress is not None and done != shown:
                shown = done
                progress(min(done, max(expected, 1)), max(expected, done), time.perf_counter() - t0)
            if not any(p.is_alive() for p in procs) and results.empty():
                return None  # a worker died without a word
    finally:
        for p in procs:
            p.join(timeout=10.0)
            if p.is_alive():
                p.terminate()
    chunks = [got[i] for i in range(workers)]
    if any(not isinstance(c, dict) or c["truncated"] or not len(c["times"]) for c in chunks):
        return None
    base = chunks[0]["times"][0]
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("times", "points", "conf", "world", "found")}
    last = -np.inf
    for i, c in enumerate(chunks):
        t = (seeks[i] - s0) + c["times"] - base if i else c["times"] - base
        keep = t > last + 0.5 / rate
        if i:
            # the chunk's settling frames are dropped: keep from where the previous chunk stopped
            if not keep.any() or (t[keep][0] - last) > 1.5 / rate:
                return None  # the chunks do not meet (an odd file): one pass instead
        parts["times"].append(t[keep])
        for k in ("points", "conf", "world", "found"):
            parts[k].append(c[k][keep])
        if keep.any():
            last = float(t[keep][-1])
    out = {k: np.concatenate(v) for k, v in parts.items()}
    out["truncated"], out["problem"] = False, ""
    if progress is not None:
        progress(len(out["times"]), max(expected, len(out["times"])), time.perf_counter() - t0)
    return out


if __name__ == "__main__":  # a pose worker (:class:`_SubprocessWorker`)
    import sys

    _subprocess_main(int(sys.argv[1]))
