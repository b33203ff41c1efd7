"""BVH writer: an :class:`~mocanet_anim.types.Animation` -> BVH text, and re-basing a read BVH on a rig's rest.

Writing an Animation (metres, Y up, facing +Z, local rotations relative to the rig's rest frames)
as BVH. BVH has no rest rotations: in its rest pose (all angles zero) every joint frame is
parallel to the world axes. With G_b the rest world rotation of joint b and L_b(t) its local
rotation, the BVH rotation of b relative to its parent's world-aligned frame is
``R'_b(t) = G_parent(b) · L_b(t) · G_bᵀ`` (``G_parent = I`` for the root), and its OFFSET is the
rest translation expressed in that frame, ``G_parent(b) · t_b``. World positions are unchanged.
Angles are Euler degrees in the one order ``ROTATION_ORDER`` (intrinsic: ``Zrotation Xrotation
Yrotation`` means R = Rz · Rx · Ry), unwrapped over time.
"""

from __future__ import annotations

import re

import numpy as np

from mocanet_anim.errors import FormatError, InputError
from mocanet_anim.formats._math import (
    animated_joints,
    matrix_to_quat,
    quat_continuous,
    quat_to_matrix,
    rest_world_rotations,
)
from mocanet_anim.formats.bvh_data import BvhData
from mocanet_anim.types import Animation

#: The rotation channel order written for every joint (the classic BVH order).
ROTATION_ORDER = "ZXY"
#: Factor from metres to each unit the writer accepts.
WRITE_UNITS: dict[str, float] = {"m": 1.0, "cm": 100.0}


def matrix_to_euler_zxy(r: np.ndarray) -> np.ndarray:
    """Intrinsic Z, X, Y angles in degrees ``(..., 3)`` with ``R = Rz(a) · Rx(b) · Ry(c)``.

    Args:
        r: rotation matrices ``(..., 3, 3)``.

    Returns:
        ``(..., 3)`` = (a, b, c), b in [-90, 90]; at gimbal lock (|b| = 90) c is 0.
    """
    sb = np.clip(r[..., 2, 1], -1.0, 1.0)
    b = np.arcsin(sb)
    lock = np.abs(sb) > 1.0 - 1e-12
    a = np.where(lock, np.arctan2(r[..., 1, 0], r[..., 0, 0]), np.arctan2(-r[..., 0, 1], r[..., 1, 1]))
    c = np.where(lock, 0.0, np.arctan2(-r[..., 2, 0], r[..., 2, 2]))
    return np.degrees(np.stack([a, b, c], axis=-1))


def bvh_joint_name(name: str) -> str:
    """A joint name BVH tokenisers accept: whitespace replaced by ``_`` (``mixamorig:`` kept)."""
    return re.sub(r"\s+", "_", name.strip()) or "joint"


