"""What ``retarget`` and ``canonicalize`` share: reading a source and writing its 3D joints."""

from __future__ import annotations

from pathlib import Path

import click

from mocanet_anim.cli._options import PATH, PREVIEW_HELP, model_option, span_options, stack
from mocanet_anim.cli._output import warn, wrote
from mocanet_anim.errors import InputError
from mocanet_anim.export_job import load_track
from mocanet_anim.types import Joints3D, PoseTrack2D


def read_track(path: Path, start: float | None, end: float | None) -> PoseTrack2D:
    """A video's or pose track's track, its warnings printed; at least 2 frames."""
    track, _report, warnings = load_track(path, start, end)
    for w in warnings:
        warn(f"{path.name}: {w}")
    if track.num_frames < 2:
        raise InputError(f"{path}: only {track.num_frames} frame(s); give a clip of at least 2 frames")
    return track


def joints_options(what: str = "SOURCE"):
    """``-o`` (the 3D-joints ``.npz``), ``--model``, ``--preview``, ``--start``/``--end``: the options of the model commands."""
    return stack(
        click.option("-o", "--output", "out", required=True, type=PATH, help="The 3D-joints .npz to write."),
        model_option(),
        click.option("--preview", type=PATH, default=None, help=PREVIEW_HELP),
        span_options(what),
    )


def say_written(out: Path, joints: Joints3D, preview: Path | None, what: str) -> None:
    """The "Wrote ..." line of a model command."""
    wrote(
        out, f"{what}, {joints.num_frames} frames at {joints.fps:g} fps" + (f"; preview {preview}" if preview else "")
    )
