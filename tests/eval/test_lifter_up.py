"""Fitting a lifter's up head: the regression, the file it writes, determinism."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from mocanet_anim import render
from mocanet_anim.eval import lifter as lf
from mocanet_anim.eval import lifter_up as lu
from mocanet_anim.model import lifter as ml
from mocanet_anim.train import data as tdata
from mocanet_anim.train.config import TrainConfig

SMALL = lf.LifterConfig(channels=16, blocks=1)


def walking_clips() -> list[tdata.Clip]:
    """The renderer's synthetic walk, squat and wave (3D, metres)."""
    return [
        tdata.Clip(k, render.synthetic_motion(k, 96, 30.0).joints.astype(np.float64), k)
        for k in ("walk", "squat", "wave")
    ]


def test_the_ridge_fit_recovers_a_linear_map_and_folds_the_standardisation():
    rng = np.random.default_rng(0)
    feats = rng.normal(3.0, [0.5, 2.0, 0.1, 1.0], (400, 4))  # scales far apart
    w_true = rng.normal(size=(3, 4))
    ups = feats @ w_true.T + np.array([0.1, 1.0, -0.2])
    weight, bias = lu.fit_up_head(feats, ups, ridge=1e-6)
    assert weight.shape == (3, 4) and bias.shape == (3,)
    np.testing.assert_allclose(feats @ weight.T + bias, ups, atol=1e-6)
    assert lu.angle_deg(np.array([[1.0, 0, 0]]), np.array([[0, 2.0, 0]]))[0] == pytest.approx(90.0)


def test_the_fitted_head_is_written_into_a_copy_of_the_lifter_and_read_back(tmp_path):
    torch.set_num_threads(1)
    cfg = TrainConfig(seq_len=32, pitch_deg=25.0, persp_prob=0.5)
    net, rec, _ = lf.train_lifter(walking_clips(), cfg, steps=5, batch_size=8, lr=3e-3, cfg=SMALL)
    src = lf.save_lifter(tmp_path / "l.safetensors", net, rec)
    before = src.read_bytes()
    lifter = ml.NumpyLifter(src)
    feats, ups = lu.window_samples(lifter, walking_clips(), cfg, batches=6, batch_size=8, seed=7)
    assert feats.shape == (48, SMALL.channels) and ups.shape == (48, 3)
    assert np.allclose(np.linalg.norm(ups, axis=-1), 1.0, atol=1e-6)
    again = lu.window_samples(lifter, walking_clips(), cfg, batches=6, batch_size=8, seed=7)
    assert np.array_equal(again[0], feats) and np.array_equal(again[1], ups)  # deterministic
    weight, bias = lu.fit_up_head(feats, ups, ridge=1.0)
    out = lu.write_with_up(src, tmp_path / "up.safetensors", weight, bias, {"ridge": 1.0})
    assert src.read_bytes() == before  # the input is not touched
    got = ml.NumpyLifter(out)
    assert got.has_up and not lifter.has_up
    x = np.random.default_rng(1).normal(0, 0.3, (2, 32, 15, 2))
    joints, up = got.lift_up(x)
    np.testing.assert_array_equal(joints, lifter(x))  # the network itself is unchanged
    _, f = lifter.lift_features(x)
    np.testing.assert_allclose(up, f @ weight.T + bias, rtol=1e-5, atol=1e-6)  # as fitted (float32 file)
    assert json.loads(got.meta["up_head"]) == {"ridge": 1.0}
    torch_net, _ = lf.load_lifter(out)  # the torch loader leaves the head out
    with torch.no_grad():
        np.testing.assert_allclose(torch_net(torch.from_numpy(x.astype(np.float32))).numpy(), joints, atol=1e-4)
