"""Several people in one video: one cleaned 2D track per person (:func:`extract_people`) and the choice among them."""

from __future__ import annotations

import time

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim.errors import InputError
from mocanet_anim.pose.detect import landmarks_to_canonical
from mocanet_anim.pose.extract import (
    ExtractOptions,
    ExtractReport,
    PathLike,
    ProgressFn,
    _build_track,
    _check_range,
)
from mocanet_anim.pose.video import DecodeStats, iter_frames, output_size, probe
from mocanet_anim.types import PoseTrack2D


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
        found = np.array([i in frames for i in range(len(times))], dtype=bool)
        # arrays, as extract_track passes them (clean.resample_to_grid copies them as they are)
        pts, conf, world = np.stack(pts), np.stack(conf), np.stack(world)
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
