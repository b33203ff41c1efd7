"""Fixtures of the export tests: a small model file and short clips rendered at test time."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from mocanet_anim import render
from mocanet_anim.model import MoCaNet, save_model, space

SIZE = 256
FPS = 30.0


def make_model(seed: int = 0) -> MoCaNet:
    """A randomly initialised model with real learning-space statistics and a tame output.

    The statistics come from synthetic walks, squats and waves; the view encoder's last layer gives
    the identity view and the decoder's last layer is scaled down, so the decoded body stays near
    the mean pose plus a small, smooth, random motion (a stand-in for a trained model that keeps
    the tests independent of any training run).
    """
    torch.manual_seed(seed)
    model = MoCaNet()
    seqs = [render.synthetic_motion(k, 64, FPS, turn=t).joints for k in ("walk", "squat", "wave") for t in (0.0, 90.0)]
    model.set_stats(*space.compute_stats(torch.from_numpy(np.stack(seqs))))
    with torch.no_grad():
        view_last = [m for m in model.view_encoder.modules() if isinstance(m, torch.nn.Conv1d)][-1]
        view_last.weight.mul_(0.0)
        view_last.bias.copy_(torch.tensor([1.0, 0.0, 0.0, 0.0, 1.0, 0.0]))
        dec_last = [m for m in model.decoder.modules() if isinstance(m, torch.nn.Conv1d)][-1]
        dec_last.weight.mul_(0.02)
    return model.eval()


@pytest.fixture(scope="session")
def model_file(tmp_path_factory) -> Path:
    """The model of :func:`make_model`, saved with ``save_model``."""
    path = tmp_path_factory.mktemp("model") / "tiny.safetensors"
    save_model(path, make_model(), extra={"note": "test fixture: random initialisation"})
    return path


@pytest.fixture(scope="session")
def walk_video(tmp_path_factory) -> tuple[Path, np.ndarray]:
    """A 2 s 256x256 clip of the synthetic walk (turning 30 degrees), and its 3D truth."""
    folder = tmp_path_factory.mktemp("clips")
    motion = render.synthetic_motion("walk", 60, FPS, turn=30.0)
    cam = render.fit_camera(motion.joints, SIZE, SIZE, yaw=20.0, pitch=10.0)
    path = folder / "walk.mp4"
    render.render_video(motion, path, cam, FPS)
    return path, motion.joints


@pytest.fixture(scope="session")
def walk_track(tmp_path_factory) -> Path:
    """The true 2D track of a 70-frame synthetic squat as a pose-track ``.npz`` (no video decoding)."""
    motion = render.synthetic_motion("squat", 70, FPS)
    cam = render.fit_camera(motion.joints, SIZE, SIZE, yaw=-30.0, pitch=5.0)
    from mocanet_anim.types import PoseTrack2D

    track = PoseTrack2D(render.project(motion, cam), np.ones((70, 15)), FPS, (SIZE, SIZE))
    path = tmp_path_factory.mktemp("tracks") / "squat.npz"
    track.save(path)
    return path
