"""Real detector 2D paired with true 3D: the rendered-and-posed pairs and the lifter's fine-tune on them."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mocanet_anim import render, skeleton
from mocanet_anim.errors import ConfigError, InputError
from mocanet_anim.eval import detector_tracks as dt
from mocanet_anim.eval import lifter as lf
from mocanet_anim.train import data as tdata
from mocanet_anim.train.config import TrainConfig, load_config

SMALL = lf.LifterConfig(channels=32, blocks=2)


def test_camera_frame_projects_to_the_render_cameras_pixels():
    joints = render.synthetic_motion("walk", 20, turn=90.0).joints
    cam = render.fit_camera(joints, 384, 320, yaw=-60.0, pitch=15.0, fov=50.0)
    x3d = dt.camera_frame(joints, cam)
    assert np.all(x3d[..., 2] < 0)  # in front of the camera, which looks down -z
    uv = dt.normalised_uv(render.project(joints, cam), cam)
    np.testing.assert_allclose(x3d[..., :2] / -x3d[..., 2:], uv, atol=1e-9)
    # the camera frame is a rotation of the world: lengths are kept
    bones = np.linalg.norm(joints[:, 1] - joints[:, 0], axis=-1)
    np.testing.assert_allclose(np.linalg.norm(x3d[:, 1] - x3d[:, 0], axis=-1), bones, atol=1e-9)


def test_segments_take_every_clips_first_segment_first():
    clips = [tdata.Clip(f"c{k}", np.zeros((T, 15, 3)), f"g{k}") for k, T in enumerate((400, 60, 200, 10))]
    segs = dt.segments(clips, 30.0, 6.0, 10**6, seed=1)
    names = [n for n, _ in segs]
    assert sorted(names[:3]) == ["c0", "c1", "c2"]  # c3 is too short for any window
    assert names.count("c0") == 2 and names.count("c2") == 1 and names.count("c1") == 1
    assert [s.shape[0] for n, s in segs if n == "c0"] == [180, 180]
    assert sum(s.shape[0] for _, s in dt.segments(clips, 30.0, 6.0, 300, seed=1)) <= 300 + 180


def _pair(path, T=80, seed=0):
    rng = np.random.default_rng(seed)
    x3d = rng.normal(size=(T, 15, 3)) * 0.3 + np.array([0.0, 0.0, -4.0])
    uv = x3d[..., :2] / -x3d[..., 2:]
    np.savez(path, uv=uv.astype(np.float32), x3d=x3d.astype(np.float32), truth_uv=uv.astype(np.float32))


def test_windows_use_the_pinhole_convention_and_mirror_both_halves(tmp_path):
    _pair(tmp_path / "00000.npz")
    _pair(tmp_path / "00001.npz", T=20)  # shorter than a window: not used
    (tmp_path / "00002.tmp.npz").write_bytes(b"")  # a pair still being written: not read
    w = dt.DetectorWindows([str(tmp_path)], 32, mirror_prob=0.0)
    assert len(w) == 1
    x2d, x3d = w.windows(np.random.default_rng(0), 4)
    assert x2d.shape == (4, 32, 15, 2) and x3d.shape == (4, 32, 15, 3)
    dist = -x3d[:, :, skeleton.ROOT, 2].mean(axis=1)[:, None, None, None]
    np.testing.assert_allclose(x2d, x3d[..., :2] / -x3d[..., 2:] * dist, rtol=1e-5)
    m2d, m3d = dt.DetectorWindows([str(tmp_path)], 32, mirror_prob=1.0).windows(np.random.default_rng(0), 4)
    np.testing.assert_allclose(m2d[..., 0], -x2d[:, :, list(skeleton.MIRROR), 0])
    np.testing.assert_allclose(m3d[..., 1:], x3d[:, :, list(skeleton.MIRROR), 1:])
    with pytest.raises(InputError, match="no detector pairs"):
        dt.DetectorWindows([str(tmp_path)], 128)


def test_config_needs_folders_for_a_share(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("detector_share = 0.5\n")
    with pytest.raises(ConfigError, match="detector_tracks"):
        load_config(cfg)
    cfg.write_text("detector_share = 1.5\ndetector_tracks = ['x']\n")
    with pytest.raises(ConfigError, match="detector_share"):
        load_config(cfg)


def test_a_rendered_and_posed_pair_and_a_fine_tune_on_it(tmp_path):
    """The real renderer and pose model on a short walk; then a lifter trains on half real pairs."""
    walk = render.synthetic_motion("walk", 48, turn=60.0).joints
    clips = [tdata.Clip("walk.bvh", walk, "walk")]
    out = tmp_path / "pairs"
    assert dt.build(clips, out, seconds=1.6, max_frames=48, seed=5, log=lambda *_: None) == 1
    assert dt.build(clips, out, seconds=1.6, max_frames=48, seed=5, log=lambda *_: None) == 0  # resumed: kept
    with np.load(out / "00000.npz") as z:
        uv, truth, x3d = z["uv"], z["truth_uv"], z["x3d"]
        assert str(z["name"]) == "walk.bvh" and uv.shape == truth.shape == (48, 15, 2)
    height = np.ptp(truth[..., 1], axis=1).mean()
    err = np.linalg.norm(uv - truth, axis=-1)
    assert np.median(err) < 0.15 * height  # the detector found the figure
    assert np.median(err) > 1e-4 * height  # and it is the detector's 2D, not the projection
    np.testing.assert_allclose(x3d[..., :2] / -x3d[..., 2:], truth, atol=1e-5)

    torch.set_num_threads(1)
    cfg = TrainConfig(seq_len=32, detector_tracks=[str(out)], detector_share=0.5)
    _, _, losses = lf.train_lifter(clips, cfg, steps=6, batch_size=4, lr=1e-3, cfg=SMALL)
    _, _, again = lf.train_lifter(clips, cfg, steps=6, batch_size=4, lr=1e-3, cfg=SMALL)
    _, _, without = lf.train_lifter(clips, TrainConfig(seq_len=32), steps=6, batch_size=4, lr=1e-3, cfg=SMALL)
    assert losses == again  # deterministic
    assert losses != without  # the pairs are in the batches
