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

import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import IO

import click

from mocanet_anim._fsutil import check_output_path
from mocanet_anim.errors import InputError


class Progress:
    """Progress on stderr: a bar on a terminal, JSON lines with ``--json``, otherwise nothing."""

    def __init__(self, stage: str, as_json: bool, stream: IO[str] | None = None, interval: float = 0.5) -> None:
        self.stage = stage
        self.as_json = as_json
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.interval = interval
        self._last = -1e9
        self._state: tuple[int, int, float] | None = None

    def __call__(self, done: int, total: int, elapsed: float) -> None:
        self._state = (done, total, elapsed)
        now = time.monotonic()
        if now - self._last >= (self.interval if self.as_json else 0.1):
            self._last = now
            self._emit(done, total, elapsed)

    def _emit(self, done: int, total: int, elapsed: float, final: bool = False) -> None:
        fps = done / elapsed if elapsed > 0 else 0.0
        eta = max(total - done, 0) / fps if fps > 0 else None
        if self.as_json:
            msg = {"event": "progress", "stage": self.stage, "frame": done, "total": total, "fps": round(fps, 2)}
            msg["eta_s"] = None if eta is None else round(eta, 2)
            self.stream.write(json.dumps(msg) + "\n")
            self.stream.flush()
        elif self.tty:
            width = 30
            filled = int(width * min(done / total, 1.0)) if total else width
            eta_txt = "--:--" if eta is None else f"{int(eta) // 60:02d}:{int(eta) % 60:02d}"
            line = f"\r{self.stage:8s} [{'#' * filled}{'.' * (width - filled)}] {done}/{total} frames  {fps:5.1f} fps  ETA {eta_txt}"
            self.stream.write(line + ("\n" if final else ""))
            self.stream.flush()

    def finish(self) -> None:
        """Emit the last state of the stage (and end the bar's line)."""
        if self._state is not None:
            done, _total, elapsed = self._state
            self._emit(done, done, elapsed, final=True)


def _seconds(ctx: click.Context, param: click.Parameter, value: float | None) -> float | None:
    if value is not None and value < 0:
        raise click.BadParameter("must be a non-negative number of seconds")
    return value


