"""Small numpy transform helpers shared by the writers and readers.

Conventions (as everywhere in the toolkit): matrices act on column vectors (``p' = R @ p``),
quaternions are ``(w, x, y, z)``, homogeneous matrices are ``(..., 4, 4)`` with the translation in
the last column. Every function works over any leading batch dimensions.
"""

from __future__ import annotations

import numpy as np

from mocanet_anim.types import Animation


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)``; a zero quaternion becomes the identity."""
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    out = np.where(n > 0, q / np.where(n > 0, n, 1.0), np.array([1.0, 0.0, 0.0, 0.0]))
    return out


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` from quaternions ``(..., 4)`` (w, x, y, z)."""
    w, x, y, z = np.moveaxis(quat_normalize(q), -1, 0)
    r = np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    )  # fmt: skip
    return r.reshape(r.shape[:-1] + (3, 3))


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """Quaternions ``(..., 4)`` (w, x, y, z), w >= 0, from rotation matrices ``(..., 3, 3)``."""
    m = np.asarray(m, dtype=np.float64)
    batch = m.shape[:-2]
    m = m.reshape(-1, 3, 3)
    m00, m11, m22 = m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]
    # four candidate forms (Shepperd); pick the best conditioned one per matrix
    cand = np.stack(
        [
            np.stack([1 + m00 + m11 + m22, m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1]], -1),
            np.stack([m[:, 2, 1] - m[:, 1, 2], 1 + m00 - m11 - m22, m[:, 0, 1] + m[:, 1, 0], m[:, 0, 2] + m[:, 2, 0]], -1),
            np.stack([m[:, 0, 2] - m[:, 2, 0], m[:, 0, 1] + m[:, 1, 0], 1 - m00 + m11 - m22, m[:, 1, 2] + m[:, 2, 1]], -1),
            np.stack([m[:, 1, 0] - m[:, 0, 1], m[:, 0, 2] + m[:, 2, 0], m[:, 1, 2] + m[:, 2, 1], 1 - m00 - m11 + m22], -1),
        ],
        axis=1,
    )  # (N, 4 candidates, 4)
    best = np.argmax(np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1), -1)
    q = cand[np.arange(len(m)), best]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.where(q[:, :1] < 0, -q, q)
    return q.reshape(batch + (4,))


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of quaternions ``(..., 4)`` (w, x, y, z)."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a, dtype=np.float64), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, dtype=np.float64), -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_conj(q: np.ndarray) -> np.ndarray:
    """Conjugate (the inverse of a unit quaternion) ``(..., 4)``."""
    q = np.asarray(q, dtype=np.float64)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_continuous(q: np.ndarray) -> np.ndarray:
    """Sign-align successive quaternions along axis 0 (q and -q are one rotation; slerp is not).

    Args:
        q: ``(T, ..., 4)``; frame 0 keeps its sign.

    Returns:
        ``(T, ..., 4)`` with ``dot(q[t], q[t-1]) >= 0`` for every t.
    """
    q = np.array(q, dtype=np.float64, copy=True)
    if len(q) < 2:
        return q
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    flips = np.cumsum(dots < 0, axis=0) % 2  # a flip at t propagates to every later frame
    sign = np.concatenate([np.ones((1,) + flips.shape[1:]), np.where(flips == 1, -1.0, 1.0)], axis=0)
    return q * sign[..., None]


def trs_matrix(t: np.ndarray, q: np.ndarray, s: np.ndarray | None = None) -> np.ndarray:
    """Homogeneous matrices ``(..., 4, 4)`` = T(t) · R(q) · S(s)."""
    t = np.asarray(t, dtype=np.float64)
    r = quat_to_matrix(q)
    if s is not None:
        r = r * np.asarray(s, dtype=np.float64)[..., None, :]
    batch = np.broadcast_shapes(t.shape[:-1], r.shape[:-2])
    m = np.zeros(batch + (4, 4))
    m[..., :3, :3] = r
    m[..., :3, 3] = t
    m[..., 3, 3] = 1.0
    return m


def decompose(m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split matrices ``(..., 4, 4)`` into translation ``(..., 3)``, quaternion ``(..., 4)``, scale ``(..., 3)``.

    Assumes no shear (as every skeleton format here does).
    """
    m = np.asarray(m, dtype=np.float64)
    t = m[..., :3, 3].copy()
    r = m[..., :3, :3]
    s = np.linalg.norm(r, axis=-2)
    det = np.linalg.det(r)
    s = np.where(det[..., None] < 0, s * np.array([-1.0, 1.0, 1.0]), s)
    r = r / np.where(s == 0, 1.0, s)[..., None, :]
    return t, matrix_to_quat(r), s


def rest_animation(anim: Animation) -> Animation:
    """A one-frame animation holding ``anim``'s rest pose (rest rotations, rest root translation)."""
    return Animation(
        anim.joint_names,
        anim.parents,
        anim.rest_translations,
        anim.rest_rotations,
        anim.rest_rotations[None],
        anim.rest_translations[:1],
        anim.fps,
    )


def world_matrices(anim: Animation, rest: bool = False) -> np.ndarray:
    """World joint matrices by the design's formula ``W_b = W_parent · T · R``.

    Uses the rig layer's :func:`~mocanet_anim.rigs.forward_kinematics`.

    Returns:
        ``(T, B, 4, 4)`` (or ``(B, 4, 4)`` for the rest pose when ``rest``), in the animation's
        world frame (metres, Y up).
    """
    from mocanet_anim.rigs import forward_kinematics

    pos, rot = forward_kinematics(rest_animation(anim) if rest else anim)
    m = np.zeros(pos.shape[:2] + (4, 4))
    m[..., :3, :3] = rot
    m[..., :3, 3] = pos
    m[..., 3, 3] = 1.0
    return m[0] if rest else m


def animated_joints(anim: Animation) -> list[int]:
    """Joints whose rotation differs from their rest rotation in some frame; the root always."""
    # |q · rest| = 1 exactly when q = ±rest (unit quaternions); anything else counts as moving
    dots = np.einsum("tbi,bi->tb", anim.rotations, quat_normalize(anim.rest_rotations))  # (T, B)
    moving = np.abs(dots).min(axis=0) < 1.0 - 1e-12  # (B,)
    moving[0] = True
    return [int(b) for b in np.flatnonzero(moving)]


def rest_world_rotations(anim: Animation) -> np.ndarray:
    """World rotation ``(B, 3, 3)`` of every joint in the rest pose."""
    return world_matrices(anim, rest=True)[:, :3, :3]


def root_path_length(anim: Animation) -> float:
    """Length in metres of the path the root joint travels (sum of frame-to-frame steps)."""
    if anim.num_frames < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(anim.root_translation, axis=0), axis=-1).sum())


def character_height(anim: Animation) -> float:
    """Vertical extent (metres) of the rest-pose joints; at least 1 mm."""
    y = world_matrices(anim, rest=True)[:, 1, 3]
    return max(float(y.max() - y.min()), 1e-3)
