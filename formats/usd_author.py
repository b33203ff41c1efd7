"""Authoring an :class:`~mocanet_anim.types.Animation` onto an existing USD stage (UsdSkel).

Where :func:`mocanet_anim.formats.usd.write_usd` writes a stand-alone character file, this module
composes into a studio's own stages: a ``SkelAnimation`` is written into the stage's edit target
(or a given layer) and bound to a ``Skeleton`` that is already there, typically one brought in by
a reference to a character asset. Every other opinion is left as it was: the asset's layer is never
touched, and only the specs named below are written into the target layer.

What :func:`author` writes (``S`` = the Skeleton's path, ``A`` = the animation's path, by default
``S/Animation``)::

    over S (apiSchemas prepend SkelBindingAPI)     # in the target layer
        rel skel:animationSource = <A>
    def SkelAnimation A                              # joints, translations, rotations, scales
        uniform token[] joints = [...]               # the Skeleton's own joint paths

With ``take="walk"`` both go inside the variant ``walk`` of the variant set ``take`` (the name is
an option) on the deepest prim holding both ``S`` and ``A`` (``S`` itself by default), so several
clips can target one character and a shot picks one by a variant selection.

Joints are matched by name: the last element of each Skeleton joint path (and its ``jointNames``
entry when authored) against the animation's bone names, ignoring a Mixamo prefix
(``mixamorig:``, ``mixamorig1_`` …, any case), any other ``namespace:`` and letter case. The
animation may cover only part of the Skeleton (the other joints keep their ``restTransforms``, as
UsdSkel defines); bones of the animation that the Skeleton lacks are an error unless
``strict=False``, which drops them. The animation's root may match a joint below others (an
armature or ``root`` joint): its world pose is then made local to their rest pose.

Frames and units:

* The animation's world frame (metres, Y up, facing +Z) is taken as the Skeleton's own space; it
  is converted to the stage's ``metersPerUnit`` and ``upAxis`` (a Z-up stage turns the character
  +90° about X), as the file writer does.
* Time: frame ``i`` of a clip at ``fps`` lands on the stage time code
  ``time_offset + time_scale * i * tcps / fps``, ``tcps`` being the stage's ``timeCodesPerSecond``.
  So ``time_scale=1`` keeps the clip's real speed whatever the two rates are (a 30 fps clip on a
  24 fps shot has samples 0.8 time codes apart), ``time_offset`` is in stage time codes (where
  frame 0 lands), and ``time_scale=2`` plays it at half speed. This is the mapping of a USD
  ``LayerOffset(offset, scale)`` combined with the time-codes-per-second ratio, which is exactly
  what :func:`add_animation_layer` authors on a sublayer or reference.

Errors (nothing is authored when one is raised): :class:`~mocanet_anim.errors.InputError` for a
missing Skeleton, a bad path or bad time options, :class:`~mocanet_anim.errors.RigError` for joint
names that do not match (the message lists them), :class:`~mocanet_anim.errors.FormatError` for a
layer that cannot be edited or saved.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import numpy.typing as npt

from mocanet_anim.errors import FormatError, InputError, RigError
from mocanet_anim.types import Animation

if TYPE_CHECKING:  # pragma: no cover
    from pxr import Sdf, Usd

__all__ = ["AuthoredAnimation", "add_animation_layer", "author", "joint_key"]

_MIXAMO = re.compile(r"^mixamorig\d*[:_]", re.IGNORECASE)
_F64 = npt.NDArray[np.float64]
_NAME_OK = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


@dataclass(frozen=True)
class AuthoredAnimation:
    """What :func:`author` (or :func:`add_animation_layer`) wrote.

    Attributes:
        layer: identifier of the layer the animation samples were written to.
        skeleton_path: the bound Skeleton's prim path (stage namespace).
        animation_path: the SkelAnimation's prim path (stage namespace).
        take: the variant name, or ``None`` when no variant set is used.
        variant_set: the variant set's name (``None`` without a take).
        variant_prim: the prim holding the variant set (``None`` without a take).
        joints: the Skeleton joint paths the SkelAnimation drives, in its order.
        dropped: bones of the animation the Skeleton does not have (only with ``strict=False``).
        time_codes: ``(first, last)`` stage time codes of the samples.
        time_codes_per_second: the stage's ``timeCodesPerSecond``.
    """

    layer: str
    skeleton_path: str
    animation_path: str
    take: str | None
    variant_set: str | None
    variant_prim: str | None
    joints: tuple[str, ...] = field(repr=False)
    dropped: tuple[str, ...] = ()
    time_codes: tuple[float, float] = (0.0, 0.0)
    time_codes_per_second: float = 24.0
    meta: dict[str, Any] = field(default_factory=dict, compare=False)


def joint_key(name: str) -> str:
    """The key joints are matched by: no Mixamo prefix, no ``namespace:``, lower case.

    ``mixamorig:LeftArm``, ``mixamorig1_LeftArm`` and ``Hips/Spine/LeftArm`` all give ``leftarm``.
    """
    leaf = str(name).rsplit("/", 1)[-1]
    leaf = _MIXAMO.sub("", leaf)
    leaf = leaf.rsplit(":", 1)[-1]
    return leaf.lower()


def _listed(names: list[str] | tuple[str, ...], limit: int = 12) -> str:
    shown = ", ".join(names[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


# --------------------------------------------------------------------------------------------
# inputs


def _as_stage(stage_or_layer: Any) -> tuple[Any, Any]:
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


def _find_skeleton(stage: Any, skeleton_path: str | None) -> Any:
    from pxr import Sdf, UsdSkel

    skels = [p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton)]
    where = stage.GetRootLayer().identifier
    if skeleton_path is None:
        if not skels:
            raise InputError(f"{where}: the stage has no Skeleton prim; reference a character asset with a UsdSkel Skeleton first")
        if len(skels) > 1:
            raise InputError(
                f"{where}: the stage has {len(skels)} Skeletons ({_listed([str(p.GetPath()) for p in skels])}); "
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
class _Match:
    bones: list[int]  # animation bone of each authored joint
    joints: list[int]  # skeleton joint index of each authored joint
    tokens: list[str]  # skeleton joint paths
    dropped: list[str]


def _match_joints(anim: Animation, skel: Any, strict: bool) -> _Match:
    from mocanet_anim.formats.usd import joint_tokens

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
            f"{'root ' if bones else ''}bone(s) {_listed(lost)} (the Skeleton has {_listed(leaves)}); "
            "fit the animation to the character's rig first"
        )
    if missing and strict:
        raise RigError(
            f"Skeleton {where} has no joint for the animation's bone(s) {_listed(missing)} "
            f"(the Skeleton has {_listed(leaves)}); fit to the character's rig, or pass strict=False to drop them"
        )
    dup = sorted({tokens[j] for j in joints if joints.count(j) > 1})
    if dup:
        raise RigError(f"Skeleton {where}: several bones of the animation match the joint(s) {_listed(dup)}; rename them")
    return _Match(bones, joints, [tokens[j] for j in joints], missing)


def _check_time(time_offset: float, time_scale: float) -> tuple[float, float]:
    try:
        off, scale = float(time_offset), float(time_scale)
    except (TypeError, ValueError):
        raise InputError(f"time_offset and time_scale must be numbers, got {time_offset!r} and {time_scale!r}") from None
    if not math.isfinite(off):
        raise InputError(f"time_offset must be a finite number of time codes, got {time_offset}")
    if not math.isfinite(scale) or scale <= 0:
        raise InputError(f"time_scale must be a positive number, got {time_scale}")
    return off, scale


def _check_name(what: str, value: str) -> str:
    if not _NAME_OK.match(str(value)):
        raise InputError(f"{what} '{value}' is not a valid USD name; use letters, digits and _ (not starting with a digit)")
    return str(value)


def _check_editable(layer: Any) -> None:
    if not layer.permissionToEdit:
        raise FormatError(
            f"{layer.identifier}: the layer is read-only (permissionToEdit is off); author into another layer "
            "or call SetPermissionToEdit(True) on it"
        )


def _resolve_paths(stage: Any, skeleton_path: str | None, animation_path: str | None, take: str | None,
                   variant_set: str) -> tuple[Any, Any, Any]:  # fmt: skip
    """(Skeleton, animation prim path, prim holding the variant set or ``None``), all checked."""
    from pxr import Sdf

    skel = _find_skeleton(stage, skeleton_path)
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
        _check_name("take", take)
        _check_name("variant_set", variant_set)
        holder = skel_path.GetCommonPrefix(anim_path)
        if holder == Sdf.Path.absoluteRootPath:
            raise InputError(
                f"animation_path {anim_path} and the Skeleton {skel_path} share no prim to hold the '{variant_set}' "
                "variant set; put the animation below the character's SkelRoot"
            )
    return skel, anim_path, holder


# --------------------------------------------------------------------------------------------
# sample computation


def _local_samples(
    anim: Animation, skel: Any, match: _Match, stage: Any, keep_rest_offsets: bool
) -> tuple[_F64, _F64]:
    """Local ``translations (T, J, 3)`` (stage units) and ``rotations (T, J, 4)`` (w, x, y, z)."""
    from pxr import Usd, UsdGeom, UsdSkel

    from mocanet_anim.formats._math import decompose, quat_continuous, quat_normalize, quat_to_matrix
    from mocanet_anim.formats.usd import _edge_transform

    mpu = float(UsdGeom.GetStageMetersPerUnit(stage))
    up = "Z" if UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z else "Y"
    k = 1.0 / mpu
    _, axes, _ = _edge_transform("m", up)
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



# --------------------------------------------------------------------------------------------
# Sdf authoring


def _prim_spec(layer: Any, path: Any, define: str | None = None) -> Any:
    """The prim spec at ``path`` in ``layer`` (overs created for missing ancestors)."""
    from pxr import Sdf

    spec = layer.GetPrimAtPath(path)
    if spec is None:
        spec = Sdf.CreatePrimInLayer(layer, path)
    if define is not None:
        spec.specifier = Sdf.SpecifierDef
        spec.typeName = define
    return spec


def _attr(prim_spec: Any, name: str, type_name: Any, uniform: bool = False) -> Any:
    from pxr import Sdf

    old = prim_spec.properties.get(name)
    if old is not None:
        prim_spec.RemoveProperty(old)
    variability = Sdf.VariabilityUniform if uniform else Sdf.VariabilityVarying
    return Sdf.AttributeSpec(prim_spec, name, type_name, variability)


def _write_animation_spec(
    layer: Any, spec_path: Any, tokens: list[str], trans: _F64, rots: _F64, times: _F64
) -> None:
    """A ``def SkelAnimation`` at ``spec_path`` with one sample per frame at ``times``."""
    from pxr import Sdf, Vt

    spec = _prim_spec(layer, spec_path, define="SkelAnimation")
    joints = _attr(spec, "joints", Sdf.ValueTypeNames.TokenArray, uniform=True)
    joints.default = Vt.TokenArray(tokens)
    t_attr = _attr(spec, "translations", Sdf.ValueTypeNames.Float3Array)
    r_attr = _attr(spec, "rotations", Sdf.ValueTypeNames.QuatfArray)
    s_attr = _attr(spec, "scales", Sdf.ValueTypeNames.Half3Array)
    xyzw = np.ascontiguousarray(rots[..., [1, 2, 3, 0]], dtype=np.float32)
    trans32 = np.ascontiguousarray(trans, dtype=np.float32)
    ones = Vt.Vec3hArray.FromNumpy(np.ones((len(tokens), 3), dtype=np.float16))
    for f, tc in enumerate(times.tolist()):
        layer.SetTimeSample(t_attr.path, tc, Vt.Vec3fArray.FromNumpy(trans32[f]))
        layer.SetTimeSample(r_attr.path, tc, Vt.QuatfArray.FromNumpy(xyzw[f]))
        layer.SetTimeSample(s_attr.path, tc, ones)


def _bind(layer: Any, skel_spec_path: Any, target: Any) -> None:
    """``SkelBindingAPI`` and ``skel:animationSource = <target>`` on the Skeleton's spec."""
    from pxr import Sdf

    spec = _prim_spec(layer, skel_spec_path)
    schemas = spec.GetInfo("apiSchemas") if spec.HasInfo("apiSchemas") else Sdf.TokenListOp()
    if "SkelBindingAPI" not in schemas.GetAddedOrExplicitItems():
        items = list(schemas.prependedItems)
        if schemas.isExplicit:
            schemas.explicitItems = list(schemas.explicitItems) + ["SkelBindingAPI"]
        else:
            schemas.prependedItems = items + ["SkelBindingAPI"]
        spec.SetInfo("apiSchemas", schemas)
    rel = spec.relationships.get("skel:animationSource")
    if rel is None:
        rel = Sdf.RelationshipSpec(spec, "skel:animationSource", custom=False)
    rel.targetPathList.explicitItems = [target]


