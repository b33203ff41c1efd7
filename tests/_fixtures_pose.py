"""Fixtures of the pose tests: small clips rendered at test time from 3D joints."""

from __future__ import annotations

import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from mocanet_anim import render
from mocanet_anim.pose.preview import write_mp4
from mocanet_anim.pose.video import ffmpeg_exe
from mocanet_anim.types import PoseTrack2D

SIZE = 320
FRAMES = 40
FPS = 30.0


@dataclass
class Clip:
    """A rendered clip and the true 2D joints of its figure."""

    path: Path
    truth: PoseTrack2D
    frames: list[np.ndarray] | None = None


def ffmpeg(*args: str) -> None:
    """Run the bundled ffmpeg quietly; fail the test with its message on error."""
    proc = subprocess.run(
        [ffmpeg_exe(), "-hide_banner", "-loglevel", "error", "-y", *args], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr


def write_frames(path: Path, frames, fps: float = FPS, faststart: bool = True) -> Path:
    """Write RGB frames as an H.264 mp4 (moov atom first, so a cut file keeps its index)."""
    frames = list(frames)
    h, w = frames[0].shape[:2]
    write_mp4(path, frames, (w, h), fps)
    return path


def walk_camera(motion, size: tuple[int, int] = (SIZE, SIZE), yaw: float = 20.0) -> render.Camera:
    return render.fit_camera(motion.joints, size[0], size[1], yaw=yaw)


@pytest.fixture(scope="session")
def walk_clip(tmp_path_factory) -> Clip:
    """A 40-frame 320x320 30 fps clip of the synthetic walk, seen from 20 degrees."""
    folder = tmp_path_factory.mktemp("walk")
    motion = render.synthetic_motion("walk", FRAMES, FPS)
    cam = walk_camera(motion)
    return render_clip(folder / "walk.mp4", motion, cam)


def median_error(track: PoseTrack2D, truth: PoseTrack2D) -> np.ndarray:
    """Per-joint median distance in pixels, ``(15,)``."""
    return np.median(np.linalg.norm(track.keypoints - truth.keypoints, axis=-1), axis=0)


def render_clip(path: Path, motion, cam: render.Camera, fps: float = FPS) -> Clip:
    """Render ``motion`` through ``cam`` into ``path``; keep the frames and the true joints."""
    frames = list(render.render_frames(motion, cam))
    write_frames(path, frames, fps)
    n = len(frames)
    return Clip(path, PoseTrack2D(render.project(motion, cam), np.ones((n, 15)), fps, (cam.width, cam.height)), frames)


@pytest.fixture(scope="session")
def kit():
    """The helpers above, for the test modules (conftest files are not imported by name)."""
    from types import SimpleNamespace

    return SimpleNamespace(
        ffmpeg=ffmpeg,
        write_frames=write_frames,
        render_clip=render_clip,
        median_error=median_error,
        walk_camera=walk_camera,
        SIZE=SIZE,
        FRAMES=FRAMES,
        FPS=FPS,
    )
