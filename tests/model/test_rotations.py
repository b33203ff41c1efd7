"""Torch rotation conversions: 6D (columns) <-> matrix <-> quaternion, checked against scipy."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from mocanet_anim.model.rotations import (
    axis_rotation,
    matrix_to_quaternion,
    matrix_to_rotation_6d,
    quaternion_to_matrix,
    rotation_6d_to_matrix,
)


def test_any_6d_gives_an_orthonormal_right_handed_matrix():
    torch.manual_seed(0)
    d6 = torch.randn(4, 7, 6, dtype=torch.float64) * torch.tensor([1e-3, 1.0, 1e3]).repeat(2).double()
    degenerate = torch.tensor(
        [
            [
                [1.0, 0, 0, 2.0, 0, 0],
                [0, 0, 0, 1.0, 2.0, 3.0],
                [0.0] * 6,
                [0, 3.0, 0, 0, -1.0, 0],
                [1.0, 1.0, 1.0, 0, 0, 0],
                [0, 0, 1.0, 0, 0, 1e-12],
                [1e-12, 0, 0, 0, 1e-12, 0],
            ]
        ],
        dtype=torch.float64,
    )
    d6 = torch.cat((d6, degenerate))  # parallel or zero vectors
    R = rotation_6d_to_matrix(d6)
    assert R.shape == (5, 7, 3, 3)
    eye = torch.eye(3, dtype=torch.float64).expand_as(R)
    assert torch.allclose(R.transpose(-1, -2) @ R, eye, atol=1e-6)
    assert torch.allclose(torch.linalg.det(R), torch.ones(5, 7, dtype=torch.float64), atol=1e-6)
    # the first column is the normalised first 3-vector (Gram-Schmidt on columns)
    a1 = d6[:4, :, :3]
    assert torch.allclose(R[:4, :, :, 0], a1 / a1.norm(dim=-1, keepdim=True), atol=1e-9)


def test_6d_round_trip_and_span_invariance():
    R = torch.from_numpy(Rotation.random(50, random_state=1).as_matrix())
    d6 = matrix_to_rotation_6d(R)
    assert torch.allclose(d6[:, :3], R[:, :, 0]) and torch.allclose(d6[:, 3:], R[:, :, 1])
    assert torch.allclose(rotation_6d_to_matrix(d6), R, atol=1e-12)
    # moving the second column within span(b1, b2) (keeping its side) changes nothing
    moved = torch.cat((d6[:, :3] * 3.0, d6[:, 3:] + 0.7 * d6[:, :3]), dim=-1)
    assert torch.allclose(rotation_6d_to_matrix(moved), R, atol=1e-12)


def test_quaternions_match_scipy_and_round_trip():
    rot = Rotation.random(200, random_state=2)
    R = torch.from_numpy(rot.as_matrix())
    q = matrix_to_quaternion(R)
    xyzw = rot.as_quat()
    ref = np.concatenate((xyzw[:, 3:], xyzw[:, :3]), axis=1)
    ref *= np.sign(ref[:, :1])
    assert np.allclose(q.numpy(), ref, atol=1e-9)
    assert (q[:, 0] >= 0).all()
    assert torch.allclose(quaternion_to_matrix(q), R, atol=1e-9)


def test_rotation_by_pi_and_identity_are_exact_with_finite_gradients():
    for R in (torch.eye(3, dtype=torch.float64), torch.diag(torch.tensor([1.0, -1.0, -1.0], dtype=torch.float64))):
        R = R.clone().requires_grad_(True)
        q = matrix_to_quaternion(R)
        assert torch.allclose(quaternion_to_matrix(q), R, atol=1e-12)
        q.sum().backward()
        assert torch.isfinite(R.grad).all()
    d6 = torch.tensor([1.0, 0, 0, 0, 1.0, 0], requires_grad=True)
    rotation_6d_to_matrix(d6).sum().backward()
    assert torch.isfinite(d6.grad).all()


def test_axis_rotation_is_right_handed():
    Ry = axis_rotation("y", torch.tensor(math.pi / 2))
    # +90 degrees about +Y takes +Z to +X
    assert torch.allclose(Ry @ torch.tensor([0.0, 0.0, 1.0]), torch.tensor([1.0, 0.0, 0.0]), atol=1e-6)
    ref = Rotation.from_euler("x", 0.3).as_matrix()
    assert np.allclose(axis_rotation("x", torch.tensor(0.3, dtype=torch.float64)).numpy(), ref)
    with pytest.raises(ValueError):
        axis_rotation("w", torch.tensor(0.0))


def test_bad_shapes_are_value_errors():
    with pytest.raises(ValueError, match="6D"):
        rotation_6d_to_matrix(torch.zeros(3, 5))
    with pytest.raises(ValueError, match="matrix"):
        matrix_to_quaternion(torch.zeros(3, 3, 2))
    with pytest.raises(ValueError, match="quaternion"):
        quaternion_to_matrix(torch.zeros(3))
