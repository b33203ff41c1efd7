"""The export job: video(s) or pose track(s) -> animation files on a rig (``mocanet-anim export``).

:func:`plan_exports` checks every path and option before any work and pairs each input with its
output, preview and report; :func:`export_one` runs the whole chain for one input and writes its
files; :func:`export_many` runs several, each failing alone. The command line only parses options
and prints what these return; a Python caller gets the same job.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim._fsutil import check_output_path, check_outputs_not_inputs, staged_outputs, write_text_atomic
from mocanet_anim.errors import InputError, MocanetError
from mocanet_anim.types import Joints3D, PoseTrack2D

VIDEO_EXTENSIONS = (".mp4", ".mov", ".m4v", ".avi", ".mkv", ".webm", ".mpg", ".mpeg", ".wmv")
TRACK_EXTENSION = ".npz"
MIN_OUTPUT_FPS = 24.0  # slower videos are animated at the model's rate unless --fps says otherwise
#: How far under MIN_OUTPUT_FPS a rate still counts as film rate: 23.976 (24000/1001, the "24p" of
#: most cameras) keeps its rate.
FILM_RATE_TOLERANCE = 0.05

#: ``stage(name, seconds)``: called after each stage of one input.
StageCallback = Callable[[str, float], None]
#: ``progress(done, total, elapsed_s)``: frames posed so far.
ProgressCallback = Callable[[int, int, float], None]


def output_extensions() -> tuple[str, ...]:
    """What ``-o`` may end with."""
    from mocanet_anim import formats  # noqa: PLC0415 - the format layer loads pygltflib

    return formats.extensions(writable=True)


def expand_inputs(inputs: tuple[Path, ...] | list[Path]) -> list[Path]:
    """Video files and pose tracks named on the command line; a folder gives its videos and tracks (sorted)."""
    out: list[Path] = []
    for p in inputs:
        if p.is_dir():
            found = sorted(
                q for q in p.iterdir() if q.is_file() and q.suffix.lower() in VIDEO_EXTENSIONS + (TRACK_EXTENSION,)
            )
            if not found:
                raise InputError(
                    f"{p}: the folder holds no videos ({', '.join(VIDEO_EXTENSIONS)}) or pose tracks (.npz)"
                )
            out.extend(found)
        else:
            out.append(p)
    return out


def load_track(
    path: Path,
    start: float | None = None,
    end: float | None = None,
    *,
    progress: ProgressCallback | None = None,
    stage: StageCallback | None = None,
    person: str | int | None = None,
    **extract_options: Any,
) -> tuple[PoseTrack2D, dict[str, Any], list[str]]:
    """A pose track from a video (extracted) or a pose-track ``.npz``; with the extraction report and warnings.

    ``person`` (a number, 1-based in order of appearance, or ``"largest"``) tracks everyone in the
    video (:func:`mocanet_anim.pose.extract_people.extract_people`) and takes that person's track.
    """
    if not path.exists():
        raise InputError(f"{path}: file not found")
    if person is not None:
        return _person_track(path, person, start, end, progress, stage, **extract_options)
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

    t0 = time.perf_counter()
    track = api.extract(path, progress=progress, start=start, end=end, **extract_options)
    if stage is not None:
        stage("pose", time.perf_counter() - t0)
    return track, dict(track.meta["report"]), list(track.meta["warnings"])


def _person_track(
    path: Path,
    person: str | int,
    start: float | None,
    end: float | None,
    progress: ProgressCallback | None,
    stage: StageCallback | None,
    **extract_options: Any,
) -> tuple[PoseTrack2D, dict[str, Any], list[str]]:
    """The track of one of several people in a video (``export --person``)."""
    from mocanet_anim.pose.extract import ExtractOptions  # noqa: PLC0415
    from mocanet_anim.pose.extract_people import extract_people, select_people  # noqa: PLC0415

    if path.suffix.lower() == TRACK_EXTENSION:
        raise InputError(
            f"{path}: --person picks a person in a video; a pose track is one person's already "
            "(extract --person all writes one track per person)"
        )
    t0 = time.perf_counter()
    opts = ExtractOptions(start=start, end=end, **extract_options)
    track, report = select_people(extract_people(path, opts, progress=progress), person)[0]
    if stage is not None:
        stage("pose", time.perf_counter() - t0)
    warnings = [f"person {track.meta['person']}: {w}" for w in report.warnings()]
    track.meta["warnings"] = warnings
    return track, dict(track.meta["report"]), warnings


def output_fps(track_fps: float, model, fps: float | None) -> float | None:
    """The rate the animation is written at: ``fps`` if given, the model's rate (30) for sources
    slower than film rate (:data:`MIN_OUTPUT_FPS` less :data:`FILM_RATE_TOLERANCE`: 23.976 fps
    keeps its rate), else ``None`` (the input's own rate).

    Keys of a 5 fps video are 0.2 s apart: a limb turns tens of degrees between two of them, and an
    engine interpolates each rotation linearly over that gap. The model runs at its own rate anyway
    (:func:`mocanet_anim.model.infer.at_model_rate`), so its in-between frames are kept.
    """
    if fps is not None:
        return fps
    if track_fps < MIN_OUTPUT_FPS - FILM_RATE_TOLERANCE:
        return float(getattr(model, "fps", 30.0))
    return None


def resample_track(track: PoseTrack2D, fps: float) -> PoseTrack2D:
    """The track resampled in time to ``fps`` (linear)."""
    from mocanet_anim.timeseries import resample  # noqa: PLC0415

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


@dataclass(frozen=True)
class Planned:
    """One input and the files its export writes."""

    source: Path
    output: Path
    preview: Path | None = None
    report: Path | None = None


@dataclass(frozen=True)
class ExportJob:
    """What every input of one ``export`` run shares: model, rig, pipeline options and file options."""

    model: Any
    rig: Any
    options: Any  # mocanet_anim.pipeline.PipelineOptions
    target: PoseTrack2D | None = None
    start: float | None = None
    end: float | None = None
    fps: float | None = None
    mesh: bool = True
    embed: bool = False
    preset: str | None = None
    #: processes posing a video side by side (None: the usable cores)
    workers: int | None = None
    #: several people in a video: the one to animate (a number, 1-based, or "largest"); None: one person
    person: str | int | None = None


def _single_plan(source: Path, out: Path, preview: Path | None, report: Path | None) -> Planned:
    exts = output_extensions()
    check_output_path(out)
    if out.suffix.lower() not in exts:
        raise InputError(
            f"-o {out}: unsupported output extension '{out.suffix or '(none)'}': use one of {', '.join(exts)}"
        )
    pv = preview / f"{source.stem}.preview.mp4" if preview is not None and preview.is_dir() else preview
    rp = report / f"{source.stem}.report.json" if report is not None and report.is_dir() else report
    return Planned(source, out, pv, rp)


def _folder_plan(
    sources: list[Path], out: Path, fmt: str | None, preview: Path | None, report: Path | None
) -> list[Planned]:
    exts = output_extensions()
    if not out.is_dir():
        raise InputError(
            f"-o {out}: with several inputs -o must be an existing folder (one file per input is written into it)"
        )
    ext = "." + (fmt or "glb").lower().lstrip(".")
    if ext not in exts:
        raise InputError(f"--format {fmt}: unsupported; use one of {', '.join(e.lstrip('.') for e in exts)}")
    for extra, what in ((preview, "--preview"), (report, "--report")):
        if extra is not None and not extra.is_dir():
            raise InputError(f"{what} {extra}: with several inputs give an existing folder")
    stems = [s.stem for s in sources]
    dup = sorted({s for s in stems if stems.count(s) > 1})
    if dup:
        raise InputError(
            f"several inputs share the name '{dup[0]}': their outputs would collide; rename or export them separately"
        )
    return [
        Planned(
            s,
            out / f"{s.stem}{ext}",
            preview / f"{s.stem}.preview.mp4" if preview else None,
            report / f"{s.stem}.report.json" if report else None,
        )
        for s in sources
    ]


def plan_exports(
    sources: list[Path], out: Path, fmt: str | None = None, preview: Path | None = None, report: Path | None = None
) -> list[Planned]:
    """Output, preview and report paths per input; checks every path before any work.

    One input and ``out`` not a folder: ``out`` is the file (``preview``/``report`` files or
    folders). Otherwise ``out`` is a folder and each input writes ``<stem>.<fmt>`` there.
    """
    if len(sources) == 1 and not out.is_dir():
        plan = [_single_plan(sources[0], out, preview, report)]
    else:
        plan = _folder_plan(sources, out, fmt, preview, report)
    for p in plan:
        if p.preview is not None:
            check_output_path(p.preview, "--preview")
            if p.preview.suffix.lower() != ".mp4":
                raise InputError(f"--preview {p.preview}: the preview is an mp4 video; give a file name ending in .mp4")
        if p.report is not None:
            check_output_path(p.report, "--report")
            if p.report.suffix.lower() != ".json":
                raise InputError(f"--report {p.report}: the report is JSON; give a file name ending in .json")
        check_outputs_not_inputs(
            [("-o", p.output), ("--preview", p.preview), ("--report", p.report)], [("input", p.source)]
        )
    return plan


def check_run_inputs(plan: list[Planned], inputs: list[tuple[str, Path | None]]) -> None:
    """Refuse a run whose outputs (any input's output, preview or report) name one of ``inputs``:
    the model, the ``--rig``/``--map`` file, the ``--target-video``, or another input of the run."""
    sources = [("input", p.source) for p in plan]
    for p in plan:
        check_outputs_not_inputs(
            [("-o", p.output), ("--preview", p.preview), ("--report", p.report)], list(inputs) + sources
        )


def _write_animation(result, job: ExportJob, src: Path, out: Path) -> tuple[list[Path], Any]:
    """Write the pipeline's result to ``out``; returns the files written and the animation they hold."""
    from mocanet_anim import formats  # noqa: PLC0415

    rig, ext = job.rig, out.suffix.lower()
    if rig.name == "canonical" and ext == TRACK_EXTENSION:
        scale = rig.height / max(float(skeleton.height(result.joints)), 1e-9)
        joints = Joints3D((result.joints * scale).astype(np.float32), result.fps, meta={"source": str(src)})
        return formats.write(joints, out), result.animation
    assert result.animation is not None
    anim, popts = result.animation, {}
    if job.preset is not None:
        from mocanet_anim.formats.presets import apply_preset  # noqa: PLC0415

        anim, popts = apply_preset(anim, job.preset, out, keep_skeleton=job.embed)
    if job.embed:
        from mocanet_anim.characters import write_embedded  # noqa: PLC0415

        return [write_embedded(rig, anim, out)], anim
    return formats.write(anim, out, rig=rig, mesh=job.mesh, **popts), anim


def _quality(
    result,
    job: ExportJob,
    track: PoseTrack2D,
    out: Path,
    written_anim,
    ext_report: dict,
    warnings: list[str],
    validator=None,
) -> dict[str, Any]:
    from mocanet_anim.motion.quality import quality_report  # noqa: PLC0415
    from mocanet_anim.readback import check_written  # noqa: PLC0415

    if validator is not None:  # (started for glTF outputs only)
        validator.submit(out)  # node validates the file while the quality report is computed
    quality = quality_report(result, job.rig, track)
    quality["checks"] = check_written(out, written_anim, validator)
    quality["warnings"] = warnings
    keys = ("frames", "frames_detected", "gaps", "short_gaps", "jumps", "truncated")
    quality["extraction"] = {k: ext_report.get(k) for k in keys if k in ext_report}
    jitter = np.linalg.norm(np.diff(track.keypoints, n=2, axis=0), axis=-1).mean() if track.num_frames > 2 else 0.0
    quality["jitter_2d_px"] = round(float(jitter), 3)
    return quality


def export_one(
    item: Planned, job: ExportJob, *, stage: StageCallback | None = None, progress: ProgressCallback | None = None
) -> dict[str, Any]:
    """Run the whole export of one input and write its files; returns the summary (raises on bad input).

    The summary is the ``{"event": "done", ...}`` object of ``export --json``: input, output,
    files, preview, report, rig, frames, fps, source_fps, seconds and the quality report.
    """
    # loaded now, while a prefetched video is being posed
    from mocanet_anim import api  # noqa: F401, PLC0415
    from mocanet_anim.preview import write_preview  # noqa: F401, PLC0415

    seconds: dict[str, float] = {}

    def on_stage(name: str, s: float) -> None:
        seconds[name] = s
        if stage is not None:
            stage(name, s)

    src, out = item.source, item.output
    t_all = time.perf_counter()
    # a video is posed at the model's rate at most (a 60 fps clip: every other frame) and its track
    # interpolated back to the video's rate; the model resamples to its rate anyway
    model_fps = float(getattr(job.model, "fps", 30.0))
    from mocanet_anim.readback import start_validator  # noqa: PLC0415

    # the glTF validator (node) takes 0.2 s to load: it starts when the pose is 80 % done, as the
    # first pose workers finish, and has loaded by the time the file is written
    validator: list[Any] = []

    def posing(done: int, total: int, secs: float) -> None:
        if not validator and total and done >= 0.8 * total:
            validator.append(start_validator(out))
        if progress is not None:
            progress(done, total, secs)

    try:
        track, ext_report, warnings = load_track(
            src,
            job.start,
            job.end,
            progress=posing,
            stage=on_stage,
            person=job.person,
            workers=job.workers,
            pose_fps=model_fps,
        )
        if not validator:
            validator.append(start_validator(out))
        return _animate_and_write(item, job, track, ext_report, warnings, on_stage, seconds, t_all, validator[0])
    finally:
        if validator and validator[0] is not None:
            validator[0].close()


def _animate_and_write(item, job, track, ext_report, warnings, on_stage, seconds, t_all, validator) -> dict[str, Any]:
    """:func:`export_one` after the pose: animate the track and commit every output of the run."""
    from mocanet_anim import api  # noqa: PLC0415
    from mocanet_anim.preview import write_preview  # noqa: PLC0415

    src, out = item.source, item.output
    source_fps = float(track.fps)
    fps = output_fps(source_fps, job.model, job.fps)
    if fps is not None:
        track = resample_track(track, fps)
    if track.num_frames < 2:
        raise InputError(f"{src}: only {track.num_frames} frame(s) to animate; give a clip of at least 2 frames")
    joints_out = job.rig.name == "canonical" and out.suffix.lower() == TRACK_EXTENSION
    result = api.animate(
        track,
        job.rig,
        job.model,
        target=job.target,
        ik=not joints_out,
        stage=on_stage,
        **dataclasses.asdict(job.options),
    )
    # one commit: the output (and its .bin), the preview and the report are staged beside their
    # targets and renamed into place together only when every one of them was written
    with staged_outputs() as staging:
        t0 = time.perf_counter()
        written, written_anim = _write_animation(result, job, src, out)
        on_stage("write", time.perf_counter() - t0)
        quality = _quality(result, job, track, staging.path(out), written_anim, ext_report, warnings, validator)
        if item.preview is not None:
            t0 = time.perf_counter()
            write_preview(item.preview, src, track, result, start=job.start)
            on_stage("preview", time.perf_counter() - t0)
        if item.report is not None:
            opts = job.options
            doc = {
                "input": str(src),
                "output": str(out),
                "rig": job.rig.name,
                "root_motion": opts.root_motion,
                "foot_lock": opts.foot_lock,
                "fps": result.fps,
                "source_fps": source_fps,
                "pose3d_weight": result.world.get("pose3d_weight", 0.0),
                "lifter": result.world.get("lifter"),
                "quality": quality,
                "seconds": seconds,
            }
            write_text_atomic(item.report, json.dumps(doc, indent=2, default=json_default) + "\n")
    return {
        "event": "done",
        "input": str(src),
        "output": str(out),
        "files": [str(p) for p in written],
        "preview": str(item.preview) if item.preview else None,
        "report": str(item.report) if item.report else None,
        "rig": job.rig.name,
        "frames": int(result.joints.shape[0]),
        "fps": result.fps,
        "source_fps": source_fps,
        "seconds": round(time.perf_counter() - t_all, 3),
        "quality": quality,
    }


def json_default(o: Any) -> Any:
    """``json.dumps`` fallback for numpy scalars and arrays (and anything else as text)."""
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def export_many(
    plan: list[Planned],
    job: ExportJob,
    jobs: int = 1,
    *,
    stage: Callable[[Planned, str, float], None] | None = None,
    progress: Callable[[Planned], ProgressCallback | None] | None = None,
) -> Iterator[dict[str, Any]]:
    """Export every planned input, ``jobs`` at a time; yields each summary in plan order.

    A bad input fails alone: its summary is ``{"event": "failed", "input": ..., "error": ...}``.
    Threads in this process, no record kept: ``export FOLDER -o OUT`` runs
    :func:`mocanet_anim.batch.run_batch` instead (a manifest, resume, worker processes or Ray).
    """

    def guarded(item: Planned) -> dict[str, Any]:
        try:
            return export_one(
                item,
                job,
                stage=None if stage is None else (lambda n, s: stage(item, n, s)),
                progress=None if progress is None else progress(item),
            )
        except MocanetError as exc:
            return {"event": "failed", "input": str(item.source), "error": str(exc)}

    if jobs <= 1:
        yield from map(guarded, plan)
        return
    with ThreadPoolExecutor(max_workers=jobs) as pool:
        yield from pool.map(guarded, plan)


def check_joints_output(
    out: Path, preview: Path | None, inputs: list[Path], extra_inputs: tuple[tuple[str, Path | None], ...] = ()
) -> None:
    """Check the paths of a command that writes a 3D-joints ``.npz`` (and a preview) from ``inputs``."""
    if out.suffix.lower() != TRACK_EXTENSION:
        raise InputError(f"-o {out}: the output is a 3D-joints .npz; give a file name ending in .npz")
    check_output_path(out)
    if preview is not None:
        check_output_path(preview, "--preview")
        if preview.suffix.lower() != ".mp4":
            raise InputError(f"--preview {preview}: the preview is an mp4 video; give a file name ending in .mp4")
    for p in inputs:
        if not p.exists():
            raise InputError(f"{p}: file not found")
    check_outputs_not_inputs([("-o", out), ("--preview", preview)], [("input", p) for p in inputs] + list(extra_inputs))


def write_world_joints(
    out: Path,
    camera_joints: np.ndarray,
    source: Path,
    track: PoseTrack2D,
    preview: Path | None,
    start: float | None,
    what: str,
) -> Joints3D:
    """The model's camera-frame joints in the world frame, written as a 3D-joints ``.npz`` (and a preview)."""
    from mocanet_anim.motion.world import camera_to_world  # noqa: PLC0415

    world, facts = camera_to_world(camera_joints.astype(np.float64), track.fps)
    joints = Joints3D(world.astype(np.float32), track.fps, meta={"source": str(source), "operation": what})
    with staged_outputs():  # the joints and the preview: one commit
        _write_world_files(out, joints, world, camera_joints, facts, source, track, preview, start)
    return joints


def _write_world_files(out, joints, world, camera_joints, facts, source, track, preview, start) -> None:
    from mocanet_anim import formats  # noqa: PLC0415
    from mocanet_anim.pipeline import PipelineResult  # noqa: PLC0415
    from mocanet_anim.preview import write_preview  # noqa: PLC0415

    if preview is not None:
        result = PipelineResult(
            joints=world,
            camera_joints=camera_joints,
            animation=None,
            contacts=np.zeros((world.shape[0], 2), bool),
            world=facts,
            fps=track.fps,
        )
        write_preview(preview, source, track, result, start=start)
    formats.write(joints, out)
