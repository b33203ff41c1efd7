"""Rotation conversions (float64): round trips, orthonormality, rotations by pi, continuity."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from mocanet_anim.rigs import rotations as rot

RNG = np.random.default_rng(1234)


def random_matrices(n: int) -> np.ndarray:
    return Rotation.random(n, random_state=7).as_matrix()


def pi_matrices() -> np.ndarray:
    axes = np.concatenate([np.eye(3), -np.eye(3), RNG.normal(size=(20, 3)), [[1, 1, 0], [0, 1, 1], [1, 0, 1]]])
    return rot.axis_angle_to_matrix(axes, np.pi)


def test_6d_round_trip():
    m = random_matrices(500)
    d6 = rot.matrix_to_rotation_6d(m)
    assert d6.shape == (500, 6)
    np.testing.assert_allclose(d6[:, :3], m[:, :, 0])  # first column first
    back = rot.rotation_6d_to_matrix(d6)
    np.testing.assert_allclose(back, m, atol=1e-12)
    np.testing.assert_allclose(rot.matrix_to_rotation_6d(back), d6, atol=1e-12)


def test_6d_leading_dims():
    m = random_matrices(24).reshape(2, 3, 4, 3, 3)
    assert rot.rotation_6d_to_matrix(rot.matrix_to_rotation_6d(m)).shape == (2, 3, 4, 3, 3)


@settings(max_examples=200, deadline=None)
@given(arrays(np.float64, (6,), elements=st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)))
def test_any_6d_gives_rotation(d6):
    m = rot.rotation_6d_to_matrix(d6)
    assert np.all(np.isfinite(m))
    np.testing.assert_allclose(m.T @ m, np.eye(3), atol=1e-9)
    assert np.linalg.det(m) == pytest.approx(1.0, abs=1e-9)


def test_degenerate_6d_still_rotation():
    for d6 in ([0, 0, 0, 0, 0, 0], [1, 0, 0, 2, 0, 0], [0, 0, 0, 0, 1, 0], [1e-300, 0, 0, 0, 1, 0], [5.4e-13] * 6):
        m = rot.rotation_6d_to_matrix(np.array(d6, dtype=float))
        np.testing.assert_allclose(m.T @ m, np.eye(3), atol=1e-9)
        assert np.linalg.det(m) == pytest.approx(1.0)


def test_matrix_quat_round_trip():
    m = random_matrices(1000)
    q = rot.matrix_to_quat(m)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12)
    assert np.all(q[:, 0] >= 0)
    np.testing.assert_allclose(rot.quat_to_matrix(q), m, atol=1e-12)
    # agrees with scipy (x, y, z, w) up to sign
    ref = Rotation.from_matrix(m).as_quat()[:, [3, 0, 1, 2]]
    sign = np.sign(np.sum(ref * q, axis=-1))[:, None]
    np.testing.assert_allclose(q, ref * sign, atol=1e-12)


def test_quat_matrix_round_trip():
    q = rot.quat_normalize(RNG.normal(size=(300, 4)))
    back = rot.matrix_to_quat(rot.quat_to_matrix(q))
    # same rotation up to sign
    np.testing.assert_allclose(np.abs(np.sum(back * q, axis=-1)), 1.0, atol=1e-12)


def test_rotation_by_pi_quat_matrix():
    m = pi_matrices()
    q = rot.matrix_to_quat(m)
    np.testing.assert_allclose(q[:, 0], 0.0, atol=1e-12)
    np.testing.assert_allclose(rot.quat_to_matrix(q), m, atol=1e-12)
    # near pi as well
    near = rot.axis_angle_to_matrix(RNG.normal(size=(50, 3)), np.pi - 1e-9)
    np.testing.assert_allclose(rot.quat_to_matrix(rot.matrix_to_quat(near)), near, atol=1e-12)


@pytest.mark.parametrize("order", rot.EULER_ORDERS)
def test_euler_bvh_meaning(order):
    angles = RNG.uniform(-np.pi, np.pi, size=(50, 3))
    m = rot.euler_to_matrix(angles, order)
    axes = {"X": np.array([1.0, 0, 0]), "Y": np.array([0, 1.0, 0]), "Z": np.array([0, 0, 1.0])}
    for i in range(5):
        mats = [rot.axis_angle_to_matrix(axes[c], angles[i, k]) for k, c in enumerate(order)]
        np.testing.assert_allclose(m[i], mats[0] @ mats[1] @ mats[2], atol=1e-12)


@pytest.mark.parametrize("order", rot.EULER_ORDERS)
def test_euler_round_trip(order):
    # angles -> R -> angles (middle angle away from gimbal lock)
    angles = np.stack(
        [RNG.uniform(-np.pi, np.pi, 400), RNG.uniform(-1.5, 1.5, 400), RNG.uniform(-np.pi, np.pi, 400)], axis=-1
    )
    m = rot.euler_to_matrix(angles, order)
    back = rot.matrix_to_euler(m, order)
    np.testing.assert_allclose(back, angles, atol=1e-9)
    # R -> angles -> R for any rotation, gimbal lock and pi included
    mats = np.concatenate([random_matrices(300), pi_matrices()])
    lock = rot.euler_to_matrix(np.array([[0.3, np.pi / 2, -0.2], [1.0, -np.pi / 2, 0.5]]), order)
    mats = np.concatenate([mats, lock])
    np.testing.assert_allclose(rot.euler_to_matrix(rot.matrix_to_euler(mats, order), order), mats, atol=1e-9)


def test_euler_degrees():
    deg = np.array([[30.0, -45.0, 120.0]])
    np.testing.assert_allclose(
        rot.euler_to_matrix(deg, "ZXY", degrees=True), rot.euler_to_matrix(np.radians(deg), "ZXY")
    )
    np.testing.assert_allclose(
        rot.matrix_to_euler(rot.euler_to_matrix(deg, "ZXY", degrees=True), "ZXY", degrees=True), deg
    )


def test_euler_bad_order():
    with pytest.raises(ValueError, match="Euler order"):
        rot.euler_to_matrix(np.zeros(3), "XYX")


def test_quat_multiply_conjugate_apply():
    a = rot.quat_normalize(RNG.normal(size=(100, 4)))
    b = rot.quat_normalize(RNG.normal(size=(100, 4)))
    v = RNG.normal(size=(100, 3))
    np.testing.assert_allclose(
        rot.quat_to_matrix(rot.quat_multiply(a, b)), rot.quat_to_matrix(a) @ rot.quat_to_matrix(b), atol=1e-12
    )
    np.testing.assert_allclose(
        rot.quat_multiply(a, rot.quat_conjugate(a)), np.tile([1.0, 0, 0, 0], (100, 1)), atol=1e-12
    )
    np.testing.assert_allclose(rot.quat_apply(a, v), np.einsum("nij,nj->ni", rot.quat_to_matrix(a), v), atol=1e-12)


def test_quat_power_is_slerp_from_identity():
    q = rot.matrix_to_quat(random_matrices(50))
    half = rot.quat_power(q, 0.5)
    np.testing.assert_allclose(rot.quat_to_matrix(rot.quat_multiply(half, half)), rot.quat_to_matrix(q), atol=1e-12)
    np.testing.assert_allclose(rot.quat_power(q, 0.0), np.tile([1.0, 0, 0, 0], (50, 1)), atol=1e-12)
    np.testing.assert_allclose(rot.quat_to_matrix(rot.quat_power(q, 1.0)), rot.quat_to_matrix(q), atol=1e-12)
    ident = rot.quat_power(np.array([1.0, 0, 0, 0]), 0.3)
    np.testing.assert_allclose(ident, [1.0, 0, 0, 0])


def test_shortest_arc_general_and_opposite():
    u = RNG.normal(size=(200, 3))
    v = RNG.normal(size=(200, 3))
    for fn in (rot.shortest_arc_matrix, lambda a, b: rot.quat_to_matrix(rot.shortest_arc_quat(a, b))):
        m = fn(u, v)
        np.testing.assert_allclose(np.einsum("nij,nj->ni", m, rot.normalize(u)), rot.normalize(v), atol=1e-12)
        np.testing.assert_allclose(np.swapaxes(m, -1, -2) @ m, np.broadcast_to(np.eye(3), m.shape), atol=1e-12)
        # smallest: the rotation axis is perpendicular to both
        angle = np.arccos(np.clip(np.sum(rot.normalize(u) * rot.normalize(v), -1), -1, 1))
        got = np.arccos(np.clip((np.trace(m, axis1=-2, axis2=-1) - 1) / 2, -1, 1))
        np.testing.assert_allclose(got, angle, atol=1e-7)
        # opposite vectors: a rotation by pi taking u to -u
        mo = fn(u, -u)
        np.testing.assert_allclose(np.einsum("nij,nj->ni", mo, rot.normalize(u)), -rot.normalize(u), atol=1e-12)
        np.testing.assert_allclose(np.linalg.det(mo), 1.0, atol=1e-12)
        # axis-aligned opposite pairs and identical vectors
        e = np.eye(3)
        np.testing.assert_allclose(np.einsum("nij,nj->ni", fn(e, -e), e), -e, atol=1e-12)
        np.testing.assert_allclose(fn(e, e), np.broadcast_to(np.eye(3), (3, 3, 3)), atol=1e-12)


def test_frame_from_two_vectors():
    p = RNG.normal(size=(100, 3))
    s = RNG.normal(size=(100, 3))
    f = rot.frame_from_two_vectors(p, s)
    np.testing.assert_allclose(np.swapaxes(f, -1, -2) @ f, np.broadcast_to(np.eye(3), f.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(f), 1.0, atol=1e-12)
    np.testing.assert_allclose(f[..., 0], rot.normalize(p), atol=1e-12)
    # the secondary lies in the plane of columns 0 and 1, on the positive side
    assert np.all(np.sum(f[..., 1] * s, axis=-1) > 0)
    np.testing.assert_allclose(np.sum(f[..., 2] * s, axis=-1), 0.0, atol=1e-9)
    # parallel secondary: still a proper frame
    g = rot.frame_from_two_vectors(p, 2 * p)
    np.testing.assert_allclose(np.linalg.det(g), 1.0, atol=1e-12)


def test_quat_continuity():
    t = np.linspace(0, 4 * np.pi, 200)
    q = rot.matrix_to_quat(rot.axis_angle_to_matrix(np.tile([0.0, 1, 0], (200, 1)), t))  # w >= 0: sign jumps
    assert np.any(np.sum(q[1:] * q[:-1], axis=-1) < 0)
    flips = RNG.random(200) < 0.3
    q[flips] *= -1
    c = rot.quat_continuity(q)
    assert np.all(np.sum(c[1:] * c[:-1], axis=-1) >= 0)
    np.testing.assert_allclose(rot.quat_to_matrix(c), rot.quat_to_matrix(q), atol=1e-12)
    np.testing.assert_allclose(c[0], q[0])
    # time on another axis: (B, T, 4)
    stack = np.stack([q, -q])
    c2 = rot.quat_continuity(stack, axis=1)
    assert np.all(np.sum(c2[:, 1:] * c2[:, :-1], axis=-1) >= 0)


def test_bad_shapes():
    with pytest.raises(ValueError, match="shape"):
        rot.quat_to_matrix(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="shape"):
        rot.rotation_6d_to_matrix(np.zeros(5))
    with pytest.raises(ValueError, match="shape"):
        rot.matrix_to_quat(np.zeros((4, 4)))
