"""The canonical 15-joint skeleton of MoCaNet / TransMoMo (model space).

Joint order is the first 15 keypoints of OpenPose BODY_25, as used by the official MoCaNet and
TransMoMo code. Conventions (see ``docs/conventions.md``): world frame right-handed, Y up, metres,
the character faces +Z in the rest pose and X points to the character's left.

Arrays of joints are ``(..., 15, D)`` with D = 2 or 3. Limb vectors are child minus parent.
"""

from __future__ import annotations

import numpy as np

#: The 15 canonical joints, in MoCaNet order.
JOINT_NAMES: tuple[str, ...] = (
    "nose",  # 0
    "neck",  # 1  midpoint of the shoulders
    "r_shoulder",  # 2
    "r_elbow",  # 3
    "r_wrist",  # 4
    "l_shoulder",  # 5
    "l_elbow",  # 6
    "l_wrist",  # 7
    "mid_hip",  # 8  root; midpoint of the hips
    "r_hip",  # 9
    "r_knee",  # 10
    "r_ankle",  # 11
    "l_hip",  # 12
    "l_knee",  # 13
    "l_ankle",  # 14
)
NUM_JOINTS = len(JOINT_NAMES)
JOINT_INDEX: dict[str, int] = {n: i for i, n in enumerate(JOINT_NAMES)}

NOSE, NECK, R_SHOULDER, R_ELBOW, R_WRIST, L_SHOULDER, L_ELBOW, L_WRIST = range(8)
MID_HIP, R_HIP, R_KNEE, R_ANKLE, L_HIP, L_KNEE, L_ANKLE = range(8, 15)
ROOT = MID_HIP

#: Kinematic parent of each joint (-1 for the root). The tree is rooted at the mid-hip.
PARENTS: tuple[int, ...] = (1, 8, 1, 2, 3, 1, 5, 6, -1, 8, 9, 10, 8, 12, 13)

#: The 14 limbs as (parent, child) joint indices, in MoCaNet limb order.
LIMB_NAMES: tuple[str, ...] = (
    "neck",  # 0: 1 -> 0 (neck to nose)
    "r_shoulder",  # 1
    "r_arm",  # 2
    "r_forearm",  # 3
    "l_shoulder",  # 4
    "l_arm",  # 5
    "l_forearm",  # 6
    "spine",  # 7: 8 -> 1
    "r_pelvis",  # 8
    "r_thigh",  # 9
    "r_shin",  # 10
    "l_pelvis",  # 11
    "l_thigh",  # 12
    "l_shin",  # 13
)
LIMBS: tuple[tuple[int, int], ...] = (
    (1, 0),
    (1, 2),
    (2, 3),
    (3, 4),
    (1, 5),
    (5, 6),
    (6, 7),
    (8, 1),
    (8, 9),
    (9, 10),
    (10, 11),
    (8, 12),
    (12, 13),
    (13, 14),
)
NUM_LIMBS = len(LIMBS)

#: Joints that move when a limb is scaled (the limb's child and everything below it).
#: The spine moves the whole upper body, head included (as the official code does).
LIMB_DEPENDENTS: tuple[tuple[int, ...], ...] = (
    (0,),
    (2, 3, 4),
    (3, 4),
    (4,),
    (5, 6, 7),
    (6, 7),
    (7,),
    (0, 1, 2, 3, 4, 5, 6, 7),
    (9, 10, 11),
    (10, 11),
    (11,),
    (12, 13, 14),
    (13, 14),
    (14,),
)

#: The 8 symmetric limb-scale groups (limb indices).
SCALE_GROUP_NAMES: tuple[str, ...] = (
    "neck",
    "shoulders",
    "arms",
    "forearms",
    "spine",
    "pelvis",
    "thighs",
    "shins",
)
SCALE_GROUPS: tuple[tuple[int, ...], ...] = (
    (0,),
    (1, 4),
    (2, 5),
    (3, 6),
    (7,),
    (8, 11),
    (9, 12),
    (10, 13),
)
NUM_SCALE_GROUPS = len(SCALE_GROUPS)
#: Groups summed by :func:`height`: neck + spine + thigh + shin ("head, body and legs").
HEIGHT_GROUPS: tuple[int, ...] = (0, 4, 6, 7)

#: Bone drawing order used for previews (joint index pairs).
DRAW_BONES: tuple[tuple[int, int], ...] = (
    (0, 1),
    (1, 2),
    (1, 5),
    (1, 8),
    (2, 3),
    (3, 4),
    (5, 6),
    (6, 7),
    (8, 9),
    (8, 12),
    (9, 10),
    (10, 11),
    (12, 13),
    (13, 14),
)

#: Left/right mirror permutation of the joints.
MIRROR: tuple[int, ...] = (0, 1, 5, 6, 7, 2, 3, 4, 8, 12, 13, 14, 9, 10, 11)

