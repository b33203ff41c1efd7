"""``mocanet-anim extract`` end to end, on clips rendered at test time, and its bad-input cases."""

from __future__ import annotations

import json

import numpy as np
import pytest

from _helpers import assert_clean_error, invoke, no_new_files
from mocanet_anim import render, skeleton
from mocanet_anim.pose import video
from mocanet_anim.types import PoseTrack2D


def _files(folder) -> set[str]:
    return {p.name for p in folder.iterdir()}


def test_extract_writes_track_and_preview(tmp_path, cli_runner, walk_clip, kit):
    out, prev = tmp_path / "track.npz", tmp_path / "track.mp4"
    res = invoke(cli_runner, ["extract", walk_clip.path, "-o", out, "--preview", prev])
    assert "40/40 frames" in res.stdout
    track = PoseTrack2D.load(out)
    assert track.keypoints.shape == (kit.FRAMES, 15, 2) and track.image_size == (kit.SIZE, kit.SIZE)
    assert track.fps == pytest.approx(kit.FPS)
    err = kit.median_error(track, walk_clip.truth)
    assert np.all(err < 0.05 * skeleton.height(walk_clip.truth.keypoints)), err
    assert np.median(track.confidence) > 0.5 and track.confidence.min() > 0
    info = video.probe(prev)
    assert info.size == (kit.SIZE, kit.SIZE) and info.expected_frames == kit.FRAMES
    assert sum(1 for _ in video.iter_frames(info)) == kit.FRAMES
    assert _files(tmp_path) == {"track.npz", "track.mp4"}  # no temporary file left


def test_json_summary_on_stdout_progress_on_stderr(tmp_path, cli_runner, walk_clip, kit):
    out = tmp_path / "t.npz"
    res = invoke(cli_runner, ["extract", walk_clip.path, "-o", out, "--json", "--preview", tmp_path / "p.mp4"])
    summary = json.loads(res.stdout)
    assert summary["event"] == "done" and summary["frames"] == kit.FRAMES and summary["frames_detected"] == kit.FRAMES
    assert summary["gaps"] == [] and summary["jumps"] == [] and summary["truncated"] is False
    assert summary["output"] == str(out) and summary["warnings"] == []
    lines = [json.loads(ln) for ln in res.stderr.splitlines() if ln.strip()]
    assert lines and all(m["event"] == "progress" for m in lines)
    for stage in ("pose", "preview"):
        last = [m for m in lines if m["stage"] == stage][-1]
        assert last["frame"] == last["total"] == kit.FRAMES and last["eta_s"] == 0 and last["fps"] > 0


