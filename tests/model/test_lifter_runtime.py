"""The lifter ``export`` lifts with, in numpy: equal to the torch network, windowed, chosen by --lift."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch

from mocanet_anim import skeleton
from mocanet_anim.errors import InputError, ModelError
from mocanet_anim.eval import lifter as lf
from mocanet_anim.model import lifter as ml
from mocanet_anim.model.infer import DEFAULT_MODEL
from mocanet_anim.types import PoseTrack2D


def _trained_like(cfg: ml.LifterConfig, seed: int = 0) -> lf.TemporalLifter:
    """A lifter with random weights and batch-norm statistics far from the identity (eval mode)."""
    torch.manual_seed(seed)
    net = lf.TemporalLifter(cfg)
    with torch.no_grad():
        for mod in net.modules():
            if isinstance(mod, torch.nn.BatchNorm1d):
                mod.running_mean.uniform_(-0.5, 0.5)
                mod.running_var.uniform_(0.5, 2.0)
                mod.weight.uniform_(0.5, 1.5)
                mod.bias.uniform_(-0.2, 0.2)
    return net.eval()


@pytest.mark.parametrize("blocks", [1, 2, 3])
def test_the_numpy_forward_equals_the_torch_network(tmp_path, blocks):
    net = _trained_like(ml.LifterConfig(channels=24, blocks=blocks))
    path = lf.save_lifter(tmp_path / "l.safetensors", net)
    x = np.random.default_rng(1).normal(0, 0.3, (3, 71, 15, 2)).astype(np.float32) + 2.0
    with torch.no_grad():
        want = net(torch.from_numpy(x)).numpy()
    got = ml.NumpyLifter(path)(x)
    assert got.shape == (3, 71, 15, 3)
    assert np.abs(got - want).max() < 1e-4
    assert np.all(got[:, :, skeleton.ROOT] == 0)


def test_the_packaged_lifter_equals_its_torch_network():
    net, meta = lf.load_lifter(ml.DEFAULT_LIFTER)
    x = np.random.default_rng(2).normal(0, 0.3, (2, 64, 15, 2)).astype(np.float32)
    with torch.no_grad():
        want = net(torch.from_numpy(x)).numpy()
    lifter = ml.load_export_lifter()
    assert np.abs(lifter(x) - want).max() < 1e-4
    assert lifter.fps == 30.0 and meta["format"] == ml.FORMAT


def test_the_packaged_exact_2d_lifter_equals_its_torch_network():
    net, meta = lf.load_lifter(ml.EXACT_LIFTER)
    x = np.random.default_rng(5).normal(0, 0.3, (2, 64, 15, 2)).astype(np.float32)
    with torch.no_grad():
        want = net(torch.from_numpy(x)).numpy()
    exact = ml.NumpyLifter(ml.EXACT_LIFTER)
    assert np.abs(exact(x) - want).max() < 1e-4
    assert exact.fps == 30.0 and meta["format"] == ml.FORMAT


def _track(conf: np.ndarray, landmarks: bool = False) -> PoseTrack2D:
    rng = np.random.default_rng(6)
    T = conf.shape[0]
    px = 200 + rng.normal(0, 30, (T, 15, 2))
    l3d = rng.normal(0, 0.3, (T, 15, 3)) if landmarks else None
    return PoseTrack2D(px.astype(np.float32), conf, 30.0, (400, 400), landmarks_3d=l3d)


def test_the_packaged_lifter_hands_exact_2d_to_the_exact_2d_lifter():
    ones = np.ones((40, 15), np.float32)
    mp_like = np.full((40, 15), 0.9999995, np.float32)  # MediaPipe's highest visibility is below 1
    gap = ones.copy()
    gap[10:12, 3] = 0.0  # a missed joint, filled
    assert ml.is_exact_2d(_track(ones))
    for track in (_track(mp_like), _track(gap), _track(ones, landmarks=True)):
        assert not ml.is_exact_2d(track)
    packaged = ml.load_export_lifter()
    exact = packaged.for_track(_track(ones))
    assert exact.path == ml.EXACT_LIFTER and exact is packaged.for_track(_track(ones))  # loaded once
    assert packaged.for_track(_track(mp_like)) is packaged
    assert packaged.for_track(_track(ones, landmarks=True)) is packaged
    assert exact.for_track(_track(ones)) is exact  # a lifter of its own lifts every track
    given = ml.load_export_lifter(ml.DEFAULT_LIFTER)  # --model: that file lifts every track
    assert given.for_track(_track(ones)) is given
    # the two networks differ, so the choice shows in the lift
    x = _track(ones).keypoints[None, :, :, :] / 200.0
    assert np.abs(exact(x) - packaged(x)).max() > 1e-3


def test_a_missing_exact_2d_lifter_is_a_clear_model_error(tmp_path):
    packaged = ml.NumpyLifter(ml.DEFAULT_LIFTER, exact=tmp_path / "gone.safetensors")
    with pytest.raises(ModelError, match="exact-2D lifter is missing"):
        packaged.for_track(_track(np.ones((20, 15), np.float32)))
    assert packaged.for_track(_track(np.full((20, 15), 0.5, np.float32))) is packaged


def test_the_packaged_lifter_loads_and_lifts_without_torch():
    code = (
        "import sys; sys.modules['torch'] = None\n"
        "import numpy as np\n"
        "from mocanet_anim.model.lifter import load_export_lifter, lift_windows\n"
        "x = np.random.default_rng(0).normal(0, 0.3, (100, 15, 2))\n"
        "print(lift_windows(load_export_lifter(), x).shape)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "(100, 15, 3)"


def test_windows_cover_any_length_and_keep_the_2d_root(tmp_path):
    lifter = ml.NumpyLifter(lf.save_lifter(tmp_path / "l.safetensors", _trained_like(ml.LifterConfig(16, 2))))
    rng = np.random.default_rng(3)
    for T in (2, 30, 64, 65, 200):
        x = rng.normal(0, 0.3, (T, 15, 2))
        out = ml.lift_windows(lifter, x)
        assert out.shape == (T, 15, 3) and np.all(np.isfinite(out))
        np.testing.assert_allclose(out[:, skeleton.ROOT, :2], x[:, skeleton.ROOT])
        assert np.all(out[:, skeleton.ROOT, 2] == 0)
    x = rng.normal(0, 0.3, (64, 15, 2))  # one window: the network's own output, around the 2D root
    want = lifter(x[None])[0]
    want[..., :2] += x[:, skeleton.ROOT : skeleton.ROOT + 1]
    np.testing.assert_allclose(ml.lift_windows(lifter, x), want, atol=1e-12)
    # mirror=True: averaged with the lift of the mirror image, mirrored back
    flipped = ml.mirror_2d(lifter(ml.mirror_2d(x)[None])[0])
    want[..., :2] -= x[:, skeleton.ROOT : skeleton.ROOT + 1]
    mean = 0.5 * (want + flipped)
    mean[..., :2] += x[:, skeleton.ROOT : skeleton.ROOT + 1]
    np.testing.assert_allclose(ml.lift_windows(lifter, x, mirror=True), mean, atol=1e-12)
    assert not np.allclose(mean, ml.lift_windows(lifter, x), atol=1e-6)
    x = rng.normal(0, 0.3, (300, 15, 2))
    assert np.array_equal(ml.lift_windows(lifter, x), ml.lift_windows(lifter, x.copy()))  # deterministic


def test_the_lift_of_a_mirror_image_is_the_mirror_image_of_the_lift():
    """With the mirror average the packaged lifter is exactly left/right symmetric (the network alone is not)."""
    lifter = ml.load_export_lifter()
    x = np.random.default_rng(5).normal(0, 0.3, (150, 15, 2))
    out, out_m = ml.lift_windows(lifter, x, mirror=True), ml.lift_windows(lifter, ml.mirror_2d(x), mirror=True)
    np.testing.assert_allclose(out_m, ml.mirror_2d(out), atol=1e-9)
    raw, raw_m = ml.lift_windows(lifter, x), ml.lift_windows(lifter, ml.mirror_2d(x))
    assert np.abs(raw_m - ml.mirror_2d(raw)).max() > 1e-3


def test_bad_lifter_files(tmp_path):
    with pytest.raises(InputError, match="not found"):
        ml.NumpyLifter(tmp_path / "missing.safetensors")
    with pytest.raises(ModelError, match="not a lifter"):
        ml.NumpyLifter(DEFAULT_MODEL)  # a MoCaNet model
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{}")
    with pytest.raises(ModelError):
        ml.NumpyLifter(junk)


def test_which_network_lifts(tmp_path):
    lifter_file = lf.save_lifter(tmp_path / "l.safetensors", _trained_like(ml.LifterConfig(8, 1)))
    assert ml.resolve_lift(None, None, target=False) == "lifter"
    assert ml.resolve_lift(None, None, target=True) == "mocanet"
    assert ml.resolve_lift("mocanet", None, target=False) == "mocanet"
    assert ml.resolve_lift(None, DEFAULT_MODEL, target=False) == "mocanet"
    assert ml.resolve_lift(None, lifter_file, target=False) == "lifter"
    with pytest.raises(InputError, match="--lift mocanet"):
        ml.resolve_lift("lifter", None, target=True)
    with pytest.raises(InputError, match="is a lifter file"):
        ml.resolve_lift("mocanet", lifter_file, target=False)
    with pytest.raises(InputError, match="MoCaNet model file"):
        ml.resolve_lift("lifter", DEFAULT_MODEL, target=False)
    with pytest.raises(InputError, match="needs the MoCaNet model"):
        ml.resolve_lift(None, lifter_file, target=True)
    assert isinstance(ml.load_for_export("lifter", lifter_file), ml.NumpyLifter)


def test_the_exact_2d_lifter_has_an_up_head_and_is_mirrored():
    """The packaged exact-2D lifter (as ``for_track`` gives it) averages with the mirror image and
    has an up head; the default lifter has neither; a file given by path lifts alone."""
    packaged = ml.load_export_lifter()
    exact = packaged.for_track(_track(np.ones((40, 15), np.float32)))
    assert exact.has_up and exact.mirror
    assert not packaged.has_up and not packaged.mirror
    assert not ml.NumpyLifter(ml.EXACT_LIFTER).mirror
    with pytest.raises(ModelError, match="no up head"):
        packaged.lift_up(np.zeros((1, 10, 15, 2)))
    x = np.random.default_rng(3).normal(0, 0.3, (100, 15, 2))
    joints, up = ml.lift_windows(exact, x, with_up=True)
    assert joints.shape == (100, 15, 3) and up.shape == (3,) and abs(np.linalg.norm(up) - 1.0) < 1e-12
    assert np.array_equal(joints, ml.lift_windows(exact, x))  # the head leaves the lift as it was
    # the mirror average is mirror-symmetric, its up direction included
    j1, u1 = ml.lift_windows(exact, x, mirror=True, with_up=True)
    j2, u2 = ml.lift_windows(exact, ml.mirror_2d(x), mirror=True, with_up=True)
    assert np.abs(ml.mirror_2d(j2) - j1).max() < 1e-9
    assert np.abs(u2 * np.array([-1.0, 1.0, 1.0]) - u1).max() < 1e-9
    assert np.abs(j1 - joints).max() > 1e-3  # and it is not the network alone


def test_the_up_head_finds_the_camera_tilt_of_held_out_motion(shared_data):
    """Exact 2D of held-out performers (CMU subjects 05, 06, 09 and 10: walks, runs and more, never
    trained on) from 12 views: the up head's direction is closer to the camera's true up than the body axis of the
    same lift, which leans with the motion.

    Measured: 3.5 degrees mean from the up head against 5.9 from the body axis."""
    from mocanet_anim import render
    from mocanet_anim.mocap import load_mocap
    from mocanet_anim.model.infer import track_to_model_space
    from mocanet_anim.motion.world import estimate_up

    root = shared_data / "mocap" / "cmu" / "przestr_motion-capture"
    clips = [p for sub in ("05", "06", "09", "10") for p in sorted((root / sub).glob("*.bvh"))[:2]]
    assert len(clips) == 5
    exact = ml.load_export_lifter().for_track(_track(np.ones((40, 15), np.float32)))
    head, axis = [], []
    for path in clips:
        motion = load_mocap(path, fps=30.0, end=64 / 30.0)
        for yaw in (-150.0, -100.0, -40.0, 40.0, 100.0, 150.0):
            for pitch in (0.0, 20.0):
                cam = render.fit_camera(motion.joints, 384, 384, yaw=yaw, pitch=pitch)
                src, _ = track_to_model_space(render.project(motion, cam))
                joints, up = ml.lift_windows(exact, src.astype(np.float64), mirror=True, with_up=True)
                _, right, cam_up, fwd = cam.basis()
                true = np.array([right[1], cam_up[1], -fwd[1]])  # world +Y in the lifter's camera frame
                head.append(np.degrees(np.arccos(np.clip(up @ true, -1.0, 1.0))))
                axis.append(np.degrees(np.arccos(np.clip(estimate_up(joints)[0] @ true, -1.0, 1.0))))
    print(f"up head {np.mean(head):.1f} deg, body axis {np.mean(axis):.1f} deg")
    assert np.mean(head) < 0.75 * np.mean(axis)
    assert np.mean(head) < 6.0
