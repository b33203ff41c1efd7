"""Run ``mocanet-anim export --json`` as a child process and follow its progress.

Pure Python (standard library only, no ``bpy``), so it is testable without Blender and never
blocks Blender's main thread: two daemon threads read the child's pipes; the main thread calls
:meth:`CliJob.poll` (from a timer) and gets a :class:`JobState` back.

Protocol of the child (``mocanet-anim export ... --json``):

* stderr: one JSON object per line starting with ``{`` (``{"event": "progress", "stage": "pose",
  "frame": i, "total": n, ...}`` during pose extraction, ``{"event": "stage", "stage": name,
  "seconds": s}`` after each later stage); other lines are human messages, an error being one
  ``Error: ...`` line (or ``Internal error: ...``) followed by a non-zero exit status.
* stdout: a JSON summary ``{"event": "done", "output": path, "files": [...], "frames": n,
  "fps": f, ...}``.

Every stderr line is also written to a log file, whose path goes into every error message.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

EXECUTABLE = "mocanet-anim"
ROOT_MOTIONS = ("full", "in-place", "ground")

#: the files the add-on can have the CLI write: format -> (extension, ``--preset``, empty for none).
#: glTF is metres and +Y up by its specification, and Blender's glTF importer turns it to Z up, so
#: GLB needs no preset. FBX carries its own axes and units: the ``blender`` preset writes Z up and
#: metres, so Blender's FBX importer gives the armature the GLB path gives (no rotation on the
#: object, scale 1) and adds no root bone (the hips carry the motion, as in the GLB file).
OUTPUT_FORMATS: dict[str, tuple[str, str]] = {"GLB": (".glb", ""), "FBX": (".fbx", "blender")}

#: share of the progress bar for each stage after pose extraction (pose takes the rest).
STAGE_WEIGHTS: dict[str, float] = {"model": 0.04, "world": 0.02, "feet+smooth": 0.02, "ik": 0.04, "write": 0.08}
POSE_SHARE = 1.0 - sum(STAGE_WEIGHTS.values())


class CliNotFound(Exception):
    """The ``mocanet-anim`` executable could not be found."""


def find_executable(configured: str = "") -> str:
    """The path of the ``mocanet-anim`` executable.

    Args:
        configured: the path set in the add-on preferences; empty means "search PATH".

    Raises:
        CliNotFound: with a message saying what to do.
    """
    if configured:
        p = Path(os.path.expanduser(configured))
        if p.is_file() and os.access(p, os.X_OK):
            return str(p)
        found = shutil.which(configured)
        if found:
            return found
        raise CliNotFound(
            f"mocanet-anim not found at '{configured}': fix the path in Preferences > Add-ons > "
            "Motion from Video, or clear it to search PATH"
        )
    found = shutil.which(EXECUTABLE)
    if found is None:
        raise CliNotFound(
            "mocanet-anim not found on PATH: install it (pip install mocanet-anim) and set the path of "
            "its executable in Preferences > Add-ons > Motion from Video"
        )
    return found


def export_command(
    executable: str,
    video: str | os.PathLike[str],
    output: str | os.PathLike[str],
    rig: str,
    *,
    model: str = "",
    target_video: str = "",
    root_motion: str = "full",
    foot_lock: bool = True,
    mesh: bool = True,
    pose3d_weight: float | None = None,
    preset: str = "",
) -> list[str]:
    """The argument list of one ``mocanet-anim export`` run (JSON progress on).

    ``pose3d_weight`` is passed as ``--pose3d-weight`` when given (None: the CLI's default for the
    lift), ``preset`` as ``--preset`` (see :data:`OUTPUT_FORMATS`).
    """
    if root_motion not in ROOT_MOTIONS:
        raise ValueError(f"root motion must be one of {', '.join(ROOT_MOTIONS)}, got {root_motion!r}")
    if pose3d_weight is not None and not 0.0 <= pose3d_weight <= 1.0:
        raise ValueError(f"the MediaPipe 3D weight must be between 0 and 1, got {pose3d_weight}")
    args = [
        executable,
        "export",
        str(video),
        "--rig",
        rig,
        "-o",
        str(output),
        "--root-motion",
        root_motion,
        "--json",
    ]
    if pose3d_weight is not None:
        args += ["--pose3d-weight", f"{pose3d_weight:g}"]
    if model:
        args += ["--model", str(model)]
    if target_video:
        args += ["--target-video", str(target_video)]
    if not foot_lock:
        args.append("--no-foot-lock")
    if not mesh:
        args.append("--no-mesh")
    if preset:
        args += ["--preset", preset]
    return args


def output_path(folder: str | os.PathLike[str], stem: str, fmt: str) -> tuple[Path, str]:
    """Where the CLI writes the animation for ``fmt`` (a key of :data:`OUTPUT_FORMATS`), and its preset."""
    if fmt not in OUTPUT_FORMATS:
        raise ValueError(f"output format must be one of {', '.join(OUTPUT_FORMATS)}, got {fmt!r}")
    ext, preset = OUTPUT_FORMATS[fmt]
    return Path(folder) / f"{stem}{ext}", preset


def version_of(executable: str, timeout: float = 30.0) -> str:
    """``mocanet-anim --version`` as one line (raises ``OSError`` or ``RuntimeError`` on failure)."""
    proc = subprocess.run([executable, "--version"], capture_output=True, text=True, timeout=timeout, **_popen_flags())
    text = (proc.stdout or proc.stderr).strip().splitlines()
    if proc.returncode != 0 or not text:
        raise RuntimeError(
            f"'{executable} --version' failed with exit status {proc.returncode}: {' '.join(text)[:200]}"
        )
    return text[0]


@dataclass
class JobState:
    """What the job is doing now.

    Attributes:
        status: ``"running"``, ``"done"``, ``"failed"`` or ``"cancelled"``.
        progress: 0..1 for the progress bar.
        message: one line for the status bar (stage and frame while running, the error when failed).
        result: the CLI's JSON summary once done.
        log_path: the log file of the child's stderr.
    """

    status: str
    progress: float
    message: str
    result: dict[str, Any] | None = None
    log_path: str = ""

    @property
    def finished(self) -> bool:
        return self.status != "running"


def parse_line(line: str) -> dict[str, Any] | None:
    """The JSON object on one stderr line, or None for a human message."""
    s = line.strip()
    if not s.startswith("{"):
        return None
    try:
        obj = json.loads(s)
    except ValueError:
        return None
    return obj if isinstance(obj, dict) else None


def progress_of(event: dict[str, Any], current: float) -> tuple[float, str]:
    """(progress 0..1, status text) after one progress or stage event; never goes backwards."""
    kind = event.get("event")
    stage = str(event.get("stage", ""))
    if kind == "progress" and stage == "pose":
        frame, total = event.get("frame"), event.get("total")
        if isinstance(frame, (int, float)) and isinstance(total, (int, float)) and total > 0:
            p = POSE_SHARE * min(max(frame / total, 0.0), 1.0)
            return max(current, p), f"Pose: frame {int(frame)} of {int(total)}"
        return current, "Pose"
    if kind == "stage":
        if stage == "pose":
            return max(current, POSE_SHARE), "Pose done"
        if stage in STAGE_WEIGHTS:
            done = POSE_SHARE
            for name, w in STAGE_WEIGHTS.items():
                done += w
                if name == stage:
                    break
            return max(current, min(done, 1.0)), f"{stage} done"
        return current, f"{stage} done"
    return current, ""


def error_message(stderr_lines: Sequence[str], returncode: int | None) -> str:
    """The CLI's own error (its ``Error: ...`` line), or a description of how it ended."""
    for line in reversed(stderr_lines):
        s = line.strip()
        if s.startswith(("Error:", "Internal error:")):
            return s
    if returncode is not None and returncode < 0:
        try:
            name = signal.Signals(-returncode).name
        except ValueError:
            name = f"signal {-returncode}"
        return f"mocanet-anim was killed ({name}) before it finished"
    human = [ln.strip() for ln in stderr_lines if ln.strip() and parse_line(ln) is None]
    tail = f": {human[-1]}" if human else ""
    return f"mocanet-anim exited with status {returncode}{tail}"


