"""Training inputs that look like video: perspective, detector noise, gaps, swaps, speed (all off by default)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from _helpers import mocap_clip
from mocanet_anim.train import data as tdata
from mocanet_anim.train.config import TrainConfig, load_config

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def _clip(seed: int, T: int = 120) -> tdata.Clip:
    return mocap_clip(seed, T)


def test_paper_config_has_every_video_augmentation_off():
    cfg = load_config(CONFIGS / "paper.toml")
    assert cfg.persp_prob == cfg.noise_std == cfg.gap_prob == cfg.swap_prob == 0.0 and cfg.speed == [1.0, 1.0]
    src = tdata.BatchSource([_clip(0), _clip(1)], TrainConfig(seq_len=64), seed=5)
    b = src.batch(2, 8)
    assert np.array_equal(b["x2d"], b["x3d"][..., :2])  # orthographic, clean


def test_perspective_keeps_the_hips_depth_scale_and_enlarges_near_parts():
    x3d = np.zeros((1, 1, 15, 3))
    x3d[0, 0, 0] = (0.5, 0.5, 0.0)  # at the hips' depth
    x3d[0, 0, 1] = (0.5, 0.5, 1.0)  # 1 m nearer to the camera
    x3d[0, 0, 2] = (0.5, 0.5, -1.0)  # 1 m further
    xy = tdata.perspective(x3d, np.array([4.0]), np.zeros((1, 2)))
    assert np.allclose(xy[0, 0, 0], (0.5, 0.5))
    assert np.allclose(xy[0, 0, 1], (0.5 * 4 / 3, 0.5 * 4 / 3))
    assert np.allclose(xy[0, 0, 2], (0.5 * 4 / 5, 0.5 * 4 / 5))
    assert np.allclose(tdata.perspective(x3d, np.array([1e6]), np.zeros((1, 2))), x3d[..., :2], atol=1e-5)


def test_video_inputs_change_the_2d_but_not_the_3d_target():
    on = TrainConfig(seq_len=64, persp_prob=1.0, noise_std=0.02, gap_prob=1.0, swap_prob=1.0)
    off = TrainConfig(seq_len=64)
    a = tdata.BatchSource([_clip(0), _clip(1)], on, seed=5).batch(3, 8)
    b = tdata.BatchSource([_clip(0), _clip(1)], off, seed=5).batch(3, 8)
    assert np.array_equal(a["x3d"], b["x3d"]) and np.array_equal(a["R_view"], b["R_view"])
    err = np.abs(a["x2d"] - b["x2d"])
    assert err.mean() > 0.005 and np.isfinite(a["x2d"]).all() and np.isfinite(a["x2d_s"]).all()
    assert err.mean() < 0.2  # still the same motion


def test_swaps_and_gaps_follow_detector_errors():
    rng = np.random.default_rng(0)
    xy = np.cumsum(np.random.default_rng(1).normal(size=(20, 1, 64, 15, 2)), axis=2)
    sw = tdata.corrupt_2d(rng, xy, 0.0, 0.0, 1.0)
    changed = (sw != xy).any(axis=(1, 4))  # (n, T, 15)
    assert changed.any()
    assert not changed[..., [0, 1, 8]].any()  # nose, neck and hips are never swapped
    gp = tdata.corrupt_2d(np.random.default_rng(2), xy, 0.0, 1.0, 0.0)
    d2 = np.diff(gp, n=2, axis=2)  # filled spans are straight lines
    assert (np.abs(d2) < 1e-9).sum() > (np.abs(np.diff(xy, n=2, axis=2)) < 1e-9).sum()


def test_speed_variation_resamples_windows_in_time():
    clip = tdata.Clip("ramp.bvh", np.repeat(np.arange(200, dtype=np.float32)[:, None, None], 15, 1).repeat(3, 2), "g")
    sampler = tdata.WindowSampler([clip], 64)
    w = sampler.windows(np.random.default_rng(0), 50, (0.5, 2.0))
    steps = np.diff(w[:, :, 0, 0], axis=1)  # frames advanced per output frame
    assert np.allclose(steps, steps[:, :1], atol=1e-6)  # constant speed within a window
    assert steps.min() < 0.8 and steps.max() > 1.5
