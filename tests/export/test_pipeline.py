"""Pipeline stages on synthetic data with known answers: windows, root path, world frame, feet."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mocanet_anim import pipeline as P
from mocanet_anim import render, skeleton
from mocanet_anim.model import MoCaNet, space
from mocanet_anim.model.infer import retarget


@pytest.fixture(scope="module")
def raw_model() -> MoCaNet:
    """A randomly initialised model (untamed: its output changes with every input frame)."""
    torch.manual_seed(1)
    model = MoCaNet()
    walk = render.synthetic_motion("walk", 64).joints
    model.set_stats(*space.compute_stats(torch.from_numpy(walk[None])))
    return model.eval()


def _source(T: int) -> np.ndarray:
    motion = render.synthetic_motion("walk", T, 30.0, turn=40.0)
    cam = render.fit_camera(motion.joints, 320, 320, yaw=25.0)
    return P.track_to_model_space(render.project(motion, cam))[0]


@pytest.mark.parametrize("T", [2, 13, 37, 63, 64, 65, 250])
def test_windows_give_any_length(raw_model, T):
    src = _source(T)
    out = P.retarget_windows(raw_model, src, P.structure_code(raw_model, src))
    assert out.shape == (T, 15, 3) and np.all(np.isfinite(out))
    assert np.allclose(out[0, skeleton.ROOT, :2], src[0, skeleton.ROOT], atol=1e-6)


@pytest.mark.parametrize("T", [20, 45, 64])
def test_one_window_matches_whole_clip_inference(raw_model, T):
    """Up to one window the result is the model's own cross3d(src, src, src) (root-relative)."""
    src = _source(T)
    ours = P.retarget_windows(raw_model, src, P.structure_code(raw_model, src))
    ref = retarget(raw_model, src)
    rel = lambda x: x - x[:, skeleton.ROOT : skeleton.ROOT + 1]  # noqa: E731
    assert np.abs(rel(ours) - rel(ref)).max() < 1e-4


def test_long_clip_blends_without_seams(raw_model):
    """Windowed decoding of 400 frames stays close to one pass over the clip, seams included."""
    src = _source(400)
    s = P.structure_code(raw_model, src)
    ours = P.retarget_windows(raw_model, src, s)
    x = raw_model.joints_to_input(torch.from_numpy(src[None]))
    with torch.no_grad():
        X = raw_model.rotate(raw_model.decode(raw_model.encode_motion(x), s[None]), raw_model.view_matrices(raw_model.encode_view(x)))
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
    w16 = P.blend_weights(64, 16)
    assert np.all(w16[16:48] == 1.0) and w16[0] < 0.01 and w16[-1] < 0.01
    w = P.blend_weights(64, 32)
    assert w.shape == (64,) and w[0] < 0.01 and w[-1] < 0.01
    assert np.all(np.diff(w[:32]) > 0)
    # two neighbours (hop 32) cover their shared frames with weights that add up to one
    assert np.allclose(w[32:] + w[:32], 1.0, atol=1e-3)


def _camera_frame(world: np.ndarray, cam: render.Camera) -> np.ndarray:
    pos, right, up, fwd = cam.basis()
    rel = world - pos
    return np.stack([rel @ right, rel @ up, -(rel @ fwd)], axis=-1)


def test_root_path_from_hip_track_and_body_scale():
    """A walker crossing the view and coming closer: the path is recovered from the 2D track alone."""
    T = 60
    motion = render.synthetic_motion("walk", T, 30.0).joints.astype(np.float64)
    t = np.arange(T) / 30.0
    motion += np.stack([0.6 * t, 0 * t, 0.8 * t], -1)[:, None]  # to the left and toward the camera
    cam = render.Camera(640, 480, yaw=0.0, pitch=0.0, distance=6.0, fov=55.0)
    kp = render.project(motion, cam)
    truth = _camera_frame(motion, cam)
    path = P.root_trajectory(kp, (640, 480), truth, 30.0, fov=55.0)
    true_path = truth[:, skeleton.ROOT] - truth[0, skeleton.ROOT]
    err = np.linalg.norm(path - true_path, axis=-1)
    assert err.max() < 0.12 * np.linalg.norm(true_path[-1]), (err.max(), true_path[-1])


