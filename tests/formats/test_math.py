"""formats._math: the transform helpers use the rig layer's one forward kinematics."""

from __future__ import annotations

import numpy as np

from mocanet_anim.formats import _math
from mocanet_anim.rigs.kinematics import forward_kinematics


def test_world_matrices_are_the_rig_layers_fk(anim):
    pos, rot = forward_kinematics(anim)
    m = _math.world_matrices(anim)
    np.testing.assert_array_equal(m[..., :3, 3], pos)
    np.testing.assert_array_equal(m[..., :3, :3], rot)
    assert np.array_equal(m[..., 3, :], np.broadcast_to([0.0, 0.0, 0.0, 1.0], m.shape[:-2] + (4,)))
    rest_pos, rest_rot = forward_kinematics(anim.rest_pose())
    np.testing.assert_array_equal(_math.world_matrices(anim, rest=True)[:, :3, 3], rest_pos[0])
    np.testing.assert_array_equal(_math.rest_world_rotations(anim), rest_rot[0])


def test_trs_and_decompose_round_trip(anim):
    q = _math.quat_normalize(anim.rotations[0])
    t = anim.rest_translations
    s = np.full(t.shape, 2.0)
    t2, q2, s2 = _math.decompose(_math.trs_matrix(t, q, s))
    np.testing.assert_allclose(t2, t, atol=1e-12)
    np.testing.assert_allclose(np.abs(np.einsum("bi,bi->b", q2, q)), 1.0, atol=1e-12)
    np.testing.assert_allclose(s2, s, atol=1e-12)


def test_root_path_length_and_height(anim):
    steps = np.linalg.norm(np.diff(anim.root_translation, axis=0), axis=-1).sum()
    assert _math.root_path_length(anim) == steps
    assert _math.root_path_length(anim.rest_pose()) == 0.0
    assert _math.character_height(anim) > 0.5
    assert 0 in _math.animated_joints(anim)
