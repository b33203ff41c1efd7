"""SIGINT and SIGTERM during a real ``mocanet-anim export`` with ``--preview`` and ``--report``
onto existing files (issue #20): every existing file byte-identical afterwards, no temporary file
left, exit status 130 / 143.

The moments: 0.5 s (start-up), 1.5 s (the model and the pose), and while the preview is being
encoded (its staged file has appeared).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

EXE = Path(sys.executable).with_name("mocanet-anim")


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else b"<dir>") for p in sorted(folder.rglob("*"))
    }


def _preview_started(folder: Path) -> bool:
    return any(folder.glob(".mocanet-stage-*/walk.preview.mp4"))


@pytest.mark.skipif(not EXE.exists() or os.name != "posix", reason="needs the installed console script on POSIX")
@pytest.mark.parametrize(
    ("signum", "moment"),
    [
        (signal.SIGINT, 0.5),
        (signal.SIGTERM, 0.5),
        (signal.SIGINT, 1.5),
        (signal.SIGTERM, 1.5),
        (signal.SIGINT, "preview"),
        (signal.SIGTERM, "preview"),
    ],
    ids=lambda v: getattr(v, "name", str(v)),
)
def test_a_signal_during_export_leaves_every_existing_file_as_it_was(tmp_path, walk_video, model_file, signum, moment):
    video, _ = walk_video
    work = tmp_path / "work"
    work.mkdir()
    shutil.copy(video, work / "walk.mp4")
    out, preview, report = work / "walk.glb", work / "walk.preview.mp4", work / "walk.json"
    out.write_bytes(b"the user's finished animation")
    preview.write_bytes(b"an older preview")
    report.write_text('{"old": true}\n')
    before = _snapshot(work)
    args = [str(EXE), "export", str(work / "walk.mp4"), "--rig", "mixamo", "-o", str(out), "--model", str(model_file)]
    args += ["--preview", str(preview), "--report", str(report)]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        if moment == "preview":
            deadline = time.monotonic() + 240
            while not _preview_started(work) and proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.02)
            assert proc.poll() is None, "the export ended before its preview was encoded"
            assert _preview_started(work)
        else:
            time.sleep(float(moment))
            assert proc.poll() is None, "the export ended before the signal"
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 128 + signum, err
    assert "Traceback" not in err and "Internal error" not in err
    assert _snapshot(work) == before, "an existing file changed or a temporary file remained"


@pytest.mark.skipif(not EXE.exists() or os.name != "posix", reason="needs the installed console script on POSIX")
def test_the_command_ends_with_its_status_its_whole_output_and_its_file(tmp_path, walk_track):
    """The console script skips the interpreter's teardown once a command is done: its exit status,
    everything it printed and the file it wrote are all there, success or failure."""
    out = tmp_path / "squat.glb"
    proc = subprocess.run(
        [str(EXE), "export", str(walk_track), "--rig", "mixamo", "-o", str(out), "--json"],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    done = json.loads(proc.stdout.strip().splitlines()[-1])
    assert done["event"] == "done" and done["frames"] == 70 and Path(done["output"]) == out
    assert done["quality"]["checks"]["read_back"] == "ok"
    assert out.is_file() and not list(tmp_path.glob(".mocanet-stage-*"))
    bad = subprocess.run(
        [str(EXE), "export", str(tmp_path / "none.mp4"), "--rig", "mixamo", "-o", str(tmp_path / "n.glb")],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert bad.returncode == 1 and bad.stdout == ""
    lines = bad.stderr.strip().splitlines()
    assert len(lines) == 1 and "file not found" in lines[0], bad.stderr
