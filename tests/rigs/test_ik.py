"""Analytic IK on synthetic joints: exact aims, shared chains, rest-rotation independence, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from mocanet_anim import skeleton
from mocanet_anim.errors import InputError
from mocanet_anim.rigs import animation_joints, forward_kinematics, load_rig, solve_ik
from mocanet_anim.rigs import rotations as rot
from mocanet_anim.rigs.ik import leg_length
from mocanet_anim.types import Animation, Joints3D

RIGS = ("mixamo", "ue5_mannequin", "smpl", "canonical")


def aim_errors_deg(rig, joints_in: np.ndarray, joints_rig: np.ndarray) -> np.ndarray:
    """``(T, n_drives)`` angle between the rig's and the input's aim direction of every drive."""
    out = []
    for d in rig.drives:
        a, b = d.aim
        u = rot.normalize(joints_rig[:, b] - joints_rig[:, a])
        v = rot.normalize(joints_in[:, b] - joints_in[:, a])
        out.append(np.degrees(np.arccos(np.clip(np.sum(u * v, axis=-1), -1, 1))))
    return np.stack(out, axis=1)


@pytest.fixture(scope="module")
def motion(synth) -> np.ndarray:
    return synth(150, seed=5)


@pytest.mark.parametrize("name", RIGS)
def test_aims_exact_and_output_valid(name, motion, tmp_path):
    rig = load_rig(name)
    anim = solve_ik(Joints3D(motion, fps=30.0), rig)
    assert isinstance(anim, Animation)
    assert anim.rotations.shape == (150, rig.num_bones, 4)
    assert anim.root_translation.shape == (150, 3)
    assert anim.fps == 30.0 and anim.meta["rig"] == name
    assert anim.joint_names == rig.bone_names
    anim.save(tmp_path / "a.npz")  # validates: unit quaternions, finite, parents first
    back = Animation.load(tmp_path / "a.npz")
    np.testing.assert_allclose(back.rotations, anim.rotations)
    y = animation_joints(anim, rig)
    err = aim_errors_deg(rig, motion, y)
    assert err.max() < 1e-3
    # the rig keeps its own bone lengths
    pos, _ = forward_kinematics(anim)
    rest = rig.rest_world()[0]
    for b, p in enumerate(rig.parents.tolist()):
        if p >= 0:
            np.testing.assert_allclose(
                np.linalg.norm(pos[:, b] - pos[:, p], axis=-1), np.linalg.norm(rest[b] - rest[p]), atol=1e-9
            )
    # the mid-hip lands on the input's, scaled to the rig's legs, raised by one constant that
    # stands the rig on the floor
    scale = leg_length(rig.canonical_rest_joints()) / leg_length(motion)
    assert anim.meta["scale"] == pytest.approx(scale)
    lift = np.array([0.0, anim.meta["ground_offset"], 0.0])
    np.testing.assert_allclose(y[:, skeleton.MID_HIP] - lift, scale * motion[:, skeleton.MID_HIP], atol=1e-9)
    # quaternion signs continuous in time
    assert np.all(np.sum(anim.rotations[1:] * anim.rotations[:-1], axis=-1) >= 0)


def test_canonical_reproduces_positions(motion):
    rig = load_rig("canonical")
    for factor in (0.6, 1.0, 1.37):
        x = motion * factor
        anim = solve_ik(x, rig, ground=False)
        y = animation_joints(anim, rig)
        assert anim.meta["scale"] == pytest.approx(1 / factor) and anim.meta["ground_offset"] == 0.0
        np.testing.assert_allclose(y / anim.meta["scale"], x, atol=1e-9)
        # standing on the floor moves the whole clip up or down by one constant, nothing else
        grounded = animation_joints(solve_ik(x, rig), rig)
        shift = grounded - y
        np.testing.assert_allclose(shift[..., [0, 2]], 0.0, atol=1e-9)
        np.testing.assert_allclose(shift[..., 1], shift[0, 0, 1], atol=1e-9)


def test_undriven_bones_keep_rest_local_rotation(motion):
    rig = load_rig("mixamo")
    driven = set(rig.driven_bones)
    assert len(driven) == 14  # hips, 3 spine, neck + head, 2 x (arm, forearm, thigh, shin)
    feet = {chain[0] for chain in rig.feet()}
    loose = solve_ik(motion, rig, ground=False)
    anim = solve_ik(motion, rig)
    for b in range(rig.num_bones):
        if b not in driven:
            np.testing.assert_allclose(
                loose.rotations[:, b], np.broadcast_to(rig.rest_rotations[b], (150, 4)), atol=1e-12
            )
        if b not in driven | feet:  # on the floor, only a foot may turn (where its toes would sink)
            np.testing.assert_allclose(
                anim.rotations[:, b], np.broadcast_to(rig.rest_rotations[b], (150, 4)), atol=1e-12
            )


def test_chain_shares_rotation_equally(motion):
    rig = load_rig("mixamo")
    anim = solve_ik(motion, rig)
    spine = [rig.index(f"mixamorig:{n}") for n in ("Spine", "Spine1", "Spine2")]
    q = anim.rotations[:, spine]  # local, identity rest: each is the same share
    # Spine and Spine1 get equal shares; Spine2 the same share plus a tiny swing that puts the
    # neck exactly on the target direction
    np.testing.assert_allclose(np.abs(np.sum(q[:, 0] * q[:, 1], axis=-1)), 1.0, atol=1e-12)
    last = 2 * np.arccos(np.clip(np.abs(np.sum(q[:, 0] * q[:, 2], axis=-1)), 0, 1))
    assert last.max() < np.radians(0.5)
    # a bent spine: about a third of the total bend each
    total = rot.quat_multiply(rot.quat_multiply(q[:, 0], q[:, 1]), q[:, 2])
    one = 2 * np.arccos(np.clip(np.abs(q[:, 0, 0]), 0, 1))
    whole = 2 * np.arccos(np.clip(np.abs(total[:, 0]), 0, 1))
    assert whole.max() > np.radians(20)  # the motion does bend the spine
    np.testing.assert_allclose(one * 3, whole, atol=np.radians(0.5))


@pytest.mark.parametrize("name", ["mixamo", "smpl"])
def test_random_rest_rotations_same_world_result(name, motion):
    rig = load_rig(name)
    q = rot.quat_normalize(np.random.default_rng(11).normal(size=(rig.num_bones, 4)))
    other = rig.with_rest_rotations(q)
    a = solve_ik(motion, rig)
    b = solve_ik(motion, other)
    pa, _ = forward_kinematics(a)
    pb, _ = forward_kinematics(b)
    np.testing.assert_allclose(pb, pa, atol=1e-9)
    np.testing.assert_allclose(animation_joints(b, other), animation_joints(a, rig), atol=1e-9)
    # the local rotations differ (they are relative to other rest frames) but undriven bones keep
    # theirs (a foot may turn to keep its toes above the floor)
    assert not np.allclose(np.abs(np.sum(a.rotations * b.rotations, axis=-1)), 1.0)
    feet = {chain[0] for chain in rig.feet()}
    undriven = [k for k in range(rig.num_bones) if k not in set(rig.driven_bones) | feet]
    np.testing.assert_allclose(
        b.rotations[:, undriven], np.broadcast_to(other.rest_rotations[undriven], (150, len(undriven), 4)), atol=1e-12
    )


def test_rest_pose_gives_rest_rotations():
    rig = load_rig("mixamo")
    j = np.broadcast_to(rig.canonical_rest_joints(), (3, 15, 3)) * 0.01 + [1.0, 0.0, 2.0]  # other size and place
    anim = solve_ik(j, rig)
    np.testing.assert_allclose(np.abs(anim.rotations[..., 0]), 1.0, atol=1e-9)


def test_straight_limb_no_flip():
    """An arm held straight while it swings through the body's plane: the twist must not flip."""
    rig = load_rig("mixamo")
    base = load_rig("canonical").canonical_rest_joints()
    t = 300
    x = np.broadcast_to(base, (t, 15, 3)).copy()
    ang = np.linspace(-0.5, 2.8, t)  # the left arm rises from below horizontal to overhead
    shoulder = base[skeleton.L_SHOULDER]
    # elbow bend goes through zero (straight) and a tiny noise keeps the plane ill-defined
    bend = 0.2 * np.sin(np.linspace(0, 3 * np.pi, t)) * np.exp(-((np.linspace(-2, 2, t)) ** 2))
    noise = np.random.default_rng(0).normal(scale=1e-4, size=(t, 3))
    d1 = np.stack([np.cos(ang), np.sin(ang), np.zeros(t)], axis=-1)
    d2 = rot.normalize(d1 + np.stack([np.zeros(t), np.zeros(t), bend], -1) + noise)
    x[:, skeleton.L_ELBOW] = shoulder + 0.27 * d1
    x[:, skeleton.L_WRIST] = x[:, skeleton.L_ELBOW] + 0.26 * d2
    anim = solve_ik(x, rig)
    _, w = forward_kinematics(anim)
    for name in ("mixamorig:LeftArm", "mixamorig:LeftForeArm"):
        r = w[:, rig.index(name)]
        rel = np.swapaxes(r[:-1], -1, -2) @ r[1:]
        step = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=-2, axis2=-1) - 1) / 2, -1, 1)))
        assert step.max() < 5.0, (name, step.max())  # input moves about 0.6° per frame


