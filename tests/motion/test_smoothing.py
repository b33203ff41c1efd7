"""Smoothing of 3D joints in time."""

from __future__ import annotations

import numpy as np

from mocanet_anim.motion.smoothing import smooth_joints
from mocanet_anim.pipeline import PipelineOptions


def test_default_smoothing_acts_at_30_fps():
    """The default 3D smoothing window spans enough frames at 30 fps to filter (at least 5)."""
    rng = np.random.default_rng(1)
    t = np.arange(90) / 30.0
    clean_path = np.stack([np.sin(2 * np.pi * 1.0 * t)] * 3, -1)[:, None, :].repeat(15, axis=1)  # 1 Hz motion
    noisy = clean_path + rng.normal(0.0, 0.01, clean_path.shape)
    out = smooth_joints(noisy, 30.0, PipelineOptions().smooth)
    assert np.abs(out - clean_path).mean() < 0.7 * np.abs(noisy - clean_path).mean()  # noise reduced
    assert np.abs(out - clean_path)[5:-5].max() < 0.05  # the 1 Hz motion itself kept


def test_a_window_under_5_frames_or_zero_leaves_the_joints_as_they_are():
    rng = np.random.default_rng(2)
    noisy = rng.normal(0.0, 1.0, (40, 15, 3))
    for window_s in (0.0, 0.1):  # 0.1 s is 3 frames at 30 fps
        out = smooth_joints(noisy, 30.0, window_s)
        assert np.array_equal(out, noisy) and out is not noisy


def test_kept_frames_stay_as_they_are():
    rng = np.random.default_rng(3)
    noisy = rng.normal(0.0, 1.0, (40, 15, 3))
    keep = np.zeros((40, 15), bool)
    keep[10:20, 11] = True
    out = smooth_joints(noisy, 30.0, 0.3, keep=keep)
    assert np.array_equal(out[keep], noisy[keep]) and not np.allclose(out[~keep], noisy[~keep])
