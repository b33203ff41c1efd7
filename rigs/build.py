"""Building a :class:`~mocanet_anim.rigs.rig.Rig` for a character skeleton from its role mapping.

From the roles (:mod:`mocanet_anim.rigs.roles`), :func:`build_rig` derives the canonical sites
(shoulders at the upper arms' heads, the neck between them, the nose ahead of and above the head
bone, hips at the thighs' heads, ...) and the IK drives (pelvis, spine chain, neck chain, and upper
arm, forearm, thigh and shin on each side). Bones between a limb's driven bones (twist segments
such as Rigify's ``upper_arm.L.001``) follow their parent rigidly.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim.errors import RigError
from mocanet_anim.rigs import rotations as rot
from mocanet_anim.rigs.rig import Drive, Rig, Site
from mocanet_anim.rigs.roles import Mapping, unresolved_message
from mocanet_anim.rigs.tree import chain_between, common_ancestor, rest_world

__all__ = ["build_rig", "rest_pose_kind"]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-12)


def rest_pose_kind(joints: np.ndarray) -> str:
    """``"T-pose"``, ``"A-pose"`` or ``"other"`` from canonical rest joints ``(15, 3)``.

    T-pose: both upper arms within 20° of horizontal; A-pose: 20°–65° below horizontal; legs must
    be within 20° of vertical for either.
    """
    j = np.asarray(joints)
    kinds = []
    for s, e in ((skeleton.L_SHOULDER, skeleton.L_ELBOW), (skeleton.R_SHOULDER, skeleton.R_ELBOW)):
        d = _unit(j[e] - j[s])
        kinds.append(float(np.degrees(np.arcsin(np.clip(-d[1], -1, 1)))))  # degrees below horizontal
    legs_ok = all(
        np.degrees(np.arccos(np.clip(-_unit(j[k] - j[h])[1], -1, 1))) < 20
        for h, k in ((skeleton.L_HIP, skeleton.L_KNEE), (skeleton.R_HIP, skeleton.R_KNEE))
    )
    if legs_ok and all(abs(a) < 20 for a in kinds):
        return "T-pose"
    if legs_ok and all(20 <= a <= 65 for a in kinds):
        return "A-pose"
    return "other"


def build_rig(
    name: str,
    names: list[str] | tuple[str, ...],
    parents: np.ndarray,
    offsets: np.ndarray,
    rest_rotations: np.ndarray,
    mapping: Mapping,
    *,
    units: str = "m",
    description: str = "",
    source: str = "",
    path: Path | None = None,
    where: str = "skeleton",
) -> Rig:
    """A :class:`Rig` for a character skeleton and its role mapping.

    Args:
        name: rig name (the character file's stem).
        names, parents, offsets, rest_rotations: the skeleton (see the module docstring).
        mapping: the roles (:func:`auto_map`); every role of :data:`REQUIRED_ROLES` is needed.
        units: the units the character file was written in (``"m"`` or ``"cm"``), kept for output.
        description, source, path: carried into the rig.
        where: the file's name, for messages.

    Raises:
        RigError: required roles missing, or roles that do not form a body (an upper arm not
            below the chest, a hand not below its forearm...).
    """
    names = tuple(str(n) for n in names)
    parents = np.asarray(parents, dtype=np.int64)
    offsets = np.asarray(offsets, dtype=np.float64).reshape(-1, 3)
    rquat = rot.quat_normalize(np.asarray(rest_rotations, dtype=np.float64).reshape(-1, 4))
    if mapping.missing():
        raise RigError(unresolved_message(where, names, mapping))
    b = mapping.bones
    pos, rw = rest_world(parents, offsets, rquat)

    def chain(top: int, bottom: int, what: str) -> list[int]:
        p = chain_between(parents, top, bottom)
        if p is None:
            raise RigError(
                f"{where}: bone '{names[bottom]}' ({what}) is not below '{names[top]}'; fix the mapping with --map"
            )
        return p

    chest = common_ancestor(parents, b["l_upper_arm"], b["r_upper_arm"])
    pelvis = b["pelvis"]
    spine = chain(pelvis, chest, "the chest")[1:]
    for side in ("l", "r"):
        chain(b[f"{side}_upper_arm"], b[f"{side}_forearm"], f"{side}_forearm")
        chain(b[f"{side}_forearm"], b[f"{side}_hand"], f"{side}_hand")
        chain(pelvis, b[f"{side}_thigh"], f"{side}_thigh")
        chain(b[f"{side}_thigh"], b[f"{side}_shin"], f"{side}_shin")
        chain(b[f"{side}_shin"], b[f"{side}_foot"], f"{side}_foot")
    head = b["head"]
    neck_top = b.get("neck", head)
    if chain_between(parents, chest, neck_top) is None:
        raise RigError(
            f"{where}: the head '{names[head]}' is not below the chest '{names[chest]}'; fix the mapping with --map"
        )
    neck_chain = chain(neck_top, head, "head")
    # a neck bone that hangs from a spine bone below the chest: start the neck chain at the chest's child
    full = chain(chest, head, "head")[1:]
    if neck_top == head and full:
        neck_chain = full
    spine = [x for x in spine if x not in neck_chain]

    # canonical sites -----------------------------------------------------------------------
    jb = skeleton.JOINT_INDEX

    def head_site(bone: int) -> Site:
        return Site((bone,), np.zeros((1, 3)))

    sites: list[Site | None] = [None] * skeleton.NUM_JOINTS
    for side in ("l", "r"):
        sites[jb[f"{side}_shoulder"]] = head_site(b[f"{side}_upper_arm"])
        sites[jb[f"{side}_elbow"]] = head_site(b[f"{side}_forearm"])
        sites[jb[f"{side}_wrist"]] = head_site(b[f"{side}_hand"])
        sites[jb[f"{side}_hip"]] = head_site(b[f"{side}_thigh"])
        sites[jb[f"{side}_knee"]] = head_site(b[f"{side}_shin"])
        sites[jb[f"{side}_ankle"]] = head_site(b[f"{side}_foot"])
    sites[jb["neck"]] = Site((b["r_upper_arm"], b["l_upper_arm"]), np.zeros((2, 3)))
    sites[jb["mid_hip"]] = Site((b["r_thigh"], b["l_thigh"]), np.zeros((2, 3)))
    # facing: X to the left, Y up -> forward = left x up
    left = pos[b["l_thigh"]] - pos[b["r_thigh"]] + pos[b["l_upper_arm"]] - pos[b["r_upper_arm"]]
    left[1] = 0.0
    up = np.array([0.0, 1.0, 0.0])
    fwd = _unit(np.cross(_unit(left), up))
    shoulder_mid = 0.5 * (pos[b["l_upper_arm"]] + pos[b["r_upper_arm"]])
    hip_mid = 0.5 * (pos[b["l_thigh"]] + pos[b["r_thigh"]])
    torso = float(np.linalg.norm(shoulder_mid - hip_mid))
    if torso < 1e-6:
        raise RigError(f"{where}: the shoulders and hips of the mapping coincide; fix the mapping with --map")
    # the nose: in proportion to the torso (Mixamo-like: 7 cm up, 11 cm ahead of the head joint for a ~50 cm torso)
    nose_world = pos[head] + torso * (0.14 * up + 0.22 * fwd)
    if pos[head, 1] < shoulder_mid[1] - 0.05 * torso:
        raise RigError(f"{where}: the head '{names[head]}' is below the shoulders at rest; fix the mapping with --map")
    sites[jb["nose"]] = Site((head,), (rw[head].T @ (nose_world - pos[head]))[None, :])
    j = skeleton.JOINT_INDEX
    site_t = tuple(s for s in sites if s is not None)
    assert len(site_t) == skeleton.NUM_JOINTS

    # drives --------------------------------------------------------------------------------
    drives = [Drive((pelvis,), (j["r_hip"], j["l_hip"]), twist=(j["mid_hip"], j["neck"]))]
    if spine:
        drives.append(Drive(tuple(spine), (j["mid_hip"], j["neck"]), twist=(j["r_shoulder"], j["l_shoulder"])))
    drives.append(Drive(tuple(neck_chain), (j["neck"], j["nose"])))
    for side, sgn in (("r", "r"), ("l", "l")):
        for up_b, lo_b, a, m_, e, bend in (
            (f"{side}_upper_arm", f"{side}_forearm", f"{sgn}_shoulder", f"{sgn}_elbow", f"{sgn}_wrist", fwd),
            (f"{side}_thigh", f"{side}_shin", f"{sgn}_hip", f"{sgn}_knee", f"{sgn}_ankle", -fwd),
        ):
            plane = (j[a], j[m_], j[e])
            drives.append(Drive((b[up_b],), (j[a], j[m_]), plane=plane, bend=bend.copy()))
            drives.append(Drive((b[lo_b],), (j[m_], j[e]), plane=plane, bend=bend.copy()))
    used: dict[int, int] = {}
    for k, dr in enumerate(drives):
        for x in dr.bones:
            if x in used:
                raise RigError(f"{where}: bone '{names[x]}' plays two roles in the mapping; fix the mapping with --map")
            used[x] = k
    drives.sort(key=lambda dr: dr.bones[0])
    rig = Rig(
        name=name,
        description=description,
        source=source,
        units=units,
        scale_to_m=0.01 if units == "cm" else 1.0,
        up="+Y",
        forward="+Z",
        bone_names=names,
        parents=parents,
        offsets=offsets,
        rest_rotations=rquat,
        sites=site_t,
        drives=tuple(drives),
        path=path,
    )
    cj = rig.canonical_rest_joints()
    for dr in rig.drives:
        a0 = cj[dr.aim[1]] - cj[dr.aim[0]]
        if np.linalg.norm(a0) < 1e-6:
            raise RigError(
                f"{where}: bone '{names[dr.bones[0]]}': the rest positions of its joints coincide; fix the mapping with --map"
            )
    return rig
