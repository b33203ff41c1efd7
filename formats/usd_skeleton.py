"""The target of :mod:`.usd_author`: the stage, its Skeleton, the joint match, and the samples in its space.

* :func:`joint_key` and :func:`match_joints`: the animation's bones against the Skeleton's joints
  (by name, ignoring a Mixamo prefix, any ``namespace:`` and letter case);
* :func:`resolve_paths`: the Skeleton, the SkelAnimation's path and the prim holding a take's
  variant set, all checked;
* :func:`local_samples`: the animation's local translations and rotations in the stage's units and
  axes, its root made local to whatever the Skeleton has above the matched joint.

``pxr`` is imported inside the functions.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from mocanet_anim.errors import FormatError, InputError, RigError
from mocanet_anim.formats._math import decompose, quat_continuous, quat_normalize, quat_to_matrix
from mocanet_anim.formats._usd_common import edge_transform, joint_tokens
from mocanet_anim.types import Animation

_MIXAMO = re.compile(r"^mixamorig\d*[:_]", re.IGNORECASE)
_F64 = npt.NDArray[np.float64]
_NAME_OK = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def joint_key(name: str) -> str:
    """The key joints are matched by: no Mixamo prefix, no ``namespace:``, lower case.

    ``mixamorig:LeftArm``, ``mixamorig1_LeftArm`` and ``Hips/Spine/LeftArm`` all give ``leftarm``.
    """
    leaf = str(name).rsplit("/", 1)[-1]
    leaf = _MIXAMO.sub("", leaf)
    leaf = leaf.rsplit(":", 1)[-1]
    return leaf.lower()


def listed(names: list[str] | tuple[str, ...], limit: int = 12) -> str:
    shown = ", ".join(names[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


def as_stage(stage_or_layer: Any) -> tuple[Any, Any]:
    """(stage, edit target) from a ``Usd.Stage`` or an ``Sdf.Layer``."""
    from pxr import Sdf, Usd

    if isinstance(stage_or_layer, Usd.Stage):
        return stage_or_layer, stage_or_layer.GetEditTarget()
    if isinstance(stage_or_layer, Sdf.Layer):
        stage = Usd.Stage.Open(stage_or_layer)
        return stage, Usd.EditTarget(stage_or_layer)
    raise InputError(
        f"author: expected a pxr Usd.Stage or Sdf.Layer, got {type(stage_or_layer).__name__}; "
        "open the shot with Usd.Stage.Open(path) first"
    )


def find_skeleton(stage: Any, skeleton_path: str | None) -> Any:
    from pxr import Sdf, UsdSkel

    skels = [p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton)]
    where = stage.GetRootLayer().identifier
    if skeleton_path is None:
        if not skels:
            raise InputError(
                f"{where}: the stage has no Skeleton prim; reference a character asset with a UsdSkel Skeleton first"
            )
        if len(skels) > 1:
            raise InputError(
                f"{where}: the stage has {len(skels)} Skeletons ({listed([str(p.GetPath()) for p in skels])}); "
                "pass skeleton_path to pick one"
            )
        return UsdSkel.Skeleton(skels[0])
    if not Sdf.Path.IsValidPathString(str(skeleton_path)) or not Sdf.Path(str(skeleton_path)).IsAbsolutePath():
        raise InputError(f"{where}: '{skeleton_path}' is not an absolute USD prim path (such as /World/Char/Skeleton)")
    prim = stage.GetPrimAtPath(str(skeleton_path))
    if not prim or not prim.IsA(UsdSkel.Skeleton):
        found = ", ".join(str(p.GetPath()) for p in skels) or "none"
        what = "no prim" if not prim else f"a {prim.GetTypeName() or 'typeless'} prim, not a Skeleton,"
        raise InputError(f"{where}: there is {what} at {skeleton_path}; the stage's Skeletons: {found}")
    return UsdSkel.Skeleton(prim)


@dataclass
class JointMatch:
    bones: list[int]  # animation bone of each authored joint
    joints: list[int]  # skeleton joint index of each authored joint
    tokens: list[str]  # skeleton joint paths
    dropped: list[str]


def match_joints(anim: Animation, skel: Any, strict: bool) -> JointMatch:
    tokens = [str(t) for t in (skel.GetJointsAttr().Get() or [])]
    where = str(skel.GetPath())
    if not tokens:
        raise RigError(f"Skeleton {where} has no joints; author its 'joints' attribute first")
    names_attr = skel.GetJointNamesAttr().Get()
    names = [str(n) for n in names_attr] if names_attr is not None and len(names_attr) == len(tokens) else None
    # full-path keys first (unambiguous), then leaf keys where the leaf is unique on the skeleton
    by_path: dict[str, int] = {}
    by_leaf: dict[str, list[int]] = {}
    for index, tok in enumerate(tokens):
        by_path.setdefault("/".join(joint_key(e) for e in tok.split("/")), index)
        keys = {joint_key(tok)} | ({joint_key(names[index])} if names else set())
        for k in keys:
            by_leaf.setdefault(k, []).append(index)
    anim_paths = joint_tokens(anim.joint_names, anim.parents)
    bones: list[int] = []
    joints: list[int] = []
    missing: list[str] = []
    for b, name in enumerate(anim.joint_names):
        j: int | None = by_path.get("/".join(joint_key(e) for e in anim_paths[b].split("/")))
        if j is None:
            cands = by_leaf.get(joint_key(name), [])
            j = cands[0] if len(cands) == 1 else None
        if j is None:
            missing.append(name)
        else:
            bones.append(b)
            joints.append(j)
    leaves = [t.rsplit("/", 1)[-1] for t in tokens]
    if not bones or 0 not in bones:
        lost = [anim.joint_names[0]] if bones else list(anim.joint_names)
        raise RigError(
            f"Skeleton {where}: no joint matches the animation's "
            f"{'root ' if bones else ''}bone(s) {listed(lost)} (the Skeleton has {listed(leaves)}); "
            "fit the animation to the character's rig first"
        )
    if missing and strict:
        raise RigError(
            f"Skeleton {where} has no joint for the animation's bone(s) {listed(missing)} "
            f"(the Skeleton has {listed(leaves)}); fit to the character's rig, or pass strict=False to drop them"
        )
    dup = sorted({tokens[j] for j in joints if joints.count(j) > 1})
    if dup:
        raise RigError(
            f"Skeleton {where}: several bones of the animation match the joint(s) {listed(dup)}; rename them"
        )
    return JointMatch(bones, joints, [tokens[j] for j in joints], missing)


def check_time(time_offset: float, time_scale: float) -> tuple[float, float]:
    try:
        off, scale = float(time_offset), float(time_scale)
    except (TypeError, ValueError):
        raise InputError(
            f"time_offset and time_scale must be numbers, got {time_offset!r} and {time_scale!r}"
        ) from None
    if not math.isfinite(off):
        raise InputError(f"time_offset must be a finite number of time codes, got {time_offset}")
    if not math.isfinite(scale) or scale <= 0:
        raise InputError(f"time_scale must be a positive number, got {time_scale}")
    return off, scale


def check_name(what: str, value: str) -> str:
    if not _NAME_OK.match(str(value)):
        raise InputError(
            f"{what} '{value}' is not a valid USD name; use letters, digits and _ (not starting with a digit)"
        )
    return str(value)


def check_editable(layer: Any) -> None:
    if not layer.permissionToEdit:
        raise FormatError(
            f"{layer.identifier}: the layer is read-only (permissionToEdit is off); author into another layer "
            "or call SetPermissionToEdit(True) on it"
        )


def resolve_paths(
    stage: Any, skeleton_path: str | None, animation_path: str | None, take: str | None, variant_set: str
) -> tuple[Any, Any, Any]:
    """(Skeleton, animation prim path, prim holding the variant set or ``None``), all checked."""
    from pxr import Sdf

    skel = find_skeleton(stage, skeleton_path)
    skel_path = skel.GetPath()
    if animation_path is None:
        anim_path = skel_path.AppendChild("Animation")
    else:
        if not Sdf.Path.IsValidPathString(str(animation_path)) or not Sdf.Path(str(animation_path)).IsAbsolutePath():
            raise InputError(f"animation_path '{animation_path}' is not an absolute USD prim path")
        anim_path = Sdf.Path(str(animation_path))
        if not anim_path.IsPrimPath() or anim_path == Sdf.Path.absoluteRootPath:
            raise InputError(f"animation_path '{animation_path}' is not a prim path")
        existing = stage.GetPrimAtPath(anim_path)
        if existing and existing.GetTypeName() not in ("", "SkelAnimation"):
            raise InputError(f"animation_path {anim_path} holds a {existing.GetTypeName()} prim; choose another path")
    holder = None
    if take is not None:
        check_name("take", take)
        check_name("variant_set", variant_set)
        holder = skel_path.GetCommonPrefix(anim_path)
        if holder == Sdf.Path.absoluteRootPath:
            raise InputError(
                f"animation_path {anim_path} and the Skeleton {skel_path} share no prim to hold the '{variant_set}' "
                "variant set; put the animation below the character's SkelRoot"
            )
    return skel, anim_path, holder


def local_samples(
    anim: Animation, skel: Any, match: JointMatch, stage: Any, keep_rest_offsets: bool
) -> tuple[_F64, _F64]:
    """Local ``translations (T, J, 3)`` (stage units) and ``rotations (T, J, 4)`` (w, x, y, z)."""
    from pxr import Usd, UsdGeom, UsdSkel

    mpu = float(UsdGeom.GetStageMetersPerUnit(stage))
    up = "Z" if UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z else "Y"
    k = 1.0 / mpu
    _, axes, _ = edge_transform("m", up)
    num_frames = anim.num_frames
    rots = quat_normalize(anim.rotations[:, match.bones]).copy()  # (T, J, 4)
    trans = np.broadcast_to(k * anim.rest_translations[match.bones], (num_frames, len(match.bones), 3)).copy()

    query = UsdSkel.Cache().GetSkelQuery(skel)
    topo = UsdSkel.Topology(skel.GetJointsAttr().Get())
    rest_local = None
    if query:
        rest_local = np.array(query.ComputeJointLocalTransforms(Usd.TimeCode.Default(), atRest=True), dtype=np.float64)
    if rest_local is not None and rest_local.size:
        rest_local = np.swapaxes(rest_local.reshape(-1, 4, 4), -1, -2)  # column-vector layout
    else:
        rest_local = None
    if keep_rest_offsets and rest_local is not None:
        for i, j in enumerate(match.joints):
            if match.bones[i] != 0:
                trans[:, i] = rest_local[j, :3, 3]

    # the root: the animation's world pose in the stage's units and axes, made local to the rest
    # pose of whatever the Skeleton has above the matched joint
    root_world = np.zeros((num_frames, 4, 4))
    root_world[:, :3, :3] = axes @ quat_to_matrix(rots[:, 0])
    root_world[:, :3, 3] = k * (anim.root_translation @ axes.T)
    root_world[:, 3, 3] = 1.0
    parent = topo.GetParent(match.joints[0])
    if parent >= 0 and rest_local is not None:
        above = np.eye(4)
        chain = []
        while parent >= 0:
            chain.append(parent)
            parent = topo.GetParent(parent)
        for p in reversed(chain):
            above = above @ rest_local[p]
        root_world = np.linalg.inv(above) @ root_world
    t0, q0, _ = decompose(root_world)
    trans[:, 0], rots[:, 0] = t0, q0
    return trans, quat_continuous(rots)
