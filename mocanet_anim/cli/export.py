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

With ``-o`` a folder the run is a batch (:mod:`mocanet_anim.batch`): ``OUT/manifest.jsonl``
records every input; a rerun skips what is done (``Skipped <input>: ...`` lines on stdout,
``{"event": "skipped", ...}`` with ``--json``), ``--retry-failed`` reruns only the failures,
``--force`` redoes all; ``--jobs N`` runs a local process pool and ``--cluster`` a Ray cluster.

The job itself is :mod:`mocanet_anim.export_job`.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import click

from mocanet_anim import batch
from mocanet_anim.batch import JobSpec
from mocanet_anim.cli._options import (
    COUNT,
    FPS,
    PATH,
    Person,
    check_span,
    file_options,
    json_option,
    model_option,
    rig_options,
    span_options,
    workers_option,
)
from mocanet_anim.cli._output import Progress, echo_json, warn, wrote
from mocanet_anim.errors import InputError
from mocanet_anim.export_job import (
    ExportJob,
    Planned,
    check_run_inputs,
    expand_inputs,
    export_one,
    load_track,
    plan_exports,
)
from mocanet_anim.pose.chunks import default_workers
from mocanet_anim.pose.extract import cancel_prefetch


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
            sys.stderr.write(
                json.dumps({"event": "stage", "stage": name, "input": str(item.source), "seconds": round(seconds, 4)})
                + "\n"
            )
            sys.stderr.flush()


def _print_done(summary: dict[str, Any], as_json: bool) -> None:
    for w in summary["quality"]["warnings"]:
        warn(f"{Path(summary['input']).name}: {w}")
    if as_json:
        echo_json(summary)
        return
    q = summary["quality"]
    rate = (
        f" (the input is {summary['source_fps']:g} fps)" if abs(summary["fps"] - summary["source_fps"]) > 1e-6 else ""
    )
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


def _print_skipped(res: dict[str, Any], as_json: bool) -> None:
    if as_json:
        echo_json(res)
        return
    click.echo(
        f"Skipped {res['input']}: {res['reason']}" + (f" ({res['output']})" if res["status"] != "failed" else "")
    )


def _print_summary(results: list[dict[str, Any]], as_json: bool) -> None:
    failed = [r["input"] for r in results if r["event"] == "failed"]
    skipped = [r["input"] for r in results if r["event"] == "skipped"]
    # an input skipped because it failed before is still missing its output
    still_failed = [r["input"] for r in results if r["event"] == "skipped" and r.get("status") == "failed"]
    ok = len(results) - len(failed) - len(skipped)
    if as_json:
        doc = {"event": "summary", "exported": ok, "failed": failed, "total": len(results)}
        if skipped:
            doc["skipped"] = skipped
        echo_json(doc)
    tail = f", {len(skipped)} skipped (see the manifest)" if skipped else ""
    tail += f"; {len(failed)} failed: {', '.join(Path(f).name for f in failed)}" if failed else ""
    tail += (
        f"; {len(still_failed)} failed before: {', '.join(Path(f).name for f in still_failed)}" if still_failed else ""
    )
    click.echo(f"{ok} of {len(results)} inputs exported{tail}", err=True)
    if failed or still_failed:
        raise click.exceptions.Exit(1)


def _job(
    rig_name: str,
    map_file: Path | None,
    model_path: Path | None,
    lift: str | None,
    target_video: Path | None,
    as_json: bool,
    plan: list[Planned],
    embed: bool,
    options,
    **settings,
) -> tuple[JobSpec, ExportJob]:
    """The job as plain values (what a worker process receives), and built here (checks the rig and model)."""
    from mocanet_anim.characters import check_embed, resolve_rig  # noqa: PLC0415
    from mocanet_anim.model.lifter import load_for_export, resolve_lift  # noqa: PLC0415

    rig = resolve_rig(rig_name, map_file)
    if embed:
        for p in plan:
            check_embed(rig, p.output)
    from mocanet_anim.pipeline import POSE3D_WEIGHT  # noqa: PLC0415

    lift = resolve_lift(lift, model_path, target_video is not None)
    if options.pose3d_weight is None:  # the lift's own default, written out (the options hash, the workers)
        options = dataclasses.replace(options, pose3d_weight=POSE3D_WEIGHT[lift])
    model = load_for_export(lift, model_path)  # numpy or onnxruntime: no torch
    target = None
    if target_video is not None:
        bar = Progress("pose", as_json)
        target, _, _ = load_track(target_video, progress=bar)
        bar.finish()
    spec = JobSpec(
        rig=str(rig_name),
        model_path=None if model_path is None else str(model_path),
        map_file=None if map_file is None else str(map_file),
        options=dataclasses.asdict(options),
        target=target,
        embed=embed,
        lift=lift,
        backend={"OnnxModel": "onnx", "NumpyLifter": "numpy"}.get(type(model).__name__, "torch"),
        **settings,
    )
    return spec, ExportJob(model=model, rig=rig, target=target, embed=embed, options=options, **settings)


