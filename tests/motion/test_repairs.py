"""Repairs of camera-frame joints: depth flips undone, the pose estimator's 3D blended in, one length per bone."""

from __future__ import annotations

import numpy as np

from mocanet_anim import render, skeleton
from mocanet_anim.motion.repairs import blend_pose3d, bone_vectors, fix_depth_flips, from_bone_vectors, steady_limbs
from mocanet_anim.motion.world import rot_y


def test_depth_flips_of_a_few_frames_are_repaired_and_nothing_else_moves():
    motion = render.synthetic_motion("walk", 60, 30.0, turn=30.0)
    R = rot_y(np.radians(40.0))
    cam = motion.joints.astype(np.float64) @ R.T  # camera frame, the body turned 40 degrees
    assert np.allclose(fix_depth_flips(cam), cam)  # a consistent clip is left alone
    broken = cam.copy()
    # mirror the right forearm in depth for frames 20-22 (the wrist moves, its 2D stays)
    e, w = skeleton.JOINT_NAMES.index("r_elbow"), skeleton.JOINT_NAMES.index("r_wrist")
    bone = broken[20:23, w] - broken[20:23, e]
    broken[20:23, w] = broken[20:23, e] + bone * np.array([1.0, 1.0, -1.0])
    assert not np.allclose(broken, cam)
    fixed = fix_depth_flips(broken)
    assert np.allclose(fixed[..., :2], broken[..., :2])  # the 2D projection is kept exactly
    assert np.allclose(fixed, cam, atol=1e-9)


def _camera_frame_walk() -> np.ndarray:
    motion = render.synthetic_motion("walk", 40, 30.0, turn=30.0)
    return motion.joints.astype(np.float64) @ rot_y(np.radians(40.0)).T


def _unit_bones(joints: np.ndarray) -> np.ndarray:
    v = skeleton.limb_vectors(joints)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_blend_pose3d_mixes_bone_directions_and_keeps_the_models_lengths():
    cam = _camera_frame_walk()  # the "model's" joints (x right, y up, z toward)
    other = rot_y(np.radians(50.0))  # the estimator sees the body turned 50 degrees further
    truth = (cam - cam[:, skeleton.ROOT : skeleton.ROOT + 1]) @ other.T * 0.8  # another scale
    landmarks = truth * np.array([1.0, -1.0, -1.0])  # in the estimator's axes (y down, z away)
    assert np.allclose(blend_pose3d(cam, landmarks, 0.0), cam)
    full = blend_pose3d(cam, landmarks, 1.0)
    assert np.allclose(_unit_bones(full), _unit_bones(truth), atol=1e-9)  # the landmarks' directions
    half = blend_pose3d(cam, landmarks, 0.5)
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
    assert np.allclose(blend_pose3d(cam, landmarks, 0.5), cam)


def test_bone_vectors_rebuild_the_joints_from_the_root():
    cam = _camera_frame_walk()
    bones = bone_vectors(cam)
    assert np.all(bones[:, skeleton.ROOT] == 0.0)
    for child, parent in enumerate(skeleton.PARENTS):
        if parent >= 0:
            assert np.allclose(bones[:, child], cam[:, child] - cam[:, parent])
    assert np.allclose(from_bone_vectors(cam[:, skeleton.ROOT], bones), cam, atol=1e-12)


def test_depth_flips_leave_short_clips_alone():
    cam = _camera_frame_walk()[:2]
    out = fix_depth_flips(cam)
    assert np.array_equal(out, cam) and out is not cam


def _two_state_reference(step: np.ndarray, unary: np.ndarray) -> np.ndarray:
    """The dynamic programme written with numpy per frame, to check the plain-float one against."""
    n = step.shape[0] + 1
    cost = np.array(unary, dtype=np.float64)
    back = np.zeros((n, 2), dtype=np.int64)
    for k in range(1, n):
        total = cost[:, None] + step[k - 1]
        back[k] = np.argmin(total, axis=0)
        cost = total[back[k], [0, 1]] + unary
    state = np.zeros(n, dtype=np.int64)
    state[-1] = int(np.argmin(cost))
    for k in range(n - 1, 0, -1):
        state[k - 1] = back[k, state[k]]
    return state


def test_the_two_state_path_is_the_cheapest_one_ties_to_state_0():
    from mocanet_anim._viterbi import two_state_path

    rng = np.random.default_rng(7)
    for trial in range(200):
        n = int(rng.integers(1, 300))
        step = rng.random((n - 1, 2, 2)) * rng.choice([0.01, 1.0, 100.0])
        if trial % 3 == 0:
            step = np.round(step, 1)  # many ties
        unary = np.array([0.0, 0.0 if trial % 5 == 0 else rng.random()])
        assert np.array_equal(two_state_path(step, unary), _two_state_reference(step, unary)), trial
    # brute force on short chains: no other path costs less
    for n in range(1, 8):
        step, unary = rng.random((n - 1, 2, 2)), np.array([0.0, 0.2])
        path = two_state_path(step, unary)

        best = min(_path_cost(step, unary, [(m >> i) & 1 for i in range(n)]) for m in range(2**n))
        assert _path_cost(step, unary, list(path)) <= best + 1e-12


def _path_cost(step: np.ndarray, unary: np.ndarray, path: list[int]) -> float:
    return sum(unary[s] for s in path) + sum(step[k, path[k], path[k + 1]] for k in range(len(path) - 1))


def test_steady_limbs_gives_each_bone_one_length_left_as_right_and_keeps_its_directions():
    cam = _camera_frame_walk()
    rng = np.random.default_rng(3)
    bones = bone_vectors(cam)
    # per-frame length noise (like a lifter's) and a right leg 4 % longer than the left
    noisy = bones * rng.uniform(0.9, 1.1, size=bones.shape[:2])[..., None]
    noisy[:, [skeleton.R_KNEE, skeleton.R_ANKLE]] *= 1.04
    noisy = from_bone_vectors(cam[:, skeleton.ROOT] + 0.1, noisy)
    out = steady_limbs(noisy)
    length = np.linalg.norm(bone_vectors(out), axis=-1)  # (T, 15)
    np.testing.assert_allclose(length, length[:1].repeat(len(out), axis=0), atol=1e-12)  # one length per bone
    np.testing.assert_allclose(length[0], length[0, list(skeleton.MIRROR)], atol=1e-12)  # left as right
    med = np.median(np.linalg.norm(bone_vectors(noisy), axis=-1), axis=0)
    np.testing.assert_allclose(length[0], 0.5 * (med + med[list(skeleton.MIRROR)]), atol=1e-12)

    def unit(b):
        return b / np.maximum(np.linalg.norm(b, axis=-1, keepdims=True), 1e-12)

    np.testing.assert_allclose(unit(bone_vectors(out)), unit(bone_vectors(noisy)), atol=1e-12)  # directions kept
    np.testing.assert_allclose(out[:, skeleton.ROOT], noisy[:, skeleton.ROOT])  # the root stays
    # a body that already has one length per bone, symmetric, is left as it is
    np.testing.assert_allclose(steady_limbs(cam), cam, atol=1e-6)  # (float32 synthetic motion)
