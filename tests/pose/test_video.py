"""Streaming decode: sizes, timestamps, rotation metadata, variable frame rate, cut files, 4K."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from mocanet_anim import render
from mocanet_anim.errors import InputError
from mocanet_anim.pose import video


def test_probe_and_iter_frames(walk_clip, kit):
    info = video.probe(walk_clip.path)
    assert info.size == (kit.SIZE, kit.SIZE) and info.fps == pytest.approx(kit.FPS) and info.rotation == 0
    assert info.expected_frames == kit.FRAMES
    stats = video.DecodeStats()
    frames = list(video.iter_frames(info, stats=stats))
    assert len(frames) == kit.FRAMES and not stats.truncated
    assert np.allclose([f.time for f in frames], np.arange(kit.FRAMES) / kit.FPS, atol=1e-3)
    assert frames[0].image.shape == (kit.SIZE, kit.SIZE, 3) and frames[0].image.dtype == np.uint8
    # what was rendered is what is decoded (H.264 is lossy: compare means)
    assert np.abs(frames[7].image.astype(float) - walk_clip.frames[7]).mean() < 4.0


def test_trim_by_seconds(walk_clip):
    info = video.probe(walk_clip.path)
    frames = list(video.iter_frames(info, start=0.5, end=1.0))
    assert len(frames) == 15
    assert frames[0].time == pytest.approx(0.0, abs=1e-3)
    assert np.abs(frames[0].image.astype(float) - walk_clip.frames[15]).mean() < 4.0


@pytest.mark.parametrize("rotation", [90, 270])
def test_rotation_metadata_is_honoured(tmp_path, kit, rotation):
    """A portrait clip stored landscape with a display rotation decodes upright, portrait."""
    motion = render.synthetic_motion("stand", 6, kit.FPS)
    cam = render.fit_camera(motion.joints, 192, 320)
    upright = list(render.render_frames(motion, cam))
    # stored = displayed turned the other way (the player turns it back by `rotation`, counter-clockwise)
    stored = [np.ascontiguousarray(np.rot90(f, k=-rotation // 90)) for f in upright]
    plain = kit.write_frames(tmp_path / "stored.mp4", stored)
    rotated = tmp_path / "rotated.mp4"
    kit.ffmpeg("-display_rotation", str(rotation), "-i", str(plain), "-c", "copy", str(rotated))
    info = video.probe(rotated)
    assert info.rotation == rotation and info.coded_size == (320, 192) and info.size == (192, 320)
    first = next(video.iter_frames(info))
    assert first.image.shape == (320, 192, 3)
    assert np.abs(first.image.astype(float) - upright[0]).mean() < 4.0


def test_variable_frame_rate_uses_timestamps(tmp_path, walk_clip, kit):
    """Every third frame dropped, timestamps kept: times show the holes."""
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
    info = video.probe(vfr)
    times = np.array([f.time for f in video.iter_frames(info)])
    kept = np.array([n for n in range(kit.FRAMES) if n % 3 != 2])
    assert len(times) == len(kept)
    assert np.allclose(times, kept / kit.FPS, atol=2e-3)


def test_cut_file_keeps_frames_before_the_cut(tmp_path, walk_clip):
    data = walk_clip.path.read_bytes()
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: int(len(data) * 0.55)])
    info = video.probe(cut)
    stats = video.DecodeStats()
    n = sum(1 for _ in video.iter_frames(info, stats=stats))
    assert 5 <= n < 40 and stats.truncated, (n, stats.truncated, stats.problem, stats.log[-5:])


@pytest.mark.parametrize(
    "content, fragment",
    [(None, "not found"), (b"", "empty"), (b"this is a text file, not a video\n" * 20, "not a video")],
)
def test_probe_rejects_non_videos(tmp_path, content, fragment):
    path = tmp_path / "clip.mp4"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(InputError, match=fragment):
        video.probe(path)


def test_4k_decodes_with_bounded_memory(tmp_path, kit):
    """A 3840x2160 clip goes through the whole extract command in a child process under 1 GB peak RSS."""
    motion = render.synthetic_motion("wave", 6, kit.FPS)
    cam = render.fit_camera(motion.joints, 3840, 2160)
    clip = kit.write_frames(tmp_path / "uhd.mp4", render.render_frames(motion, cam))
    out = tmp_path / "uhd.npz"
    code = (
        "import resource, sys\n"
        "from mocanet_anim.cli import main\n"
        "try:\n"
        f"    main(['extract', {str(clip)!r}, '-o', {str(out)!r}, '--json'])\n"
        "except SystemExit as e:\n"
        "    rc = e.code\n"
        # VmHWM is this process's own peak; ru_maxrss would carry the forking parent's peak over exec
        "self_kb = int([l for l in open('/proc/self/status') if l.startswith('VmHWM')][0].split()[1])\n"
        "kids_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss\n"
        "print('RSS', self_kb, kids_kb, file=sys.stderr)\n"
        "sys.exit(rc)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env={**os.environ})
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["image_size"] == [3840, 2160] and summary["frames_detected"] == 6
    assert summary["processed_size"] == [1920, 1080]
    from mocanet_anim import skeleton
    from mocanet_anim.types import PoseTrack2D

    truth = render.project(motion, cam)
    err = np.median(np.linalg.norm(PoseTrack2D.load(out).keypoints - truth, axis=-1), axis=0)
    assert np.all(err < 0.08 * skeleton.height(truth)), err  # full 4K pixels (a wrong scale would be off by half)
    rss = [ln for ln in proc.stderr.splitlines() if ln.startswith("RSS")][-1].split()
    self_mb, ffmpeg_mb = int(rss[1]) / 1024, int(rss[2]) / 1024
    assert self_mb < 1024 and ffmpeg_mb < 1024, (self_mb, ffmpeg_mb)


def test_frames_decoded_for_display_match_the_pose_frames(walk_clip, kit):
    """``yuv420=True, for_display=True`` (the preview's cheap decode) gives the same pictures and
    times as the RGB frames the pose model is given, once converted with OpenCV."""
    import cv2

    info = video.probe(walk_clip.path)
    rgb = list(video.iter_frames(info, max_side=160))
    yuv = list(video.iter_frames(info, max_side=160, yuv420=True, for_display=True))
    assert len(yuv) == len(rgb) == kit.FRAMES
    assert yuv[0].image.shape == (240, 160) and yuv[0].image.dtype == np.uint8
    assert np.allclose([f.time for f in yuv], [f.time for f in rgb])
    for a, b in zip(yuv[::7], rgb[::7]):
        shown = cv2.cvtColor(a.image, cv2.COLOR_YUV2RGB_I420).astype(float)
        assert shown.shape == b.image.shape and np.abs(shown - b.image).mean() < 3.0


def test_probe_answers_again_once_the_file_changes(tmp_path, kit):
    """``probe`` keeps its answer for an unchanged file only: a video written anew at the same path
    (another size, rate and length) is probed again."""
    path = tmp_path / "clip.mp4"
    kit.write_frames(path, [np.full((64, 96, 3), 90, np.uint8)] * 10, fps=10.0)
    first = video.probe(path)
    assert video.probe(path) is first  # unchanged: the kept answer
    kit.write_frames(path, [np.full((48, 32, 3), 90, np.uint8)] * 30, fps=30.0)
    again = video.probe(path)
    assert (first.size, first.fps) == ((96, 64), 10.0) and (again.size, again.fps) == ((32, 48), 30.0)
    path.unlink()
    with pytest.raises(InputError, match="file not found"):
        video.probe(path)


def test_the_checked_ffmpeg_is_remembered_until_it_changes(tmp_path, monkeypatch):
    """imageio-ffmpeg runs ``ffmpeg -version`` to check its binary in every process; the checked path
    is kept in the cache and trusted while the binary's size and time are unchanged."""
    import imageio_ffmpeg

    monkeypatch.setenv("MOCANET_CACHE", str(tmp_path))
    monkeypatch.delenv("IMAGEIO_FFMPEG_EXE", raising=False)
    monkeypatch.setattr(video, "_FFMPEG", [])
    exe = video.ffmpeg_exe()
    assert exe == imageio_ffmpeg.get_ffmpeg_exe()
    kept = json.loads((tmp_path / "ffmpeg.json").read_text())
    assert kept["exe"] == exe and kept["size"] == os.stat(exe).st_size
    calls = []
    real = imageio_ffmpeg.get_ffmpeg_exe

    def counted():
        calls.append(1)
        return real()

    monkeypatch.setattr(imageio_ffmpeg, "get_ffmpeg_exe", counted)
    monkeypatch.setattr(video, "_FFMPEG", [])  # a new process
    assert video.ffmpeg_exe() == exe and not calls  # from the cache
    (tmp_path / "ffmpeg.json").write_text(json.dumps({**kept, "size": kept["size"] + 1}))  # the binary changed
    monkeypatch.setattr(video, "_FFMPEG", [])
    assert video.ffmpeg_exe() == exe and calls == [1]  # checked again, and kept again
    assert json.loads((tmp_path / "ffmpeg.json").read_text()) == kept
    subprocess.run([exe, "-version"], check=True, capture_output=True)
