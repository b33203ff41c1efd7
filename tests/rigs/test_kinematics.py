"""Forward kinematics (:mod:`mocanet_anim.rigs.kinematics`): the interchange formula, one pose or a
sequence, subsets of bones, and the two products (each bit-for-bit what its callers computed before)."""

from __future__ import annotations

import numpy as np
import pytest

from mocanet_anim.rigs import forward_kinematics, load_rig, world_pose
from mocanet_anim.rigs import rotations as rot
from mocanet_anim.types import Animation

PARENTS = np.array([-1, 0, 1, 1, 3, 0])


def _random_pose(seed: int, t: int = 6, b: int = len(PARENTS)):
    rng = np.random.default_rng(seed)
    trans = rng.normal(size=(t, b, 3)) * 0.3
    quats = rot.quat_normalize(rng.normal(size=(t, b, 4)))
    return trans, quats


def test_forward_kinematics_formula():
    """W_b = W_parent · T(rest_translation_b) · R(rotations_b), root from root_translation."""
    rng = np.random.default_rng(4)
    parents = np.array([-1, 0, 1, 1, 3])
    b, t = 5, 7
    anim = Animation(
        joint_names=[f"b{i}" for i in range(b)],
        parents=parents,
        rest_translations=rng.normal(size=(b, 3)),
        rest_rotations=rot.quat_normalize(rng.normal(size=(b, 4))),
        rotations=rot.quat_normalize(rng.normal(size=(t, b, 4))),
        root_translation=rng.normal(size=(t, 3)),
        fps=30.0,
    )
    pos, world = forward_kinematics(anim)
    for f in range(t):
        mats = []
        for i, p in enumerate(parents.tolist()):
            m = np.eye(4)
            m[:3, :3] = rot.quat_to_matrix(anim.rotations[f, i])
            m[:3, 3] = anim.root_translation[f] if p < 0 else anim.rest_translations[i]
            mats.append(m if p < 0 else mats[p] @ m)
            np.testing.assert_allclose(pos[f, i], mats[i][:3, 3], atol=1e-12)
            np.testing.assert_allclose(world[f, i], mats[i][:3, :3], atol=1e-12)


def test_world_pose_matches_the_formula_per_frame_translations():
    trans, quats = _random_pose(1)
    pos, world = world_pose(PARENTS, trans, quats)
    for f in range(trans.shape[0]):
        mats = []
        for i, p in enumerate(PARENTS.tolist()):
            m = np.eye(4)
            m[:3, :3] = rot.quat_to_matrix(quats[f, i])
            m[:3, 3] = trans[f, i]
            mats.append(m if p < 0 else mats[p] @ m)
            np.testing.assert_allclose(pos[f, i], mats[i][:3, 3], atol=1e-12)
            np.testing.assert_allclose(world[f, i], mats[i][:3, :3], atol=1e-12)


def test_quaternions_and_matrices_give_the_same_pose():
    trans, quats = _random_pose(2)
    a = world_pose(PARENTS, trans[0], quats)
    b = world_pose(PARENTS, trans[0], rot.quat_to_matrix(quats))
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


def test_one_pose_equals_the_frames_of_a_sequence():
    """Constant offsets: a pose without a frame axis is, bit for bit, each frame of the sequence."""
    trans, quats = _random_pose(3)
    seq_pos, seq_rot = world_pose(PARENTS, trans[0], quats)
    for f in range(quats.shape[0]):
        pos, world = world_pose(PARENTS, trans[0], quats[f])
        assert pos.shape == (len(PARENTS), 3) and world.shape == (len(PARENTS), 3, 3)
        np.testing.assert_array_equal(pos, seq_pos[f])
        np.testing.assert_array_equal(world, seq_rot[f])


def test_constant_and_repeated_offsets_agree_bitwise():
    trans, quats = _random_pose(4)
    tiled = np.broadcast_to(trans[0], trans.shape).copy()
    for x, y in zip(world_pose(PARENTS, trans[0], quats), world_pose(PARENTS, tiled, quats)):
        np.testing.assert_array_equal(x, y)


def test_products_are_the_callers_former_formulas_bit_for_bit():
    """ "matmul" is ``R_p @ t`` (rigs), "einsum" is ``einsum("fij,fj->fi", R_p, t)`` (BVH reader)."""
    trans, quats = _random_pose(5, t=40)
    local = rot.quat_to_matrix(quats)
    for product, turn in (
        ("matmul", lambda r, t: (r @ t[..., None])[..., 0]),
        ("einsum", lambda r, t: np.einsum("fij,fj->fi", r, t)),
    ):
        pos = np.zeros(trans.shape)
        world = np.zeros(local.shape)
        for b, p in enumerate(PARENTS.tolist()):
            if p < 0:
                pos[:, b], world[:, b] = trans[:, b], local[:, b]
            else:
                pos[:, b] = pos[:, p] + turn(world[:, p], trans[:, b])
                world[:, b] = world[:, p] @ local[:, b]
        got_pos, got_rot = world_pose(PARENTS, trans, quats, product=product)
        np.testing.assert_array_equal(got_pos, pos)
        np.testing.assert_array_equal(got_rot, world)
    a = world_pose(PARENTS, trans, quats, product="matmul")[0]
    b = world_pose(PARENTS, trans, quats, product="einsum")[0]
    np.testing.assert_allclose(a, b, atol=1e-12)
    with pytest.raises(ValueError, match="product"):
        world_pose(PARENTS, trans, quats, product="dot")


def test_root_translation_replaces_the_roots_row():
    trans, quats = _random_pose(6)
    root = np.random.default_rng(0).normal(size=(quats.shape[0], 3))
    pos, _ = world_pose(PARENTS, trans[0], quats, root_translation=root)
    np.testing.assert_array_equal(pos[:, 0], root)
    moved = np.broadcast_to(trans[0], trans.shape).copy()
    moved[:, 0] = root
    np.testing.assert_allclose(pos, world_pose(PARENTS, moved, quats)[0], atol=1e-12)


def test_a_subset_of_bones_leaves_the_others_nan():
    trans, quats = _random_pose(7)
    full_pos, full_rot = world_pose(PARENTS, trans, quats)
    pos, world = world_pose(PARENTS, trans, quats, bones=[0, 1, 3, 4], rotations_of={0, 1, 3})
    for b in (0, 1, 3, 4):
        np.testing.assert_array_equal(pos[:, b], full_pos[:, b])
    for b in (0, 1, 3):
        np.testing.assert_array_equal(world[:, b], full_rot[:, b])
    assert np.isnan(pos[:, [2, 5]]).all() and np.isnan(world[:, [2, 4, 5]]).all()


def test_rig_rest_pose_is_the_fk_of_its_rest_animation():
    rig = load_rig("mixamo")
    pos, world = rig.rest_world()
    fk_pos, fk_rot = forward_kinematics(rig.to_animation_rest(2))
    np.testing.assert_allclose(fk_pos[1], pos, atol=1e-12)
    np.testing.assert_allclose(fk_rot[1], world, atol=1e-12)