@pytest.mark.parametrize("travel", [False, True])
def test_world_frame_recovered_from_a_tilted_camera(travel):
    """Known ground truth seen through a tilted, turned camera: up, facing and ground come back."""
    T = 90
    world = render.synthetic_motion("walk", T, 30.0).joints.astype(np.float64)
    if travel:  # walk a curve: the feet then span the ground plane
        a = np.linspace(0.0, np.pi, T)
        world += np.stack([1.5 * (1 - np.cos(a)), 0 * a, 1.5 * np.sin(a)], -1)[:, None]
    world[..., 0] -= world[0, skeleton.ROOT, 0]
    world[..., 2] -= world[0, skeleton.ROOT, 2]
    cam = render.Camera(320, 320, yaw=70.0, pitch=25.0, distance=5.0)
    cam_j = _camera_frame(world, cam)
    h = skeleton.height(world)
    got, info = P.camera_to_world(cam_j, 30.0, ankle_height=0.08 / h)
    assert info["up_source"] == ("ground plane" if travel else "body axis")
    assert abs(info["camera_tilt_deg"] - 25.0) < 3.0
    err = np.linalg.norm(got - world, axis=-1)
    assert err.mean() < 0.03 * h, err.mean()
    assert np.all(got[:, skeleton.NECK, 1] > got[:, skeleton.MID_HIP, 1])


def _planted_clip(noise: float = 0.005, seed: int = 0) -> tuple[np.ndarray, slice]:
    """Standing still with 5 mm jitter; the left foot lifts and steps forward in frames 20-39."""
    T = 60
    j = render.synthetic_motion("stand", T, 30.0).joints.astype(np.float64)
    lift = slice(20, 40)
    ph = np.sin(np.linspace(0, np.pi, 20))
    j[lift, skeleton.L_ANKLE, 1] += 0.15 * ph
    j[lift, skeleton.L_ANKLE, 2] += 0.25 * np.linspace(0, 1, 20)
    j[40:, skeleton.L_ANKLE, 2] += 0.25
    j[lift, skeleton.L_KNEE] = 0.5 * (j[lift, skeleton.L_HIP] + j[lift, skeleton.L_ANKLE]) + np.array([0, 0, 0.1])
    j[40:, skeleton.L_KNEE, 2] += 0.125
    rng = np.random.default_rng(seed)
    return j + rng.normal(0, noise, j.shape), lift


def test_contacts_found_and_planted_feet_held_still():
    j, lift = _planted_clip()
    c = P.detect_contacts(j, 30.0)
    assert c[:, 0].mean() > 0.9  # the right foot never moves
    assert not c[25:35, 1].any() and c[:15, 1].all() and c[45:, 1].all()
    locked = P.lock_feet(j, c, 30.0)
    r = locked[:, skeleton.R_ANKLE]
    assert np.abs(np.diff(r[c[:, 0]], axis=0)).max() < 1e-9  # held at one point
    assert np.abs(np.diff(j[:, skeleton.R_ANKLE], axis=0)).max() > 0.005  # it was jittering before
    # leg lengths kept by the knee re-solve
    for hip, knee, ankle in P._LEGS:
        for a, b in ((hip, knee), (knee, ankle)):
            before = np.linalg.norm(j[:, a] - j[:, b], axis=-1)
            after = np.linalg.norm(locked[:, a] - locked[:, b], axis=-1)
            assert np.allclose(before, after, atol=1e-6)
    # the swing is left free (it only follows the body where the pelvis was lowered to reach a target)
    sw = slice(25, 35)
    moved = locked[sw, skeleton.L_ANKLE] - j[sw, skeleton.L_ANKLE]
    hip_moved = locked[sw, skeleton.MID_HIP] - j[sw, skeleton.MID_HIP]
    assert np.abs(moved - hip_moved).max() < 1e-9 and np.abs(hip_moved).max() < 0.02
    assert P.foot_skate_cm(locked, c) < 1e-6 < P.foot_skate_cm(j, c)


