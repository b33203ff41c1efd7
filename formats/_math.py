"""Small numpy transform helpers shared by the writers and readers.

Conventions (as everywhere in the toolkit): matrices act on column vectors (``p' = R @ p``),
quaternions are ``(w, x, y, z)``, homogeneous matrices are ``(..., 4, 4)`` with the translation in
the last column. Every function works over any leading batch dimensions.
"""

from __future__ import annotations

import numpy as np

from mocanet_anim.rigs import rotations
from mocanet_anim.rigs.kinematics import forward_kinematics
from mocanet_anim.types import Animation


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)``; a zero quaternion becomes the identity."""
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    out = np.where(n > 0, q / np.where(n > 0, n, 1.0), np.array([1.0, 0.0, 0.0, 0.0]))
    return out


# the rotation conversions are the rig layer's (one module per stack holds them)
quat_to_matrix = rotations.quat_to_matrix
matrix_to_quat = rotations.matrix_to_quat
quat_mul = rotations.quat_multiply
quat_conj = rotations.quat_conjugate


def quat_continuous(q: np.ndarray) -> np.ndarray:
    """Sign-align successive quaternions along axis 0 (``(T, ..., 4)``; frame 0 keeps its sign)."""
    return rotations.quat_continuity(q, axis=0)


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
    return anim.rest_pose()


def world_matrices(anim: Animation, rest: bool = False) -> np.ndarray:
    """World joint matrices by the design's formula ``W_b = W_parent · T · R``.

    Uses the rig layer's one forward kinematics (:func:`~mocanet_anim.rigs.kinematics.forward_kinematics`).

    Returns:
        ``(T, B, 4, 4)`` (or ``(B, 4, 4)`` for the rest pose when ``rest``), in the animation's
        world frame (metres, Y up).
    """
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
