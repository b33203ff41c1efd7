"""Characters as BVH skeletons, driven by another performer's joint rotations (retargeting ground truth).

The ground truth of "motion of A on B" is B's skeleton driven by A's joint rotations, as a
rotation-based retargeter (Mixamo's) makes it. This module does that on the BVH skeletons of the
mocap performers.

A :class:`Body` is the part of a BVH hierarchy from the pelvis down (bones above the pelvis, such
as Bandai Namco's ground-level ``joint_Root``, only carry the root motion), with

* its rest offsets in metres (BVH ``OFFSET`` s, in the parent's frame);
* the bones of the canonical joints (the mocap profile of :mod:`mocanet_anim.mocap`);
* *key bones* (pelvis = the lowest common ancestor of the two hips, chest = that of the two
  shoulders, head, and the twelve limb joints) and the *chains* of bones between them (the spine
  from pelvis to chest, the neck, each collar, each buttock);
* a rest pose: world rest rotations ``G_b`` of every bone in a T-pose facing +Z (Y up, X to the
  character's left). When the file's zero pose is already a T-pose (CMU's cgspeed skeleton) that
  is the rest pose, with its own bind geometry (hands a little forward, ankles a little back). When
  it is not (Bandai Namco's zero pose, whose joint orientations are baked into the rotation
  channels), the T-pose is built: every bone aims its child at the T-pose direction of its role
  (spine, neck and head up, arms out to the sides, legs down, feet forward) by the smallest
  rotation, and the pelvis and chest are set from their up child and their left-right pair.

Driving ``B`` with ``A``'s pose: ``A``'s world rotation of each bone relative to its rest,
``D_a = W_a G_a^T``, is put on the corresponding bone ``b`` of ``B``: ``W_b = D_a G_b``
(key bone to key bone; a chain's ``k``-th of ``n_B`` bones takes ``A``'s bone ``ceil(k n_A / n_B)``
of the same chain, or the chain's top when ``A``'s chain is empty; other bones follow their
parent). Positions follow by forward kinematics with ``B``'s own offsets, from the pelvis, which
moves like ``A``'s scaled by the ratio of leg lengths. For the same skeleton this is exactly
``A``'s local rotations on ``B``'s offsets; for a scaled copy of ``A`` it is ``A``'s pose scaled;
for two skeletons whose rest bones point differently (CMU's bind pose against the ideal T-pose),
the limbs of ``B`` point differently from ``A``'s, as on a real retargeted character.

Canonical joints are read back as :mod:`mocanet_anim.mocap` does (profile bones, neck and mid-hip
the midpoints of shoulders and hips, the nose ahead of and above the head joint in the head's
frame, sized from the body's rest proportions).

:func:`rig_for` turns a body into a :class:`~mocanet_anim.rigs.Rig` in its rest T-pose for the
project's analytic IK (the "+IK" rows).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim.errors import InputError
from mocanet_anim.mocap import MAPPED_JOINTS, MocapProfile, detect_profile

if TYPE_CHECKING:
    from mocanet_anim.formats.bvh import BvhData

#: Key bones that are canonical joints (besides ``pelvis`` and ``chest``).
LIMB_KEYS: tuple[str, ...] = (
    "r_shoulder",
    "r_elbow",
    "r_wrist",
    "l_shoulder",
    "l_elbow",
    "l_wrist",
    "r_hip",
    "r_knee",
    "r_ankle",
    "l_hip",
    "l_knee",
    "l_ankle",
)
#: Chains between key bones: name -> (top key, bottom key, whether the bottom key is part of it).
CHAINS: dict[str, tuple[str, str, bool]] = {
    "spine": ("pelvis", "chest", True),
    "neck": ("chest", "head", False),
    "r_collar": ("chest", "r_shoulder", False),
    "l_collar": ("chest", "l_shoulder", False),
    "r_buttock": ("pelvis", "r_hip", False),
    "l_buttock": ("pelvis", "l_hip", False),
    "r_upper_arm": ("r_shoulder", "r_elbow", False),
    "r_forearm": ("r_elbow", "r_wrist", False),
    "l_upper_arm": ("l_shoulder", "l_elbow", False),
    "l_forearm": ("l_elbow", "l_wrist", False),
    "r_thigh": ("r_hip", "r_knee", False),
    "r_shin": ("r_knee", "r_ankle", False),
    "l_thigh": ("l_hip", "l_knee", False),
    "l_shin": ("l_knee", "l_ankle", False),
}
#: The scale group (:data:`mocanet_anim.skeleton.SCALE_GROUP_NAMES`) of the offset leading to a
#: key bone or chain bone.
_GROUP_OF = {
    "spine": 4,
    "neck": 0,
    "head": 0,
    "r_collar": 1,
    "l_collar": 1,
    "r_shoulder": 1,
    "l_shoulder": 1,
    "r_buttock": 5,
    "l_buttock": 5,
    "r_hip": 5,
    "l_hip": 5,
    "r_elbow": 2,
    "l_elbow": 2,
    "r_upper_arm": 2,
    "l_upper_arm": 2,
    "r_wrist": 3,
    "l_wrist": 3,
    "r_forearm": 3,
    "l_forearm": 3,
    "r_knee": 6,
    "l_knee": 6,
    "r_thigh": 6,
    "l_thigh": 6,
    "r_ankle": 7,
    "l_ankle": 7,
    "r_shin": 7,
    "l_shin": 7,
}
_UP, _LEFT, _FWD = np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])


@dataclass
class Body:
    """A BVH skeleton from its pelvis down, with its rest T-pose (see the module docstring).

    Attributes:
        name: the character's name.
        names: ``(B,)`` bone names, parents first; bone 0 is the pelvis.
        parents: ``(B,)`` parent indices (-1 for the pelvis).
        offsets: ``(B, 3)`` rest offsets in the parent's frame, metres (the pelvis's is unused).
        source_index: ``(B,)`` index of each bone in the BVH file it was read from.
        profile: the mocap profile that names the canonical joints' bones.
        keys: key name (``pelvis``, ``chest``, ``head`` and :data:`LIMB_KEYS`) -> bone index.
        chains: chain name (:data:`CHAINS`) -> bone indices, top to bottom.
        rest: ``(B, 3, 3)`` world rest rotations (the T-pose).
        rest_kind: ``"zero pose"`` (the file's own T-pose) or ``"built T-pose"``.
    """

    name: str
    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    source_index: np.ndarray
    profile: MocapProfile
    keys: dict[str, int]
    chains: dict[str, list[int]]
    rest: np.ndarray
    rest_kind: str

    @property
    def num_bones(self) -> int:
        return len(self.names)

    def fingerprint(self) -> tuple:
        """Equal for bodies with the same bones and offsets (to 0.1 mm)."""
        return (self.names, tuple(np.round(self.offsets[1:] * 1e4).astype(np.int64).ravel().tolist()))

    def rest_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """``(B, 3)`` rest positions (pelvis at the origin) and ``(B, 3, 3)`` rest rotations."""
        pos = np.zeros((self.num_bones, 3))
        for b in range(1, self.num_bones):
            p = self.parents[b]
            pos[b] = pos[p] + self.rest[p] @ self.offsets[b]
        return pos, self.rest

    def leg_length(self) -> float:
        """Rest thigh + shin length, the ratio of which scales the root motion between bodies."""
        pos, _ = self.rest_pose()
        k = self.keys
        return float(
            np.linalg.norm(pos[k["l_knee"]] - pos[k["l_hip"]]) + np.linalg.norm(pos[k["l_ankle"]] - pos[k["l_knee"]])
        )

    def nose_local(self) -> np.ndarray:
        """``(3,)`` the nose in the head bone's frame, sized from the rest body (as :mod:`mocanet_anim.mocap`)."""
        pos, _ = self.rest_pose()
        joints = self._canonical(pos[None], self.rest[None], nose=np.zeros(3))[0]
        lengths = skeleton.group_lengths(joints)
        size = float(lengths[4] + lengths[6] + lengths[7])
        p = self.profile
        return size * (p.nose_forward * np.asarray(p.head_forward) + p.nose_up * np.asarray(p.head_up))

    def _canonical(self, pos: np.ndarray, rot: np.ndarray, nose: np.ndarray) -> np.ndarray:
        joints = np.zeros(pos.shape[:-2] + (skeleton.NUM_JOINTS, 3))
        for name in MAPPED_JOINTS:
            joints[..., skeleton.JOINT_INDEX[name], :] = pos[..., self.keys[name], :]
        joints = skeleton.recompute_neck_and_hip(joints)
        h = self.keys["head"]
        joints[..., skeleton.NOSE, :] = pos[..., h, :] + np.einsum("...ij,j->...i", rot[..., h, :, :], nose)
        return joints

    def canonical(self, pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
        """Canonical joints ``(F, 15, 3)`` of a pose: bone positions ``(F, B, 3)``, rotations ``(F, B, 3, 3)``."""
        return self._canonical(pos, rot, self.nose_local())

    def rest_joints(self) -> np.ndarray:
        """``(15, 3)`` canonical joints of the rest T-pose (pelvis at the origin)."""
        pos, rot = self.rest_pose()
        return self.canonical(pos[None], rot[None])[0]

    def scaled(self, group_factors: np.ndarray, name: str) -> Body:
        """A variant: each offset scaled by the factor of its scale group (``(8,)``, one per group).

        The offset leading to a key bone or chain bone takes the group of that key or chain
        (:data:`_GROUP_OF`); other bones (fingers, toes, eyes) take their parent's factor.
        """
        f = np.asarray(group_factors, dtype=np.float64)
        role = _roles(self)
        factor = np.ones(self.num_bones)
        for b in range(1, self.num_bones):
            r = role[b]
            factor[b] = f[_GROUP_OF[r]] if r in _GROUP_OF else factor[self.parents[b]]
        return dataclasses.replace(self, name=name, offsets=self.offsets * factor[:, None])


# ------------------------------------------------------------------------------------ building


def _path(parents: np.ndarray, top: int, bottom: int) -> list[int]:
    out = [bottom]
    while out[-1] != top:
        p = int(parents[out[-1]])
        if p < 0:
            raise InputError(f"bone {bottom} is not below bone {top}")
        out.append(p)
    return out[::-1]


def _lca(parents: np.ndarray, a: int, b: int) -> int:
    up = set(_path(parents, 0, a)) if a else {0}
    x = b
    while x not in up:
        x = int(parents[x])
    return x


def _roles(body: Body) -> list[str | None]:
    """Per bone: its key name, its chain name, or ``None``."""
    role: list[str | None] = [None] * body.num_bones
    for cname, bones in body.chains.items():
        for b in bones:
            role[b] = cname
    for k, b in body.keys.items():
        if k != "chest":
            role[b] = k
    return role


def _min_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit ``a`` onto unit ``b``."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    v, c = np.cross(a, b), float(a @ b)
    if c < -1.0 + 1e-12:  # opposite: half a turn about any axis normal to a
        n = np.cross(a, _LEFT if abs(a[0]) < 0.9 else _UP)
        n /= np.linalg.norm(n)
        return 2.0 * np.outer(n, n) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def _frame(primary_local, secondary_local, primary_world, secondary_world) -> np.ndarray:
    """The rotation taking a local (primary, secondary) pair onto a world pair (Gram-Schmidt)."""

    def basis(p, s):
        e1 = p / np.linalg.norm(p)
        e2 = s - (s @ e1) * e1
        e2 /= np.linalg.norm(e2)
        return np.stack([e1, e2, np.cross(e1, e2)], axis=1)

    return basis(primary_world, secondary_world) @ basis(primary_local, secondary_local).T


def _side_target(role: str | None, inherited: np.ndarray) -> np.ndarray:
    if role is None:
        return inherited
    if role in ("spine", "neck", "head"):
        return _UP
    side = _LEFT if role.startswith("l_") else -_LEFT
    if any(s in role for s in ("collar", "shoulder", "elbow", "wrist", "arm")):
        return side
    if "ankle" in role:
        return _FWD
    return -_UP  # buttock, hip, thigh, knee, shin


def _is_tpose(body: Body) -> bool:
    """True if the zero pose (identity rest) stands in a T-pose facing +Z."""
    j = body.rest_joints()
    unit = lambda v: v / max(np.linalg.norm(v), 1e-12)  # noqa: E731
    ok = unit(j[skeleton.NECK] - j[skeleton.MID_HIP]) @ _UP > 0.9
    for a, b, d in (
        (skeleton.L_SHOULDER, skeleton.L_WRIST, _LEFT),
        (skeleton.R_SHOULDER, skeleton.R_WRIST, -_LEFT),
        (skeleton.L_HIP, skeleton.L_ANKLE, -_UP),
        (skeleton.R_HIP, skeleton.R_ANKLE, -_UP),
    ):
        ok = ok and unit(j[b] - j[a]) @ d > 0.9
    return bool(ok and (j[skeleton.L_HIP] - j[skeleton.R_HIP]) @ _LEFT > 0)


def _build_tpose(body: Body) -> np.ndarray:
    """World rest rotations of the built T-pose (see the module docstring)."""
    role = _roles(body)
    kids: list[list[int]] = [[] for _ in range(body.num_bones)]
    for b in range(1, body.num_bones):
        kids[body.parents[b]].append(b)
    on_path = set()
    for top, bottom, _ in CHAINS.values():
        on_path.update(_path(body.parents, body.keys[top], body.keys[bottom]))
    k = body.keys

    def child_towards(b: int, key: str) -> int:
        return _path(body.parents, b, k[key])[1]

    rest = np.zeros((body.num_bones, 3, 3))
    target = [np.zeros(3)] * body.num_bones
    for b in range(body.num_bones):
        parent_target = target[body.parents[b]] if b else _UP
        target[b] = _side_target(role[b], parent_target) if role[b] is not None else parent_target
        if b == k["pelvis"]:
            up = body.offsets[child_towards(b, "chest")]
            left = body.offsets[child_towards(b, "l_hip")] - body.offsets[child_towards(b, "r_hip")]
            rest[b] = _frame(up, left, _UP, _LEFT)
        elif b == k["chest"]:
            up = body.offsets[child_towards(b, "head")]
            left = body.offsets[child_towards(b, "l_shoulder")] - body.offsets[child_towards(b, "r_shoulder")]
            rest[b] = _frame(up, left, _UP, _LEFT)
        elif b == k["head"]:
            p = body.profile
            rest[b] = _frame(np.asarray(p.head_up, float), np.asarray(p.head_forward, float), _UP, _FWD)
        else:
            aim = [c for c in kids[b] if c in on_path] or kids[b]
            if aim and np.linalg.norm(body.offsets[aim[0]]) > 1e-9:
                rest[b] = _min_rotation(body.offsets[aim[0]], target[b])
            else:
                rest[b] = rest[body.parents[b]] if b else np.eye(3)
    return rest


def body_from_bvh(bvh: BvhData, name: str, profile: MocapProfile | None = None) -> Body:
    """The :class:`Body` of a parsed BVH file (offsets in metres, rest T-pose found or built).

    Raises:
        InputError: the skeleton has no mocap profile, or its hips and shoulders do not form a body.
    """
    prof = detect_profile(bvh) if profile is None else profile
    found, missing = prof.match(bvh.joint_names)
    if missing:
        raise InputError(f"{bvh.source}: the skeleton does not fit mocap profile '{prof.name}'")
    parents = bvh.parents
    pelvis = _lca(parents, found["l_hip"], found["r_hip"])
    keep = [pelvis] + [b for b in range(bvh.num_joints) if b != pelvis and pelvis in _ancestors(parents, b)]
    keep.sort()
    new = {old: i for i, old in enumerate(keep)}
    sub_parents = np.array([-1 if old == pelvis else new[int(parents[old])] for old in keep])
    offsets = bvh.offsets[keep] * bvh.scale_to_m
    keys = {j: new[found[j]] for j in ("head",) + LIMB_KEYS}
    keys["pelvis"] = 0
    keys["chest"] = _lca(sub_parents, keys["l_shoulder"], keys["r_shoulder"])
    chains = {}
    for cname, (top, bottom, with_bottom) in CHAINS.items():
        p = _path(sub_parents, keys[top], keys[bottom])
        chains[cname] = p[1:] if with_bottom else p[1:-1]
    body = Body(
        name,
        tuple(bvh.joint_names[i] for i in keep),
        sub_parents,
        offsets,
        np.array(keep),
        prof,
        keys,
        chains,
        np.tile(np.eye(3), (len(keep), 1, 1)),
        "zero pose",
    )
    if not _is_tpose(body):
        body = dataclasses.replace(body, rest=_build_tpose(body), rest_kind="built T-pose")
    return body


def _ancestors(parents: np.ndarray, b: int) -> set[int]:
    out = set()
    while b >= 0:
        b = int(parents[b])
        if b >= 0:
            out.add(b)
    return out


# ------------------------------------------------------------------------------------ driving


def source_pose(bvh: BvhData, body: Body, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World pelvis positions ``(F, 3)`` (metres) and bone rotations ``(F, B, 3, 3)`` of the file's frames."""
    pos, rot = bvh.forward_kinematics(frames=np.asarray(frames))
    return pos[:, body.source_index[0]] * bvh.scale_to_m, rot[:, body.source_index]


def correspondence(src: Body, dst: Body) -> np.ndarray:
    """``(B_dst,)`` the bone of ``src`` whose rest-relative rotation each bone of ``dst`` takes."""
    out = np.full(dst.num_bones, -1)
    for k, b in dst.keys.items():
        if k != "chest":
            out[b] = src.keys[k]
    for cname, bones in dst.chains.items():
        theirs = src.chains[cname]
        top = src.keys[CHAINS[cname][0]]
        for i, b in enumerate(bones):
            out[b] = theirs[math.ceil((i + 1) * len(theirs) / len(bones)) - 1] if theirs else top
    for b in range(dst.num_bones):
        if out[b] < 0:
            out[b] = out[dst.parents[b]]
    return out


def drive(src: Body, pelvis: np.ndarray, rot: np.ndarray, dst: Body) -> tuple[np.ndarray, np.ndarray]:
    """``dst`` posed by ``src``'s rotations: bone positions ``(F, B, 3)`` and rotations ``(F, B, 3, 3)``.

    Args:
        src: the performing body.
        pelvis: ``(F, 3)`` ``src``'s pelvis positions, metres.
        rot: ``(F, B_src, 3, 3)`` ``src``'s world bone rotations.
        dst: the body to drive. The pelvis path is scaled by the ratio of leg lengths about the
            first frame's pelvis (its height scaled from the ground).
    """
    delta = rot @ np.swapaxes(src.rest, -1, -2)[None]  # (F, B_src, 3, 3)
    corr = correspondence(src, dst)
    world = delta[:, corr] @ dst.rest[None]
    s = dst.leg_length() / src.leg_length()
    anchor = pelvis[:1].copy()
    anchor[:, 1] = 0.0
    pos = np.zeros(world.shape[:2] + (3,))
    pos[:, 0] = anchor + s * (pelvis - anchor)
    for b in range(1, dst.num_bones):
        p = dst.parents[b]
        pos[:, b] = pos[:, p] + world[:, p] @ dst.offsets[b]
    return pos, world


# ------------------------------------------------------------------------------------ IK rig


def rig_for(body: Body):
    """A :class:`~mocanet_anim.rigs.Rig` of the body in its rest T-pose, its nose where :meth:`Body.canonical` puts it."""
    from mocanet_anim.rigs import mapping as rmap
    from mocanet_anim.rigs import rotations as rrot
    from mocanet_anim.rigs.rig import Site

    par = np.maximum(body.parents, 0)
    local = np.swapaxes(body.rest[par], -1, -2) @ body.rest
    local[0] = body.rest[0]
    quats = rrot.matrix_to_quat(local)
    offsets = body.offsets.copy()
    offsets[0] = (0.0, -body.rest_joints()[:, 1].min(), 0.0)  # pelvis over the ground at its rest height
    m = rmap.auto_map(body.names, body.parents, offsets, quats, where=body.name)
    rig = rmap.build_rig(
        body.name,
        body.names,
        body.parents,
        offsets,
        quats,
        m,
        where=body.name,
        description=f"rest T-pose of {body.name} ({body.rest_kind})",
    )
    sites = list(rig.sites)
    sites[skeleton.NOSE] = Site((body.keys["head"],), body.nose_local()[None])
    return dataclasses.replace(rig, sites=tuple(sites), _cache={})