def _variant_spec_path(layer: Any, holder: Any, set_name: str, take: str) -> Any:
    """Create (if needed) the variant ``take`` of ``set_name`` on ``holder``; return its spec path."""
    from pxr import Sdf

    prim = _prim_spec(layer, holder)
    vset = prim.variantSets.get(set_name)
    if vset is None:
        vset = Sdf.VariantSetSpec(prim, set_name)
    if take not in vset.variants:
        Sdf.VariantSpec(vset, take)
    if set_name not in prim.variantSetNameList.prependedItems and set_name not in prim.variantSetNameList.explicitItems:
        prim.variantSetNameList.prependedItems.append(set_name)
    return holder.AppendVariantSelection(set_name, take)


def _select(layer: Any, holder: Any, set_name: str, take: str) -> None:
    _prim_spec(layer, holder).variantSelections[set_name] = take


def _retarget_into(path: Any, old_prefix: Any, new_prefix: Any) -> Any:
    return path.ReplacePrefix(old_prefix, new_prefix) if path.HasPrefix(old_prefix) else path


# --------------------------------------------------------------------------------------------
# public


def author(
    anim: Animation,
    stage_or_layer: Usd.Stage | Sdf.Layer,
    skeleton_path: str | None = None,
    animation_path: str | None = None,
    *,
    time_offset: float = 0.0,
    time_scale: float = 1.0,
    take: str | None = None,
    variant_set: str = "take",
    select: bool = True,
    layer: Sdf.Layer | None = None,
    strict: bool = True,
    keep_rest_offsets: bool = False,
    extend_time_range: bool = True,
) -> AuthoredAnimation:
    """Write ``anim`` as a SkelAnimation into a stage and bind it to an existing Skeleton.

    The samples and the binding go into ``layer`` when given, else into the stage's edit target
    (its layer and path mapping, so a variant edit target works too); no other layer is changed,
    and in the target layer only the specs listed in the module docstring are written (an earlier
    animation at the same path in that layer is replaced).

    Args:
        anim: the animation (metres, world frame Y up, facing +Z; bone names as the rig's, e.g.
            ``mixamorig:Hips``).
        stage_or_layer: a ``Usd.Stage`` (author into its edit target), or an ``Sdf.Layer`` (a
            stage is opened on it and the layer itself is authored into).
        skeleton_path: prim path of the Skeleton to bind to; the stage's only Skeleton when
            ``None``.
        animation_path: prim path of the SkelAnimation; default ``<skeleton_path>/Animation``.
            With a ``take`` it must share an ancestor-or-self with the Skeleton (it always does
            when it is below the SkelRoot).
        time_offset: the stage time code frame 0 lands on.
        time_scale: stretch of the clip on the stage's timeline (1 = real speed; see the module
            docstring: frame ``i`` lands on ``time_offset + time_scale * i * tcps / fps``).
        take: author inside this variant of the variant set ``variant_set`` (letters, digits, _).
        variant_set: name of the takes' variant set.
        select: set the variant selection to ``take`` (in the target layer).
        layer: author into this layer instead of the edit target (it need not be part of the
            stage yet: :func:`add_animation_layer` uses this to build an animation-only layer).
        strict: raise when a bone of ``anim`` has no joint on the Skeleton; ``False`` drops such
            bones (the root must always match).
        keep_rest_offsets: take the non-root joints' translations from the Skeleton's
            ``restTransforms`` (the character's proportions) instead of the animation's rest
            offsets (which reproduce the animation's FK exactly).
        extend_time_range: when the target layer is the stage's root layer, widen its
            ``startTimeCode``/``endTimeCode`` to cover the samples (a separate layer always gets
            its own range).

    Returns:
        An :class:`AuthoredAnimation` describing what was written.

    Raises:
        InputError: no such Skeleton (or several and no ``skeleton_path``), a bad path, name or
            time option.
        RigError: the animation's bones do not match the Skeleton's joints (the message lists them).
        FormatError: the target layer is read-only.
    """
    return _author(anim, stage_or_layer, skeleton_path, animation_path, time_offset=time_offset,
                   time_scale=time_scale, take=take, variant_set=variant_set, select=select, layer=layer,
                   strict=strict, keep_rest_offsets=keep_rest_offsets, extend_time_range=extend_time_range)  # fmt: skip


