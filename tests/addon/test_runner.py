"""The pure-Python runner (no Blender): command line, JSON-lines protocol, errors, real child runs."""

from __future__ import annotations

import importlib.util
import os
import signal
import sys
import time
from pathlib import Path

import pytest

ADDON_DIR = Path(__file__).resolve().parents[2] / "addons" / "blender"


def _load_runner():
    spec = importlib.util.spec_from_file_location("mocanet_addon_runner", ADDON_DIR / "runner.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look the module up
    spec.loader.exec_module(mod)
    return mod


runner = _load_runner()


def test_export_command_has_every_option():
    args = runner.export_command(
        "/x/mocanet-anim",
        "in.mp4",
        "out.glb",
        "mixamo",
        model="m.safetensors",
        target_video="t.mp4",
        root_motion="ground",
        foot_lock=False,
        mesh=False,
        pose3d_weight=0.25,
    )
    assert args[:3] == ["/x/mocanet-anim", "export", "in.mp4"]
    for pair in (
        ["--rig", "mixamo"],
        ["-o", "out.glb"],
        ["--model", "m.safetensors"],
        ["--target-video", "t.mp4"],
        ["--root-motion", "ground"],
        ["--pose3d-weight", "0.25"],
    ):
        i = args.index(pair[0])
        assert args[i : i + 2] == pair
    assert "--json" in args and "--no-foot-lock" in args and "--no-mesh" in args
    plain = runner.export_command("mocanet-anim", "in.mp4", "out.glb", "smpl")
    assert "--no-foot-lock" not in plain and "--model" not in plain and "--target-video" not in plain
    assert "--preset" not in plain
    assert "--pose3d-weight" not in plain  # the CLI's default for the lift
    fbx = runner.export_command("mocanet-anim", "in.mp4", "out.fbx", "smpl", preset="blender")
    assert fbx[fbx.index("--preset") :][:2] == ["--preset", "blender"] and fbx[fbx.index("-o") + 1] == "out.fbx"
    with pytest.raises(ValueError, match="root motion"):
        runner.export_command("m", "a", "b", "mixamo", root_motion="sideways")
    with pytest.raises(ValueError, match="3D weight"):
        runner.export_command("m", "a", "b", "mixamo", pose3d_weight=1.5)


def test_output_path_per_format(tmp_path):
    assert runner.output_path(tmp_path, "walk", "GLB") == (tmp_path / "walk.glb", "")
    assert runner.output_path(tmp_path, "walk", "FBX") == (tmp_path / "walk.fbx", "blender")
    with pytest.raises(ValueError, match="GLB, FBX"):
        runner.output_path(tmp_path, "walk", "USD")


def test_parse_line_and_progress_never_go_backwards():
    assert runner.parse_line("Warning: something") is None
    assert runner.parse_line("{not json") is None
    assert runner.parse_line('{"event": "stage", "stage": "ik"}') == {"event": "stage", "stage": "ik"}
    p, msg = runner.progress_of({"event": "progress", "stage": "pose", "frame": 5, "total": 10}, 0.0)
    assert p == pytest.approx(runner.POSE_SHARE / 2) and msg == "Pose: frame 5 of 10"
    p2, _ = runner.progress_of({"event": "progress", "stage": "pose", "frame": 2, "total": 10}, p)
    assert p2 == p
    p3, _ = runner.progress_of({"event": "stage", "stage": "write"}, p2)
    assert p3 == pytest.approx(1.0)


def test_error_message_prefers_the_cli_line():
    lines = ['{"event": "progress"}', "Error: clip.mp4: not a video file", "trailing noise"]
    assert runner.error_message(lines, 1) == "Error: clip.mp4: not a video file"
    assert "SIGKILL" in runner.error_message(['{"event": "progress"}'], -signal.SIGKILL)
    assert runner.error_message(["boom"], 3) == "mocanet-anim exited with status 3: boom"


def test_find_executable(tmp_path, monkeypatch, cli_exe):
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(runner.CliNotFound, match="not found on PATH"):
        runner.find_executable("")
    with pytest.raises(runner.CliNotFound, match="not found at '/no/such/mocanet-anim'"):
        runner.find_executable("/no/such/mocanet-anim")
    exe = cli_exe
    assert runner.find_executable(str(exe)) == str(exe)
    assert runner.version_of(str(exe)).startswith("mocanet-anim, version ")


def test_real_cli_on_a_bad_video(tmp_path, bad_video, model_file, cli_exe):
    exe = str(cli_exe)
    job = runner.CliJob(
        runner.export_command(exe, bad_video, tmp_path / "o.glb", "mixamo", model=str(model_file)), tmp_path / "log.txt"
    ).start()
    st = job.wait(timeout=120)
    assert st.status == "failed"
    assert st.message.startswith("Error: ") and "not a video file" in st.message
    assert st.log_path == str(tmp_path / "log.txt")
    log = Path(st.log_path).read_text()
    assert log.startswith("$ " + exe) and st.message in log and "exit status 1" in log
    assert not (tmp_path / "o.glb").exists()


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="POSIX signals")
def test_real_cli_killed_and_cancelled(tmp_path, clip, model_file, cli_exe):
    exe = str(cli_exe)
    args = runner.export_command(exe, clip, tmp_path / "o.glb", "mixamo", model=str(model_file))
    job = runner.CliJob(args, tmp_path / "a.log").start()
    assert job.poll().status == "running"
    os.kill(job.proc.pid, signal.SIGKILL)
    st = job.wait(timeout=30)
    assert st.status == "failed" and "killed (SIGKILL)" in st.message
    job2 = runner.CliJob(args, tmp_path / "b.log").start()
    time.sleep(0.2)
    job2.cancel()
    st2 = job2.poll()
    assert st2.status == "cancelled" and job2.proc.returncode is not None
    assert not (tmp_path / "o.glb").exists()
