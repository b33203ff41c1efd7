"""Sdf spec authoring for :mod:`.usd_author`: prim and attribute specs, the SkelAnimation, the binding, takes.

Every function writes into one ``Sdf.Layer`` at spec paths (already mapped through an edit target
where there is one) and changes nothing else in it. ``pxr`` is imported inside the functions.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

_F64 = npt.NDArray[np.float64]


def prim_spec(layer: Any, path: Any, define: str | None = None) -> Any:
    """The prim spec at ``path`` in ``layer`` (overs created for missing ancestors)."""
    from pxr import Sdf

    spec = layer.GetPrimAtPath(path)
    if spec is None:
        spec = Sdf.CreatePrimInLayer(layer, path)
    if define is not None:
        spec.specifier = Sdf.SpecifierDef
        spec.typeName = define
    return spec


def attr_spec(spec: Any, name: str, type_name: Any, uniform: bool = False) -> Any:
    """A new attribute spec ``name`` on the prim spec ``spec`` (an earlier one of that name is removed)."""
    from pxr import Sdf

    old = spec.properties.get(name)
    if old is not None:
        spec.RemoveProperty(old)
    variability = Sdf.VariabilityUniform if uniform else Sdf.VariabilityVarying
    return Sdf.AttributeSpec(spec, name, type_name, variability)


def write_animation_spec(layer: Any, spec_path: Any, tokens: list[str], trans: _F64, rots: _F64, times: _F64) -> None:
    """A ``def SkelAnimation`` at ``spec_path`` with one sample per frame at ``times``."""
    from pxr import Sdf, Vt

    spec = prim_spec(layer, spec_path, define="SkelAnimation")
    joints = attr_spec(spec, "joints", Sdf.ValueTypeNames.TokenArray, uniform=True)
    joints.default = Vt.TokenArray(tokens)
    t_attr = attr_spec(spec, "translations", Sdf.ValueTypeNames.Float3Array)
    r_attr = attr_spec(spec, "rotations", Sdf.ValueTypeNames.QuatfArray)
    s_attr = attr_spec(spec, "scales", Sdf.ValueTypeNames.Half3Array)
    xyzw = np.ascontiguousarray(rots[..., [1, 2, 3, 0]], dtype=np.float32)
    trans32 = np.ascontiguousarray(trans, dtype=np.float32)
    ones = Vt.Vec3hArray.FromNumpy(np.ones((len(tokens), 3), dtype=np.float16))
    for f, tc in enumerate(times.tolist()):
        layer.SetTimeSample(t_attr.path, tc, Vt.Vec3fArray.FromNumpy(trans32[f]))
        layer.SetTimeSample(r_attr.path, tc, Vt.QuatfArray.FromNumpy(xyzw[f]))
        layer.SetTimeSample(s_attr.path, tc, ones)


def bind_animation(layer: Any, skel_spec_path: Any, target: Any) -> None:
    """``SkelBindingAPI`` and ``skel:animationSource = <target>`` on the Skeleton's spec."""
    from pxr import Sdf

    spec = prim_spec(layer, skel_spec_path)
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


def variant_spec_path(layer: Any, holder: Any, set_name: str, take: str) -> Any:
    """Create (if needed) the variant ``take`` of ``set_name`` on ``holder``; return its spec path."""
    from pxr import Sdf

    prim = prim_spec(layer, holder)
    vset = prim.variantSets.get(set_name)
    if vset is None:
        vset = Sdf.VariantSetSpec(prim, set_name)
    if take not in vset.variants:
        Sdf.VariantSpec(vset, take)
    if set_name not in prim.variantSetNameList.prependedItems and set_name not in prim.variantSetNameList.explicitItems:
        prim.variantSetNameList.prependedItems.append(set_name)
    return holder.AppendVariantSelection(set_name, take)


def select_variant(layer: Any, holder: Any, set_name: str, take: str) -> None:
    """Set the variant selection ``set_name = take`` on ``holder``'s spec."""
    prim_spec(layer, holder).variantSelections[set_name] = take


def retarget_into(path: Any, old_prefix: Any, new_prefix: Any) -> Any:
    """``path`` moved below ``new_prefix`` when it lies below ``old_prefix``."""
    return path.ReplacePrefix(old_prefix, new_prefix) if path.HasPrefix(old_prefix) else path


def take_specs(
    layer: Any, holder: Any, anim_spec: Any, skel_spec: Any, set_name: str, take: str, select: bool
) -> tuple[Any, Any]:
    """The animation's and the Skeleton's spec paths inside the variant ``take`` of ``set_name`` on ``holder``.

    The variant (and its set) is created if needed; with ``select`` it becomes the selection.
    """
    vpath = variant_spec_path(layer, holder, set_name, take)
    if select:
        select_variant(layer, holder, set_name, take)
    return retarget_into(anim_spec, holder, vpath), retarget_into(skel_spec, holder, vpath)


def widen_time_range(layer: Any, first: float, last: float) -> None:
    """Set ``layer``'s start/end time codes to cover ``[first, last]`` as well as the range it had."""
    lo, hi = first, last
    if layer.HasStartTimeCode():
        lo = min(lo, layer.startTimeCode)
    if layer.HasEndTimeCode():
        hi = max(hi, layer.endTimeCode)
    layer.startTimeCode, layer.endTimeCode = lo, hi