def _author(
    anim: Animation,
    stage_or_layer: Any,
    skeleton_path: str | None,
    animation_path: str | None,
    *,
    time_offset: float,
    time_scale: float,
    take: str | None,
    variant_set: str,
    select: bool,
    layer: Any,
    strict: bool,
    keep_rest_offsets: bool,
    extend_time_range: bool,
    native_time: bool = False,
) -> AuthoredAnimation:
    """:func:`author`; ``native_time`` puts frame ``i`` on time code ``i`` (an animation-only layer)."""
    from pxr import Sdf

    stage, edit_target = _as_stage(stage_or_layer)
    anim.validate("author")
    off, scale = _check_time(time_offset, time_scale)
    skel, anim_path, holder = _resolve_paths(stage, skeleton_path, animation_path, take, variant_set)
    skel_path = skel.GetPath()
    match = _match_joints(anim, skel, strict)
    target_layer = layer if layer is not None else edit_target.GetLayer()
    _check_editable(target_layer)

    tcps = float(stage.GetTimeCodesPerSecond())
    frames = np.arange(anim.num_frames, dtype=np.float64)
    times = frames if native_time else off + scale * frames * (tcps / float(anim.fps))
    trans, rots = _local_samples(anim, skel, match, stage, keep_rest_offsets)

    def to_spec(path: Any) -> Any:
        return path if layer is not None else edit_target.MapToSpecPath(path)

    with Sdf.ChangeBlock():
        if holder is not None:
            vpath = _variant_spec_path(target_layer, to_spec(holder), variant_set, take)  # type: ignore[arg-type]
            base = to_spec(holder)
            anim_spec = _retarget_into(to_spec(anim_path), base, vpath)
            skel_spec = _retarget_into(to_spec(skel_path), base, vpath)
            if select:
                _select(target_layer, base, variant_set, take)  # type: ignore[arg-type]
        else:
            anim_spec, skel_spec = to_spec(anim_path), to_spec(skel_path)
        _write_animation_spec(target_layer, anim_spec, match.tokens, trans, rots, times)
        _bind(target_layer, skel_spec, anim_path)
        first, last = float(times[0]), float(times[-1])
        is_root = target_layer == stage.GetRootLayer()
        if is_root and extend_time_range:
            lo, hi = first, last
            if target_layer.HasStartTimeCode():
                lo = min(lo, target_layer.startTimeCode)
            if target_layer.HasEndTimeCode():
                hi = max(hi, target_layer.endTimeCode)
            target_layer.startTimeCode, target_layer.endTimeCode = lo, hi
        elif not is_root and layer is not None and not target_layer.HasStartTimeCode():
            target_layer.startTimeCode, target_layer.endTimeCode = first, last
    return AuthoredAnimation(
        layer=target_layer.identifier,
        skeleton_path=str(skel_path),
        animation_path=str(anim_path),
        take=take,
        variant_set=variant_set if take is not None else None,
        variant_prim=str(holder) if holder is not None else None,
        joints=tuple(match.tokens),
        dropped=tuple(match.dropped),
        time_codes=(float(times[0]), float(times[-1])),
        time_codes_per_second=tcps,
    )