def animation_to_bvh(anim: Animation, units: str = "cm") -> BvhData:
    """Express an :class:`~mocanet_anim.types.Animation` as BVH data (world-aligned rest frames).

    Args:
        anim: the animation (metres, Y up, facing +Z).
        units: ``"cm"`` or ``"m"`` for the file's lengths.

    Returns:
        A :class:`BvhData` whose root has 6 channels (``Xposition Yposition Zposition`` then the
        rotation order) and every other joint 3; joints without children get an End Site.
    """
    if units not in WRITE_UNITS:
        raise FormatError(f"BVH: unknown units '{units}'; use m or cm")
    anim.validate()
    k = WRITE_UNITS[units]
    parents = anim.parents
    num_frames, num_bones = anim.num_frames, anim.num_bones
    g = rest_world_rotations(anim)  # (B, 3, 3)
    g_par = np.where((parents < 0)[:, None, None], np.eye(3), g[np.maximum(parents, 0)])  # (B, 3, 3)
    offsets = k * np.einsum("bij,bj->bi", g_par, anim.rest_translations)
    # a joint that keeps its rest rotation has R' = G_b · G_bᵀ = I: zero angles, nothing to compute
    moving = animated_joints(anim)
    local = quat_to_matrix(anim.rotations[:, moving])  # (T, M, 3, 3)
    bvh_rot = g_par[moving][None] @ local @ np.swapaxes(g[moving], -1, -2)[None]  # (T, M, 3, 3)
    angles = np.zeros((num_frames, num_bones, 3))
    angles[:, moving] = np.unwrap(matrix_to_euler_zxy(bvh_rot), period=360.0, axis=0)  # degrees
    rot_channels = tuple(f"{a}rotation" for a in ROTATION_ORDER)
    channels = [("Xposition", "Yposition", "Zposition") + rot_channels] + [rot_channels] * (num_bones - 1)
    motion = np.concatenate([k * anim.root_translation, angles.reshape(num_frames, -1)], axis=1)
    # a BVH file lists joints depth first: put them in that order (channels follow the hierarchy)
    order = _depth_first(parents)
    new_index = np.empty(num_bones, dtype=np.int64)
    new_index[order] = np.arange(num_bones)
    new_parents = np.array([-1 if parents[b] < 0 else new_index[parents[b]] for b in order], dtype=np.int64)
    cols = np.concatenate([[0, 1, 2], (3 + 3 * np.asarray(order)[:, None] + np.arange(3)).reshape(-1)])
    offsets = offsets[order]
    motion = motion[:, cols]
    has_child = np.zeros(num_bones, dtype=bool)
    has_child[new_parents[new_parents >= 0]] = True
    leaves = np.flatnonzero(~has_child)
    ends = []
    for b in leaves:
        d = offsets[b]
        n = np.linalg.norm(d)
        # continue the incoming bone by a quarter of its length (straight up when it has none)
        ends.append(0.25 * d if n > 1e-9 * k else np.array([0.0, 0.05 * k, 0.0]))
    return BvhData(
        joint_names=tuple(bvh_joint_name(anim.joint_names[b]) for b in order),
        parents=new_parents,
        offsets=offsets,
        channels=tuple(channels),
        end_site_parents=leaves.astype(np.int64),
        end_site_offsets=np.array(ends, dtype=np.float64).reshape(-1, 3),
        motion=motion,
        frame_time=1.0 / float(anim.fps),
        units=units,
        scale_to_m=1.0 / k,
    )


def _depth_first(parents: np.ndarray) -> list[int]:
    """Joint indices in depth-first order from the root, children in index order."""
    children: list[list[int]] = [[] for _ in range(len(parents))]
    for j, p in enumerate(parents.tolist()):
        if p >= 0:
            children[p].append(j)
    order, stack = [], [0]
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(children[j]))
    return order


def _fmt(values: np.ndarray) -> str:
    return " ".join(f"{v:.6f}" for v in values)


def format_bvh(data: BvhData) -> str:
    """The text of a BVH file for ``data`` (tabs for indentation, ``\\n`` line ends, 6 decimals)."""
    children: list[list[int]] = [[] for _ in range(data.num_joints)]
    for j, p in enumerate(data.parents.tolist()):
        if p >= 0:
            children[p].append(j)
    ends: dict[int, list[np.ndarray]] = {}
    for p, off in zip(data.end_site_parents.tolist(), data.end_site_offsets):
        ends.setdefault(p, []).append(off)
    out = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        pad = "\t" * depth
        kind = "ROOT" if data.parents[j] < 0 else "JOINT"
        out.append(f"{pad}{kind} {data.joint_names[j]}")
        out.append(f"{pad}{{")
        out.append(f"{pad}\tOFFSET {_fmt(data.offsets[j])}")
        out.append(f"{pad}\tCHANNELS {len(data.channels[j])} {' '.join(data.channels[j])}")
        for c in children[j]:
            emit(c, depth + 1)
        for off in ends.get(j, []):
            out.append(f"{pad}\tEnd Site")
            out.append(f"{pad}\t{{")
            out.append(f"{pad}\t\tOFFSET {_fmt(off)}")
            out.append(f"{pad}\t}}")
        out.append(f"{pad}}}")

    emit(0, 0)
    out.append("MOTION")
    out.append(f"Frames: {data.num_frames}")
    out.append(f"Frame Time: {data.frame_time:.8f}")
    out.extend(_motion_lines(data.motion))
    return "\n".join(out) + "\n"


