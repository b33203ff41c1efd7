"""``mocanet-anim extract``: video → pose-track ``.npz`` (and an optional preview mp4).

Output streams:

* stdout: a one-paragraph summary; with ``--json``, a single JSON object (the summary) instead.
* stderr: a progress bar with frames/s and ETA when stderr is a terminal; with ``--json``, one JSON
  object per line instead, ``{"event": "progress", "stage": "pose" | "preview", "frame": n,
  "total": N, "fps": f, "eta_s": s}``, at most about twice a second plus a last one per stage;
  warnings (``Warning: ...``; with ``--json`` also in the summary's ``warnings`` list); errors as
  one ``Error: ...`` line (exit status 1, no file written).
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from mocanet_anim._fsutil import check_output_path, check_outputs_not_inputs, staged_outputs
from mocanet_anim.cli._options import PATH, PERSON, SECONDS, json_option, span_options, workers_option
from mocanet_anim.cli._output import Progress, echo_json, warn, wrote
from mocanet_anim.errors import InputError


def person_path(path: Path, number: int) -> Path:
    """``track.npz`` -> ``track.person2.npz``."""
    return path.with_name(f"{path.stem}.person{number}{path.suffix}")


def _extract_people(video: Path, output: Path, preview: Path | None, opts, person: str | int, as_json: bool) -> None:
    """``extract --person N|largest|all``: every person tracked, the chosen one(s) written."""
    from mocanet_anim.pose.extract import write_preview  # noqa: PLC0415
    from mocanet_anim.pose.extract_people import extract_people, select_people  # noqa: PLC0415

    bar = Progress("pose", as_json)
    people = extract_people(video, opts, progress=bar)
    bar.finish()
    chosen = select_people(people, person)
    if person == "all":  # no person's file may be the video (nor overwrite it)
        check_outputs_not_inputs(
            [
                (f"person {int(t.meta['person'])}", person_path(x, int(t.meta["person"])))
                for t, _ in chosen
                for x in (output, preview)
                if x is not None
            ],
            [("input video", video)],
        )
    written = []
    with staged_outputs():  # every person's track and preview: one commit
        for track, report in chosen:
            number = int(track.meta["person"])
            out = person_path(output, number) if person == "all" else output
            prev = (person_path(preview, number) if person == "all" else preview) if preview is not None else None
            if prev is not None:
                pbar = Progress("preview", as_json)
                write_preview(video, track, prev, opts, progress=pbar)
                pbar.finish()
            track.meta["warnings"] = report.warnings()
            track.save(out)
            written.append((number, out, prev, report, track.meta["warnings"]))
    for number, _, _, _, warnings in written:
        for w in warnings:
            warn(f"person {number}: {w}")
    if as_json:
        items = [
            {"person": n, "output": str(o), "preview": str(p) if p else None}
            | r.to_dict()
            | {"seconds": round(r.seconds, 3), "warnings": w}
            for n, o, p, r, w in written
        ]
        echo_json({"event": "done", "people_found": len(people), "people": items})
        return
    click.echo(f"Found {len(people)} person(s) in {video}.")
    for number, out, prev, report, _ in written:
        w, h = report.image_size
        wrote(
            out,
            f"person {number}, {report.frames} frames at {report.fps:g} fps, {w}x{h} px; "
            f"detected in {report.frames_detected}/{report.frames} frames.",
        )
        if prev is not None:
            wrote(prev, f"preview of person {number}.")


def _check_paths(video: Path, output: Path, preview: Path | None) -> None:
    if output.suffix.lower() != ".npz":
        raise InputError(f"-o {output}: extract writes a pose track (.npz); give a file name ending in .npz")
    check_output_path(output)
    if preview is not None:
        check_output_path(preview, "--preview")
        if preview.suffix.lower() != ".mp4":
            raise InputError(f"--preview {preview}: the preview is an mp4 video; give a file name ending in .mp4")
    check_outputs_not_inputs([("-o", output), ("--preview", preview)], [("input video", video)])


@click.command("extract")
@click.argument("video", type=click.Path(path_type=Path, dir_okay=True))
@click.option("-o", "--output", type=PATH, required=True, help="Pose-track .npz to write.")
@click.option("--preview", type=PATH, default=None, help="Also write an mp4 with the skeleton drawn over the video.")
@span_options("the video")
@click.option(
    "--smooth",
    type=SECONDS,
    default=0.15,
    show_default=True,
    help="Smoothing window in seconds (Savitzky-Golay, order 2); 0 turns it off.",
)
@click.option(
    "--max-gap",
    type=SECONDS,
    default=0.5,
    show_default=True,
    help="Gaps (nobody detected) longer than this many seconds are reported.",
)
@click.option(
    "--max-side",
    type=click.IntRange(min=64),
    default=1920,
    show_default=True,
    help="Downscale larger frames to this longer side for detection.",
)
@click.option(
    "--person",
    type=PERSON,
    default=None,
    metavar="N|largest|all",
    help="Several people: track everyone (ONNX backend) and write person N (1-based, in order of appearance), "
    "the largest, or all of them (OUTPUT's name + .person1, .person2, ...). Default: one person, as before.",
)
@workers_option()
@json_option("Print a JSON summary on stdout and JSON progress lines on stderr.")
def extract_command(
    video: Path,
    output: Path,
    preview: Path | None,
    start: float | None,
    end: float | None,
    smooth: float,
    max_gap: float,
    max_side: int,
    person: str | int | None,
    workers: int | None,
    as_json: bool,
) -> None:
    """Extract the 2D pose track (15 joints, pixels) of the person in VIDEO."""
    from mocanet_anim.pose.extract import ExtractOptions, extract_track, write_preview  # noqa: PLC0415

    _check_paths(video, output, preview)
    opts = ExtractOptions(
        start=start, end=end, max_side=max_side, smooth_window=smooth, max_gap=max_gap, workers=workers
    )
    if person is not None:
        _extract_people(video, output, preview, opts, person, as_json)
        return
    bar = Progress("pose", as_json)
    track, report = extract_track(video, opts, progress=bar)  # the pose layer alone: no torch, no formats
    bar.finish()
    with staged_outputs():  # the track and the preview: one commit
        if preview is not None:
            pbar = Progress("preview", as_json)
            write_preview(video, track, preview, opts, progress=pbar)
            pbar.finish()
        track.save(output)
    warnings = report.warnings()
    for w in warnings:
        warn(w)
    if as_json:
        summary = {"event": "done", "output": str(output), "preview": str(preview) if preview else None}
        echo_json(summary | report.to_dict() | {"seconds": round(report.seconds, 3), "warnings": warnings})
    else:
        w, h = report.image_size
        fps_proc = report.frames_decoded / report.seconds if report.seconds > 0 else 0.0
        wrote(
            output,
            f"{report.frames} frames at {report.fps:g} fps, {w}x{h} px; person detected in "
            f"{report.frames_detected}/{report.frames} frames ({fps_proc:.1f} frames/s).",
        )
        if preview is not None:
            wrote(preview, "preview with the skeleton and confidences.")
    sys.stderr.flush()
    sys.stdout.flush()
