"""Root-bone extraction: a ground-level root carrying travel and heading, world poses unchanged.

Checks by forward kinematics: every original joint keeps its world position (1e-6 m) and rotation;
the root's rotation is a pure turn about +Y that follows the hips' heading through a turning walk;
its path is the hips' ground-plane path, at height 0 while the hips are at rest height.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mocanet_anim import render
from mocanet_anim.errors import InputError
from mocanet_anim.rigs import forward_kinematics, load_rig, solve_ik
from mocanet_anim.rigs import rotations as rot
from mocanet_anim.rigs.root_bone import extract_root_bone, find_ground_root, heading_twist
from mocanet_anim.types import Animation, Joints3D

Y = np.array([0.0, 1.0, 0.0])


def quat_y(angle: np.ndarray) -> np.ndarray:
    """(T, 4) w-x-y-z quaternions of turns by ``angle`` radians about +Y."""
    return rot.matrix_to_quat(rot.axis_angle_to_matrix(np.broadcast_to(Y, np.shape(angle) + (3,)), angle))


def turning_walk(rig_name: str = "mixamo", frames: int = 60, turn_deg: float = 120.0, bob: float = 0.03, seed: int = 0):
    """An animation on a built-in rig whose hips turn by ``turn_deg`` while travelling along a curve.

    The hips' world rotation is a heading ``psi(t)`` about +Y times a small sway about horizontal
    axes (so the heading must be separated from the swing); the hips bob by ``bob`` m below their rest
    height; every other driven bone swings smoothly.

    Returns:
        ``(animation, psi (T,) radians)``.
    """
    rig = load_rig(rig_name)
    anim = rig.to_animation_rest(frames)
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / 30.0
    psi = np.radians(turn_deg) * t / t[-1]
    sway = Rotation.from_rotvec(np.stack([0.15 * np.sin(5 * t), np.zeros_like(t), 0.1 * np.cos(4 * t)], -1))
    hips_q = (Rotation.from_rotvec(psi[:, None] * Y) * sway).as_quat()[:, [3, 0, 1, 2]]
    hips = find_ground_root(anim) or 0  # the hips: below a ground root, else the root itself
    anim.rotations[:, hips] = rot.quat_multiply(hips_q, anim.rest_rotations[hips])
    for b in range(hips + 1, rig.num_bones):
        axis = rng.normal(size=3)
        angle = 0.3 * np.sin(2 * np.pi * 0.8 * t + rng.uniform(0, 6))
        anim.rotations[:, b] = rot.quat_multiply(
            rot.matrix_to_quat(rot.axis_angle_to_matrix(np.broadcast_to(axis, (frames, 3)), angle)),
            anim.rest_rotations[b],
        )
    heading = np.stack([np.sin(psi), np.zeros_like(psi), np.cos(psi)], -1)
    travel = np.cumsum(1.3 / 30.0 * heading, axis=0)
    dip = bob * 0.5 * (1 - np.cos(4 * np.pi * t))  # 0 .. bob, below the rest height
    anim.root_translation[:] = anim.rest_translations[0] + travel - dip[:, None] * Y
    return anim, psi


def world(anim: Animation) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    pos, rots = forward_kinematics(anim)
    return {n: (pos[:, i], rots[:, i]) for i, n in enumerate(anim.joint_names)}


def assert_world_unchanged(before: Animation, after: Animation, skip: tuple[str, ...] = ()) -> None:
    w0, w1 = world(before), world(after)
    for name, (p, r) in w0.items():
        if name in skip:
            continue
        np.testing.assert_allclose(w1[name][0], p, atol=1e-6, err_msg=name)
        np.testing.assert_allclose(w1[name][1], r, atol=1e-6, err_msg=name)


def yaw_degrees(q: np.ndarray) -> np.ndarray:
    """Unwrapped turn about +Y (degrees) of (T, 4) quaternions that turn about +Y only."""
    return np.degrees(np.unwrap(2.0 * np.arctan2(q[:, 2], q[:, 0])))


def test_turning_walk_keeps_world_poses_and_moves_the_root_on_the_ground():
    anim, psi = turning_walk(bob=0.0)
    out = extract_root_bone(anim)
    out.validate()
    assert out.joint_names == ("root",) + anim.joint_names
    assert out.parents[0] == -1 and out.parents[1] == 0 and np.all(out.parents[2:] == anim.parents[1:] + 1)
    np.testing.assert_allclose(out.rest_translations[0], 0.0)
    np.testing.assert_allclose(out.rest_rotations[0], [1.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(out.rest_translations[1], anim.rest_translations[0])  # the bind pose is kept
    assert_world_unchanged(anim, out)
    hips = anim.root_translation
    np.testing.assert_allclose(out.root_translation[:, [0, 2]], hips[:, [0, 2]], atol=1e-9)
    np.testing.assert_allclose(out.root_translation[:, 1], 0.0, atol=1e-9)  # hips at rest height: on the ground
    root_q = out.rotations[:, 0]
    np.testing.assert_allclose(root_q[:, [1, 3]], 0.0, atol=1e-12)  # a turn about +Y only
    np.testing.assert_allclose(yaw_degrees(root_q), np.degrees(psi), atol=1e-6)
    assert np.linalg.norm(np.diff(out.root_translation, axis=0), axis=-1).sum() > 2.0  # it travels


def test_the_hips_bob_stays_exact_and_the_root_follows_only_their_height_change():
    anim, _ = turning_walk(bob=0.03)
    out = extract_root_bone(anim)
    assert_world_unchanged(anim, out)
    dip = anim.root_translation[:, 1] - anim.rest_translations[0, 1]
    np.testing.assert_allclose(out.root_translation[:, 1], dip, atol=1e-9)
    assert -0.03 - 1e-9 <= out.root_translation[:, 1].min() and out.root_translation[:, 1].max() <= 1e-9


def test_heading_is_the_twist_about_up():
    a = np.linspace(-3.0, 3.0, 25)
    swing = Rotation.from_rotvec(np.stack([0.4 * np.cos(a), np.zeros_like(a), 0.5 * np.sin(a)], -1))
    m = (Rotation.from_rotvec(a[:, None] * Y) * swing).as_matrix()
    diff = (yaw_degrees(heading_twist(m)) - np.degrees(a) + 180.0) % 360.0 - 180.0  # same turn, any branch
    np.testing.assert_allclose(diff, 0.0, atol=1e-9)
    # upside down (180 deg about a horizontal axis): undefined, the previous heading is held
    flips = np.stack([rot.axis_angle_to_matrix(Y, 0.7), rot.axis_angle_to_matrix(np.array([1.0, 0.0, 0.0]), np.pi)])
    np.testing.assert_allclose(heading_twist(flips), np.repeat(quat_y(np.array(0.7))[None], 2, axis=0), atol=1e-12)


def test_a_full_turn_stays_continuous():
    anim, psi = turning_walk(frames=90, turn_deg=400.0, bob=0.0)
    out = extract_root_bone(anim)
    q = out.rotations[:, 0]
    assert np.all(np.sum(q[1:] * q[:-1], axis=-1) > 0)  # sign-continuous keys
    np.testing.assert_allclose(yaw_degrees(q), np.degrees(psi), atol=1e-6)
    assert_world_unchanged(anim, out)


def test_ik_walk_that_turns():
    """A walk solved by IK onto Mixamo: the root turns with the body and world poses are kept."""
    j = render.synthetic_motion("walk", 60, 30.0, turn=90.0)
    heading = np.radians(90.0) * np.arange(60) / 60.0
    step = np.stack([np.sin(heading), np.zeros(60), np.cos(heading)], -1) * (1.2 / 30.0)
    j = Joints3D(j.joints + np.cumsum(step, axis=0)[:, None].astype(np.float32), j.fps)
    anim = solve_ik(j, "mixamo")
    out = extract_root_bone(anim)
    assert_world_unchanged(anim, out)
    yaw = yaw_degrees(out.rotations[:, 0])
    assert abs(yaw[0]) < 5.0 and abs(yaw[-1] - 90.0 * 59 / 60) < 5.0
    assert np.all(np.diff(yaw) > -2.0)  # turns one way, up to the pelvis's sway
    np.testing.assert_allclose(out.root_translation[:, [0, 2]], anim.root_translation[:, [0, 2]], atol=1e-9)
    assert np.abs(out.root_translation[:, 1]).max() < 0.1


def test_an_existing_ground_root_carries_the_motion():
    """UE5 mannequin: its own 'root' (on the ground) is reused, nothing is added."""
    anim, psi = turning_walk("ue5_mannequin", bob=0.0)
    assert find_ground_root(anim) == 1
    out = extract_root_bone(anim)
    assert out.joint_names == anim.joint_names
    assert_world_unchanged(anim, out, skip=("root",))
    np.testing.assert_allclose(yaw_degrees(out.rotations[:, 0]), np.degrees(psi), atol=1e-6)
    w = world(anim)
    np.testing.assert_allclose(out.root_translation[:, [0, 2]], w["pelvis"][0][:, [0, 2]], atol=1e-9)
    np.testing.assert_allclose(out.root_translation[:, 1], 0.0, atol=1e-9)
    assert out.meta["root_bone"] == "root"


def test_a_hips_root_is_not_a_ground_root():
    for name in ("mixamo", "smpl", "canonical"):
        assert find_ground_root(load_rig(name).to_animation_rest(2)) is None


def test_a_rest_pose_below_the_ground_is_stood_on_it():
    """BVH-style: the root's rest OFFSET is zero, so the rest pose's feet are a metre below Y = 0."""
    anim, _ = turning_walk(bob=0.0)
    sunk = Animation(
        anim.joint_names,
        anim.parents,
        anim.rest_translations * [1, 1, 1],
        anim.rest_rotations,
        anim.rotations,
        anim.root_translation,
        anim.fps,
    )
    sunk.rest_translations[0] = 0.0
    out = extract_root_bone(sunk)
    assert_world_unchanged(sunk, out)
    assert np.abs(out.root_translation[:, 1]).max() < 0.05  # not the hips' full height


def test_name_clash_and_empty_name_are_input_errors():
    anim, _ = turning_walk(frames=4)
    with pytest.raises(InputError, match="already has a bone named 'mixamorig:Spine'"):
        extract_root_bone(anim, "mixamorig:Spine")
    with pytest.raises(InputError, match="must not be empty"):
        extract_root_bone(anim, "")


def test_deterministic_and_input_untouched():
    anim, _ = turning_walk(frames=20)
    before = anim.rotations.copy(), anim.root_translation.copy()
    a, b = extract_root_bone(anim), extract_root_bone(anim)
    np.testing.assert_array_equal(a.rotations, b.rotations)
    np.testing.assert_array_equal(a.root_translation, b.root_translation)
    np.testing.assert_array_equal(anim.rotations, before[0])
    np.testing.assert_array_equal(anim.root_translation, before[1])