def test_root_motion_modes():
    j, _ = _planted_clip(noise=0.0)
    j = j + np.linspace(0, 1, len(j))[:, None, None] * np.array([0.5, 0.1, 1.0])
    inplace = P.apply_root_motion_joints(j, "in-place")
    assert np.allclose(inplace[:, skeleton.ROOT][:, [0, 2]], 0.0)
    assert np.allclose(inplace[:, skeleton.ROOT, 1], j[:, skeleton.ROOT, 1])
    ground = P.apply_root_motion_joints(j, "ground", ankle_height=0.05)
    low = ground[:, list(P._ANKLES), 1].min(axis=1)
    assert np.allclose(low, 0.05 * skeleton.height(j))
    assert np.allclose(ground[..., [0, 2]], j[..., [0, 2]])
    assert np.array_equal(P.apply_root_motion_joints(j, "full"), j)


def test_rig_proportions_drawn_into_the_source_motion():
    src = _source(40)
    from mocanet_anim.rigs import load_rig

    rest = load_rig("mixamo").canonical_rest_joints()
    out = P.rig_structure_sequence(src, rest)
    assert out.shape == src.shape and abs(skeleton.height(out) - P.REFERENCE_HEIGHT) < 1e-6
    want = skeleton.group_lengths(rest[None]) / skeleton.height(rest[None])
    got = skeleton.group_lengths(out) / skeleton.height(out)
    assert np.allclose(got, want, rtol=0.05)


def test_model_space_matches_the_training_normalisation():
    from mocanet_anim.train.data import REFERENCE_HEIGHT, track_to_metres

    assert P.REFERENCE_HEIGHT == REFERENCE_HEIGHT
    kp = render.project(render.synthetic_motion("wave", 30), render.Camera(320, 240))
    assert np.allclose(P.track_to_model_space(kp)[0], track_to_metres(kp), atol=1e-5)


def test_depth_flips_of_a_few_frames_are_repaired_and_nothing_else_moves():
    motion = render.synthetic_motion("walk", 60, 30.0, turn=30.0)
    R = P._rot_y(np.radians(40.0))
    cam = motion.joints.astype(np.float64) @ R.T  # camera frame, the body turned 40 degrees
    assert np.allclose(P.fix_depth_flips(cam), cam)  # a consistent clip is left alone
    broken = cam.copy()
    # mirror the right forearm in depth for frames 20-22 (the wrist moves, its 2D stays)
    e, w = skeleton.JOINT_NAMES.index("r_elbow"), skeleton.JOINT_NAMES.index("r_wrist")
    bone = broken[20:23, w] - broken[20:23, e]
    broken[20:23, w] = broken[20:23, e] + bone * np.array([1.0, 1.0, -1.0])
    assert not np.allclose(broken, cam)
    fixed = P.fix_depth_flips(broken)
    assert np.allclose(fixed[..., :2], broken[..., :2])  # the 2D projection is kept exactly
    assert np.allclose(fixed, cam, atol=1e-9)


def test_a_low_frame_rate_clip_is_run_at_the_model_rate(raw_model):
    """A 10 fps track reaches the model at 30 fps (its training rate) and comes back at 10 fps."""
    from mocanet_anim.rigs import load_rig
    from mocanet_anim.types import PoseTrack2D

    motion = render.synthetic_motion("walk", 88, 30.0)
    cam = render.fit_camera(motion.joints, 256, 256, yaw=30.0, pitch=5.0)
    kp = render.project(motion, cam).astype(np.float64)
    up = P.at_model_rate(kp[::3], 10.0, 30.0)
    assert up.shape[0] == 88  # 29 intervals x 3 + 1
    assert np.abs(up - kp).max() < 0.02 * 256  # the 30 fps motion, up to linear interpolation
    assert np.allclose(P.from_model_rate(up, 30.0, 10.0, 30), kp[::3])  # and back, exactly
    low = PoseTrack2D(kp[::3].astype(np.float32), np.ones((30, 15)), 10.0, (256, 256))
    res = P.run_pipeline(low, raw_model, load_rig("canonical"), P.PipelineOptions(foot_lock=False), ik=False)
    assert res.joints.shape == (30, 15, 3) and res.fps == 10.0


def _camera_frame_walk() -> np.ndarray:
    motion = render.synthetic_motion("walk", 40, 30.0, turn=30.0)
    return motion.joints.astype(np.float64) @ P._rot_y(np.radians(40.0)).T