def test_start_end_trim(tmp_path, cli_runner, walk_clip, kit):
    out = tmp_path / "t.npz"
    invoke(cli_runner, ["extract", walk_clip.path, "-o", out, "--start", "0.5", "--end", "1.0"])
    track = PoseTrack2D.load(out)
    assert track.num_frames == 15
    truth = walk_clip.truth.keypoints[15:30]
    err = np.median(np.linalg.norm(track.keypoints - truth, axis=-1), axis=0)
    assert np.all(err < 0.05 * skeleton.height(truth)), err


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["--start", "5"], "past the end"),
        (["--start", "1.0", "--end", "0.5"], "must be after"),
        (["--preview", "p.gif"], "mp4"),
    ],
)
def test_bad_options(tmp_path, cli_runner, walk_clip, args, fragment, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = invoke(cli_runner, ["extract", walk_clip.path, "-o", "t.npz", *args], exit_code=1)
    assert_clean_error(res, fragment)
    no_new_files(tmp_path, set())


def test_output_folder_missing(tmp_path, cli_runner, walk_clip):
    res = invoke(cli_runner, ["extract", walk_clip.path, "-o", tmp_path / "nope" / "t.npz"], exit_code=1)
    assert_clean_error(res, "does not exist")


@pytest.mark.parametrize(
    "name, content, fragment",
    [
        ("missing.mp4", None, "not found"),
        ("empty.mp4", b"", "empty"),
        ("notes.mp4", b"Shopping list: eggs, milk, bread.\n" * 30, "not a video"),
    ],
)
def test_unreadable_inputs(tmp_path, cli_runner, name, content, fragment):
    src = tmp_path / name
    if content is not None:
        src.write_bytes(content)
    before = _files(tmp_path)
    res = invoke(cli_runner, ["extract", src, "-o", tmp_path / "t.npz", "--preview", tmp_path / "t.mp4"], exit_code=1)
    assert_clean_error(res, fragment, name)
    no_new_files(tmp_path, before)


def test_cut_mid_stream_uses_frames_before_the_cut(tmp_path, cli_runner, walk_clip, kit):
    data = walk_clip.path.read_bytes()
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: int(len(data) * 0.55)])
    res = invoke(cli_runner, ["extract", cut, "-o", tmp_path / "t.npz", "--json"])
    summary = json.loads(res.stdout)
    assert summary["truncated"] is True and 5 <= summary["frames"] < kit.FRAMES
    assert any("ends early" in w for w in summary["warnings"])
    assert "Warning: the video ends early" in res.stderr
    track = PoseTrack2D.load(tmp_path / "t.npz")
    n = track.num_frames
    err = np.median(np.linalg.norm(track.keypoints - walk_clip.truth.keypoints[:n], axis=-1), axis=0)
    assert np.all(err < 0.05 * skeleton.height(walk_clip.truth.keypoints)), err


def test_nobody_in_the_video(tmp_path, cli_runner, kit):
    cam = render.Camera(kit.SIZE, kit.SIZE)
    empty = kit.write_frames(tmp_path / "room.mp4", [render.background(cam)] * 20)
    (tmp_path / "t.npz").write_bytes(b"the user's old file")
    before = _files(tmp_path)
    res = invoke(cli_runner, ["extract", empty, "-o", tmp_path / "t.npz", "--preview", tmp_path / "p.mp4"], exit_code=1)
    assert_clean_error(res, "nobody was detected", "20 frames")
    no_new_files(tmp_path, before)
    assert (tmp_path / "t.npz").read_bytes() == b"the user's old file"  # not overwritten


def test_person_leaves_the_frame(tmp_path, cli_runner, walk_clip, kit):
    """Frames 12-29 show the empty room: the gap is reported, filled with confidence 0, the track written."""
    cam = render.Camera(kit.SIZE, kit.SIZE, yaw=20.0)
    frames = list(walk_clip.frames)
    room = render.background(cam)
    for k in range(12, 30):
        frames[k] = room
    clip = kit.write_frames(tmp_path / "leaves.mp4", frames)
    res = invoke(cli_runner, ["extract", clip, "-o", tmp_path / "t.npz", "--json"])
    summary = json.loads(res.stdout)
    assert len(summary["gaps"]) == 1
    s, e = summary["gaps"][0]
    assert abs(s - 12) <= 1 and abs(e - 29) <= 1
    assert any("nobody detected in frames" in w for w in summary["warnings"])
    track = PoseTrack2D.load(tmp_path / "t.npz")
    assert track.num_frames == kit.FRAMES
    assert np.all(track.confidence[s : e + 1] == 0) and np.all(track.confidence[:10] > 0)
    seen = np.r_[0:10, 32:40]
    err = np.median(np.linalg.norm(track.keypoints[seen] - walk_clip.truth.keypoints[seen], axis=-1), axis=0)
    assert np.all(err < 0.05 * skeleton.height(walk_clip.truth.keypoints)), err


