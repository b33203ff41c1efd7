"""Mocap skeletons no mocap profile knows: the bones mapped as a character's are, any up axis.

:func:`map_bvh_skeleton` maps a BVH skeleton onto the canonical joints with the character mapper
(:func:`mocanet_anim.rigs.mapping.auto_map`: a ``--source-map`` table first, then the rig name
profiles of ``rigs/profiles/``, then the topology fallback), on the BVH rest pose: the OFFSETs with
identity rotations, in metres. The skeleton's up axis is found from that rest pose: of the six axis
directions, the one that puts the mapped head highest above the feet (a Z-up file comes out upright;
+Y is kept when it is already upright). A file whose rest pose is no body (bones that only line
up through each frame's rotations, as in the Bandai Namco files) is mapped on its first frame's
pose instead.

The mapped skeleton becomes a :class:`~mocanet_anim.rigs.Rig` (:func:`~mocanet_anim.rigs.mapping.build_rig`),
and :meth:`SkeletonMapping.joints` poses it with the BVH forward kinematics and reads the canonical
joints where the rig's sites put them (:meth:`Rig.joints_from_pose`): shoulders, elbows, wrists,
hips, knees and ankles at the heads of the mapped bones, the neck and mid-hip the midpoints of the
shoulders and hips, the nose ahead of and above the head bone in proportion to the torso, fixed in
the head's frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim.errors import RigError
from mocanet_anim.formats.bvh import BvhData
from mocanet_anim.rigs import mapping as rmap
from mocanet_anim.rigs import rotations as rot
from mocanet_anim.rigs.rig import Rig
from mocanet_anim.rigs.tree import rest_world

__all__ = ["SkeletonMapping", "map_bvh_skeleton", "JOINT_ROLES"]

#: The role whose bone head is each canonical joint (the neck and mid-hip are midpoints; the nose
#: hangs from the head bone).
JOINT_ROLES: dict[str, str] = {
    "nose": "head",
    "r_shoulder": "r_upper_arm",
    "r_elbow": "r_forearm",
    "r_wrist": "r_hand",
    "l_shoulder": "l_upper_arm",
    "l_elbow": "l_forearm",
    "l_wrist": "l_hand",
    "r_hip": "r_thigh",
    "r_knee": "r_shin",
    "r_ankle": "r_foot",
    "l_hip": "l_thigh",
    "l_knee": "l_shin",
    "l_ankle": "l_foot",
}

#: Rotations taking each axis direction of a file to +Y (proper rotations: left stays left).
_TO_Y_UP: dict[str, np.ndarray] = {
    "+Y": np.eye(3),
    "+Z": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),
    "-Z": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
    "-Y": np.array([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]]),
    "+X": np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]),
    "-X": np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]),
}
#: Cosine between the feet-to-head line and +Y above which a mapping counts as upright.
_UPRIGHT = 0.9


@dataclass
class SkeletonMapping:
    """How a mocap skeleton was mapped onto the canonical joints.

    Attributes:
        names: ``(B,)`` the file's bone names.
        mapping: the roles (:class:`~mocanet_anim.rigs.mapping.Mapping`); ``mapping.profile`` is the
            rig name profile used, ``"topology"`` or ``"map"``.
        up: the motion's up axis as found (``"+Y"``, ``"+Z"``, ...).
        to_y_up: ``(3, 3)`` the rotation applied to the file's positions to put that axis up.
        rest: what the mapping was found on: ``"offsets"`` (the BVH rest pose) or ``"frame 0"``.
        rest_up: the up axis of that rest pose (the motion's unless the rest is authored on
            another axis than the motion, as in files whose rest pose is not a real pose).
        rest_to_y_up: ``(3, 3)`` the rotation that puts ``rest_up`` up (the rig's frame).
        rig: the rig built on the mapping (``None`` while required roles are missing).
        parents, offsets, rest_rotations: the skeleton as mapped (Y up, metres).
    """

    names: tuple[str, ...]
    mapping: rmap.Mapping
    up: str
    to_y_up: np.ndarray
    rest: str
    rest_up: str
    rest_to_y_up: np.ndarray
    parents: np.ndarray
    offsets: np.ndarray
    rest_rotations: np.ndarray
    rig: Rig | None = None
    _site_bones: list[int] = field(default_factory=list, repr=False)

    @property
    def how(self) -> str:
        """``"topology"``, ``"map"`` or ``"names (<profile>)"``."""
        p = self.mapping.profile
        return p if p in ("topology", "map") else f"names ({p})"

    def roles(self) -> dict[str, str]:
        """``{role: bone name}`` for the roles found, in role order."""
        return {r: self.names[self.mapping.bones[r]] for r in rmap.ROLES if r in self.mapping.bones}

    def joint_bones(self) -> dict[str, str]:
        """``{canonical joint: bone}``: the bone whose head is each joint (the nose's: the head bone)."""
        b = self.mapping.bones
        return {j: self.names[b[r]] for j, r in JOINT_ROLES.items() if r in b}

    def meta(self) -> dict:
        """What :func:`~mocanet_anim.mocap.load_mocap` records in ``Joints3D.meta``."""
        return {
            "profile": self.mapping.profile,
            "mapped_by": self.how,
            "joint_bones": self.joint_bones(),
            "roles": self.roles(),
            "role_sources": {r: self.mapping.source.get(r, "") for r in self.roles()},
            "up_axis": self.up,
            "mapped_on": self.rest,
        }

    def joints(self, bvh: BvhData, frames: np.ndarray) -> np.ndarray:
        """``(F, 15, 3)`` canonical joints (metres, the Y-up frame of the mapping) of ``frames``."""
        assert self.rig is not None
        if not self._site_bones:
            self._site_bones = sorted({b for s in self.rig.sites for b in s.bones})
        bones = self._site_bones
        pos, wr = bvh.forward_kinematics(joints=bones, frames=frames, rotations_of=bones)
        u = self.rest_to_y_up
        pos = np.einsum("ij,fbj->fbi", u, pos * bvh.scale_to_m)
        wr = np.einsum("ij,fbjk,lk->fbil", u, wr, u)
        joints = self.rig.joints_from_pose(pos, wr)
        if self.up == self.rest_up:
            return joints
        return np.einsum("ij,fkj->fki", self.to_y_up @ u.T, joints)


def _frame0_rest(bvh: BvhData) -> tuple[np.ndarray, np.ndarray]:
    """The first frame's pose as a rest pose: local translations (metres) and rotations (w, x, y, z)."""
    first = np.array([0])
    t = np.stack([bvh.local_translations(j, first)[0] for j in range(bvh.num_joints)]) * bvh.scale_to_m
    r = np.stack([bvh.local_rotations(j, first)[0] for j in range(bvh.num_joints)])
    return t, rot.matrix_to_quat(r)


def _upright(m: rmap.Mapping, parents: np.ndarray, offsets: np.ndarray, rquat: np.ndarray) -> float:
    """How upright a complete mapping stands: the cosine between +Y and the line from the mid-feet
    to the head, when the feet, knees, hips, shoulders and head are in that order from the bottom
    up; -1 when they are not, -2 when the mapping misses roles."""
    if m.missing():
        return -2.0
    pos, _ = rest_world(parents, offsets, rquat)
    b = m.bones

    def mid(role: str) -> np.ndarray:
        return 0.5 * (pos[b[f"l_{role}"]] + pos[b[f"r_{role}"]])

    levels = [mid("foot"), mid("shin"), mid("thigh"), mid("upper_arm"), pos[b["head"]]]
    if any(hi[1] <= lo[1] for lo, hi in zip(levels, levels[1:])):
        return -1.0
    v = levels[-1] - levels[0]
    return float(v[1] / max(float(np.linalg.norm(v)), 1e-12))


def _motion_up(bvh: BvhData, sm: SkeletonMapping) -> None:
    """Set the motion's up axis: the rest pose's, unless the motion stands upright on another axis.

    Over up to 60 frames spread through the clip, the median cosine between each axis and the line
    from the mid-feet to the head; the rest's axis is kept when it reaches 0.5 (the body within 60°
    of upright on the median frame) or no other axis does.
    """
    if bvh.num_frames == 0:
        return
    b = sm.mapping.bones
    bones = [b["head"], b["l_foot"], b["r_foot"]]
    frames = np.unique(np.linspace(0, bvh.num_frames - 1, min(bvh.num_frames, 60)).round().astype(np.int64))
    pos, _ = bvh.forward_kinematics(joints=bones, frames=frames)
    v = pos[:, bones[0]] - 0.5 * (pos[:, bones[1]] + pos[:, bones[2]])  # (F, 3) file frame
    v = v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)
    score = {up: float(np.median(v @ u[1])) for up, u in _TO_Y_UP.items()}  # u[1]: the axis sent to +Y
    if score[sm.rest_up] >= 0.5:
        return
    up = max(score, key=lambda k: score[k])
    if score[up] >= 0.5:
        sm.up, sm.to_y_up = up, _TO_Y_UP[up]


def _oriented(u: np.ndarray, offsets: np.ndarray, rquat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The skeleton turned by ``u`` (every local frame conjugated, so the posed world turns by ``u`` too)."""
    qu = rot.matrix_to_quat(u)
    q = rot.quat_multiply(rot.quat_multiply(np.broadcast_to(qu, rquat.shape), rquat), rot.quat_conjugate(qu))
    return offsets @ u.T, rot.quat_normalize(q)


def map_bvh_skeleton(bvh: BvhData, explicit: dict[str, str] | None = None, build: bool = True) -> SkeletonMapping:
    """Map a BVH skeleton onto the canonical joints (see the module docstring).

    Args:
        bvh: the parsed file (its units set).
        explicit: ``{role: bone name}`` (a ``--source-map`` table); the other roles are found
            automatically.
        build: build the rig (and raise when the skeleton cannot be mapped); with ``False`` a
            mapping that misses roles is returned as it is (``rig inspect``).

    Raises:
        RigError: (with ``build``) the skeleton cannot be mapped; one line naming the roles found
            and missing, and how to write ``--source-map``/``--map``. An explicit entry naming an
            unknown role or bone.
    """
    where = bvh.source
    names = tuple(bvh.joint_names)
    parents = np.asarray(bvh.parents, dtype=np.int64)
    identity = np.tile([1.0, 0.0, 0.0, 0.0], (len(names), 1))
    best: tuple[tuple[float, int], SkeletonMapping] | None = None
    rests = [("offsets", bvh.offsets * bvh.scale_to_m, identity)]
    if bvh.num_frames:
        rests.append(("frame 0", *_frame0_rest(bvh)))
    for rest, offsets, rquat in rests:
        for up, u in _TO_Y_UP.items():
            off_u, q_u = _oriented(u, offsets, rquat)
            m = rmap.auto_map(names, parents, off_u, q_u, explicit=explicit, where=where)
            key = (_upright(m, parents, off_u, q_u), len(m.bones))  # upright first; else the most roles found
            if best is None or key > best[0]:
                best = (key, SkeletonMapping(names, m, up, u, rest, up, u, parents, off_u, q_u))
            if key[0] > _UPRIGHT and up == "+Y":
                break
        if best is not None and best[0][0] > _UPRIGHT:
            break
    assert best is not None
    sm = best[1]
    if not sm.mapping.missing():
        _motion_up(bvh, sm)
    if not build:
        return sm
    if sm.mapping.missing():
        hint = " (with --rig a character file, --source-map maps the source)"
        raise RigError(rmap.unresolved_message(where, names, sm.mapping) + hint)
    sm.rig = rmap.build_rig(
        "source",
        names,
        parents,
        sm.offsets,
        sm.rest_rotations,
        sm.mapping,
        units=bvh.units if bvh.units in ("m", "cm") else "m",
        description=f"mocap skeleton of {where}",
        source=where,
        where=where,
    )
    assert len(sm.rig.sites) == skeleton.NUM_JOINTS
    return sm