def _save_layer(layer: Any, path: Path) -> None:
    """Export ``layer`` to ``path`` atomically (text for ``.usda``, crate otherwise)."""
    from pxr import Sdf, Tf

    from mocanet_anim._fsutil import atomic_path

    try:
        with atomic_path(path, suffix=path.suffix) as tmp:
            if not layer.Export(str(tmp), args={"format": "usda" if path.suffix.lower() == ".usda" else "usdc"}):
                raise FormatError(f"{path}: the animation layer could not be written; nothing was written")
    except Tf.ErrorException as exc:
        raise FormatError(f"{path}: the animation layer could not be written ({str(exc).strip().splitlines()[-1][:120]})") from None
    except OSError as exc:
        raise FormatError(f"{path}: could not write the layer ({exc.strerror or exc}); check the folder's permissions") from None
    found = Sdf.Layer.Find(str(path))
    if found is not None:
        found.Reload(force=True)


def _asset_path(root: Any, path: Path) -> str:
    """``path`` as written in ``root``: relative to its folder when it has one, else absolute."""
    real = root.realPath
    if real:
        try:
            return "./" + os.path.relpath(path.resolve(), Path(real).resolve().parent).replace(os.sep, "/")
        except ValueError:  # another drive
            pass
    return str(path.resolve())


