"""``mocanet-anim export``: video(s) or pose track(s) -> an animation file on a named rig.

Output streams (as for ``extract``):

* stdout: one line per written input; with ``--json``, one JSON object per input
  (``{"event": "done", ...}``, or ``{"event": "failed", "input": ..., "error": ...}``) and, for
  several inputs, a last ``{"event": "summary", ...}``.
* stderr: a progress bar on a terminal; with ``--json``, JSON lines ``{"event": "progress",
  "stage": "pose", ...}`` during pose extraction and ``{"event": "stage", "stage": ..., "input":
  ..., "seconds": s}`` after each later stage; warnings (``Warning: ...``); errors as one
  ``Error: ...`` line. With several inputs a bad input fails alone: its error is printed as
  ``Error: <input>: ...``, the others are written, a summary line says how many failed and the
  exit status is 1.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import click
import numpy as np

from mocanet_anim import skeleton
from mocanet_anim._fsutil import check_output_path
from mocanet_anim.errors import InputError, MocanetError

VIDEO_EXTENSIONS = (".mp4", ".mov", ".m4v", ".avi", ".mkv", ".webm", ".mpg", ".mpeg", ".wmv")
TRACK_EXTENSION = ".npz"


def _output_extensions() -> tuple[str, ...]:
    from mocanet_anim import formats  # noqa: PLC0415

    return (".npz",) + tuple(formats.SUPPORTED_EXTENSIONS)


def expand_inputs(inputs: tuple[Path, ...]) -> list[Path]:
    """Video files and pose tracks named on the command line; a folder gives its videos and tracks (sorted)."""
    out: list[Path] = []
    for p in inputs:
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if q.is_file() and q.suffix.lower() in VIDEO_EXTENSIONS + (TRACK_EXTENSION,))
            if not found:
                raise InputError(f"{p}: the folder holds no videos ({', '.join(VIDEO_EXTENSIONS)}) or pose tracks (.npz)")
            out.extend(found)
        else:
            out.append(p)
    return out


def load_track(path: Path, start: float | None, end: float | None, as_json: bool, stage_cb) -> tuple[Any, dict[str, Any], list[str]]:
    """A pose track from a video (extracted) or a pose-track ``.npz``; with the extraction report and warnings."""
    from mocanet_anim.types import PoseTrack2D  # noqa: PLC0415

    if not path.exists():
        raise InputError(f"{path}: file not found")
    if path.suffix.lower() == TRACK_EXTENSION:
        track = PoseTrack2D.load(path)
        if start is not None or end is not None:
            t = np.arange(track.num_frames) / track.fps
            keep = (t >= (start or 0.0) - 1e-9) & (t <= (np.inf if end is None else end) + 1e-9)
            if not keep.any():
                raise InputError(f"{path}: no frames between --start and --end")
            track = track.select(keep)
        report = {"frames": track.num_frames, "frames_detected": int((track.confidence.max(axis=1) > 0).sum())}
        return track, report, []
    from mocanet_anim import api  # noqa: PLC0415
    from mocanet_anim.pose.command import Progress  # noqa: PLC0415

    bar = Progress("pose", as_json)
    t0 = time.perf_counter()
    track = api.extract(path, progress=bar, start=start, end=end)
    bar.finish()
    stage_cb("pose", time.perf_counter() - t0)
    return track, dict(track.meta["report"]), list(track.meta["warnings"])


MIN_OUTPUT_FPS = 24.0  # slower videos are animated at the model's rate unless --fps says otherwise


def output_fps(track_fps: float, model, fps: float | None) -> float | None:
    """The rate the animation is written at: ``fps`` if given, the model's rate (30) for sources
    slower than :data:`MIN_OUTPUT_FPS`, else ``None`` (the input's own rate).

    Keys of a 5 fps video are 0.2 s apart: a limb turns tens of degrees between two of them, and an
    engine interpolates each rotation linearly over that gap. The model runs at its own rate anyway
    (:func:`mocanet_anim.pipeline.at_model_rate`), so its in-between frames are kept.
    """
    if fps is not None:
        return fps
    if track_fps < MIN_OUTPUT_FPS:
        return float(getattr(model, "fps", 30.0))
    return None


def resample_track(track, fps: float):
    """The track resampled in time to ``fps`` (linear)."""
    from mocanet_anim.train.data import resample  # noqa: PLC0415
    from mocanet_anim.types import PoseTrack2D  # noqa: PLC0415

    if abs(fps - track.fps) < 1e-9:
        return track
    kp = resample(track.keypoints, track.fps, fps)
    conf = resample(track.confidence, track.fps, fps)
    det = track.meta.get("detected")
    meta = {}
    if det is not None:
        meta["detected"] = resample(det.astype(np.float64), track.fps, fps) > 0.5
    lm = None if track.landmarks_3d is None else resample(track.landmarks_3d, track.fps, fps)
    return PoseTrack2D(kp, np.clip(conf, 0, 1), fps, track.image_size, meta=meta, landmarks_3d=lm)


def export_one(src: Path, out: Path, model, rig, opts, *, target=None, preview: Path | None = None,
               report_path: Path | None = None, start: float | None = None, end: float | None = None,
               fps: float | None = None, mesh: bool = True, as_json: bool = False, embed: bool = False,
               preset: str | None = None) -> dict[str, Any]:  # fmt: skip
    """Run the whole export of one input and write its files; returns the summary (raises on bad input)."""
    from mocanet_anim import pipeline  # noqa: PLC0415
    from mocanet_anim.types import Joints3D  # noqa: PLC0415

    seconds: dict[str, float] = {}

    def stage(name: str, s: float) -> None:
        seconds[name] = s
        if as_json:
            sys.stderr.write(json.dumps({"event": "stage", "stage": name, "input": str(src), "seconds": round(s, 4)}) + "\n")
            sys.stderr.flush()

    t_all = time.perf_counter()
    track, ext_report, warnings = load_track(src, start, end, as_json, stage)
    source_fps = float(track.fps)
    fps = output_fps(source_fps, model, fps)
    if fps is not None:
        track = resample_track(track, fps)
    if track.num_frames < 2:
        raise InputError(f"{src}: only {track.num_frames} frame(s) to animate; give a clip of at least 2 frames")
    ext = out.suffix.lower()
    joints_out = rig.name == "canonical" and ext == ".npz"
    from mocanet_anim import api  # noqa: PLC0415

    result = api.animate(track, rig, model, target=target, ik=not joints_out, stage=stage, **dataclasses.asdict(opts))
    t0 = time.perf_counter()
    scale = rig.height / max(float(skeleton.height(result.joints)), 1e-9)
    written_anim = result.animation
    if joints_out:
        Joints3D((result.joints * scale).astype(np.float32), result.fps, meta={"source": str(src)}).save(out)
        written = [out]
    elif ext == ".npz":
        assert result.animation is not None
        result.animation.save(out)
        written = [out]
    else:
        assert result.animation is not None
        anim, popts = result.animation, {}
        if preset is not None:
            from mocanet_anim.formats.presets import apply_preset  # noqa: PLC0415

            anim, popts = apply_preset(anim, preset, out, keep_skeleton=embed)
        if embed:
            from mocanet_anim.characters import write_embedded  # noqa: PLC0415

            written = [write_embedded(rig, anim, out)]
        else:
            written = api.write(anim, out, rig=rig, mesh=mesh, **popts)
        written_anim = anim
    stage("write", time.perf_counter() - t0)
    quality = pipeline.quality_report(result, rig, track)
    quality["checks"] = pipeline.check_written(out, written_anim)
    quality["warnings"] = warnings
    quality["extraction"] = {k: ext_report.get(k) for k in ("frames", "frames_detected", "gaps", "short_gaps", "jumps", "truncated") if k in ext_report}
    quality["jitter_2d_px"] = round(float(np.linalg.norm(np.diff(track.keypoints, n=2, axis=0), axis=-1).mean()), 3) if track.num_frames > 2 else 0.0
    if preview is not None:
        t0 = time.perf_counter()
        pipeline.write_preview(preview, src, track, result, start=start)
        stage("preview", time.perf_counter() - t0)
    if report_path is not None:
        from mocanet_anim._fsutil import write_text_atomic  # noqa: PLC0415

        doc = {"input": str(src), "output": str(out), "rig": rig.name, "root_motion": opts.root_motion,
               "foot_lock": opts.foot_lock, "fps": result.fps, "source_fps": source_fps, "pose3d_weight": result.world.get("pose3d_weight", 0.0), "quality": quality, "seconds": seconds}  # fmt: skip
        write_text_atomic(report_path, json.dumps(doc, indent=2, default=_json_default) + "\n")
    for w in warnings:
        click.echo(f"Warning: {src.name}: {w}", err=True)
    return {
        "event": "done",
        "input": str(src),
        "output": str(out),
        "files": [str(p) for p in written],
        "preview": str(preview) if preview else None,
        "report": str(report_path) if report_path else None,
        "rig": rig.name,
        "frames": int(result.joints.shape[0]),
        "fps": result.fps,
        "source_fps": source_fps,
        "seconds": round(time.perf_counter() - t_all, 3),
        "quality": quality,
    }


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def _plan_outputs(sources: list[Path], out: Path, fmt: str | None, preview: Path | None, report: Path | None):
    """Output, preview and report paths per input; checks everything before any work."""
    exts = _output_extensions()
    if len(sources) == 1 and not out.is_dir():
        check_output_path(out)
        if out.suffix.lower() not in exts:
            raise InputError(f"-o {out}: unsupported output extension '{out.suffix or '(none)'}': use one of {', '.join(exts)}")
        pv = preview / f"{sources[0].stem}.preview.mp4" if preview is not None and preview.is_dir() else preview
        rp = report / f"{sources[0].stem}.report.json" if report is not None and report.is_dir() else report
        plan = [(sources[0], out, pv, rp)]
    else:
        if not out.is_dir():
            raise InputError(f"-o {out}: with several inputs -o must be an existing folder (one file per input is written into it)")
        ext = "." + (fmt or "glb").lower().lstrip(".")
        if ext not in exts:
            raise InputError(f"--format {fmt}: unsupported; use one of {', '.join(e.lstrip('.') for e in exts)}")
        for extra, what in ((preview, "--preview"), (report, "--report")):
            if extra is not None and not extra.is_dir():
                raise InputError(f"{what} {extra}: with several inputs give an existing folder")
        stems = [s.stem for s in sources]
        dup = sorted({s for s in stems if stems.count(s) > 1})
        if dup:
            raise InputError(f"several inputs share the name '{dup[0]}': their outputs would collide; rename or export them separately")
        plan = [
            (s, out / f"{s.stem}{ext}", preview / f"{s.stem}.preview.mp4" if preview else None,
             report / f"{s.stem}.report.json" if report else None)  # fmt: skip
            for s in sources
        ]
    for src, o, pv, rp in plan:
        if src.exists() and o.exists() and src.resolve() == o.resolve():
            raise InputError(f"-o {o} is the input {src}; choose another output path")
        if pv is not None:
            check_output_path(pv)
            if pv.suffix.lower() != ".mp4":
                raise InputError(f"--preview {pv}: the preview is an mp4 video; give a file name ending in .mp4")
        if rp is not None:
            check_output_path(rp)
            if rp.suffix.lower() != ".json":
                raise InputError(f"--report {rp}: the report is JSON; give a file name ending in .json")
    return plan


def _seconds(ctx: click.Context, param: click.Parameter, value: float | None) -> float | None:
    if value is not None and (value < 0 or not np.isfinite(value)):
        raise click.BadParameter("must be a non-negative number of seconds")
    return value


@click.command("export")
@click.argument("inputs", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--rig", "rig_name", required=True,
              help="Target rig: a built-in name (see 'mocanet-anim rigs'), a rig TOML path, or a character file (.glb/.gltf/.usd*/.fbx/.bvh).")  # fmt: skip
@click.option("--map", "map_file", default=None, type=click.Path(path_type=Path),
              help="Bone mapping TOML for a character file (see 'mocanet-anim rig inspect').")  # fmt: skip
@click.option("--embed", is_flag=True,
              help="With a glTF character: write a copy of it with the new animation added; with a USD character: an animation layer to sublayer onto it.")  # fmt: skip
@click.option("-o", "--output", "out", required=True, type=click.Path(path_type=Path),
              help="Output file (.glb .gltf .bvh .usda .usdc .usdz .npz), or a folder for several inputs.")  # fmt: skip
@click.option("--model", "model_path", type=click.Path(path_type=Path), default=None,
              help="A .safetensors model (default: the packaged model).")  # fmt: skip
@click.option("--target-video", type=click.Path(path_type=Path), default=None,
              help="Take the body proportions from the person in this video (or pose track) instead of the rig.")  # fmt: skip
@click.option("--root-motion", type=click.Choice(["full", "in-place", "ground"]), default="full", show_default=True,
              help="full: the whole root path; in-place: no horizontal travel; ground: travel kept, feet on the ground every frame.")  # fmt: skip
@click.option("--no-foot-lock", is_flag=True, help="Do not hold planted feet still.")
@click.option("--smooth", type=float, default=0.2, show_default=True,
              help="3D smoothing window in seconds (Savitzky-Golay, order 2; 0 turns it off).")
@click.option("--pose3d-weight", type=float, default=0.5, show_default=True,
              help="Weight of the pose estimator's own 3D landmarks in each bone's direction (0: the model alone).")  # fmt: skip
@click.option("--preview", type=click.Path(path_type=Path), default=None,
              help="Also write an mp4: the input with its 2D skeleton beside the 3D result from the camera and from the side.")  # fmt: skip
@click.option("--report", "report_path", type=click.Path(path_type=Path), default=None, help="Also write a JSON quality report.")
@click.option("--start", type=float, default=None, callback=_seconds, help="First second of the input to use.")
@click.option("--end", type=float, default=None, callback=_seconds, help="Second of the input to stop at.")
@click.option("--fps", type=float, default=None, help="Frame rate of the animation (default: the input's; inputs under 24 fps are animated at the model's 30 fps).")
@click.option("--format", "fmt", default=None, help="Output format when -o is a folder (default glb).")
@click.option("--no-mesh", is_flag=True, help="glTF/USD: write the skeleton and animation only, without a body mesh.")
@click.option("--preset", type=click.Choice(["blender", "unity", "unreal", "godot"]), default=None,
              help="Engine conventions: units and up axis where the format has them, and a ground-level 'root' bone "
                   "carrying the root motion for unity, unreal and godot.")  # fmt: skip
@click.option("--jobs", type=int, default=1, show_default=True, help="Inputs processed at the same time.")
@click.option("--json", "as_json", is_flag=True, help="JSON results on stdout and JSON progress lines on stderr.")
def export_command(
    inputs: tuple[Path, ...],
    rig_name: str,
    map_file: Path | None,
    embed: bool,
    out: Path,
    model_path: Path | None,
    target_video: Path | None,
    root_motion: str,
    no_foot_lock: bool,
    smooth: float,
    pose3d_weight: float,
    preview: Path | None,
    report_path: Path | None,
    start: float | None,
    end: float | None,
    fps: float | None,
    fmt: str | None,
    no_mesh: bool,
    preset: str | None,
    jobs: int,
    as_json: bool,
) -> None:
    """Animate the person in each INPUT (video or pose track .npz) on a named rig.

    With --rig canonical and an .npz output, writes the 3D joints; otherwise an animation .npz or a
    .bvh/.gltf/.glb/.usda/.usdc/.usdz/.fbx file chosen by the extension of -o.
    """
    from mocanet_anim import api, pipeline  # noqa: PLC0415
    from mocanet_anim.characters import check_embed, resolve_rig  # noqa: PLC0415

    # everything cheap first: options, paths, rig, model
    if fps is not None and (fps <= 0 or not np.isfinite(fps)):
        raise InputError(f"--fps must be a positive number, got {fps}")
    if start is not None and end is not None and end <= start:
        raise InputError(f"--end ({end:g} s) must be after --start ({start:g} s)")
    if jobs < 1:
        raise InputError(f"--jobs must be at least 1, got {jobs}")
    opts = pipeline.PipelineOptions(root_motion=root_motion, foot_lock=not no_foot_lock, smooth=smooth,
                                    pose3d_weight=pose3d_weight)  # fmt: skip
    sources = expand_inputs(inputs)
    plan = _plan_outputs(sources, out, fmt, preview, report_path)
    rig = resolve_rig(rig_name, map_file)
    if embed:
        for _src, o, _pv, _rp in plan:
            check_embed(rig, o)
    model = api.load_model(model_path)
    target = None
    if target_video is not None:
        target, _, _ = load_track(target_video, None, None, as_json, lambda *_: None)

    def job(item):
        src, o, pv, rp = item
        return export_one(src, o, model, rig, opts, target=target, preview=pv, report_path=rp, start=start,
                          end=end, fps=fps, mesh=not no_mesh, as_json=as_json, embed=embed, preset=preset)  # fmt: skip

    if len(plan) == 1:
        summary = job(plan[0])
        _print_done(summary, as_json)
        return

    results: list[dict[str, Any]] = []

    def guarded(item):
        try:
            return job(item)
        except MocanetError as exc:
            return {"event": "failed", "input": str(item[0]), "error": str(exc)}

    pool = ThreadPoolExecutor(max_workers=jobs) if jobs > 1 else None
    gen: Iterator[dict[str, Any]] = map(guarded, plan) if pool is None else pool.map(guarded, plan)
    for res in gen:
        results.append(res)
        if res["event"] == "failed":
            msg = res["error"]
            name = res["input"]
            click.echo(f"Error: {msg}" if msg.startswith(name) else f"Error: {name}: {msg}", err=True)
            if as_json:
                click.echo(json.dumps(res))
        else:
            _print_done(res, as_json)
    if pool is not None:
        pool.shutdown()
    failed = [r["input"] for r in results if r["event"] == "failed"]
    ok = len(results) - len(failed)
    line = f"{ok} of {len(results)} inputs exported" + (f"; {len(failed)} failed: {', '.join(Path(f).name for f in failed)}" if failed else "")
    if as_json:
        click.echo(json.dumps({"event": "summary", "exported": ok, "failed": failed, "total": len(results)}))
    click.echo(line, err=True)
    if failed:
        raise click.exceptions.Exit(1)


def _print_done(summary: dict[str, Any], as_json: bool) -> None:
    if as_json:
        click.echo(json.dumps(summary, default=_json_default))
        return
    q = summary["quality"]
    click.echo(
        f"Wrote {summary['output']}: {summary['frames']} frames at {summary['fps']:g} fps"
        + (f" (the input is {summary['source_fps']:g} fps)" if abs(summary["fps"] - summary["source_fps"]) > 1e-6 else "")
        + f" on rig '{summary['rig']}' "
        f"(person detected in {q['detection_coverage'] * 100:.0f}% of frames, foot skate {q['foot_skate_cm']:.1f} cm, "
        f"{summary['seconds']:.1f} s)."
    )
    if summary.get("preview"):
        click.echo(f"Wrote {summary['preview']}: preview.")
    if summary.get("report"):
        click.echo(f"Wrote {summary['report']}: quality report.")