#: A topological order (parents before children), for forward kinematics over the tree.
TOPO_ORDER: tuple[int, ...] = (8, 9, 10, 11, 12, 13, 14, 1, 0, 2, 3, 4, 5, 6, 7)


def recompute_neck_and_hip(joints: np.ndarray) -> np.ndarray:
    """Return a copy with neck = mid-shoulders and mid-hip = mid-hips, as MoCaNet always does.

    Args:
        joints: ``(..., 15, D)``.
    """
    out = np.array(joints, copy=True)
    out[..., NECK, :] = 0.5 * (out[..., R_SHOULDER, :] + out[..., L_SHOULDER, :])
    out[..., MID_HIP, :] = 0.5 * (out[..., R_HIP, :] + out[..., L_HIP, :])
    return out


def limb_vectors(joints: np.ndarray) -> np.ndarray:
    """Limb vectors (child minus parent), ``(..., 15, D)`` -> ``(..., 14, D)``."""
    joints = np.asarray(joints)
    parent = np.array([p for p, _ in LIMBS])
    child = np.array([c for _, c in LIMBS])
    return joints[..., child, :] - joints[..., parent, :]


def limb_lengths(joints: np.ndarray) -> np.ndarray:
    """Per-frame limb lengths, ``(..., 15, D)`` -> ``(..., 14)``."""
    return np.linalg.norm(limb_vectors(joints), axis=-1)


def group_lengths(joints: np.ndarray) -> np.ndarray:
    """The 8 group lengths of a sequence, as the official code computes them.

    For 3D input ``(T, 15, 3)``: each limb's length averaged over time, then averaged over left and
    right. For 2D input ``(T, 15, 2)``: the maximum over time, then the maximum over left and right
    (a 2D limb is at most as long as its 3D self, so the maximum is the best estimate).

    Returns:
        ``(8,)`` lengths in the input's units.
    """
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim == 2:
        joints = joints[None]
    lengths = limb_lengths(joints).reshape(-1, NUM_LIMBS)  # (T, 14)
    if joints.shape[-1] == 3:
        per_limb = lengths.mean(axis=0)
        return np.array([per_limb[list(g)].mean() for g in SCALE_GROUPS])
    per_limb = lengths.max(axis=0)
    return np.array([per_limb[list(g)].max() for g in SCALE_GROUPS])


def height(joints: np.ndarray) -> float:
    """Body height used to normalise errors: neck + spine + thigh + shin group lengths.

    Args:
        joints: ``(T, 15, 3)`` (or ``(15, 3)``) joint positions.

    Returns:
        The height in the input's units (about 0.85 of stature for an adult).
    """
    return float(group_lengths(joints)[list(HEIGHT_GROUPS)].sum())


def scale_limbs(joints: np.ndarray, limb_scales: np.ndarray) -> np.ndarray:
    """Scale each limb by its factor, keeping the root fixed (the official ``scale_limbs``).

    Each limb's vector is multiplied by its factor and the change is carried by the limb's
    dependents, so after the call ``limb_vectors(out)[..., k, :] == limb_scales[k] * limb_vectors(joints)[..., k, :]``.

    Args:
        joints: ``(..., 15, D)``.
        limb_scales: ``(14,)`` or ``(..., 14)`` factors (broadcast over leading dims).
    """
    joints = np.asarray(joints, dtype=np.float64)
    scales = np.asarray(limb_scales, dtype=np.float64)
    vectors = limb_vectors(joints)  # (..., 14, D)
    out = joints.copy()
    for k, deps in enumerate(LIMB_DEPENDENTS):
        delta = (scales[..., k, None] - 1.0) * vectors[..., k, :]  # (..., D)
        out[..., list(deps), :] += delta[..., None, :]
    return out


def group_scales_to_limb_scales(group_scales: np.ndarray, global_scale: float = 1.0) -> np.ndarray:
    """Expand 8 group factors (and one global factor) into 14 limb factors."""
    group_scales = np.asarray(group_scales, dtype=np.float64)
    out = np.empty(group_scales.shape[:-1] + (NUM_LIMBS,))
    for g, limbs in enumerate(SCALE_GROUPS):
        for k in limbs:
            out[..., k] = group_scales[..., g]
    return out * global_scale


def body_size(points: np.ndarray) -> np.ndarray:
    """A per-frame body size robust to turning and bending: max(torso length, shoulder width).

    Args:
        points: ``(..., 15, 2)``.

    Returns:
        ``(...)`` sizes in the input's units.
    """
    torso = np.linalg.norm(points[..., NECK, :] - points[..., MID_HIP, :], axis=-1)
    shoulders = np.linalg.norm(points[..., R_SHOULDER, :] - points[..., L_SHOULDER, :], axis=-1)
    return np.maximum(torso, shoulders)
