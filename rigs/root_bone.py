"""Root-bone extraction: a ground-level ``root`` bone that carries the character's travel and heading.

Game engines drive *root motion* from a dedicated top bone: its translation moves the character's
capsule over the ground and its rotation about the up axis turns it. Mixamo-style rigs have no
such bone (the hips are the root), so :func:`extract_root_bone` adds one.

Frames and units are the project's: world frame Y up, metres, the character faces +Z at rest;
quaternions (w, x, y, z); ``W_b = W_parent · T(rest_translation_b or root_translation) · R(rotations_b)``.

What the new root carries, per frame:

* **Heading** (a rotation about +Y only): the twist about +Y of the hips' world rotation relative to
  their rest world rotation (swing-twist decomposition: ``q = swing · twist``, the twist being the
  normalised ``(w, 0, y, 0)`` part of ``q``). At rest the heading is the identity. Where the twist
  is undefined (the hips turned upside down, ``w`` and ``y`` both ~0) the previous frame's heading
  is held.
* **Ground-plane travel**: the root is placed so that the hips keep their world position; with the
  hips' rest offset vertical (every rig whose hips are centred over the root, as all built-in
  rigs), its X/Z are exactly the hips' X/Z path and its height is the hips' height above their rest
  height: 0 whenever the hips are at rest height, a few centimetres below it in a walk, and
  following the hips in a crouch or a jump. (An :class:`~mocanet_anim.types.Animation` translates
  its root only, so the hips' own height changes cannot live on the hips; keeping every joint's
  world position exact takes precedence over a root pinned to Y = 0.)

The hips keep everything else: their local rotation becomes relative to the new root, so every
joint's world position and rotation is unchanged (to float precision).
"""

from __future__ import annotations

import numpy as np

from mocanet_anim.errors import InputError
from mocanet_anim.rigs import rotations as rot
from mocanet_anim.rigs.kinematics import forward_kinematics
from mocanet_anim.types import Animation

__all__ = ["extract_root_bone", "heading_twist", "find_ground_root", "GROUND_TOLERANCE"]

#: Fraction of the rest-pose height within which a root counts as "at the ground".
GROUND_TOLERANCE = 0.1
_TWIST_EPS = 1e-6


def heading_twist(rotations: np.ndarray) -> np.ndarray:
    """The twist about +Y of world rotations (swing-twist decomposition).

    Args:
        rotations: ``(T, 3, 3)`` rotation matrices.

    Returns:
        ``(T, 4)`` unit quaternions (w, 0, y, 0), signs continuous in time. A frame whose twist is
        undefined (a rotation of 180° about a horizontal axis) holds the previous frame's twist
        (the identity for leading frames).
    """
    from scipy.spatial.transform import Rotation  # noqa: PLC0415 - scipy.spatial takes 0.25 s to import

    q = Rotation.from_matrix(np.asarray(rotations, dtype=np.float64)).as_quat()  # (T, 4) x, y, z, w
    twist = np.zeros((len(q), 4))
    twist[:, 0] = q[:, 3]
    twist[:, 2] = q[:, 1]
    norm = np.linalg.norm(twist, axis=-1)
    ok = norm > _TWIST_EPS
    last = np.array([1.0, 0.0, 0.0, 0.0])
    for t in range(len(q)):
        if ok[t]:
            last = twist[t] / norm[t]
        twist[t] = last
    return rot.quat_continuity(twist, axis=0)


def _rest_world(anim: Animation) -> tuple[np.ndarray, np.ndarray]:
    """Rest world positions ``(B, 3)`` and rotations ``(B, 3, 3)``."""
    pos, world = forward_kinematics(anim.rest_pose())
    return pos[0], world[0]


def _subtree_sizes(parents: np.ndarray) -> np.ndarray:
    size = np.ones(len(parents), dtype=np.int64)
    for b in range(len(parents) - 1, 0, -1):
        size[parents[b]] += size[b]
    return size


def find_ground_root(anim: Animation) -> int | None:
    """The hips below an existing ground-level root bone, or ``None`` when the root is the hips.

    The root counts as a ground root (UE5 mannequin's ``root``) when, in the rest pose, it sits
    at the height of the lowest joint (within :data:`GROUND_TOLERANCE` of the figure's height) and
    its child with the most descendants (the hips) stands well above it.

    Returns:
        The index of that child (the hips), or ``None``.
    """
    parents = np.asarray(anim.parents)
    children = [b for b in range(1, len(parents)) if parents[b] == 0]
    if not children:
        return None
    pos, _ = _rest_world(anim)
    y = pos[:, 1]
    height = float(y.max() - y.min())
    if height <= 0.0:
        return None
    sizes = _subtree_sizes(parents)
    hips = max(children, key=lambda b: (int(sizes[b]), -b))
    at_ground = abs(float(y[0] - y.min())) <= GROUND_TOLERANCE * height
    hips_high = float(y[hips] - y[0]) >= 2.0 * GROUND_TOLERANCE * height
    return hips if at_ground and hips_high and sizes[hips] >= 0.5 * (len(parents) - 1) else None


