"""``mocanet-anim retarget`` and ``mocanet-anim canonicalize``: the model's own operations as commands.

Both take videos or pose tracks (``extract``'s ``.npz``) and write a 3D-joints ``.npz``
(``joints (T, 15, 3)`` metres, world frame: Y up, facing +Z at the start, ground at y = 0, as
DESIGN.md's interchange format), optionally with a preview video. They run through the public API
(:func:`mocanet_anim.api.retarget`, :func:`mocanet_anim.api.canonicalize`).
"""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from mocanet_anim._fsutil import check_output_path
from mocanet_anim.errors import InputError

_MODEL_HELP = "A .safetensors model from 'mocanet-anim train' [default: the packaged model]."
_PREVIEW_HELP = "Also write an mp4: the input with its 2D skeleton beside the 3D result from the camera and from the side."


def _check_out(out: Path, preview: Path | None, inputs: list[Path]) -> None:
    if out.suffix.lower() != ".npz":
        raise InputError(f"-o {out}: the output is a 3D-joints .npz; give a file name ending in .npz")
    check_output_path(out)
    if preview is not None:
        check_output_path(preview)
        if preview.suffix.lower() != ".mp4":
            raise InputError(f"--preview {preview}: the preview is an mp4 video; give a file name ending in .mp4")
        if preview.resolve() == out.resolve():
            raise InputError("--preview and -o name the same file; give two different paths")
    for p in inputs:
        if not p.exists():
            raise InputError(f"{p}: file not found")
        if out.exists() and p.resolve() == out.resolve():
            raise InputError(f"-o {out} is an input; choose another output path")


def _track(path: Path, start: float | None, end: float | None):
    from mocanet_anim.export_command import load_track  # noqa: PLC0415

    track, _report, warnings = load_track(path, start, end, False, lambda *_: None)
    for w in warnings:
        click.echo(f"Warning: {path.name}: {w}", err=True)
    if track.num_frames < 2:
        raise InputError(f"{path}: only {track.num_frames} frame(s); give a clip of at least 2 frames")
    return track


def _write(out: Path, camera_joints: np.ndarray, source: Path, track, preview: Path | None, start: float | None,
           what: str) -> None:  # fmt: skip
    from mocanet_anim import pipeline  # noqa: PLC0415
    from mocanet_anim.types import Joints3D  # noqa: PLC0415

    world, facts = pipeline.camera_to_world(camera_joints.astype(np.float64), track.fps)
    joints = Joints3D(world.astype(np.float32), track.fps, meta={"source": str(source), "operation": what})
    if preview is not None:
        result = pipeline.PipelineResult(joints=world, camera_joints=camera_joints, animation=None,
                                         contacts=np.zeros((world.shape[0], 2), bool), world=facts, fps=track.fps)  # fmt: skip
        pipeline.write_preview(preview, source, track, result, start=start)
    joints.save(out)
    click.echo(f"Wrote {out}: {what}, {joints.num_frames} frames at {track.fps:g} fps" + (f"; preview {preview}" if preview else ""))


@click.command("retarget")
@click.argument("source", type=click.Path(path_type=Path))
@click.option("--target", "target", required=True, type=click.Path(path_type=Path),
              help="The person whose body to use: a video or a pose track.")  # fmt: skip
@click.option("-o", "--output", "out", required=True, type=click.Path(path_type=Path), help="The 3D-joints .npz to write.")
@click.option("--model", "model_path", type=click.Path(path_type=Path), default=None, help=_MODEL_HELP)
@click.option("--preview", type=click.Path(path_type=Path), default=None, help=_PREVIEW_HELP)
@click.option("--start", type=float, default=None, help="First second of SOURCE to use.")
@click.option("--end", type=float, default=None, help="Second of SOURCE to stop at.")
def retarget_command(source: Path, target: Path, out: Path, model_path: Path | None, preview: Path | None,
                     start: float | None, end: float | None) -> None:  # fmt: skip
    """SOURCE's motion on the body of the person in --target, in 3D (both videos or pose tracks).

    The motion and per-frame view come from SOURCE, the body structure from TARGET (any length).
    """
    from mocanet_anim import api  # noqa: PLC0415

    _check_out(out, preview, [source, target])
    model = api.load_model(model_path)
    src = _track(source, start, end)
    tgt = _track(target, None, None)
    cam = api.retarget(src, tgt, model=model)
    _write(out, cam, source, src, preview, start, f"motion of {source.name} on the body of {target.name}")


@click.command("canonicalize")
@click.argument("source", type=click.Path(path_type=Path))
@click.option("--view", "mode", flag_value="view", help="Canonical view: the person's own body, seen from the canonical camera.")
@click.option("--structure", "mode", flag_value="structure", help="Canonical body (the mean body), in the input's own view.")
@click.option("--both", "mode", flag_value="dual", help="Canonical body and canonical view.")
@click.option("-o", "--output", "out", required=True, type=click.Path(path_type=Path), help="The 3D-joints .npz to write.")
@click.option("--model", "model_path", type=click.Path(path_type=Path), default=None, help=_MODEL_HELP)
@click.option("--preview", type=click.Path(path_type=Path), default=None, help=_PREVIEW_HELP)
@click.option("--start", type=float, default=None, help="First second of SOURCE to use.")
@click.option("--end", type=float, default=None, help="Second of SOURCE to stop at.")
def canonicalize_command(source: Path, mode: str | None, out: Path, model_path: Path | None, preview: Path | None,
                         start: float | None, end: float | None) -> None:  # fmt: skip
    """The canonical forms of SOURCE (a video or a pose track): --view, --structure or --both."""
    from mocanet_anim import api  # noqa: PLC0415

    if mode is None:
        raise InputError("choose what to canonicalize: --view, --structure or --both")
    _check_out(out, preview, [source])
    model = api.load_model(model_path)
    src = _track(source, start, end)
    cam = api.canonicalize(src, mode, model=model)  # type: ignore[arg-type]
    label = {"view": "canonical view", "structure": "canonical body", "dual": "canonical body and view"}[mode]
    _write(out, cam, source, src, preview, start, label)