def test_one_frame_and_array_input(synth):
    x = synth(1, seed=2)
    anim = solve_ik(x, "smpl", fps=24.0)
    assert anim.num_frames == 1 and anim.fps == 24.0


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros((0, 15, 3)), "no frames"),
        (np.zeros((5, 14, 3)), "shape"),
        (np.full((2, 15, 3), np.nan), "NaN"),
        (np.zeros((2, 15, 3)), "zero height"),
    ],
)
def test_bad_input(bad, match):
    with pytest.raises(InputError, match=match):
        solve_ik(bad, "mixamo")


@pytest.mark.parametrize("name", RIGS)
def test_a_rest_pose_anywhere_stands_at_rest_on_the_floor(name):
    rig = load_rig(name)
    j = np.broadcast_to(rig.canonical_rest_joints(), (4, 15, 3)) * 0.7 + [1.0, 0.5, 2.0]  # other size and place
    anim = solve_ik(j, rig)
    pos, _ = forward_kinematics(anim)
    np.testing.assert_allclose(pos[..., 1], np.broadcast_to(rig.rest_heights(), pos.shape[:2]), atol=1e-4)
    np.testing.assert_allclose(pos[:, 0, [0, 2]], np.broadcast_to(np.array([1.0, 2.0]) / 0.7, (4, 2)), atol=1e-9)


