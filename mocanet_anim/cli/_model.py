"""What ``retarget`` and ``canonicalize`` share: reading a source and writing its 3D joints."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mocanet_anim.cli._output import warn, wrote
from mocanet_anim.errors import InputError
from mocanet_anim.export_job import load_track, write_world_joints
from mocanet_anim.types import PoseTrack2D


def read_track(path: Path, start: float | None, end: float | None) -> PoseTrack2D:
    """A video's or pose track's track, its warnings printed; at least 2 frames."""
    track, _report, warnings = load_track(path, start, end)
    for w in warnings:
        warn(f"{path.name}: {w}")
    if track.num_frames < 2:
        raise InputError(f"{path}: only {track.num_frames} frame(s); give a clip of at least 2 frames")
    return track


def write_joints(
    out: Path,
    camera_joints: np.ndarray,
    source: Path,
    track: PoseTrack2D,
    preview: Path | None,
    start: float | None,
    what: str,
) -> None:
    """Write the 3D joints (and the preview) and say so."""
    joints = write_world_joints(out, camera_joints, source, track, preview, start, what)
    wrote(out, f"{what}, {joints.num_frames} frames at {track.fps:g} fps" + (f"; preview {preview}" if preview else ""))
