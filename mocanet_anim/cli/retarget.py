"""``mocanet-anim retarget``: one person's motion on another person's body, as 3D joints.

Takes videos or pose tracks (``extract``'s ``.npz``) and writes a 3D-joints ``.npz`` (``joints
(T, 15, 3)`` metres, world frame: Y up, facing +Z at the start, ground at y = 0, as DESIGN.md's
interchange format), optionally with a preview video, through :func:`mocanet_anim.api.retarget`.
"""

from __future__ import annotations

from pathlib import Path

import click

from mocanet_anim.cli._model import joints_options, read_track, say_written
from mocanet_anim.cli._options import PATH, check_span
from mocanet_anim.export_job import check_joints_output, write_world_joints


@click.command("retarget")
@click.argument("source", type=PATH)
@click.option(
    "--target", "target", required=True, type=PATH, help="The person whose body to use: a video or a pose track."
)
@joints_options()
def retarget_command(
    source: Path,
    target: Path,
    out: Path,
    model_path: Path | None,
    preview: Path | None,
    start: float | None,
    end: float | None,
) -> None:
    """SOURCE's motion on the body of the person in --target, in 3D (both videos or pose tracks).

    The motion and per-frame view come from SOURCE, the body structure from TARGET (any length).
    """
    from mocanet_anim import api  # noqa: PLC0415
    from mocanet_anim.model.infer import load_export_model  # noqa: PLC0415

    check_span(start, end)
    check_joints_output(out, preview, [source, target], (("--model file", model_path),))
    model = load_export_model(model_path)  # onnxruntime: no torch
    src = read_track(source, start, end)
    tgt = read_track(target, None, None)
    cam = api.retarget(src, tgt, model=model)
    what = f"motion of {source.name} on the body of {target.name}"
    say_written(out, write_world_joints(out, cam, source, src, preview, start, what), preview, what)
