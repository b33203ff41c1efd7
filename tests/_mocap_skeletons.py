"""Odd mocap skeletons made from a real CMU BVH file (importable as ``_mocap_skeletons``).

Each helper takes a parsed :class:`~mocanet_anim.formats.bvh.BvhData` and returns a new one with the
same motion on another skeleton: bones renamed, extra bones inserted in the chains (identity
rotations, so every original joint keeps its world position), another frame rate, another unit, or
the whole figure turned so that Z is up. :func:`write` saves one as a ``.bvh`` file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from mocanet_anim.formats.bvh import BvhData, format_bvh, read_bvh
from mocanet_anim.mocap import load_mocap

CMU_WALK = "mocap/cmu/przestr_motion-capture/07/07_01.bvh"

#: CMU cgspeed names -> Unreal mannequin names (a rig name profile knows them, no mocap profile does).
UE_NAMES = {
    "hip": "pelvis",
    "abdomen": "spine_01",
    "chest": "spine_02",
    "neck": "neck_01",
    "head": "head",
    "rCollar": "clavicle_r",
    "rShldr": "upperarm_r",
    "rForeArm": "lowerarm_r",
    "rHand": "hand_r",
    "lCollar": "clavicle_l",
    "lShldr": "upperarm_l",
    "lForeArm": "lowerarm_l",
    "lHand": "hand_l",
    "rButtock": "buttock_r",
    "rThigh": "thigh_r",
    "rShin": "calf_r",
    "rFoot": "foot_r",
    "lButtock": "buttock_l",
    "lThigh": "thigh_l",
    "lShin": "calf_l",
    "lFoot": "foot_l",
}


def cmu_walk(shared_data: Path, frames: int = 240) -> tuple[BvhData, int]:
    """The CMU walk without the frames its mocap profile drops (the added T-pose), ``frames`` long.

    Returns:
        ``(bvh, dropped)``: the data and the number of leading frames removed.
    """
    path = shared_data / CMU_WALK
    dropped = int(load_mocap(path, end=0.05).meta["dropped_frames"])
    bvh = read_bvh(path)
    return _copy(bvh, motion=bvh.motion[dropped : dropped + frames]), dropped


def _copy(bvh: BvhData, **changes) -> BvhData:
    fields = dict(
        joint_names=bvh.joint_names,
        parents=bvh.parents,
        offsets=bvh.offsets,
        channels=bvh.channels,
        end_site_parents=bvh.end_site_parents,
        end_site_offsets=bvh.end_site_offsets,
        motion=bvh.motion,
        frame_time=bvh.frame_time,
        source=bvh.source,
    )
    fields.update(changes)
    return BvhData(**fields).with_units(bvh.units)


def renamed(bvh: BvhData, names: dict[str, str] | None = None) -> BvhData:
    """Bones renamed by ``names`` (others kept); ``None``: every bone ``joint_NN``."""
    new = (
        [f"joint_{i:02d}" for i in range(bvh.num_joints)]
        if names is None
        else [names.get(n, n) for n in bvh.joint_names]
    )
    return _copy(bvh, joint_names=tuple(new))


def with_fps(bvh: BvhData, fps: float) -> BvhData:
    """The same frames declared at another rate."""
    return _copy(bvh, frame_time=1.0 / fps)


def scaled(bvh: BvhData, factor: float) -> BvhData:
    """Every length times ``factor`` (offsets, End Sites, position channels)."""
    motion = bvh.motion.copy()
    for j in range(bvh.num_joints):
        start = sum(len(c) for c in bvh.channels[:j])
        for k, ch in enumerate(bvh.channels[j]):
            if ch.endswith("position"):
                motion[:, start + k] *= factor
    return _copy(bvh, offsets=bvh.offsets * factor, end_site_offsets=bvh.end_site_offsets * factor, motion=motion)


def turned(bvh: BvhData, r: np.ndarray) -> BvhData:
    """The figure and its motion turned by the rotation matrix ``r`` about the origin.

    Offsets and position channels turn by ``r``; every local rotation becomes ``r R r^T`` (written
    back in the joint's own channel order), so each world position ``p`` becomes ``r p``.
    """
    motion = bvh.motion.copy()
    for j in range(bvh.num_joints):
        start = sum(len(c) for c in bvh.channels[:j])
        chans = bvh.channels[j]
        pos_cols = [start + k for k, c in enumerate(chans) if c.endswith("position")]
        if pos_cols:
            t = bvh.local_translations(j) @ r.T
            for k, c in enumerate(chans):
                if c.endswith("position"):
                    motion[:, start + k] = t[:, "XYZ".index(c[0])]
        rot_cols = [start + k for k, c in enumerate(chans) if c.endswith("rotation")]
        if rot_cols:
            axes = "".join(c[0] for c in chans if c.endswith("rotation"))
            m = r @ bvh.local_rotations(j) @ r.T
            motion[:, rot_cols] = Rotation.from_matrix(m).as_euler(axes.upper(), degrees=True)
    return _copy(bvh, offsets=bvh.offsets @ r.T, end_site_offsets=bvh.end_site_offsets @ r.T, motion=motion)


#: Y up -> Z up (+90 degrees about X: +Y goes to +Z).
Y_TO_Z = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def with_inserted(bvh: BvhData, inserts: list[tuple[str, str, float]]) -> BvhData:
    """Extra bones: ``(new name, child, fraction)`` puts a bone between ``child`` and its parent, at
    ``fraction`` of the way along the child's offset, with three rotation channels kept at zero."""
    names = list(bvh.joint_names)
    parents = list(bvh.parents.tolist())
    offsets = [o.copy() for o in bvh.offsets]
    channels = list(bvh.channels)
    blocks = [bvh.channel_values(j) for j in range(bvh.num_joints)]
    for name, child, frac in inserts:
        c = names.index(child)
        names.append(name)
        parents.append(parents[c])
        offsets.append(frac * offsets[c])
        channels.append(("Zrotation", "Xrotation", "Yrotation"))
        blocks.append(np.zeros((bvh.num_frames, 3)))
        offsets[c] = (1.0 - frac) * offsets[c]
        parents[c] = len(names) - 1
    # depth-first order (the writer's), children in the order they were listed
    kids: dict[int, list[int]] = {}
    for j, p in enumerate(parents):
        kids.setdefault(p, []).append(j)
    order, stack = [], [0]
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(kids.get(j, [])))
    new = {old: k for k, old in enumerate(order)}
    return _copy(
        bvh,
        joint_names=tuple(names[j] for j in order),
        parents=np.array([new[parents[j]] if parents[j] >= 0 else -1 for j in order]),
        offsets=np.array([offsets[j] for j in order]),
        channels=tuple(channels[j] for j in order),
        end_site_parents=np.array([new[int(p)] for p in bvh.end_site_parents]),
        motion=np.concatenate([blocks[j] for j in order], axis=1),
    )


