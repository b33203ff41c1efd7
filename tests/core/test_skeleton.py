"""The canonical skeleton: joint order, limbs, scale groups and height."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mocanet_anim import skeleton as sk


def _t_pose() -> np.ndarray:
    """A T-pose in metres, facing +Z, X to the character's left."""
    j = np.zeros((15, 3))
    j[sk.MID_HIP] = (0, 1.0, 0)
    j[sk.NECK] = (0, 1.5, 0)
    j[sk.NOSE] = (0, 1.65, 0.08)
    j[sk.R_SHOULDER], j[sk.L_SHOULDER] = (-0.2, 1.5, 0), (0.2, 1.5, 0)
    j[sk.R_ELBOW], j[sk.L_ELBOW] = (-0.48, 1.5, 0), (0.48, 1.5, 0)
    j[sk.R_WRIST], j[sk.L_WRIST] = (-0.74, 1.5, 0), (0.74, 1.5, 0)
    j[sk.R_HIP], j[sk.L_HIP] = (-0.1, 1.0, 0), (0.1, 1.0, 0)
    j[sk.R_KNEE], j[sk.L_KNEE] = (-0.1, 0.55, 0), (0.1, 0.55, 0)
    j[sk.R_ANKLE], j[sk.L_ANKLE] = (-0.1, 0.1, 0), (0.1, 0.1, 0)
    return j


def test_joint_order_is_the_body25_prefix():
    assert sk.JOINT_NAMES[:2] == ("nose", "neck") and sk.JOINT_NAMES[8] == "mid_hip"
    assert len(sk.JOINT_NAMES) == 15 and len(sk.LIMBS) == 14 and len(sk.SCALE_GROUPS) == 8
    # every joint but the root is the child of exactly one limb, whose parent is its tree parent
    for parent, child in sk.LIMBS:
        assert sk.PARENTS[child] == parent
    assert sorted(c for _, c in sk.LIMBS) == sorted(set(range(15)) - {sk.ROOT})
    seen = set()
    for j in sk.TOPO_ORDER:
        assert sk.PARENTS[j] == -1 or sk.PARENTS[j] in seen
        seen.add(j)
    # the mirror swaps left and right and is an involution
    mirror = np.array(sk.MIRROR)
    assert (mirror[mirror] == np.arange(15)).all()


def test_height_is_neck_spine_thigh_shin():
    j = _t_pose()
    expected = np.linalg.norm(j[0] - j[1]) + 0.5 + 0.45 + 0.45
    assert np.isclose(sk.height(j), expected)
    assert np.isclose(sk.height(np.stack([j, j])), expected)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(0.5, 2.0), min_size=14, max_size=14))
def test_scale_limbs_keeps_root_and_scales_each_limb(scales):
    j = _t_pose()[None].repeat(3, 0) + np.random.default_rng(0).normal(scale=0.05, size=(3, 15, 3))
    out = sk.scale_limbs(j, np.array(scales))
    np.testing.assert_allclose(out[:, sk.ROOT], j[:, sk.ROOT])
    np.testing.assert_allclose(sk.limb_vectors(out), np.array(scales)[None, :, None] * sk.limb_vectors(j), atol=1e-12)


def test_group_scales_expand_symmetrically():
    limb = sk.group_scales_to_limb_scales(np.arange(1, 9, dtype=float), 2.0)
    assert limb[sk.LIMB_NAMES.index("r_thigh")] == limb[sk.LIMB_NAMES.index("l_thigh")] == 14.0
    assert limb[sk.LIMB_NAMES.index("spine")] == 10.0


def test_recompute_neck_and_hip():
    j = _t_pose() + 0.01
    j[sk.NECK] += 1.0
    out = sk.recompute_neck_and_hip(j)
    np.testing.assert_allclose(out[sk.NECK], (j[sk.R_SHOULDER] + j[sk.L_SHOULDER]) / 2)
    np.testing.assert_allclose(out[sk.MID_HIP], (j[sk.R_HIP] + j[sk.L_HIP]) / 2)