def _unit_bones(joints: np.ndarray) -> np.ndarray:
    v = skeleton.limb_vectors(joints)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_blend_pose3d_mixes_bone_directions_and_keeps_the_models_lengths():
    cam = _camera_frame_walk()  # the "model's" joints (x right, y up, z toward)
    other = P._rot_y(np.radians(50.0))  # the estimator sees the body turned 50 degrees further
    truth = (cam - cam[:, skeleton.ROOT : skeleton.ROOT + 1]) @ other.T * 0.8  # another scale
    landmarks = truth * np.array([1.0, -1.0, -1.0])  # in the estimator's axes (y down, z away)
    assert np.allclose(P.blend_pose3d(cam, landmarks, 0.0), cam)
    full = P.blend_pose3d(cam, landmarks, 1.0)
    assert np.allclose(_unit_bones(full), _unit_bones(truth), atol=1e-9)  # the landmarks' directions
    half = P.blend_pose3d(cam, landmarks, 0.5)
    for out in (full, half):
        assert np.allclose(out[:, skeleton.ROOT], cam[:, skeleton.ROOT])
        assert np.allclose(skeleton.limb_lengths(out), skeleton.limb_lengths(cam))  # the model's lengths
    # equal weights: each bone halfway between the two directions
    a = np.arccos(np.clip(np.sum(_unit_bones(half) * _unit_bones(cam), -1), -1, 1))
    b = np.arccos(np.clip(np.sum(_unit_bones(half) * _unit_bones(truth), -1), -1, 1))
    assert np.allclose(a, b, atol=1e-9) and a.max() > 0.1


def test_blend_pose3d_with_degenerate_landmarks_keeps_the_model():
    cam = _camera_frame_walk()
    landmarks = np.zeros_like(cam)  # every landmark bone has zero length
    assert np.allclose(P.blend_pose3d(cam, landmarks, 0.5), cam)


def test_pipeline_uses_the_tracks_3d_landmarks_only_when_present(raw_model):
    from mocanet_anim.rigs import load_rig
    from mocanet_anim.types import PoseTrack2D

    motion = render.synthetic_motion("walk", 48, 30.0)
    cam = render.fit_camera(motion.joints, 256, 256, yaw=30.0, pitch=5.0)
    kp = render.project(motion, cam)
    truth = motion.joints - motion.joints[:, skeleton.ROOT : skeleton.ROOT + 1]
    pos, right, up, fwd = cam.basis()
    landmarks = np.stack((truth @ right, -(truth @ up), truth @ fwd), axis=-1)  # estimator axes
    rig = load_rig("canonical")
    opts = P.PipelineOptions(foot_lock=False, smooth=0.0)
    plain = P.run_pipeline(PoseTrack2D(kp, np.ones((48, 15)), 30.0, (256, 256)), raw_model, rig, opts, ik=False)
    with_lm = PoseTrack2D(kp, np.ones((48, 15)), 30.0, (256, 256), landmarks_3d=landmarks)
    fused = P.run_pipeline(with_lm, raw_model, rig, opts, ik=False)
    off = P.run_pipeline(with_lm, raw_model, rig, P.PipelineOptions(foot_lock=False, smooth=0.0, pose3d_weight=0.0), ik=False)
    assert plain.world["pose3d_weight"] == 0.0 and fused.world["pose3d_weight"] == 0.5
    assert np.allclose(off.joints, plain.joints)

    def err(res):  # camera-frame bone directions against the truth's (x right, y up, z toward)
        true_cam = landmarks * np.array([1.0, -1.0, -1.0])
        return np.degrees(np.arccos(np.clip(np.sum(_unit_bones(res.camera_joints) * _unit_bones(true_cam), -1), -1, 1))).mean()

    assert err(fused) < err(plain)  # the untrained model is far off; the landmarks pull it toward the truth


def test_default_smoothing_acts_at_30_fps():
    """The default 3D smoothing window spans enough frames at 30 fps to filter (at least 5)."""
    rng = np.random.default_rng(1)
    t = np.arange(90) / 30.0
    clean_path = np.stack([np.sin(2 * np.pi * 1.0 * t)] * 3, -1)[:, None, :].repeat(15, axis=1)  # 1 Hz motion
    noisy = clean_path + rng.normal(0.0, 0.01, clean_path.shape)
    out = P.smooth_joints(noisy, 30.0, P.PipelineOptions().smooth)
    assert np.abs(out - clean_path).mean() < 0.7 * np.abs(noisy - clean_path).mean()  # noise reduced
    assert np.abs(out - clean_path)[5:-5].max() < 0.05  # the 1 Hz motion itself kept