def _popen_flags() -> dict[str, Any]:
    if sys.platform == "win32":
        return {"creationflags": getattr(subprocess, "CREATE_NO_WINDOW", 0)}
    return {}


@dataclass
class CliJob:
    """One running ``mocanet-anim`` child process.

    Args:
        args: the full argument list (``export_command(...)``).
        log_path: file that receives the command line and every stderr line.
        env: environment of the child (default: this process's).
    """

    args: list[str]
    log_path: Path
    env: dict[str, str] | None = None
    proc: subprocess.Popen[str] | None = field(default=None, init=False)
    stderr_lines: list[str] = field(default_factory=list, init=False)
    stdout_text: list[str] = field(default_factory=list, init=False)
    _events: list[dict[str, Any]] = field(default_factory=list, init=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, init=False)
    _threads: list[threading.Thread] = field(default_factory=list, init=False)
    _progress: float = field(default=0.0, init=False)
    _message: str = field(default="Starting mocanet-anim", init=False)
    _cancelled: bool = field(default=False, init=False)
    _final: JobState | None = field(default=None, init=False)
    started: float = field(default=0.0, init=False)

    def start(self) -> CliJob:
        """Start the child; raises ``OSError`` if it cannot be started."""
        self.log_path = Path(self.log_path)
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self._log = open(self.log_path, "w", encoding="utf-8")  # noqa: SIM115 - closed when the job ends
        self._log.write("$ " + " ".join(_quote(a) for a in self.args) + "\n")
        self._log.flush()
        env = dict(os.environ if self.env is None else self.env)
        env.setdefault("PYTHONUNBUFFERED", "1")
        try:
            self.proc = subprocess.Popen(
                self.args,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
                encoding="utf-8",
                errors="replace",
                bufsize=1,
                env=env,
                **_popen_flags(),
            )
        except OSError as exc:
            self._log.write(f"could not start: {exc}\n")
            self._log.close()
            raise
        self.started = time.monotonic()
        for target, stream in ((self._read_stderr, self.proc.stderr), (self._read_stdout, self.proc.stdout)):
            t = threading.Thread(target=target, args=(stream,), daemon=True)
            t.start()
            self._threads.append(t)
        return self

    def _read_stderr(self, stream: Any) -> None:
        for line in stream:
            with self._lock:
                self.stderr_lines.append(line.rstrip("\n"))
                self._log.write(line if line.endswith("\n") else line + "\n")
                self._log.flush()
                ev = parse_line(line)
                if ev is not None:
                    self._events.append(ev)
        stream.close()

    def _read_stdout(self, stream: Any) -> None:
        for line in stream:
            with self._lock:
                self.stdout_text.append(line)
        stream.close()

    def cancel(self) -> None:
        """Stop the child (terminate, then kill after 2 s)."""
        self._cancelled = True
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()

    def poll(self) -> JobState:
        """The current state; never blocks for long (at most a short join once the child exited)."""
        if self._final is not None:
            return self._final
        assert self.proc is not None, "start() first"
        with self._lock:
            events, self._events = self._events, []
        for ev in events:
            self._progress, msg = progress_of(ev, self._progress)
            if msg:
                self._message = msg
        rc = self.proc.poll()
        if rc is None:
            return JobState("running", self._progress, self._message, log_path=str(self.log_path))
        for t in self._threads:
            t.join(timeout=5.0)
        self._final = self._finish(rc)
        return self._final

    def wait(self, timeout: float | None = None, interval: float = 0.05) -> JobState:
        """Poll until the job ends (for scripts and tests)."""
        t_end = None if timeout is None else time.monotonic() + timeout
        while True:
            st = self.poll()
            if st.finished:
                return st
            if t_end is not None and time.monotonic() > t_end:
                return st
            time.sleep(interval)

    def _finish(self, rc: int) -> JobState:
        log = str(self.log_path)
        try:
            self._log.write(f"exit status {rc}\n")
            self._log.close()
        except (OSError, ValueError):
            pass
        if self._cancelled:
            return JobState("cancelled", self._progress, "Cancelled", log_path=log)
        if rc == 0:
            summary = None
            for line in "".join(self.stdout_text).splitlines():
                ev = parse_line(line)
                if ev is not None and ev.get("event") == "done":
                    summary = ev
            if summary is not None:
                return JobState("done", 1.0, "Done", result=summary, log_path=log)
            return JobState(
                "failed", self._progress, "mocanet-anim finished without a JSON summary on stdout", log_path=log
            )
        return JobState("failed", self._progress, error_message(self.stderr_lines, rc), log_path=log)


def _quote(arg: str) -> str:
    return f'"{arg}"' if (" " in arg or not arg) else arg
