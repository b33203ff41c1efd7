"""The supervised lifter baseline: shapes, training, determinism, files."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from _helpers import stick_rest_pose
from mocanet_anim import skeleton
from mocanet_anim.errors import InputError
from mocanet_anim.eval import lifter as lf
from mocanet_anim.train import data as tdata
from mocanet_anim.train.config import TrainConfig

SMALL = lf.LifterConfig(channels=32, blocks=2)


def walking_clips(n: int = 3, T: int = 96) -> list[tdata.Clip]:
    """Stick bodies swinging their limbs (3D, metres)."""
    base = stick_rest_pose()
    t = np.linspace(0, 4 * math.pi, T)
    clips = []
    for k in range(n):
        j = np.repeat(base[None], T, axis=0)
        swing = 0.15 * np.sin(t * (1 + 0.3 * k))
        for knee, ankle in ((skeleton.R_KNEE, skeleton.R_ANKLE), (skeleton.L_KNEE, skeleton.L_ANKLE)):
            j[:, knee, 2] += swing
            j[:, ankle, 2] += 2 * swing
            swing = -swing
        j[:, skeleton.R_WRIST, 2] += 0.2 * np.cos(t)
        clips.append(tdata.Clip(f"walk{k}", j, f"g{k}"))
    return clips


def test_shapes_and_root_relative_output():
    net = lf.TemporalLifter(SMALL).eval()
    x = torch.randn(2, 64, 15, 2) * 0.3 + 5.0  # anywhere in the image
    with torch.no_grad():
        y = net(x)
    assert y.shape == (2, 64, 15, 3)
    assert torch.all(y[:, :, skeleton.ROOT] == 0)
    with torch.no_grad():  # root-relative and scale-equivariant input handling
        y2 = net((x - 5.0) * 2.0 + 1.0)
    torch.testing.assert_close(y2, 2.0 * y, rtol=1e-4, atol=1e-5)


def test_fifty_steps_reduce_the_loss_and_are_deterministic():
    torch.set_num_threads(1)
    cfg = TrainConfig(seq_len=32)
    net, rec, losses = lf.train_lifter(walking_clips(), cfg, steps=50, batch_size=8, lr=3e-3, cfg=SMALL)
    assert len(losses) == 50 and rec.steps == 50 and rec.seed == 123
    assert np.mean(losses[-5:]) < 0.8 * np.mean(losses[:5])
    net2, _, losses2 = lf.train_lifter(walking_clips(), cfg, steps=50, batch_size=8, lr=3e-3, cfg=SMALL)
    assert losses2 == losses
    for a, b in zip(net.state_dict().values(), net2.state_dict().values()):
        assert torch.equal(a, b)


def test_motion_losses_see_a_sliding_planted_ankle():
    x3d = torch.from_numpy(np.stack([c.joints for c in walking_clips(2, 32)])).float()
    for ankle in (skeleton.R_ANKLE, skeleton.L_ANKLE):  # both ankles planted (in the camera frame)
        x3d[:, :, ankle] = x3d[:, :1, ankle]
    pred = x3d - x3d[:, :, skeleton.ROOT : skeleton.ROOT + 1]
    vel, feet = lf.velocity_losses(pred, x3d)
    assert float(vel) < 1e-6 and float(feet) < 1e-6  # the truth itself
    slid = pred.clone()
    slid[:, :, skeleton.R_ANKLE, 2] += torch.linspace(0, 0.3, 32)  # drifts 0.3 m in depth, 1 cm a frame
    vel2, feet2 = lf.velocity_losses(slid, x3d)
    assert float(feet2) == pytest.approx(0.3 / 31 * lf.FEET_STRIDE / 2, rel=1e-3)  # one of two planted ankles
    assert float(vel2) == pytest.approx(0.3 / 31 / 15, rel=1e-3)  # one joint of 15 off by 1 cm a frame


def test_motion_terms_train_deterministically():
    torch.set_num_threads(1)
    cfg = TrainConfig(seq_len=32)
    kw = dict(steps=20, batch_size=8, lr=3e-3, cfg=SMALL)
    _, _, plain = lf.train_lifter(walking_clips(), cfg, **kw)
    _, _, a = lf.train_lifter(walking_clips(), cfg, w_vel=1.0, w_feet=2.0, **kw)
    _, _, b = lf.train_lifter(walking_clips(), cfg, w_vel=1.0, w_feet=2.0, **kw)
    assert a == b and a[0] == plain[0] and a != plain  # same first MPJPE, then the terms change the steps


def test_save_load_round_trip(tmp_path):
    net = lf.TemporalLifter(SMALL).eval()
    rec = lf.TrainRecord(1, 8, 1e-3, 123, 3, 0.5, 0.1)
    path = lf.save_lifter(tmp_path / "l.safetensors", net, rec)
    back, meta = lf.load_lifter(path)
    assert back.cfg == SMALL and '"seed": 123' in meta["train"]
    x = np.random.default_rng(0).normal(size=(3, 16, 15, 2)).astype(np.float32)
    np.testing.assert_array_equal(lf.lift_fn(back)(x), lf.lift_fn(net)(x))
    np.testing.assert_allclose(lf.lift_fn(back, batch=2)(x), lf.lift_fn(net)(x), atol=1e-5)


def test_bad_files(tmp_path):
    with pytest.raises(InputError, match="not found"):
        lf.load_lifter(tmp_path / "missing.safetensors")
    (tmp_path / "junk.safetensors").write_bytes(b"junk")
    with pytest.raises(InputError, match="not a readable"):
        lf.load_lifter(tmp_path / "junk.safetensors")
    from _helpers import make_test_model
    from mocanet_anim.model import save_model

    save_model(tmp_path / "m.safetensors", make_test_model())  # a model file is not a lifter file
    with pytest.raises(InputError, match="not a lifter file"):
        lf.load_lifter(tmp_path / "m.safetensors")


def test_video_like_inputs_and_a_killed_run_resumes_to_the_same_lifter(tmp_path):
    torch.set_num_threads(1)
    cfg = TrainConfig(seq_len=32, persp_prob=0.5, noise_std=0.02, gap_prob=0.3, swap_prob=0.1, speed=(0.8, 1.25))
    kw = dict(batch_size=8, lr=3e-3, cfg=SMALL)
    net, rec, losses = lf.train_lifter(walking_clips(), cfg, steps=30, **kw)
    # stopped at step 20 of a 30-step schedule (as a kill after the step-20 checkpoint leaves it), then resumed
    run = tmp_path / "run"
    _, rec20, _ = lf.train_lifter(walking_clips(), cfg, steps=20, schedule_steps=30, run_dir=run, ckpt_every=10, **kw)
    assert rec20.steps == 20 and (run / lf.CKPT).is_file()
    assert json.loads(lf.load_lifter(run / "lifter.safetensors")[1]["train"])["steps"] == 20
    net2, rec2, losses2 = lf.train_lifter(
        walking_clips(), cfg, steps=30, run_dir=run, ckpt_every=10, snapshots=(25,), **kw
    )
    assert losses2 == losses and rec2.steps == 30
    for a, b in zip(net.state_dict().values(), net2.state_dict().values()):
        assert torch.equal(a, b)
    assert (run / "lifter_step_25.safetensors").is_file()
    x = np.random.default_rng(1).normal(size=(2, 32, 15, 2)).astype(np.float32)
    np.testing.assert_array_equal(lf.lift_fn(lf.load_lifter(run / "lifter.safetensors")[0])(x), lf.lift_fn(net)(x))
    # the inputs are the video-like ones, not the orthographic x, y of their 3D
    b = tdata.BatchSource(walking_clips(), cfg, 123).batch(0, 32, stream=5)
    assert np.abs(b["x2d"] - b["x3d"][..., :2]).mean() > 1e-3