#: Five spine bones, two bones per clavicle, in-chain twist bones in the forearms and thighs.
EXTRA_BONES = [
    ("spine_a", "chest", 0.5),
    ("spine_b", "neck", 0.5),
    ("spine_c", "neck", 0.5),
    ("r_scapula", "rCollar", 0.5),
    ("l_scapula", "lCollar", 0.5),
    ("r_forearm_twist", "rHand", 0.5),
    ("l_forearm_twist", "lHand", 0.5),
    ("r_thigh_twist", "rShin", 0.5),
    ("l_thigh_twist", "lShin", 0.5),
]


def without(bvh: BvhData, drop: set[str]) -> BvhData:
    """The skeleton without the bones in ``drop`` and everything below them."""
    gone: set[int] = set()
    for j, n in enumerate(bvh.joint_names):
        if n in drop or int(bvh.parents[j]) in gone:
            gone.add(j)
    keep = [j for j in range(bvh.num_joints) if j not in gone]
    new = {old: k for k, old in enumerate(keep)}
    ends = [e for e, p in enumerate(bvh.end_site_parents.tolist()) if p not in gone]
    return _copy(
        bvh,
        joint_names=tuple(bvh.joint_names[j] for j in keep),
        parents=np.array([new[int(bvh.parents[j])] if bvh.parents[j] >= 0 else -1 for j in keep]),
        offsets=bvh.offsets[keep],
        channels=tuple(bvh.channels[j] for j in keep),
        end_site_parents=np.array([new[int(bvh.end_site_parents[e])] for e in ends], dtype=np.int64),
        end_site_offsets=bvh.end_site_offsets[ends],
        motion=np.concatenate([bvh.channel_values(j) for j in keep], axis=1),
    )


def write(bvh: BvhData, path: Path) -> Path:
    """Save as a ``.bvh`` file."""
    path.write_text(format_bvh(bvh))
    return path
