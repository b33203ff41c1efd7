"""``mocanet-anim canonicalize``: the canonical forms of a video's person, as 3D joints.

``--view`` (canonical camera), ``--structure`` (the mean body) or ``--both``; writes a 3D-joints
``.npz`` like ``retarget``, through :func:`mocanet_anim.api.canonicalize`.
"""

from __future__ import annotations

from pathlib import Path

import click

from mocanet_anim.cli._model import joints_options, read_track, say_written
from mocanet_anim.cli._options import PATH, check_span
from mocanet_anim.export_job import check_joints_output, write_world_joints

LABELS = {"view": "canonical view", "structure": "canonical body", "dual": "canonical body and view"}


@click.command("canonicalize")
@click.argument("source", type=PATH)
@click.option(
    "--view", "mode", flag_value="view", help="Canonical view: the person's own body, seen from the canonical camera."
)
@click.option(
    "--structure", "mode", flag_value="structure", help="Canonical body (the mean body), in the input's own view."
)
@click.option("--both", "mode", flag_value="dual", help="Canonical body and canonical view.")
@joints_options()
def canonicalize_command(
    source: Path,
    mode: str | None,
    out: Path,
    model_path: Path | None,
    preview: Path | None,
    start: float | None,
    end: float | None,
) -> None:
    """The canonical forms of SOURCE (a video or a pose track): --view, --structure or --both."""
    from mocanet_anim import api  # noqa: PLC0415
    from mocanet_anim.model.infer import load_export_model  # noqa: PLC0415

    if mode is None:
        raise click.UsageError("choose what to canonicalize: --view, --structure or --both")
    check_span(start, end)
    check_joints_output(out, preview, [source], (("--model file", model_path),))
    model = load_export_model(model_path)  # onnxruntime: no torch
    src = read_track(source, start, end)
    cam = api.canonicalize(src, mode, model=model)  # type: ignore[arg-type]
    say_written(out, write_world_joints(out, cam, source, src, preview, start, LABELS[mode]), preview, LABELS[mode])
