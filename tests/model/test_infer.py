"""Model loading and windowed inference on synthetic data with known answers (:mod:`mocanet_anim.model.infer`)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mocanet_anim import render, skeleton
from mocanet_anim.errors import InputError, ModelError
from mocanet_anim.model import infer, space
from mocanet_anim.rigs import load_rig
from mocanet_anim.timeseries import REFERENCE_HEIGHT


def _source(T: int) -> np.ndarray:
    motion = render.synthetic_motion("walk", T, 30.0, turn=40.0)
    cam = render.fit_camera(motion.joints, 320, 320, yaw=25.0)
    return infer.track_to_model_space(render.project(motion, cam))[0]


@pytest.mark.parametrize("T", [2, 13, 37, 63, 64, 65, 250])
def test_windows_give_any_length(raw_model, T):
    src = _source(T)
    out = infer.retarget_windows(raw_model, src, infer.structure_code(raw_model, src))
    assert out.shape == (T, 15, 3) and np.all(np.isfinite(out))
    assert np.allclose(out[0, skeleton.ROOT, :2], src[0, skeleton.ROOT], atol=1e-6)


@pytest.mark.parametrize("T", [20, 45, 64])
def test_one_window_matches_whole_clip_inference(raw_model, T):
    """Up to one window the result is the model's own cross3d(src, src, src) (root-relative)."""
    src = _source(T)
    ours = infer.retarget_windows(raw_model, src, infer.structure_code(raw_model, src))
    ref = infer.retarget(raw_model, src)
    rel = lambda x: x - x[:, skeleton.ROOT : skeleton.ROOT + 1]  # noqa: E731
    assert np.abs(rel(ours) - rel(ref)).max() < 1e-4


def test_long_clip_blends_without_seams(raw_model):
    """Windowed decoding of 400 frames stays close to one pass over the clip, seams included."""
    src = _source(400)
    s = infer.structure_code(raw_model, src)
    ours = infer.retarget_windows(raw_model, src, s)
    x = raw_model.joints_to_input(torch.from_numpy(src[None]))
    with torch.no_grad():
        X = raw_model.rotate(
            raw_model.decode(raw_model.encode_motion(x), s[None]), raw_model.view_matrices(raw_model.encode_view(x))
        )
        whole = space.denormalize(space.from_channels(X, 3), raw_model.mean, raw_model.std)[0, :, :14].numpy()
    ours_rel = (ours - ours[:, skeleton.ROOT : skeleton.ROOT + 1])[:, list(space.SLOT_JOINTS)]
    h = skeleton.height(ours)
    err = np.linalg.norm(ours_rel - whole, axis=-1).mean(axis=1) / h  # (T,)
    assert np.median(err) < 0.02, np.median(err)
    # no jump at the seams: the largest frame-to-frame change is no larger than in the single pass
    step = np.linalg.norm(np.diff(ours_rel, axis=0), axis=-1).mean(axis=1)
    step_whole = np.linalg.norm(np.diff(whole, axis=0), axis=-1).mean(axis=1)
    assert step.max() <= 1.2 * step_whole.max()


def test_blend_weights_fade_in_and_out():
    w16 = infer.blend_weights(64, 16)
    assert np.all(w16[16:48] == 1.0) and w16[0] < 0.01 and w16[-1] < 0.01
    w = infer.blend_weights(64, 32)
    assert w.shape == (64,) and w[0] < 0.01 and w[-1] < 0.01
    assert np.all(np.diff(w[:32]) > 0)
    # two neighbours (hop 32) cover their shared frames with weights that add up to one
    assert np.allclose(w[32:] + w[:32], 1.0, atol=1e-3)


def test_rig_proportions_drawn_into_the_source_motion():
    src = _source(40)
    rest = load_rig("mixamo").canonical_rest_joints()
    out = infer.rig_structure_sequence(src, rest)
    assert out.shape == src.shape and abs(skeleton.height(out) - REFERENCE_HEIGHT) < 1e-6
    want = skeleton.group_lengths(rest[None]) / skeleton.height(rest[None])
    got = skeleton.group_lengths(out) / skeleton.height(out)
    assert np.allclose(got, want, rtol=0.05)