def test_one_frame_video(tmp_path, cli_runner, walk_clip, kit):
    clip = kit.write_frames(tmp_path / "one.mp4", walk_clip.frames[:1])
    res = invoke(cli_runner, ["extract", clip, "-o", tmp_path / "t.npz", "--preview", tmp_path / "p.mp4"])
    assert "1/1 frames" in res.stdout
    track = PoseTrack2D.load(tmp_path / "t.npz")
    assert track.num_frames == 1
    err = np.linalg.norm(track.keypoints[0] - walk_clip.truth.keypoints[0], axis=-1)
    assert np.median(err) < 0.05 * skeleton.height(walk_clip.truth.keypoints)


@pytest.mark.parametrize("rotation", [0, 90])
def test_portrait_and_rotated(tmp_path, cli_runner, kit, rotation):
    motion = render.synthetic_motion("walk", 24, kit.FPS)
    cam = render.fit_camera(motion.joints, 240, 400, yaw=-15.0)
    clip = kit.render_clip(tmp_path / "portrait.mp4", motion, cam)
    path = clip.path
    if rotation:
        stored = kit.write_frames(
            tmp_path / "stored.mp4", [np.ascontiguousarray(np.rot90(f, k=-1)) for f in clip.frames]
        )
        path = tmp_path / "rotated.mp4"
        kit.ffmpeg("-display_rotation", str(rotation), "-i", str(stored), "-c", "copy", str(path))
    res = invoke(cli_runner, ["extract", path, "-o", tmp_path / "t.npz", "--json"])
    summary = json.loads(res.stdout)
    assert summary["rotation"] == rotation and summary["image_size"] == [240, 400]
    track = PoseTrack2D.load(tmp_path / "t.npz")
    assert track.image_size == (240, 400) and summary["frames_detected"] == 24
    err = kit.median_error(track, clip.truth)
    assert np.all(err < 0.05 * skeleton.height(clip.truth.keypoints)), err


def test_identity_jump_is_reported(tmp_path, cli_runner, kit):
    """The tracked person vanishes and a smaller one appears elsewhere in the very next frame."""
    a = render.synthetic_motion("walk", 20, kit.FPS)
    b = render.synthetic_motion("wave", 20, kit.FPS, stature=0.6)
    b.joints[..., 0] += 1.1  # to the character's left
    both = np.concatenate([a.joints, b.joints])
    cam = render.fit_camera(both, 400, 300, yaw=0.0, fill=0.9)
    clip = kit.write_frames(tmp_path / "swap.mp4", render.render_frames(both, cam))
    res = invoke(cli_runner, ["extract", clip, "-o", tmp_path / "t.npz", "--json"])
    summary = json.loads(res.stdout)
    jumps = [j["frame"] for j in summary["jumps"]]
    assert len(jumps) == 1 and jumps[0] in (20, 21), summary  # the tracker may need a frame to re-detect
    assert summary["jumps"][0]["size_ratio"] < 0.8
    assert any(f"tracking jumped at frame {jumps[0]}" in w for w in summary["warnings"])


def test_variable_frame_rate_track_is_on_the_regular_grid(tmp_path, cli_runner, walk_clip, kit):
    """Every third frame dropped with timestamps kept: the track still has one pose per 1/30 s."""
    vfr = tmp_path / "vfr.mp4"
    kit.ffmpeg(
        "-i",
        str(walk_clip.path),
        "-vf",
        "select='not(eq(mod(n\\,3)\\,2))'",
        "-fps_mode",
        "vfr",
        "-c:v",
        "libx264",
        str(vfr),
    )
    res = invoke(cli_runner, ["extract", vfr, "-o", tmp_path / "t.npz", "--json"])
    summary = json.loads(res.stdout)
    assert summary["frames_decoded"] == 27 and summary["frames"] in (kit.FRAMES - 1, kit.FRAMES)
    track = PoseTrack2D.load(tmp_path / "t.npz")
    n = track.num_frames
    err = np.median(np.linalg.norm(track.keypoints - walk_clip.truth.keypoints[:n], axis=-1), axis=0)
    assert np.all(err < 0.05 * skeleton.height(walk_clip.truth.keypoints)), err
