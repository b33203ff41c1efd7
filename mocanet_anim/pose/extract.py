"""Video file → clean 15-joint 2D pose track (the ``extract`` stage).

:func:`extract_track` streams the video (:mod:`~mocanet_anim.pose.video`), runs MediaPipe on each
frame (:mod:`~mocanet_anim.pose.detect`), and cleans the result
(:mod:`~mocanet_anim.pose.clean`). The returned :class:`~mocanet_anim.types.PoseTrack2D` has
keypoints ``(T, 15, 2)`` in pixels of the displayed video (x right, y down, rotation applied,
full resolution even when frames were downscaled for detection), confidences ``(T, 15)`` (0 where
nobody was detected and the pose was filled in), the video's nominal fps and its displayed
``(width, height)``. Everything that could not be seen is in the :class:`ExtractReport`.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim.errors import InputError
from mocanet_anim.pose import clean
from mocanet_anim.pose.detect import PoseDetector, landmarks_to_canonical
from mocanet_anim.pose.video import DecodeStats, VideoInfo, iter_frames, output_size, probe
from mocanet_anim.timeseries import resample
from mocanet_anim.types import PoseTrack2D

PathLike = str | os.PathLike[str]
#: ``progress(frames_done, frames_expected, seconds_elapsed)``.
ProgressFn = Callable[[int, int, float], None]


@dataclass(frozen=True)
class ExtractOptions:
    """Settings of :func:`extract_track` (defaults are what ``mocanet-anim extract`` uses).

    Attributes:
        start: first second of the video to use (None: the beginning).
        end: second to stop at (None: the end).
        max_side: frames whose longer side exceeds this are downscaled for detection (pixels);
            keypoints are still given in full-resolution pixels.
        smooth_window: Savitzky–Golay window in seconds (0 turns smoothing off).
        smooth_order: Savitzky–Golay polynomial order.
        max_gap: gaps up to this many seconds are filled silently; longer ones are reported.
        fix_swaps: undo frames where the detector swapped the left and right arms or legs
            (:func:`mocanet_anim.pose.clean.fix_left_right_swaps`).
        min_detection_confidence: MediaPipe person-detector threshold.
        min_tracking_confidence: MediaPipe tracking threshold.
        pose_backend: ``"onnx"``, ``"mediapipe"`` or None for the default
            (:func:`mocanet_anim.pose.detect.default_backend`).
        workers: processes that decode and pose chunks of the video side by side (None: the
            usable cores, :func:`default_workers`; 1: one pass in this process). Each chunk starts
            :data:`SETTLE` seconds early so MediaPipe's tracker has settled at its first frame;
            the chunks are stitched into one track before the cleaning.
        pose_fps: pose at most this many frames per second (the frames nearest that grid; None:
            every frame); a faster video's track is interpolated back to the video's rate.
            ``export`` poses at the model's rate, 30 fps.
    """

    start: float | None = None
    end: float | None = None
    max_side: int = 1920
    smooth_window: float = 0.15
    smooth_order: int = 2
    max_gap: float = 0.5
    fix_swaps: bool = True
    min_detection_confidence: float = 0.5
    min_tracking_confidence: float = 0.5
    pose_backend: str | None = None
    workers: int | None = None
    pose_fps: float | None = None


@dataclass
class ExtractReport:
    """What happened during extraction (all frame numbers index the written track).

    Attributes:
        video: the input path.
        frames: track length T.
        frames_decoded: frames read from the file and posed (at ``pose_fps`` when that is lower
            than the video's rate).
        frames_detected: track frames where a person was found.
        fps: track frame rate. image_size: (width, height) of the displayed video.
        processed_size: (width, height) the detector saw.
        rotation: display rotation applied, degrees.
        gaps: long gaps ``[start, end]`` (inclusive frames) where nobody was found.
        short_gaps: number of short gaps filled by interpolation.
        jumps: frames where tracking jumped to another person.
        left_right_swaps: frames where swapped left/right arms or legs were relabelled.
        truncated: the file ended early (cut or damaged); the frames before were used.
        problem: ffmpeg's message about the damage, if any.
        seconds: wall-clock time of the decode + detection pass.
    """

    video: str
    frames: int = 0
    frames_decoded: int = 0
    frames_detected: int = 0
    fps: float = 0.0
    image_size: tuple[int, int] = (0, 0)
    processed_size: tuple[int, int] = (0, 0)
    rotation: int = 0
    start: float = 0.0
    gaps: list[tuple[int, int]] = field(default_factory=list)
    short_gaps: int = 0
    jumps: list[dict[str, float]] = field(default_factory=list)
    left_right_swaps: int = 0
    truncated: bool = False
    problem: str = ""
    seconds: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["image_size"] = list(self.image_size)
        d["processed_size"] = list(self.processed_size)
        d["gaps"] = [list(g) for g in self.gaps]
        return d

    def warnings(self) -> list[str]:
        """One-line warnings for the user (empty when everything was seen)."""
        out: list[str] = []
        if self.truncated:
            msg = f"the video ends early (cut or damaged): used the {self.frames_decoded} frames before the damage"
            out.append(msg + (f" ({self.problem})" if self.problem else ""))
        for s, e in self.gaps:
            out.append(
                f"nobody detected in frames {s}-{e} ({(e - s + 1) / self.fps:.2f} s); "
                "the pose there is interpolated and has confidence 0"
            )
        for j in self.jumps:
            out.append(
                f"tracking jumped at frame {int(j['frame'])} (from frame {int(j['before'])}: moved "
                f"{j['displacement']:.1f} body sizes, size x{j['size_ratio']:.2f}); another person may be tracked from there"
            )
        return out


def _check_range(info: VideoInfo, start: float | None, end: float | None) -> None:
    for name, value in (("--start", start), ("--end", end)):
        if value is not None and (not np.isfinite(value) or value < 0):
            raise InputError(f"{name} must be a non-negative number of seconds, got {value}")
    if start is not None and end is not None and end <= start:
        raise InputError(f"--end ({end:g} s) must be after --start ({start:g} s)")
    if start is not None and info.duration > 0 and start >= info.duration:
        raise InputError(f"--start {start:g} s is past the end of {info.path.name} ({info.duration:.2f} s long)")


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
    try:

        def tick(n: int) -> None:
            counts[i] = n

        stats = DecodeStats()
        out = _pose_frames(info, seek, end, opts, fps, scale, stats, tick, relative=False)
        out["truncated"], out["problem"] = stats.truncated, stats.problem
        results.put((i, out))
    except BaseException as exc:  # noqa: BLE001 - reported to the parent, which falls back
        results.put((i, exc))


def _fork_is_safe() -> bool:
    """fork (Linux) is the cheapest start (nothing re-imported) but only while this process has not
    loaded MediaPipe (a forked copy of its runtime aborts) or torch (its thread pools)."""
    import sys  # noqa: PLC0415

    return sys.platform.startswith("linux") and not any(m in sys.modules for m in ("mediapipe", "torch"))


class _SubprocessWorker:
    """A chunk in a fresh interpreter (``python -m mocanet_anim.pose.extract``): arguments pickled on
    its stdin, frames done on a progress pipe, the result pickled on its stdout. Unlike
    multiprocessing's spawn it never re-imports the caller's ``__main__``."""

    def __init__(self, args: tuple, counts: list[int], i: int, results: Any) -> None:
        import pickle  # noqa: PLC0415
        import subprocess  # noqa: PLC0415
        import sys  # noqa: PLC0415
        import threading  # noqa: PLC0415

        r, w = os.pipe()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "mocanet_anim.pose.extract", str(w)],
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


def _start_workers(info, opts, fps, scale, workers: int, first: int) -> _Workers:
    rate = fps or info.fps
    s0 = float(opts.start or 0.0)
    e0 = min(opts.end, info.duration) if opts.end is not None else info.duration
    bounds = [s0 + (e0 - s0) * i / workers for i in range(workers + 1)]
    # seek points on the frame grid of the range, so every chunk's frames (and fps grid) line up
    seeks = [s0] + [s0 + max(0.0, np.floor((b - SETTLE - s0) * rate + 1e-6) / rate) for b in bounds[1:-1]]
    ends: list[float | None] = [bounds[i + 1] + 2.0 / rate for i in range(workers - 1)] + [opts.end]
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


#: Workers started by :func:`prefetch`, by (video, options), for the next :func:`extract_track`.
_PENDING: dict[tuple[str, ExtractOptions], _Workers] = {}


def _key(video: PathLike, opts: ExtractOptions) -> tuple[str, ExtractOptions]:
    return (str(Path(video).resolve()), opts)


def prefetch(video: PathLike, options: ExtractOptions | None = None) -> bool:
    """Start posing ``video`` now, in worker processes (every chunk, this process takes none).

    The next :func:`extract_track` with the same video and options collects their results, so
    whatever the caller does in between (loading the model and the rig, importing the formats)
    overlaps with the pose workers' start-up and work. Returns False (nothing started) when the
    video cannot be read here (the error comes again from :func:`extract_track`).
    """
    opts = options or ExtractOptions()
    try:
        info = probe(video)
        _check_range(info, opts.start, opts.end)
    except InputError:
        return False
    _rate, subsample, expected, workers, scale = _layout(info, opts)
    if info.duration <= 0 or expected < 2:
        return False
    _PENDING[_key(video, opts)] = _start_workers(info, opts, subsample, scale, workers, first=0)
    return True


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


def extract_track(
    video: PathLike,
    options: ExtractOptions | None = None,
    progress: ProgressFn | None = None,
) -> tuple[PoseTrack2D, ExtractReport]:
    """Extract the 2D pose track of the person in a video.

    Args:
        video: path of the video file.
        options: see :class:`ExtractOptions`.
        progress: called after each frame with (frames done, frames expected, seconds elapsed).

    Returns:
        The track (``meta`` holds the report as a dict) and the report.

    Raises:
        InputError: the file cannot be read, has no frames in the range, or nobody is in it.
    """
    opts = options or ExtractOptions()
    pending = _PENDING.pop(_key(video, opts), None)
    info = pending.info if pending is not None else probe(video)
    _check_range(info, opts.start, opts.end)
    rate, subsample, expected, workers, (sx, sy) = _layout(info, opts)
    t0 = time.perf_counter()
    posed = None
    if pending is not None:
        posed = _pose_parallel(info, opts, subsample, (sx, sy), workers, expected, progress, t0, pending)
    elif workers > 1:
        posed = _pose_parallel(info, opts, subsample, (sx, sy), workers, expected, progress, t0)
    if posed is None:
        stats = DecodeStats()

        def tick(n: int) -> None:
            if progress is not None:
                progress(n, max(expected, n), time.perf_counter() - t0)

        posed = _pose_frames(info, opts.start, opts.end, opts, subsample, (sx, sy), stats, tick)
        posed["truncated"], posed["problem"] = stats.truncated, stats.problem
    times, found = list(posed["times"]), posed["found"]
    pts, conf, world = posed["points"], posed["conf"], posed["world"]
    stats = DecodeStats(frames=len(times), truncated=bool(posed["truncated"]), problem=str(posed["problem"]))
    seconds = time.perf_counter() - t0
    if not times:
        rng = "" if opts.start is None and opts.end is None else " in the chosen --start/--end range"
        raise InputError(f"{info.path}: no video frames could be decoded{rng}")
    return _build_track(info, opts, stats, times, pts, conf, found, world, seconds, rate, subsample)


def _build_track(
    info: VideoInfo,
    opts: ExtractOptions,
    stats: DecodeStats,
    times: list[float],
    pts: list[np.ndarray] | np.ndarray,
    conf: list[np.ndarray] | np.ndarray,
    found: list[bool] | np.ndarray,
    world: list[np.ndarray] | np.ndarray,
    seconds: float,
    rate: float,
    subsample: float | None = None,
) -> tuple[PoseTrack2D, ExtractReport]:
    """Per-frame detections (full-resolution pixels, posed at ``rate``) → the cleaned track at the
    video's rate and its report."""
    where = info.path
    # the 3D landmarks travel with the pixels through resampling, smoothing and gap filling
    both = np.concatenate((pts, world), axis=-1)  # (N, 15, 5)
    both_g, conf_g, det_g = clean.resample_to_grid(np.array(times), both, conf, found, rate)
    if not det_g.any():
        raise InputError(
            f"{where}: nobody was detected in any of its {len(times)} frames; "
            "the person must be in view (whole body, not too small)"
        )
    jumps = clean.find_identity_jumps(both_g[..., :2], det_g, rate)
    swapped = np.zeros(len(det_g), dtype=bool)
    if opts.fix_swaps:  # a relabelled frame's 3D landmarks are the mirror image in depth (channel 4: z)
        both_g, conf_g, swapped = clean.fix_left_right_swaps(both_g, conf_g, det_g, mirror_channel=4)
    smoothed = clean.savgol_smooth(both_g, det_g, rate, opts.smooth_window, opts.smooth_order)
    filled, conf_f, gaps = clean.fill_gaps(smoothed, conf_g, det_g)
    max_gap_frames = max(1, int(round(opts.max_gap * rate)))
    long_gaps = [(g.start, g.end) for g in gaps if g.length > max_gap_frames]
    k = info.fps / rate  # frame numbers of the report index the written track (at the video's rate)
    if subsample is not None:
        filled = resample(filled, rate, info.fps)
        conf_f = resample(conf_f, rate, info.fps)
        det_g = resample(det_g.astype(np.float64), rate, info.fps) > 0.5
        swapped = resample(swapped.astype(np.float64), rate, info.fps) > 0.5
        long_gaps = [(int(round(a * k)), min(int(round(b * k)), len(det_g) - 1)) for a, b in long_gaps]
        jumps = [dataclasses.replace(j, frame=int(round(j.frame * k)), before=int(round(j.before * k))) for j in jumps]
    report = ExtractReport(
        video=str(where),
        frames=int(len(det_g)),
        frames_decoded=len(times),
        frames_detected=int(det_g.sum()),
        fps=float(info.fps),
        image_size=info.size,
        processed_size=output_size(info, opts.max_side),
        rotation=info.rotation,
        start=float(opts.start or 0.0),
        gaps=long_gaps,
        short_gaps=len(gaps) - len(long_gaps),
        left_right_swaps=int(swapped.sum()),
        jumps=[
            {
                "frame": j.frame,
                "before": j.before,
                "displacement": round(j.displacement, 3),
                "size_ratio": round(j.size_ratio, 3),
            }
            for j in jumps
        ],
        truncated=stats.truncated,
        problem=stats.problem if stats.truncated else "",
        seconds=seconds,
    )
    track = PoseTrack2D(
        keypoints=filled[..., :2].astype(np.float32),
        confidence=np.clip(conf_f, 0.0, 1.0).astype(np.float32),
        fps=info.fps,
        image_size=info.size,
        meta={"report": report.to_dict(), "detected": det_g},
        landmarks_3d=filled[..., 2:].astype(np.float32),
    )
    return track, report


def extract_people(
    video: PathLike,
    options: ExtractOptions | None = None,
    progress: ProgressFn | None = None,
    max_people: int | None = None,
    min_seconds: float = 0.5,
) -> list[tuple[PoseTrack2D, ExtractReport]]:
    """Extract one 2D pose track per person in a video (the ONNX backend's multi-person tracker).

    Every person the detector finds is followed with its own identity
    (:class:`mocanet_anim.pose.people.MultiPoseTracker`), also where people cross; each gets a
    full-length track cleaned as :func:`extract_track` does (frames where that person was not
    seen are filled and have confidence 0). People seen in less than ``min_seconds`` of video are
    dropped.

    Returns:
        ``[(track, report), ...]`` in order of first appearance (person 1, 2, ...); each track's
        ``meta["person"]`` is its number.

    Raises:
        InputError: the file cannot be read, has no frames in the range, or nobody is in it.
    """
    from mocanet_anim.pose.people import MultiPoseTracker  # noqa: PLC0415

    opts = options or ExtractOptions()
    info = probe(video)
    _check_range(info, opts.start, opts.end)
    proc_w, proc_h = output_size(info, opts.max_side)
    sx, sy = info.size[0] / proc_w, info.size[1] / proc_h
    span = (
        min(opts.end, info.duration) if (opts.end is not None and info.duration > 0) else (opts.end or info.duration)
    ) - (opts.start or 0.0)
    expected = max(int(round(span * info.fps)), 0)
    stats = DecodeStats()
    times: list[float] = []
    seen: dict[int, dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
    t0 = time.perf_counter()
    tracker = MultiPoseTracker(opts.min_detection_confidence, opts.min_tracking_confidence, max_people=max_people)
    for frame in iter_frames(info, opts.start, opts.end, opts.max_side, stats):
        out = tracker.process(frame.image)
        h, w = frame.image.shape[:2]
        for pid, res in out.items():
            vis = np.clip(res.landmarks[:, 3], 0.0, 1.0)
            p, c = landmarks_to_canonical(res.landmarks[:, :2] * [w, h], vis)
            seen.setdefault(pid, {})[len(times)] = (p * (sx, sy), c, landmarks_to_canonical(res.world, vis)[0])
        times.append(frame.time)
        if progress is not None:
            progress(frame.index + 1, max(expected, frame.index + 1), time.perf_counter() - t0)
    seconds = time.perf_counter() - t0
    if not times:
        rng = "" if opts.start is None and opts.end is None else " in the chosen --start/--end range"
        raise InputError(f"{info.path}: no video frames could be decoded{rng}")
    # frames the tracker found, after the fact, to belong to another person (or to nobody)
    for f, old, new in tracker.relabels:
        item = seen.get(old, {}).pop(f, None)
        if item is not None and new and f not in seen.setdefault(new, {}):
            seen[new][f] = item
    min_frames = max(3, int(round(min_seconds * info.fps)))
    people = [pid for pid in sorted(seen) if len(seen[pid]) >= min_frames]
    if not people:
        raise InputError(
            f"{info.path}: nobody was detected in any of its {len(times)} frames; "
            "the person must be in view (whole body, not too small)"
        )
    empty_p = np.zeros((skeleton.NUM_JOINTS, 2))
    empty_w = np.zeros((skeleton.NUM_JOINTS, 3))
    empty_c = np.zeros(skeleton.NUM_JOINTS)
    results = []
    for number, pid in enumerate(people, start=1):
        frames = seen[pid]
        pts = [frames[i][0] if i in frames else empty_p for i in range(len(times))]
        conf = [frames[i][1] if i in frames else empty_c for i in range(len(times))]
        world = [frames[i][2] if i in frames else empty_w for i in range(len(times))]
        found = [i in frames for i in range(len(times))]
        track, report = _build_track(info, opts, stats, times, pts, conf, found, world, seconds, info.fps)
        track.meta["person"] = number
        results.append((track, report))
    return results


def select_people(
    people: list[tuple[PoseTrack2D, ExtractReport]], person: str | int
) -> list[tuple[PoseTrack2D, ExtractReport]]:
    """Pick from :func:`extract_people`'s result: ``"all"``, ``"largest"`` (the largest median
    body height in pixels over the frames the person was seen) or a person number (1-based)."""
    if person == "all":
        return list(people)
    if person == "largest":

        def height(item):
            track, _ = item
            det = np.asarray(track.meta["detected"], dtype=bool)
            k = track.keypoints[det] if det.any() else track.keypoints
            return float(np.median(k[..., 1].max(axis=-1) - k[..., 1].min(axis=-1)))

        return [max(people, key=height)]
    n = int(person)
    if not 1 <= n <= len(people):
        raise InputError(
            f"--person {n}: the video has {len(people)} person(s) (numbered 1 to {len(people)} in order of appearance)"
        )
    return [people[n - 1]]


def write_preview(
    video: PathLike,
    track: PoseTrack2D,
    path: PathLike,
    options: ExtractOptions | None = None,
    progress: ProgressFn | None = None,
) -> Path:
    """Write an mp4 of the video with the track's skeleton and confidences drawn over it.

    The video is decoded a second time (at the detector's resolution); each frame shows the track
    sample nearest its timestamp.

    Args:
        video: the video the track was extracted from.
        track: the extracted track (full-resolution pixels).
        path: the ``.mp4`` to write (atomically).
        options: the same options as for extraction (range and ``max_side``).
        progress: as for :func:`extract_track`.
    """
    from mocanet_anim.pose.preview import draw_skeleton, write_mp4  # noqa: PLC0415

    opts = options or ExtractOptions()
    info = probe(video)
    size = output_size(info, opts.max_side)
    scale = np.array([size[0] / info.size[0], size[1] / info.size[1]])
    detected = track.meta.get("detected")
    t_total = track.num_frames if hasattr(track, "num_frames") else len(track.keypoints)
    t0 = time.perf_counter()

    def frames():
        for frame in iter_frames(info, opts.start, opts.end, opts.max_side):
            k = int(np.clip(np.rint(frame.time * track.fps), 0, t_total - 1))
            det = True if detected is None else bool(detected[k])
            label = f"{(opts.start or 0.0) + frame.time:.2f}s  frame {k}"
            yield draw_skeleton(frame.image, track.keypoints[k] * scale, track.confidence[k], det, label)
            if progress is not None:
                progress(frame.index + 1, t_total, time.perf_counter() - t0)

    return write_mp4(path, frames(), size, track.fps, preset="ultrafast")


if __name__ == "__main__":  # a pose worker (:class:`_SubprocessWorker`)
    import sys

    _subprocess_main(int(sys.argv[1]))
