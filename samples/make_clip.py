"""Make ``samples/clip.mp4``: a 4-second cartoon person walking in place while turning, then waving.

The clip is drawn by :mod:`mocanet_anim.render` from synthetic 3D joints, so its true 2D joints are
known; they are written beside it as ``clip_truth.npz`` (a pose-track file, confidence 1).

Usage::

    python samples/make_clip.py            # writes samples/clip.mp4 and samples/clip_truth.npz
    mocanet-anim extract samples/clip.mp4 -o track.npz --preview track.mp4
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from mocanet_anim import render
from mocanet_anim.types import Joints3D

FPS = 30.0
SIZE = (360, 360)


def main(folder: Path) -> None:
    walk = render.synthetic_motion("walk", 75, FPS, turn=50.0)
    wave = render.synthetic_motion("wave", 45, FPS)
    # continue the wave from where the walk's turn ended
    turn = np.radians(50.0)
    rot = np.array([[np.cos(turn), 0, np.sin(turn)], [0, 1, 0], [-np.sin(turn), 0, np.cos(turn)]])
    wave_j = wave.joints @ rot.T
    joints = Joints3D(np.concatenate([walk.joints, wave_j]).astype(np.float32), FPS)
    cam = render.fit_camera(joints.joints, *SIZE, yaw=15.0, pitch=8.0)
    truth = render.render_video(joints, folder / "clip.mp4", cam, quality=6)
    truth.save(folder / "clip_truth.npz")
    size_kb = (folder / "clip.mp4").stat().st_size / 1024
    print(
        f"wrote {folder / 'clip.mp4'} ({joints.num_frames} frames, {SIZE[0]}x{SIZE[1]}, {size_kb:.0f} KB) and clip_truth.npz"
    )


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parent)
