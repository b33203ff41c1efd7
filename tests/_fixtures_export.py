"""Fixtures of the export tests: a small model file and short clips rendered at test time."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from _helpers import make_test_model
from mocanet_anim import render
from mocanet_anim.model import save_model

SIZE = 256
FPS = 30.0


@pytest.fixture(scope="session")
def model_file(tmp_path_factory) -> Path:
    """The model of :func:`_helpers.make_test_model`, saved with ``save_model``."""
    path = tmp_path_factory.mktemp("model") / "tiny.safetensors"
    save_model(path, make_test_model(), extra={"note": "test fixture: random initialisation"})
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


@pytest.fixture(scope="session")
def sample_track():
    """The pose track of the repository's sample clip (``samples/clip.mp4``), extracted once in one pass."""
    from mocanet_anim import api

    return api.extract(Path(__file__).resolve().parents[1] / "samples" / "clip.mp4", workers=1)


@pytest.fixture(scope="session")
def shipped_model():
    """The packaged default model, as ``export`` loads it."""
    from mocanet_anim.model.infer import load_export_model

    return load_export_model(None)
