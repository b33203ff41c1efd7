"""Rotation conversions in torch, over any number of leading batch dimensions.

Conventions (as everywhere in mocanet-anim): matrices act on column vectors (``p' = R @ p``), frames
are right-handed, angles are radians, quaternions are ``(w, x, y, z)`` with the real part first.
The 6D representation is the first two **columns** of R (Zhou et al., "On the Continuity of
Rotation Representations in Neural Networks", CVPR 2019), turned back into R by Gram–Schmidt:
``b1 = a1/|a1|``, ``b2 = normalize(a2 - (b1·a2) b1)``, ``b3 = b1 × b2``, ``R = [b1 | b2 | b3]``.
The numpy counterpart for the rig stack is ``mocanet_anim.rigs.rotations``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

_EPS = 1e-8


def rotation_6d_to_matrix(d6: torch.Tensor) -> torch.Tensor:
    """Turn 6D rotation codes into rotation matrices by Gram–Schmidt on the columns.

    Any 6D input gives an orthonormal, right-handed R: a zero first vector is replaced by +X, and a
    second vector parallel to the first by ``b1 x`` (the world axis least aligned with ``b1``).

    Args:
        d6: ``(..., 6)``: the first column of R in ``[..., :3]``, the second in ``[..., 3:]``.

    Returns:
        ``(..., 3, 3)`` rotation matrices whose columns are ``b1, b2, b3``.
    """
    if d6.shape[-1] != 6:
        raise ValueError(f"Invalid 6D rotation shape {tuple(d6.shape)}.")
    a1, a2 = d6[..., :3], d6[..., 3:]
    # degenerate inputs (a zero first vector, or a second vector parallel to it) fall back to a
    # fixed axis, so every input gives a rotation
    ex = torch.zeros_like(a1)
    ex[..., 0] = 1.0
    a1 = torch.where(a1.norm(dim=-1, keepdim=True) > _EPS, a1, ex)
    b1 = F.normalize(a1, dim=-1, eps=_EPS)
    u = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    # fallback second axis: b1 x (the world axis least aligned with b1)
    least = F.one_hot(b1.abs().argmin(dim=-1), 3).to(b1.dtype)
    fallback = torch.cross(b1, least, dim=-1)
    u = torch.where(u.norm(dim=-1, keepdim=True) > _EPS * (1.0 + a2.norm(dim=-1, keepdim=True)), u, fallback)
    b2 = F.normalize(u, dim=-1, eps=_EPS)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack((b1, b2, b3), dim=-1)  # columns


def matrix_to_rotation_6d(matrix: torch.Tensor) -> torch.Tensor:
    """The first two columns of R, ``(..., 3, 3) -> (..., 6)``."""
    if matrix.shape[-2:] != (3, 3):
        raise ValueError(f"Invalid rotation matrix shape {tuple(matrix.shape)}.")
    return torch.cat((matrix[..., :, 0], matrix[..., :, 1]), dim=-1)


def _sqrt_positive_part(x: torch.Tensor) -> torch.Tensor:
    """``sqrt(max(0, x))`` with a zero subgradient where ``x <= 0``."""
    ret = torch.zeros_like(x)
    positive = x > 0
    ret[positive] = torch.sqrt(x[positive])
    return ret


def matrix_to_quaternion(matrix: torch.Tensor) -> torch.Tensor:
    """Rotation matrices to unit quaternions ``(w, x, y, z)`` with ``w >= 0``.

    Args:
        matrix: ``(..., 3, 3)`` rotation matrices.

    Returns:
        ``(..., 4)`` quaternions, real part first, standardised to a non-negative real part.
    """
    if matrix.shape[-2:] != (3, 3):
        raise ValueError(f"Invalid rotation matrix shape {tuple(matrix.shape)}.")
    batch = matrix.shape[:-2]
    m = matrix.reshape(batch + (9,))
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = torch.unbind(m, dim=-1)
    q_abs = _sqrt_positive_part(
        torch.stack(
            (
                1.0 + m00 + m11 + m22,
                1.0 + m00 - m11 - m22,
                1.0 - m00 + m11 - m22,
                1.0 - m00 - m11 + m22,
            ),
            dim=-1,
        )
    )  # (..., 4): 2|w|, 2|x|, 2|y|, 2|z|
    # four candidate quaternions, each accurate where its own component is large
    candidates = torch.stack(
        (
            torch.stack((q_abs[..., 0] ** 2, m21 - m12, m02 - m20, m10 - m01), dim=-1),
            torch.stack((m21 - m12, q_abs[..., 1] ** 2, m10 + m01, m02 + m20), dim=-1),
            torch.stack((m02 - m20, m10 + m01, q_abs[..., 2] ** 2, m12 + m21), dim=-1),
            torch.stack((m10 - m01, m20 + m02, m21 + m12, q_abs[..., 3] ** 2), dim=-1),
        ),
        dim=-2,
    )  # (..., 4, 4)
    # the floor only matters for candidates that are not picked; it keeps their gradients finite
    candidates = candidates / (2.0 * q_abs[..., None].clamp(min=0.1))
    best = q_abs.argmax(dim=-1)  # (...)
    q = torch.gather(candidates, -2, best[..., None, None].expand(batch + (1, 4))).squeeze(-2)
    q = F.normalize(q, dim=-1, eps=_EPS)
    return torch.where(q[..., :1] < 0, -q, q)


def quaternion_to_matrix(quaternion: torch.Tensor) -> torch.Tensor:
    """Quaternions ``(w, x, y, z)`` (normalised here) to rotation matrices ``(..., 3, 3)``."""
    if quaternion.shape[-1] != 4:
        raise ValueError(f"Invalid quaternion shape {tuple(quaternion.shape)}.")
    w, x, y, z = torch.unbind(F.normalize(quaternion, dim=-1, eps=_EPS), dim=-1)
    rows = (
        1 - 2 * (y * y + z * z),
        2 * (x * y - z * w),
        2 * (x * z + y * w),
        2 * (x * y + z * w),
        1 - 2 * (x * x + z * z),
        2 * (y * z - x * w),
        2 * (x * z - y * w),
        2 * (y * z + x * w),
        1 - 2 * (x * x + y * y),
    )
    return torch.stack(rows, dim=-1).reshape(quaternion.shape[:-1] + (3, 3))


def axis_rotation(axis: str, angle: torch.Tensor) -> torch.Tensor:
    """Rotation by ``angle`` radians about the world ``"x"``, ``"y"`` or ``"z"`` axis (right-hand rule).

    Args:
        axis: one of ``"x"``, ``"y"``, ``"z"``.
        angle: ``(...)`` angles in radians.

    Returns:
        ``(..., 3, 3)``.
    """
    c, s = torch.cos(angle), torch.sin(angle)
    one, zero = torch.ones_like(angle), torch.zeros_like(angle)
    if axis == "x":
        flat = (one, zero, zero, zero, c, -s, zero, s, c)
    elif axis == "y":
        flat = (c, zero, s, zero, one, zero, -s, zero, c)
    elif axis == "z":
        flat = (c, -s, zero, s, c, zero, zero, zero, one)
    else:
        raise ValueError(f"Invalid axis {axis!r}.")
    return torch.stack(flat, dim=-1).reshape(angle.shape + (3, 3))