def _kneel_forward(rig, lean_deg: float, frames: int = 5) -> np.ndarray:
    """The rig's rest proportions with both shins leaning forward (knees ahead of the ankles) by ``lean_deg``."""
    j = np.array(np.broadcast_to(rig.canonical_rest_joints(), (frames, 15, 3)))
    a = np.radians(lean_deg)
    for knee, ankle in ((skeleton.R_KNEE, skeleton.R_ANKLE), (skeleton.L_KNEE, skeleton.L_ANKLE)):
        shin = np.linalg.norm(j[0, knee] - j[0, ankle])
        j[:, knee] = j[:, ankle] + shin * np.array([0.0, np.cos(a), np.sin(a)])
    return j


@pytest.mark.parametrize("name", ["mixamo", "ue5_mannequin", "smpl"])
def test_a_foot_pitches_up_only_as_far_as_the_floor_needs(name):
    rig = load_rig(name)
    rest_h = rig.rest_heights()
    for lean in (5.0, 35.0):
        j = _kneel_forward(rig, lean)
        anim = solve_ik(j, rig)
        loose = solve_ik(j, rig, ground=False)
        pos, _ = forward_kinematics(anim)
        lpos, _ = forward_kinematics(loose)
        lpos = lpos + [0.0, anim.meta["ground_offset"], 0.0]  # the same place, feet rigid with the shins
        for chain in rig.feet():
            ankle, below = chain[0], list(chain[1:])
            np.testing.assert_allclose(pos[:, ankle], lpos[:, ankle], atol=1e-9)  # the ankle does not move
            clear = pos[:, below, 1] - rest_h[below]
            assert clear.min() >= -1e-9  # no toe under the floor
            sunk = (lpos[:, below, 1] - rest_h[below]).min()
            if sunk < 0:  # it would have sunk: now the lowest one just touches its rest height
                np.testing.assert_allclose(clear.min(axis=1), 0.0, atol=1e-6)
            else:  # nothing to do: the foot keeps its rest rotation relative to the shin
                np.testing.assert_allclose(pos[:, below], lpos[:, below], atol=1e-9)
        if lean > 30:
            assert (lpos[:, list(rig.feet()[0][1:]), 1] - rest_h[list(rig.feet()[0][1:])]).min() < -0.02


def test_contacts_give_the_planted_level(motion):
    rig = load_rig("mixamo")
    c = np.zeros((150, 2), dtype=bool)
    c[40:60, 0] = True
    anim = solve_ik(motion, rig, contacts=c)
    pos, world = forward_kinematics(anim)
    ankle = rig.joints_from_pose(pos, world)[40:60, skeleton.R_ANKLE, 1]
    assert np.percentile(ankle, 10) == pytest.approx(rig.rest_ankle_height(), abs=1e-9)
    with pytest.raises(InputError, match="contacts"):
        solve_ik(motion, rig, contacts=c[:10])