def test_model_space_is_y_up_at_the_reference_height_from_the_first_root():
    kp = render.project(render.synthetic_motion("wave", 30), render.Camera(320, 240))
    xy, k = infer.track_to_model_space(kp)
    assert xy.dtype == np.float32 and xy.shape == (30, 15, 2)
    assert np.allclose(xy[0, skeleton.ROOT], 0.0, atol=1e-6)
    assert abs(skeleton.height(xy) - REFERENCE_HEIGHT) < 1e-5
    # y flipped (pixel rows grow downward), everything scaled by k model units per pixel
    kp_hip = skeleton.recompute_neck_and_hip(kp.astype(np.float64))
    assert np.allclose(xy[..., 1], -(kp_hip[..., 1] - kp_hip[0, skeleton.ROOT, 1]) * k, atol=1e-4)
    assert np.allclose(k, REFERENCE_HEIGHT / skeleton.height(kp_hip * np.array([1.0, -1.0])))


def test_model_space_refuses_bad_tracks():
    kp = render.project(render.synthetic_motion("wave", 10), render.Camera(320, 240))
    with pytest.raises(InputError, match=r"\(T, 15, 2\)"):
        infer.track_to_model_space(kp[:, :14])
    bad = kp.copy()
    bad[3, 2, 0] = np.nan
    with pytest.raises(InputError, match="NaN"):
        infer.track_to_model_space(bad)
    with pytest.raises(InputError, match="no body extent"):
        infer.track_to_model_space(np.zeros((10, 15, 2)))


def test_the_training_data_uses_the_same_normalisation():
    from mocanet_anim.train.data import track_to_metres

    kp = render.project(render.synthetic_motion("wave", 30), render.Camera(320, 240))
    assert np.array_equal(infer.track_to_model_space(kp)[0], track_to_metres(kp))


def test_model_rate_and_back():
    """A 10 fps track goes to 30 fps (the model's training rate) and comes back at 10 fps exactly."""
    motion = render.synthetic_motion("walk", 88, 30.0)
    cam = render.fit_camera(motion.joints, 256, 256, yaw=30.0, pitch=5.0)
    kp = render.project(motion, cam).astype(np.float64)
    up = infer.at_model_rate(kp[::3], 10.0, 30.0)
    assert up.shape[0] == 88  # 29 intervals x 3 + 1
    assert np.abs(up - kp).max() < 0.02 * 256  # the 30 fps motion, up to linear interpolation
    assert np.allclose(infer.from_model_rate(up, 30.0, 10.0, 30), kp[::3])  # and back, exactly
    assert infer.at_model_rate(kp, 30.0, 30.0) is kp
    assert np.array_equal(infer.from_model_rate(kp, 30.0, 30.0, 10), kp[:10])


@pytest.mark.parametrize("T", [2, 7, 24, 25, 64])
def test_short_clips_are_padded_to_a_multiple_of_8_of_at_least_24_frames(T):
    assert infer.padded_length(T) % 8 == 0 and infer.padded_length(T) >= max(T, infer.MIN_FRAMES)
    seq = np.arange(T, dtype=np.float64)[:, None]
    padded = infer.pad_to_model_length(seq)
    assert padded.shape[0] == infer.padded_length(T)
    assert np.array_equal(padded[:T], seq) and np.all(padded[T:] == seq[-1])
    with pytest.raises(InputError, match="too short"):
        infer.pad_to_model_length(seq[:1])


def test_windows_cover_the_clip_and_the_last_one_ends_at_its_end():
    W, starts = infer.window_layout(200, 64, 32)
    assert W == 64 and starts[0] == 0 and starts[-1] == 200 - 64
    assert all(b - a <= 64 - 32 for a, b in zip(starts, starts[1:]))
    assert infer.window_layout(30, 64, 32) == (32, [0])
    wins = infer.windows(np.arange(30, dtype=np.float32)[:, None, None], 32, [0])
    assert wins.shape == (1, 32, 1, 1) and np.all(wins[0, 30:] == 29)
    with pytest.raises(InputError, match="too short"):
        infer.window_layout(1, 64, 32)


def test_load_export_model_refuses_a_missing_default_and_pickles(tmp_path, monkeypatch):
    monkeypatch.setattr(infer, "DEFAULT_MODEL", tmp_path / "none.safetensors")
    with pytest.raises(ModelError, match="--model"):
        infer.load_export_model(None)
    with pytest.raises(ModelError, match="not found"):
        infer.load_export_model(tmp_path / "missing.safetensors")
    pickle = tmp_path / "model.pt"
    pickle.write_bytes(b"\x80\x04" + b"\0" * 16)
    with pytest.raises(ModelError, match="pickle"):
        infer.load_export_model(pickle)
