"""FBX animations as mocap: canonical 3D joints from an FBX file's skeleton and motion.

The skeleton is read and mapped onto the canonical joints exactly as a character file is
(:func:`mocanet_anim.formats.character.read_character`: names first, topology when no name profile
fits); the animation (:func:`mocanet_anim.formats.read`, through ufbx) is posed with forward
kinematics and each canonical joint taken where the mapping puts it on the skeleton. As for BVH
mocap, the clip then faces +Z at its first frame with the mid-hip over the origin (height kept).
Trimming and resampling are the caller's (``convert``'s ``--start``/``--end``/``--fps``).
"""

from __future__ import annotations

import math
import os

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim.types import Joints3D

__all__ = ["load_mocap_fbx"]


def load_mocap_fbx(
    path: str | os.PathLike[str], center: bool = True, bone_map: dict[str, str] | None = None
) -> Joints3D:
    """Canonical joints ``(T, 15, 3)`` (metres, Y up, facing +Z at the first frame) of an FBX animation.

    ``bone_map`` (``{role: bone name}``, a ``--source-map`` table) maps those roles first. ``meta``
    records the mapping as :func:`mocanet_anim.mocap.load_mocap` does for a BVH file mapped as a
    character's (``profile``, ``mapped_by``, ``joint_bones``, ``roles``).

    Raises:
        FormatError: not a readable FBX file, or no skeleton.
        RigError: the skeleton cannot be mapped onto the canonical joints (the message says what is missing).
    """
    from mocanet_anim import formats
    from mocanet_anim.formats.character import read_character
    from mocanet_anim.mocap import _facing_yaw
    from mocanet_anim.mocap_map import JOINT_ROLES
    from mocanet_anim.rigs import forward_kinematics

    where = str(path)
    anim = formats.read(path)
    rig, mapping, _ = read_character(path, explicit=bone_map)
    order = [anim.joint_names.index(n) for n in rig.bone_names]
    pos, rot = forward_kinematics(anim)  # (T, B, 3), (T, B, 3, 3)
    joints = rig.joints_from_pose(pos[:, order], rot[:, order])  # (T, 15, 3)
    yaw = _facing_yaw(joints[0])
    c, s = math.cos(-yaw), math.sin(-yaw)
    rot_y = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])  # about +Y by -yaw
    shift = np.zeros(3)
    if center:
        shift = -(rot_y @ joints[0, skeleton.MID_HIP])
        shift[1] = 0.0
    out = np.einsum("ij,tkj->tki", rot_y, joints) + shift
    meta = {
        "source": where,
        "profile": mapping.profile,
        "format": "FBX",
        "source_fps": float(anim.fps),
        "yaw_removed_deg": math.degrees(yaw),
        "shift_m": shift.tolist(),
        "mapped_by": mapping.profile if mapping.profile in ("topology", "map") else f"names ({mapping.profile})",
        "joint_bones": {j: rig.bone_names[mapping.bones[r]] for j, r in JOINT_ROLES.items()},
        "roles": {r: rig.bone_names[b] for r, b in mapping.bones.items()},
    }
    return Joints3D(joints=out.astype(np.float32), fps=float(anim.fps), meta=meta).validate(where)
