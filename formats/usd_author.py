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

The module holds the two entry points and what they return; the Skeleton matching and the samples
are in :mod:`.usd_skeleton`, the Sdf spec writing in :mod:`.usd_specs`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from mocanet_anim._fsutil import staged_path
from mocanet_anim.errors import FormatError, InputError
from mocanet_anim.formats._commit import commit
from mocanet_anim.formats._usd_common import LAYER_EXTENSIONS, exported_layer_bytes, forget_cached_layer
from mocanet_anim.formats.usd_skeleton import (
    as_stage,
    check_editable,
    check_time,
    joint_key,
    local_samples,
    match_joints,
    resolve_paths,
)
from mocanet_anim.formats.usd_specs import bind_animation, prim_spec, take_specs, widen_time_range, write_animation_spec
from mocanet_anim.types import Animation

if TYPE_CHECKING:  # pragma: no cover
    from pxr import Sdf, Usd

__all__ = ["AuthoredAnimation", "add_animation_layer", "author", "joint_key"]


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
    return _author(
        anim,
        stage_or_layer,
        skeleton_path,
        animation_path,
        time_offset=time_offset,
        time_scale=time_scale,
        take=take,
        variant_set=variant_set,
        select=select,
        layer=layer,
        strict=strict,
        keep_rest_offsets=keep_rest_offsets,
        extend_time_range=extend_time_range,
    )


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

    stage, edit_target = as_stage(stage_or_layer)
    anim.validate("author")
    off, scale = check_time(time_offset, time_scale)
    skel, anim_path, holder = resolve_paths(stage, skeleton_path, animation_path, take, variant_set)
    skel_path = skel.GetPath()
    match = match_joints(anim, skel, strict)
    target_layer = layer if layer is not None else edit_target.GetLayer()
    check_editable(target_layer)

    tcps = float(stage.GetTimeCodesPerSecond())
    frames = np.arange(anim.num_frames, dtype=np.float64)
    times = frames if native_time else off + scale * frames * (tcps / float(anim.fps))
    trans, rots = local_samples(anim, skel, match, stage, keep_rest_offsets)

    def to_spec(path: Any) -> Any:
        return path if layer is not None else edit_target.MapToSpecPath(path)

    with Sdf.ChangeBlock():
        if holder is not None:
            anim_spec, skel_spec = take_specs(
                target_layer,
                to_spec(holder),
                to_spec(anim_path),
                to_spec(skel_path),
                variant_set,
                take,  # type: ignore[arg-type]
                select,
            )
        else:
            anim_spec, skel_spec = to_spec(anim_path), to_spec(skel_path)
        write_animation_spec(target_layer, anim_spec, match.tokens, trans, rots, times)
        bind_animation(target_layer, skel_spec, anim_path)
        first, last = float(times[0]), float(times[-1])
        is_root = target_layer == stage.GetRootLayer()
        if is_root and extend_time_range:
            widen_time_range(target_layer, first, last)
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
    """Save ``layer`` as ``path`` (text for ``.usda``, crate otherwise) through the formats' one atomic commit."""
    from pxr import Tf

    try:
        data = exported_layer_bytes(layer, path.suffix)
        if data is None:
            raise FormatError(f"{path}: the animation layer could not be written; nothing was written")
        commit({path: data})
    except Tf.ErrorException as exc:
        raise FormatError(
            f"{path}: the animation layer could not be written ({str(exc).strip().splitlines()[-1][:120]})"
        ) from None
    except OSError as exc:
        raise FormatError(
            f"{path}: could not write the layer ({exc.strerror or exc}); check the folder's permissions"
        ) from None
    forget_cached_layer(path)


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
    if out is not None and out.suffix.lower() not in LAYER_EXTENSIONS:
        raise FormatError(f"{out}: an animation layer is a .usda, .usdc or .usd file")
    off, scale = check_time(time_offset, time_scale)
    root = stage.GetRootLayer()
    edit_layer = stage.GetEditTarget().GetLayer() if mode == "reference" else root
    check_editable(edit_layer)
    check_editable(root)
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
        info = _author(
            anim,
            stage,
            skeleton_path,
            animation_path,
            time_offset=0.0,
            time_scale=1.0,
            take=take,
            variant_set=variant_set,
            select=select,
            layer=new,
            strict=strict,
            keep_rest_offsets=keep_rest_offsets,
            extend_time_range=False,
            native_time=True,
        )
        new.startTimeCode, new.endTimeCode = 0.0, float(anim.num_frames - 1)
        new.defaultPrim = Sdf.Path(info.skeleton_path).GetPrefixes()[0].name  # the top prim of the overs
    else:
        skel, anim_path, _ = resolve_paths(stage, skeleton_path, animation_path, take, variant_set)
        match = match_joints(anim, skel, strict)
        skel_path = skel.GetPath()
        trans, rots = local_samples(anim, skel, match, stage, keep_rest_offsets)
        write_animation_spec(
            new, Sdf.Path("/Animation"), match.tokens, trans, rots, np.arange(anim.num_frames, dtype=np.float64)
        )
        new.defaultPrim = "Animation"
        new.startTimeCode, new.endTimeCode = 0.0, float(anim.num_frames - 1)
        info = AuthoredAnimation(
            new.identifier,
            str(skel_path),
            str(anim_path),
            take,
            variant_set if take else None,
            None,
            tuple(match.tokens),
            tuple(match.dropped),
        )

    # the layer is complete: save it before the stage is touched
    if out is not None:
        _save_layer(new, out)
        saved = Sdf.Layer.FindOrOpen(str(staged_path(out)))  # where it is until the run's commit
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
                anim_spec, skel_spec = take_specs(
                    edit_layer,
                    target.MapToSpecPath(holder_path),
                    target.MapToSpecPath(anim_path),
                    target.MapToSpecPath(skel_path),
                    variant_set,
                    take,
                    select,
                )
                holder = str(holder_path)
            else:
                anim_spec, skel_spec = target.MapToSpecPath(anim_path), target.MapToSpecPath(skel_path)
                holder = None
            spec = prim_spec(edit_layer, anim_spec, define="SkelAnimation")
            spec.referenceList.explicitItems = [
                Sdf.Reference(asset, Sdf.Path("/Animation"), Sdf.LayerOffset(off, scale))
            ]
            bind_animation(edit_layer, skel_spec, anim_path)
        if extend_time_range:
            widen_time_range(root, float(times[0]), float(times[-1]))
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
