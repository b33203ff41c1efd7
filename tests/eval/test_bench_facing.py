"""``bench_blend --facing``'s measure (``benchmarks/bench_export.py``: ``facing_errors``):
the yaw it finds is the one a motion was turned by, and what it removes is only that turn."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from mocanet_anim import render, skeleton

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def be():
    sys.path.insert(0, str(REPO / "benchmarks"))
    try:
        import bench_export  # noqa: PLC0415
    finally:
        sys.path.remove(str(REPO / "benchmarks"))
    return bench_export


def _turned(joints: np.ndarray, degrees: np.ndarray) -> np.ndarray:
    """Each frame of ``joints`` turned about the vertical through its hips by ``degrees[t]``."""
    th = np.radians(degrees)[:, None]
    root = joints[:, skeleton.ROOT : skeleton.ROOT + 1]
    p = joints - root
    x = np.cos(th) * p[..., 0] + np.sin(th) * p[..., 2]
    z = -np.sin(th) * p[..., 0] + np.cos(th) * p[..., 2]
    return np.stack([x, p[..., 1], z], axis=-1) + root


def test_one_turn_of_the_whole_clip_is_found_and_removed(be):
    walk = render.synthetic_motion("walk", 60, 30.0, turn=30.0).joints.astype(np.float64)
    h = skeleton.height(walk)
    pred = _turned(walk, np.full(len(walk), 20.0))
    assert be.mpjpe(pred, walk, h) > 0.03  # a 20 degree turn: more than half the shipped export's error
    clip, frames, yaw = be.facing_errors(pred, walk, h)
    assert yaw == pytest.approx(-20.0, abs=1e-6)  # turning the prediction back by it
    assert clip < 1e-9 and frames < 1e-9


def test_a_drifting_facing_is_left_to_the_per_frame_measure(be):
    walk = render.synthetic_motion("walk", 60, 30.0, turn=30.0).joints.astype(np.float64)
    h = skeleton.height(walk)
    pred = _turned(walk, np.linspace(0.0, 40.0, len(walk)))  # 0 at the start, 40 degrees at the end
    as_exported = be.mpjpe(pred, walk, h)
    clip, frames, yaw = be.facing_errors(pred, walk, h)
    assert -30.0 < yaw < -10.0  # about the mean turn
    assert frames < 1e-9 < clip < as_exported  # one yaw removes part of a drift, each frame's all of it
