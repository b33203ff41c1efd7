"""``mocanet-anim export``: video(s) or pose track(s) -> an animation file on a named rig.

Output streams:

* stdout: one line per written input; with ``--json``, one JSON object per input
  (``{"event": "done", ...}``, or ``{"event": "failed", "input": ..., "error": ...}``) and, for
  several inputs, a last ``{"event": "summary", ...}``.
* stderr: a progress bar on a terminal; with ``--json``, JSON lines ``{"event": "progress",
  "stage": "pose", ...}`` during pose extraction and ``{"event": "stage", "stage": ..., "input":
  ..., "seconds": s}`` after each later stage; warnings (``Warning: ...``); errors as one
  ``Error: ...`` line. With several inputs a bad input fails alone: its error is printed as
  ``Error: <input>: ...``, the others are written, a summary line says how many failed and the
  exit status is 1.

The job itself is :mod:`mocanet_anim.export_job`.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import click

from mocanet_anim.cli._options import COUNT, FPS, PATH, check_span, file_options, json_option, model_option, rig_options, span_options
from mocanet_anim.cli._output import Progress, echo_json, warn, wrote
from mocanet_anim.export_job import ExportJob, Planned, expand_inputs, export_many, export_one, load_track, plan_exports


class _Display:
    """Progress bars and ``--json`` stage lines of the inputs being exported (stderr)."""

    def __init__(self, as_json: bool) -> None:
        self.as_json = as_json
        self.bars: dict[Path, Progress] = {}

    def progress(self, item: Planned) -> Progress:
        self.bars[item.source] = bar = Progress("pose", self.as_json)
        return bar

    def stage(self, item: Planned, name: str, seconds: float) -> None:
        if name == "pose" and item.source in self.bars:
            self.bars.pop(item.source).finish()
        if self.as_json:
            sys.stderr.write(json.dumps({"event": "stage", "stage": name, "input": str(item.source), "seconds": round(seconds, 4)}) + "\n")
            sys.stderr.flush()


def _print_done(summary: dict[str, Any], as_json: bool) -> None:
    for w in summary["quality"]["warnings"]:
        warn(f"{Path(summary['input']).name}: {w}")
    if as_json:
        echo_json(summary)
        return
    q = summary["quality"]
    rate = f" (the input is {summary['source_fps']:g} fps)" if abs(summary["fps"] - summary["source_fps"]) > 1e-6 else ""
    click.echo(
        f"Wrote {summary['output']}: {summary['frames']} frames at {summary['fps']:g} fps{rate} on rig '{summary['rig']}' "
        f"(person detected in {q['detection_coverage'] * 100:.0f}% of frames, foot skate {q['foot_skate_cm']:.1f} cm, "
        f"{summary['seconds']:.1f} s)."
    )
    if summary.get("preview"):
        wrote(summary["preview"], "preview.")
    if summary.get("report"):
        wrote(summary["report"], "quality report.")


def _print_failed(res: dict[str, Any], as_json: bool) -> None:
    msg, name = res["error"], res["input"]
    click.echo(f"Error: {msg}" if msg.startswith(name) else f"Error: {name}: {msg}", err=True)
    if as_json:
        echo_json(res)


def _print_summary(results: list[dict[str, Any]], as_json: bool) -> None:
    failed = [r["input"] for r in results if r["event"] == "failed"]
    ok = len(results) - len(failed)
    if as_json:
        echo_json({"event": "summary", "exported": ok, "failed": failed, "total": len(results)})
    tail = f"; {len(failed)} failed: {', '.join(Path(f).name for f in failed)}" if failed else ""
    click.echo(f"{ok} of {len(results)} inputs exported{tail}", err=True)
    if failed:
        raise click.exceptions.Exit(1)


def _job(rig_name: str, map_file: Path | None, model_path: Path | None, target_video: Path | None, as_json: bool,
         plan: list[Planned], embed: bool, **settings) -> ExportJob:  # fmt: skip
    from mocanet_anim import api  # noqa: PLC0415
    from mocanet_anim.characters import check_embed, resolve_rig  # noqa: PLC0415

    rig = resolve_rig(rig_name, map_file)
    if embed:
        for p in plan:
            check_embed(rig, p.output)
    model = api.load_model(model_path)
    target = None
    if target_video is not None:
        bar = Progress("pose", as_json)
        target, _, _ = load_track(target_video, progress=bar)
        bar.finish()
    return ExportJob(model=model, rig=rig, target=target, embed=embed, **settings)


@click.command("export")
@click.argument("inputs", nargs=-1, required=True, type=PATH)
@rig_options(required=True)
@click.option("-o", "--output", "out", required=True, type=PATH,
              help="Output file (.glb .gltf .bvh .usda .usdc .usdz .npz), or a folder for several inputs.")  # fmt: skip
@model_option()
@click.option("--target-video", type=PATH, default=None,
              help="Take the body proportions from the person in this video (or pose track) instead of the rig.")  # fmt: skip
@click.option("--root-motion", type=click.Choice(["full", "in-place", "ground"]), default="full", show_default=True,
              help="full: the whole root path; in-place: no horizontal travel; ground: travel kept, feet on the ground every frame.")  # fmt: skip
@click.option("--no-foot-lock", is_flag=True, help="Do not hold planted feet still.")
@click.option("--smooth", type=float, default=0.2, show_default=True,
              help="3D smoothing window in seconds (Savitzky-Golay, order 2; 0 turns it off).")  # fmt: skip
@click.option("--pose3d-weight", type=float, default=0.5, show_default=True,
              help="Weight of the pose estimator's own 3D landmarks in each bone's direction (0: the model alone).")  # fmt: skip
@click.option("--preview", type=PATH, default=None,
              help="Also write an mp4: the input with its 2D skeleton beside the 3D result from the camera and from the side.")  # fmt: skip
@click.option("--report", "report_path", type=PATH, default=None, help="Also write a JSON quality report.")
@span_options()
@click.option("--fps", type=FPS, default=None,
              help="Frame rate of the animation (default: the input's; inputs under 24 fps are animated at the model's 30 fps).")  # fmt: skip
@click.option("--format", "fmt", default=None, help="Output format when -o is a folder (default glb).")
@file_options()
@click.option("--jobs", type=COUNT, default=1, show_default=True, help="Inputs processed at the same time.")
@json_option()
def export_command(inputs: tuple[Path, ...], out: Path, fmt: str | None, preview: Path | None, report_path: Path | None,
                   root_motion: str, no_foot_lock: bool, smooth: float, pose3d_weight: float, no_mesh: bool,
                   jobs: int, as_json: bool, **job_options) -> None:  # fmt: skip
    """Animate the person in each INPUT (video or pose track .npz) on a named rig.

    With --rig canonical and an .npz output, writes the 3D joints; otherwise an animation .npz or a
    .bvh/.gltf/.glb/.usda/.usdc/.usdz file chosen by the extension of -o.
    """
    from mocanet_anim.pipeline import PipelineOptions  # noqa: PLC0415

    check_span(job_options["start"], job_options["end"])
    opts = PipelineOptions(root_motion=root_motion, foot_lock=not no_foot_lock, smooth=smooth, pose3d_weight=pose3d_weight)
    plan = plan_exports(expand_inputs(inputs), out, fmt, preview, report_path)
    job = _job(plan=plan, as_json=as_json, options=opts, mesh=not no_mesh, **job_options)
    shown = _Display(as_json)
    if len(plan) == 1:
        item = plan[0]
        _print_done(export_one(item, job, stage=lambda n, t: shown.stage(item, n, t), progress=shown.progress(item)), as_json)
        return
    results = []
    for res in export_many(plan, job, jobs, stage=shown.stage, progress=shown.progress):
        results.append(res)
        if res["event"] == "failed":
            _print_failed(res, as_json)
        else:
            _print_done(res, as_json)
    _print_summary(results, as_json)
