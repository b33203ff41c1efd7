"""How every command talks to the user: one convention for all of them.

* stdout: results — "Wrote PATH: what" lines (:func:`wrote`), summaries, and with ``--json`` one
  JSON object per result instead.
* stderr: progress (a bar on a terminal, JSON lines with ``--json``), ``Warning: ...`` lines and
  ``Error: ...`` lines.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import IO, Any

import click

from mocanet_anim.export_job import json_default


def wrote(path: str | Path, what: str) -> None:
    """Say that ``path`` was written (stdout)."""
    click.echo(f"Wrote {path}: {what}")


def warn(message: str) -> None:
    """A ``Warning: ...`` line on stderr."""
    click.echo(f"Warning: {message}", err=True)


def echo_json(obj: Any) -> None:
    """One JSON object on stdout."""
    click.echo(json.dumps(obj, default=json_default))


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