def _motion_lines(motion: np.ndarray) -> list[str]:
    """One text line per frame, 6 decimals.

    Columns that never change (joints keeping their rest pose) are written into a per-line
    template once; each line is then one ``%`` formatting of the moving values.
    """
    motion = np.round(motion, 6) + 0.0  # + 0.0 turns -0.0 into 0.0
    if motion.shape[0] == 0:
        return []
    still = np.all(motion == motion[:1], axis=0)
    template = " ".join(f"{motion[0, c]:.6f}" if still[c] else "%.6f" for c in range(motion.shape[1]))
    moving = motion[:, ~still]
    if moving.shape[1] == 0:
        return [template] * motion.shape[0]
    return [template % tuple(row) for row in moving.tolist()]


def write_bvh(anim: Animation, *, units: str = "cm", **_: object) -> str:
    """Serialise an :class:`~mocanet_anim.types.Animation` as BVH text.

    Args:
        anim: the animation (metres, Y up, facing +Z).
        units: ``"cm"`` or ``"m"`` (the writer's edge is the only place lengths are scaled).

    Returns:
        The file's text: the rig's hierarchy and OFFSETs, root with 6 channels and the others with 3,
        ``Zrotation Xrotation Yrotation`` throughout, ``Frame Time`` = 1 / fps.
    """
    return format_bvh(animation_to_bvh(anim, units=units))


def rebase_rest(anim: Animation, like: Animation) -> Animation:
    """Re-express ``anim`` (e.g. read from BVH, any rest rotations) on the rest rotations of ``like``.

    World poses are unchanged; local rotations and rest translations are rewritten so that the
    rest rotations are ``like.rest_rotations``. Joints are matched by name (BVH names have their
    spaces replaced) and put in ``like``'s order.

    Raises:
        InputError: the two skeletons have different joints or parents.
    """
    if anim.num_bones != like.num_bones:
        raise InputError("rebase_rest: the two animations have different skeletons (joint counts differ)")
    names = list(anim.joint_names)
    try:
        perm = [names.index(n) if n in names else names.index(bvh_joint_name(n)) for n in like.joint_names]
    except ValueError:
        raise InputError("rebase_rest: the two animations have different joint names") from None
    inverse = np.empty(len(perm), dtype=np.int64)
    inverse[perm] = np.arange(len(perm))
    remapped = np.array([-1 if anim.parents[b] < 0 else inverse[anim.parents[b]] for b in perm])
    if not np.array_equal(remapped, like.parents):
        raise InputError("rebase_rest: the two animations have different skeletons (parents differ)")
    anim = Animation(
        like.joint_names,
        like.parents,
        anim.rest_translations[perm],
        anim.rest_rotations[perm],
        anim.rotations[:, perm],
        anim.root_translation,
        anim.fps,
        meta=dict(anim.meta),
    )
    parents = like.parents
    g_old = rest_world_rotations(anim)
    g_new = rest_world_rotations(like)
    par = np.maximum(parents, 0)
    is_root = (parents < 0)[:, None, None]
    # world-aligned -> new rest: L_new = Gn_pᵀ · Go_p · L_old · Go_bᵀ · Gn_b
    a = np.where(is_root, np.eye(3), np.swapaxes(g_new[par], -1, -2) @ g_old[par])  # (B, 3, 3)
    b = np.swapaxes(g_old, -1, -2) @ g_new
    local = a[None] @ quat_to_matrix(anim.rotations) @ b[None]
    rest_t = np.einsum("bij,bj->bi", a, anim.rest_translations)
    out = Animation(
        joint_names=like.joint_names,
        parents=parents,
        rest_translations=rest_t,
        rest_rotations=like.rest_rotations,
        rotations=quat_continuous(matrix_to_quat(local)),
        root_translation=anim.root_translation,
        fps=anim.fps,
        meta=dict(anim.meta),
    )
    return out.validate()