def _prefetch_pose(video: Path, job_options: dict[str, Any], workers: int | None) -> None:
    """Start posing one input video in worker processes now, so the model, the rig and the formats
    load while they work (:func:`mocanet_anim.pose.extract.prefetch`); ``export_one`` collects them."""
    from mocanet_anim.model import onnx as monnx  # noqa: PLC0415
    from mocanet_anim.model.infer import DEFAULT_MODEL  # noqa: PLC0415
    from mocanet_anim.pose.extract import ExtractOptions, prefetch  # noqa: PLC0415

    try:  # the rate the model runs at (export poses at most at it), from the file's header
        model_fps = monnx.train_fps(monnx.safetensors_metadata(job_options["model_path"] or DEFAULT_MODEL))
    except Exception:  # noqa: BLE001 - the model's own error comes when it is loaded
        return
    opts = ExtractOptions(start=job_options["start"], end=job_options["end"], workers=workers, pose_fps=model_fps)
    prefetch(video, opts)


def _check_batch_options(jobs: int, cluster: str | None, retry_failed: bool, force: bool) -> None:
    """The batch options that exclude each other, and ``--cluster``'s address and Ray: before any work."""
    if cluster is not None and jobs > 1:
        raise click.BadParameter(
            "--jobs is the local pool's size; with --cluster Ray places the inputs", param_hint="'--jobs'"
        )
    if retry_failed and force:
        raise click.BadParameter(
            "--retry-failed and --force exclude each other (--force redoes every input)", param_hint="'--force'"
        )
    if cluster is not None:
        batch.parse_cluster(cluster)  # a malformed address, or Ray missing: before any work
        batch.import_ray()


def _check_plan(
    plan: list[Planned], out: Path, cluster: str | None, retry_failed: bool, force: bool, job_options: dict[str, Any]
) -> None:
    """The batch options that need a folder, and every input file of the run, before any work."""
    if not out.is_dir() and (cluster is not None or retry_failed or force):
        what = "--cluster" if cluster is not None else ("--retry-failed" if retry_failed else "--force")
        raise InputError(f"{what} needs -o to be a folder (the batch's manifest.jsonl is kept there)")
    rig_file = Path(job_options["rig_name"])
    check_run_inputs(
        plan,
        [
            ("--model file", job_options["model_path"]),
            ("--rig file", rig_file if rig_file.suffix else None),
            ("--map file", job_options["map_file"]),
            ("--target-video", job_options["target_video"]),
        ],
    )


def _print_batch(run: Iterator[dict[str, Any]], inputs: int, as_json: bool) -> None:
    """Each result of a batch as it comes, then the summary (several inputs) or exit 1 (one that failed)."""
    results = []
    for res in run:
        results.append(res)
        if res["event"] == "failed":
            _print_failed(res, as_json)
        elif res["event"] == "skipped":
            _print_skipped(res, as_json)
        else:
            _print_done(res, as_json)
    if inputs > 1:
        _print_summary(results, as_json)
    elif results and results[0]["event"] == "failed":
        raise click.exceptions.Exit(1)