def extract_root_bone(anim: Animation, name: str = "root") -> Animation:
    """An animation whose top bone is a ground-level root carrying travel and heading.

    Without a ground root, a new top bone ``name`` is added as the parent of the old root (the
    hips), at the origin with the identity rest rotation; bone indices shift by one. When the
    animation already has a root at the ground (UE5 mannequin's ``root``, see
    :func:`find_ground_root`), no bone is added: that root is made to carry the motion the same
    way, and other children of it (IK helper bones) keep their world rotations and follow it.

    See the module docstring for what the root carries. If the old root's rest pose does not
    stand on the ground (its lowest joint more than :data:`GROUND_TOLERANCE` of the figure's
    height away from Y = 0, as in BVH files whose root OFFSET is zero), the hips' rest offset from
    the new root is lifted to stand it there; otherwise the rest (bind) pose is unchanged.

    Args:
        anim: the animation (metres, Y up, facing +Z at rest).
        name: the new root bone's name.

    Returns:
        A new :class:`~mocanet_anim.types.Animation` (``meta`` copied, ``meta["root_bone"]`` set to
        the root's name); world positions and rotations of every original joint are unchanged.

    Raises:
        InputError: ``name`` is empty or already names a bone (and the root is not a ground root),
            or the animation is malformed.
    """
    anim.validate("extract_root_bone")
    hips = find_ground_root(anim)
    pos, world = forward_kinematics(anim)  # (T, B, 3), (T, B, 3, 3)
    rest_pos, rest_world = _rest_world(anim)
    if hips is None:
        if not name or not str(name).strip():
            raise InputError("root bone: the root bone's name must not be empty")
        if name in anim.joint_names:
            raise InputError(
                f"root bone: the skeleton already has a bone named '{name}' that is not a root at the ground; "
                "choose another name for the root bone"
            )
        return _add_root(anim, name, pos, world, rest_pos, rest_world)
    return _reuse_root(anim, hips, pos, world, rest_world)


def _heading(world_hips: np.ndarray, rest_hips: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Heading quaternions ``(T, 4)`` and matrices ``(T, 3, 3)`` from the hips' world rotations."""
    delta = world_hips @ rest_hips.T  # world delta from the rest orientation
    yaw_q = heading_twist(delta)
    return yaw_q, rot.quat_to_matrix(yaw_q)


def _local_quats(m: np.ndarray) -> np.ndarray:
    return rot.quat_continuity(rot.quat_normalize(rot.matrix_to_quat(m)), axis=0)


def _add_root(
    anim: Animation, name: str, pos: np.ndarray, world: np.ndarray, rest_pos: np.ndarray, rest_world: np.ndarray
) -> Animation:
    t, nb = anim.num_frames, anim.num_bones
    offset = np.asarray(anim.rest_translations[0], dtype=np.float64).copy()
    height = float(rest_pos[:, 1].max() - rest_pos[:, 1].min())
    lowest = float(rest_pos[:, 1].min())
    if abs(lowest) > GROUND_TOLERANCE * max(height, 1e-9):
        offset[1] -= lowest  # stand the rest pose on the ground
    yaw_q, yaw_m = _heading(world[:, 0], rest_world[0])
    root_t = pos[:, 0] - np.einsum("tij,j->ti", yaw_m, offset)
    hips_local = np.swapaxes(yaw_m, -1, -2) @ world[:, 0]
    rotations = np.empty((t, nb + 1, 4))
    rotations[:, 0] = yaw_q
    rotations[:, 1] = _local_quats(hips_local)
    rotations[:, 2:] = anim.rotations[:, 1:]
    parents = np.concatenate([[-1], np.where(anim.parents < 0, 0, anim.parents + 1)]).astype(np.int64)
    rest_t = np.concatenate([np.zeros((1, 3)), offset[None], anim.rest_translations[1:]])
    rest_q = np.concatenate([np.array([[1.0, 0.0, 0.0, 0.0]]), anim.rest_rotations])
    meta = dict(anim.meta)
    meta["root_bone"] = name
    return Animation((name,) + tuple(anim.joint_names), parents, rest_t, rest_q, rotations, root_t, anim.fps, meta=meta)


def _reuse_root(anim: Animation, hips: int, pos: np.ndarray, world: np.ndarray, rest_world: np.ndarray) -> Animation:
    yaw_q, yaw_m = _heading(world[:, hips], rest_world[hips])
    root_rest = rot.quat_to_matrix(anim.rest_rotations[0])
    root_m = yaw_m @ root_rest  # (T, 3, 3): the heading on top of the root's rest orientation
    root_inv = np.swapaxes(root_m, -1, -2)
    offset = np.asarray(anim.rest_translations[hips], dtype=np.float64)
    root_t = pos[:, hips] - np.einsum("tij,j->ti", root_m, offset)
    rotations = anim.rotations.copy()
    rotations[:, 0] = _local_quats(root_m)
    for c in np.flatnonzero(np.asarray(anim.parents) == 0):
        rotations[:, c] = _local_quats(root_inv @ world[:, c])
    meta = dict(anim.meta)
    meta["root_bone"] = anim.joint_names[0]
    return Animation(
        anim.joint_names,
        anim.parents.copy(),
        anim.rest_translations.copy(),
        anim.rest_rotations.copy(),
        rotations,
        root_t,
        anim.fps,
        meta=meta,
    )