def add_animation_layer(
    stage: Usd.Stage,
    anim: Animation,
    path: str | os.PathLike[str] | None = None,
    *,
    mode: Literal["sublayer", "reference"] = "sublayer",
    skeleton_path: str | None = None,
    animation_path: str | None = None,
    time_offset: float = 0.0,
    time_scale: float = 1.0,
    take: str | None = None,
    variant_set: str = "take",
    select: bool = True,
    strict: bool = True,
    keep_rest_offsets: bool = False,
    extend_time_range: bool = True,
) -> tuple[Sdf.Layer, AuthoredAnimation]:
    """Write ``anim`` into an animation-only layer and add that layer to a shot stage.

    The new layer holds the clip on its own timeline (frames ``0 … T-1``, ``timeCodesPerSecond`` =
    the clip's fps), so one file can be reused by many shots; ``time_offset``/``time_scale`` become
    the ``LayerOffset`` of the sublayer or reference, and USD's time-codes-per-second scaling puts
    frame ``i`` on ``time_offset + time_scale * i * tcps / fps`` of the shot, as :func:`author` does.

    * ``mode="sublayer"``: the layer holds ``over``\\ s at the shot's paths (the binding, and the
      ``take`` variant if any) plus the SkelAnimation, and is inserted as the strongest sublayer
      of the stage's root layer.
    * ``mode="reference"``: the layer holds only the SkelAnimation, as its ``defaultPrim``
      ``/Animation``; the stage's edit target gets a ``def SkelAnimation`` at ``animation_path``
      referencing it, and the binding (both inside the ``take`` variant when given).

    Args:
        stage: the shot stage (its root layer, or edit target for references, gets the
            composition arc; nothing else in it changes).
        anim: the animation (metres, Y up, facing +Z).
        path: where to save the layer (``.usda``, ``.usdc`` or ``.usd``; written atomically,
            before the stage is touched, replacing a file of that name); an anonymous in-memory
            layer when ``None`` (usable in this process only).
        mode: ``"sublayer"`` or ``"reference"``.
        skeleton_path, animation_path, take, variant_set, select, strict, keep_rest_offsets:
            as for :func:`author`.
        time_offset, time_scale: the layer offset (stage time codes; stretch).
        extend_time_range: widen the root layer's start/end time codes to cover the clip.

    Returns:
        ``(layer, what was authored)``; the layer stays open for as long as it is referenced.

    Raises:
        InputError, RigError, FormatError: as :func:`author`; ``FormatError`` also for an output
        path that cannot be written or a root layer that is read-only.
    """
    from pxr import Sdf, Usd, UsdGeom

    if mode not in ("sublayer", "reference"):
        raise InputError(f"add_animation_layer: unknown mode '{mode}'; use sublayer or reference")
    if not isinstance(stage, Usd.Stage):
        raise InputError(f"add_animation_layer: expected a pxr Usd.Stage, got {type(stage).__name__}")
    out = Path(path) if path is not None else None
    if out is not None and out.suffix.lower() not in (".usda", ".usdc", ".usd"):
        raise FormatError(f"{out}: an animation layer is a .usda, .usdc or .usd file")
    off, scale = _check_time(time_offset, time_scale)
    root = stage.GetRootLayer()
    edit_layer = stage.GetEditTarget().GetLayer() if mode == "reference" else root
    _check_editable(edit_layer)
    _check_editable(root)
    fps = float(anim.fps)
    new = Sdf.Layer.CreateAnonymous("animation.usda")
    new.timeCodesPerSecond = fps
    new.framesPerSecond = fps
    new.documentation = "mocanet-anim animation layer"
    # the shot's units and axes, so the layer describes itself (its samples are in them)
    new.pseudoRoot.SetInfo("metersPerUnit", float(UsdGeom.GetStageMetersPerUnit(stage)))
    new.pseudoRoot.SetInfo("upAxis", str(UsdGeom.GetStageUpAxis(stage)))

    if mode == "sublayer":
        # author at the shot's paths, on the clip's own timeline (offset 0, 1 frame per time code)
        info = _author(anim, stage, skeleton_path, animation_path, time_offset=0.0, time_scale=1.0, take=take,
                       variant_set=variant_set, select=select, layer=new, strict=strict,
                       keep_rest_offsets=keep_rest_offsets, extend_time_range=False, native_time=True)  # fmt: skip
        new.startTimeCode, new.endTimeCode = 0.0, float(anim.num_frames - 1)
        new.defaultPrim = Sdf.Path(info.skeleton_path).GetPrefixes()[0].name  # the top prim of the overs
    else:
        skel, anim_path, _ = _resolve_paths(stage, skeleton_path, animation_path, take, variant_set)
        match = _match_joints(anim, skel, strict)
        skel_path = skel.GetPath()
        trans, rots = _local_samples(anim, skel, match, stage, keep_rest_offsets)
        _write_animation_spec(new, Sdf.Path("/Animation"), match.tokens, trans, rots, np.arange(anim.num_frames, dtype=np.float64))
        new.defaultPrim = "Animation"
        new.startTimeCode, new.endTimeCode = 0.0, float(anim.num_frames - 1)
        info = AuthoredAnimation(new.identifier, str(skel_path), str(anim_path), take,
                                 variant_set if take else None, None, tuple(match.tokens), tuple(match.dropped))  # fmt: skip

    # the layer is complete: save it before the stage is touched
    if out is not None:
        _save_layer(new, out)
        saved = Sdf.Layer.FindOrOpen(str(out))
        if saved is None:
            raise FormatError(f"{out}: the animation layer was written but cannot be opened again")
        new = saved
    asset = _asset_path(root, out) if out is not None else new.identifier

    tcps = float(stage.GetTimeCodesPerSecond())
    times = off + scale * np.arange(anim.num_frames, dtype=np.float64) * (tcps / fps)
    with Sdf.ChangeBlock():
        if mode == "sublayer":
            if asset in list(root.subLayerPaths):  # the same file again: move it to the top
                root.subLayerPaths.remove(asset)
            root.subLayerPaths.insert(0, asset)
            root.subLayerOffsets[0] = Sdf.LayerOffset(off, scale)
            holder = info.variant_prim
        else:
            target = stage.GetEditTarget()
            skel_path = Sdf.Path(info.skeleton_path)
            anim_path = Sdf.Path(info.animation_path)
            if take is not None:
                holder_path = skel_path.GetCommonPrefix(anim_path)
                base = target.MapToSpecPath(holder_path)
                vpath = _variant_spec_path(edit_layer, base, variant_set, take)
                anim_spec = _retarget_into(target.MapToSpecPath(anim_path), base, vpath)
                skel_spec = _retarget_into(target.MapToSpecPath(skel_path), base, vpath)
                if select:
                    _select(edit_layer, base, variant_set, take)
                holder = str(holder_path)
            else:
                anim_spec, skel_spec = target.MapToSpecPath(anim_path), target.MapToSpecPath(skel_path)
                holder = None
            spec = _prim_spec(edit_layer, anim_spec, define="SkelAnimation")
            spec.referenceList.explicitItems = [Sdf.Reference(asset, Sdf.Path("/Animation"), Sdf.LayerOffset(off, scale))]
            _bind(edit_layer, skel_spec, anim_path)
        if extend_time_range:
            lo, hi = float(times[0]), float(times[-1])
            if root.HasStartTimeCode():
                lo = min(lo, root.startTimeCode)
            if root.HasEndTimeCode():
                hi = max(hi, root.endTimeCode)
            root.startTimeCode, root.endTimeCode = lo, hi
    result = AuthoredAnimation(
        layer=new.identifier,
        skeleton_path=info.skeleton_path,
        animation_path=info.animation_path,
        take=take,
        variant_set=variant_set if take is not None else None,
        variant_prim=holder,
        joints=info.joints,
        dropped=info.dropped,
        time_codes=(float(times[0]), float(times[-1])),
        time_codes_per_second=tcps,
        meta={"mode": mode, "asset_path": asset},
    )
    return new, result
