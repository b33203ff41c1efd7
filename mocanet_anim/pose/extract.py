"""Video file → clean 15-joint 2D pose track (the ``extract`` stage).

:func:`extract_track` streams the video (:mod:`~mocanet_anim.pose.video`), runs MediaPipe on each
frame (:mod:`~mocanet_anim.pose.detect`), and cleans the result
(:mod:`~mocanet_anim.pose.clean`). The returned :class:`~mocanet_anim.types.PoseTrack2D` has
keypoints ``(T, 15, 2)`` in pixels of the displayed video (x right, y down, rotation applied,
full resolution even when frames were downscaled for detection), confidences ``(T, 15)`` (0 where
nobody was detected and the pose was filled in), the video's nominal fps and its displayed
``(width, height)``. Everything that could not be seen is in the :class:`ExtractReport`.

Posing the frames (one pass, or chunks in worker processes) is :mod:`~mocanet_anim.pose.chunks`'s;
several people in one video are :mod:`~mocanet_anim.pose.extract_people`'s.
"""

from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mocanet_anim.errors import InputError
from mocanet_anim.pose import clean
from mocanet_anim.pose.chunks import (
    MIN_CHUNK_FRAMES,
    SETTLE,
    ProgressFn,
    _layout,
    _pose_frames,
    _pose_parallel,
    _start_workers,
    _Workers,
    default_workers,
)
from mocanet_anim.pose.video import DecodeStats, VideoInfo, iter_frames, output_size, probe
from mocanet_anim.timeseries import resample
from mocanet_anim.types import PoseTrack2D

PathLike = str | os.PathLike[str]

__all__ = [
    "MIN_CHUNK_FRAMES",
    "SETTLE",
    "ExtractOptions",
    "ExtractReport",
    "PathLike",
    "ProgressFn",
    "cancel_prefetch",
    "default_workers",
    "extract_track",
    "prefetch",
    "write_preview",
]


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


#: Workers started by :func:`prefetch`, by (video, options), for the next :func:`extract_track`.
_PENDING: dict[tuple[str, ExtractOptions], _Workers] = {}


def _key(video: PathLike, opts: ExtractOptions) -> tuple[str, ExtractOptions]:
    # workers=None means the usable cores: the same run as asking for that number
    workers = default_workers() if opts.workers is None else max(1, int(opts.workers))
    return (str(Path(video).resolve()), dataclasses.replace(opts, workers=workers))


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


def cancel_prefetch() -> None:
    """Stop the workers of every :func:`prefetch` no :func:`extract_track` collected (a run that failed first)."""
    while _PENDING:
        _, run = _PENDING.popitem()
        for p in run.procs:
            p.terminate()
        for p in run.procs:
            p.join(timeout=10.0)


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