@click.command("extract")
@click.argument("video", type=click.Path(path_type=Path, dir_okay=True))
@click.option("-o", "--output", type=click.Path(path_type=Path), required=True, help="Pose-track .npz to write.")
@click.option("--preview", type=click.Path(path_type=Path), default=None, help="Also write an mp4 with the skeleton drawn over the video.")
@click.option("--start", type=float, default=None, callback=_seconds, help="First second of the video to use.")
@click.option("--end", type=float, default=None, callback=_seconds, help="Second of the video to stop at.")
@click.option("--smooth", type=float, default=0.15, show_default=True, help="Smoothing window in seconds (Savitzky-Golay, order 2); 0 turns it off.")
@click.option("--max-gap", type=float, default=0.5, show_default=True, help="Gaps (nobody detected) longer than this many seconds are reported.")
@click.option("--max-side", type=int, default=1920, show_default=True, help="Downscale larger frames to this longer side for detection.")
@click.option(
    "--person",
    default=None,
    metavar="N|largest|all",
    help="Several people: track everyone (ONNX backend) and write person N (1-based, in order of appearance), "
    "the largest, or all of them (OUTPUT's name + .person1, .person2, ...). Default: one person, as before.",
)
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary on stdout and JSON progress lines on stderr.")
def extract_command(
    video: Path,
    output: Path,
    preview: Path | None,
    start: float | None,
    end: float | None,
    smooth: float,
    max_gap: float,
    max_side: int,
    person: str | None,
    as_json: bool,
) -> None:
    """Extract the 2D pose track (15 joints, pixels) of the person in VIDEO."""
    from mocanet_anim import api  # noqa: PLC0415
    from mocanet_anim.pose.extract import ExtractOptions, ExtractReport, write_preview  # noqa: PLC0415

    if smooth < 0 or max_gap < 0:
        raise InputError("--smooth and --max-gap must be non-negative numbers of seconds")
    if max_side < 64:
        raise InputError(f"--max-side must be at least 64 pixels, got {max_side}")
    check_output_path(output)
    if preview is not None:
        check_output_path(preview)
        if preview.suffix.lower() != ".mp4":
            raise InputError(f"--preview {preview}: the preview is an mp4 video; give a file name ending in .mp4")
        if preview.resolve() == output.resolve():
            raise InputError("--preview and -o name the same file; give two different paths")
    if video.exists() and output.exists() and video.resolve() == output.resolve():
        raise InputError(f"-o {output} is the input video; choose another output path")
    if person is not None:
        person = person.strip().lower()
        if person not in ("all", "largest") and not (person.isdigit() and int(person) >= 1):
            raise InputError(f"--person {person}: give a person number (1, 2, ...), 'largest' or 'all'")
    opts = ExtractOptions(start=start, end=end, max_side=max_side, smooth_window=smooth, max_gap=max_gap)
    if person is not None:
        _extract_people(video, output, preview, opts, person, as_json)
        return
    bar = Progress("pose", as_json)
    track = api.extract(video, progress=bar, **dataclasses.asdict(opts))
    report = ExtractReport(**track.meta["report"])
    bar.finish()
    if preview is not None:
        pbar = Progress("preview", as_json)
        write_preview(video, track, preview, opts, progress=pbar)
        pbar.finish()
    track.save(output)
    warnings = list(track.meta["warnings"])
    err = sys.stderr
    for w in warnings:
        click.echo(f"Warning: {w}", err=True)
    if as_json:
        summary = {"event": "done", "output": str(output), "preview": str(preview) if preview else None}
        summary.update(report.to_dict())
        summary["seconds"] = round(report.seconds, 3)
        summary["warnings"] = warnings
        click.echo(json.dumps(summary))
    else:
        w, h = report.image_size
        fps_proc = report.frames_decoded / report.seconds if report.seconds > 0 else 0.0
        click.echo(
            f"Wrote {output}: {report.frames} frames at {report.fps:g} fps, {w}x{h} px; person detected in "
            f"{report.frames_detected}/{report.frames} frames ({fps_proc:.1f} frames/s)."
        )
        if preview is not None:
            click.echo(f"Wrote {preview}: preview with the skeleton and confidences.")
    err.flush()
    sys.stdout.flush()


def person_path(path: Path, number: int) -> Path:
    """``track.npz`` -> ``track.person2.npz``."""
    return path.with_name(f"{path.stem}.person{number}{path.suffix}")


def _extract_people(video: Path, output: Path, preview: Path | None, opts, person: str, as_json: bool) -> None:
    """``extract --person N|largest|all``: every person tracked, the chosen one(s) written."""
    from mocanet_anim.pose.extract import extract_people, select_people, write_preview  # noqa: PLC0415

    bar = Progress("pose", as_json)
    people = extract_people(video, opts, progress=bar)
    bar.finish()
    chosen = select_people(people, person if person in ("all", "largest") else int(person))
    written = []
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
        for w in track.meta["warnings"]:
            click.echo(f"Warning: person {number}: {w}", err=True)
        written.append((number, out, prev, report, track.meta["warnings"]))
    if as_json:
        summary = {"event": "done", "people_found": len(people), "people": []}
        for number, out, prev, report, warnings in written:
            item = {"person": number, "output": str(out), "preview": str(prev) if prev else None}
            item.update(report.to_dict())
            item["seconds"] = round(report.seconds, 3)
            item["warnings"] = warnings
            summary["people"].append(item)
        click.echo(json.dumps(summary))
    else:
        click.echo(f"Found {len(people)} person(s) in {video}.")
        for number, out, prev, report, _ in written:
            w, h = report.image_size
            click.echo(
                f"Wrote {out}: person {number}, {report.frames} frames at {report.fps:g} fps, {w}x{h} px; "
                f"detected in {report.frames_detected}/{report.frames} frames."
            )
            if prev is not None:
                click.echo(f"Wrote {prev}: preview of person {number}.")
    sys.stdout.flush()