@click.command("export")
@click.argument("inputs", nargs=-1, required=True, type=PATH)
@rig_options(required=True)
@click.option(
    "-o",
    "--output",
    "out",
    required=True,
    type=PATH,
    help="Output file (.glb .gltf .bvh .usda .usdc .usdz .npz), or a folder for several inputs.",
)
@model_option()
@click.option(
    "--lift",
    type=click.Choice(["lifter", "mocanet"]),
    default=None,
    help="The network that lifts 2D to 3D: lifter (the supervised temporal lifter, the most accurate; the "
    "packaged one lifts a track of exact 2D, every confidence 1, with its exact-2D network) or mocanet "
    "(MoCaNet; needed for --target-video). Default: the kind of the --model file, else lifter, else mocanet "
    "with --target-video.",
)
@click.option(
    "--target-video",
    type=PATH,
    default=None,
    help="Take the body proportions from the person in this video (or pose track) instead of the rig.",
)
@click.option(
    "--root-motion",
    type=click.Choice(["full", "in-place", "ground"]),
    default="full",
    show_default=True,
    help="full: the whole root path; in-place: no horizontal travel; ground: travel kept, feet on the ground every frame.",
)
@click.option("--no-foot-lock", is_flag=True, help="Do not hold planted feet still.")
@click.option(
    "--smooth",
    type=float,
    default=0.2,
    show_default=True,
    help="3D smoothing window in seconds (Savitzky-Golay, order 2; 0 turns it off).",
)
@click.option(
    "--pose3d-weight",
    type=float,
    default=None,
    help="Weight of the pose estimator's own 3D landmarks in each bone's direction (0: the network alone). "
    "Default: 0.25 with the lifter, 0.5 with MoCaNet.",
)
@click.option(
    "--preview",
    type=PATH,
    default=None,
    help="Also write an mp4: the input with its 2D skeleton beside the 3D result from the camera and from the side.",
)
@click.option("--report", "report_path", type=PATH, default=None, help="Also write a JSON quality report.")
@span_options()
@click.option(
    "--fps",
    type=FPS,
    default=None,
    help="Frame rate of the animation (default: the input's; inputs under film rate, 23.976 fps, are animated at the model's 30 fps; at most 1000).",
)
@click.option("--format", "fmt", default=None, help="Output format when -o is a folder (default glb).")
@file_options()
@click.option(
    "--jobs",
    type=COUNT,
    default=1,
    show_default=True,
    help="Inputs exported at the same time, by a local pool of worker processes (each loads the model once).",
)
@click.option(
    "--cluster",
    default=None,
    metavar="ADDRESS",
    help="Export on a Ray cluster, one task per input: 'auto' (the cluster this machine is a node of), HOST:PORT "
    "(the head's 'ray start --head --port'), or ray://HOST:PORT (Ray Client). Inputs and -o must be on storage "
    "every node sees. Needs the [cluster] extra.",
)
@click.option("--retry-failed", is_flag=True, help="Rerun only the inputs whose last try failed (OUT/manifest.jsonl).")
@click.option("--force", is_flag=True, help="Export every input again, even those the manifest records as done.")
@workers_option()
@click.option(
    "--person",
    type=Person(allow_all=False),
    default=None,
    help="Several people in the video: track everyone and animate person N (1-based, in order of appearance) "
    "or the largest. Default: one person, as before.",
)
@json_option()
def export_command(
    inputs: tuple[Path, ...],
    out: Path,
    fmt: str | None,
    preview: Path | None,
    report_path: Path | None,
    root_motion: str,
    no_foot_lock: bool,
    smooth: float,
    pose3d_weight: float | None,
    no_mesh: bool,
    jobs: int,
    cluster: str | None,
    retry_failed: bool,
    force: bool,
    workers: int | None,
    as_json: bool,
    **job_options,
) -> None:
    """Animate the person in each INPUT (video or pose track .npz) on a named rig.

    With --rig canonical and an .npz output, writes the 3D joints; otherwise an animation .npz or a
    .bvh/.gltf/.glb/.usda/.usdc/.usdz file chosen by the extension of -o.
    """
    check_span(job_options["start"], job_options["end"])
    _check_batch_options(jobs, cluster, retry_failed, force)
    sources = expand_inputs(inputs)
    if len(sources) == 1 and not out.is_dir() and sources[0].suffix.lower() != ".npz" and job_options["person"] is None:
        _prefetch_pose(sources[0], job_options, workers)  # first: the imports below take half a CPU second
    try:
        from mocanet_anim.pipeline import PipelineOptions  # noqa: PLC0415 - scipy and the rigs

        opts = PipelineOptions(
            root_motion=root_motion, foot_lock=not no_foot_lock, smooth=smooth, pose3d_weight=pose3d_weight
        )
        plan = plan_exports(sources, out, fmt, preview, report_path)
        _check_plan(plan, out, cluster, retry_failed, force, job_options)
        spec, job = _job(plan=plan, as_json=as_json, options=opts, mesh=not no_mesh, **job_options)
    except BaseException:
        cancel_prefetch()  # a run that stops before its pose is collected stops its pose workers
        raise
    workers = workers if workers is not None else default_workers()  # resolved once: the same in every worker
    spec, job = dataclasses.replace(spec, pose_workers=workers), dataclasses.replace(job, workers=workers)
    shown = _Display(as_json)
    if not out.is_dir():
        item = plan[0]
        _print_done(
            export_one(item, job, stage=lambda n, t: shown.stage(item, n, t), progress=shown.progress(item)), as_json
        )
        return
    run = batch.run_batch(
        plan,
        spec,
        out,
        job=job,
        jobs=jobs,
        cluster=cluster,
        retry_failed=retry_failed,
        force=force,
        stage=shown.stage,
        progress=shown.progress,
    )
    _print_batch(run, len(plan), as_json)
