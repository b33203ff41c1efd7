"""USD writer and reader (``.usda`` text, ``.usdc`` binary, ``.usdz`` package) with UsdSkel, via usd-core.

Layout of a written stage (``defaultPrim`` = ``/Character``)::

    /Character            SkelRoot
      Skeleton            Skeleton (SkelBindingAPI; skel:animationSource = Animation)
        Animation         SkelAnimation: translations, rotations, scales, time-sampled per frame,
                          for the joints that move (the others keep their restTransforms)
      Body                Mesh bound to the skeleton (rigid capsules; left out with mesh=False)

* Joint paths are built from the rig's names with the namespace prefix dropped and characters USD
  paths cannot hold replaced (``mixamorig:Hips`` → ``Hips``); the original names are kept in the
  skeleton's ``jointNames``.
* ``bindTransforms`` are the rest world (skeleton-space) matrices, ``restTransforms`` the rest
  local ones: the bind pose is the rest pose.
* Time code ``i`` is frame ``i`` (0 … T-1); ``timeCodesPerSecond`` = ``framesPerSecond`` = fps.
* Stage metadata ``upAxis`` (``Y`` or ``Z``) and ``metersPerUnit`` (1 for m, 0.01 for cm) are
  always authored. The toolkit's frame is Y up, metres, facing +Z; for ``Z`` up the whole
  character is turned +90° about X (it then faces -Y), and lengths are scaled for ``cm`` — both
  only here, at the writer's edge; the reader undoes them.

USD matrices use row vectors (translation in the last row); they are transposed at this edge.

Authoring onto an existing stage instead (a SkelAnimation bound to a character's Skeleton, takes as
variants, a shot's time codes): :func:`author` and :func:`add_animation_layer`, defined in
:mod:`mocanet_anim.formats.usd_author` and re-exported here. What both modules share (joint tokens,
the units/axes edge transform) is in :mod:`mocanet_anim.formats._usd_common`; ``pxr`` is imported
only when a USD file is written or read.
"""

from __future__ import annotations

import io
import re
import struct
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from mocanet_anim.errors import FormatError
from mocanet_anim.formats._math import (
    animated_joints,
    decompose,
    quat_continuous,
    quat_mul,
    quat_normalize,
    trs_matrix,
    world_matrices,
)
from mocanet_anim.formats._mesh import body_mesh
from mocanet_anim.formats._usd_common import (
    METERS_PER_UNIT,
    USD_EXTENSIONS,
    Y_TO_Z,
    Y_TO_Z_QUAT,
    edge_transform,
    forget_cached_layer,
    joint_tokens,
)
from mocanet_anim.formats.usd_author import AuthoredAnimation, add_animation_layer, author, joint_key
from mocanet_anim.types import Animation

__all__ = [
    "METERS_PER_UNIT",
    "AuthoredAnimation",
    "add_animation_layer",
    "author",
    "build_stage",
    "joint_key",
    "joint_tokens",
    "read_usd",
    "validate_stage",
    "write_usd",
]

_ROOT = "/Character"
_SKEL = "/Character/Skeleton"
_ANIM = "/Character/Skeleton/Animation"
_BODY = "/Character/Body"


def _pxr():
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt

    return Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt


def _row_major(m: np.ndarray) -> np.ndarray:
    """Column-vector 4x4 matrices -> USD's row-vector layout."""
    return np.ascontiguousarray(np.swapaxes(m, -1, -2))


def build_stage(anim: Animation, *, units: str = "m", up_axis: str = "Y", mesh: bool = True):
    """Build an in-memory ``Usd.Stage`` holding ``anim`` (see the module docstring for the layout).

    Args:
        anim: the animation (metres, Y up).
        units: ``"m"`` or ``"cm"`` (sets ``metersPerUnit`` and scales lengths).
        up_axis: ``"Y"`` or ``"Z"``.
        mesh: include the capsule body mesh.

    Returns:
        The stage (anonymous root layer).
    """
    Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt = _pxr()
    anim.validate()
    k, axes, axes_q = edge_transform(units, up_axis)
    num_frames = anim.num_frames
    tokens = joint_tokens(anim.joint_names, anim.parents)

    # transforms in the file's frame: only the root's change with the axes; every length scales by k
    rest_w = world_matrices(anim, rest=True)  # (B, 4, 4)
    bind = rest_w.copy()
    bind[:, :3, :3] = axes @ rest_w[:, :3, :3]
    bind[:, :3, 3] = k * (rest_w[:, :3, 3] @ axes.T)
    rest_q = quat_normalize(anim.rest_rotations).copy()
    rest_q[0] = quat_mul(axes_q, rest_q[0])
    rest_t = k * anim.rest_translations
    rest_t[0] = rest_t[0] @ axes.T
    rest_local = trs_matrix(rest_t, rest_q)
    # the SkelAnimation holds only the joints that move (the root always); the others keep their
    # restTransforms, as UsdSkel defines
    moving = animated_joints(anim)
    rots = quat_continuous(quat_normalize(anim.rotations[:, moving]))  # (T, A, 4) wxyz
    rots[:, 0] = quat_mul(axes_q[None], rots[:, 0])
    trans = np.broadcast_to(rest_t[moving], (num_frames, len(moving), 3)).copy()
    trans[:, 0] = k * (anim.root_translation @ axes.T)
    xyzw = np.ascontiguousarray(rots[..., [1, 2, 3, 0]], dtype=np.float32)
    trans32 = np.ascontiguousarray(trans, dtype=np.float32)

    stage = Usd.Stage.CreateInMemory("character.usda")
    layer = stage.GetRootLayer()
    with Sdf.ChangeBlock():
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y if up_axis == "Y" else UsdGeom.Tokens.z)
        UsdGeom.SetStageMetersPerUnit(stage, METERS_PER_UNIT[units])
        stage.SetTimeCodesPerSecond(float(anim.fps))
        stage.SetFramesPerSecond(float(anim.fps))
        stage.SetStartTimeCode(0.0)
        stage.SetEndTimeCode(float(num_frames - 1))
        layer.documentation = "mocanet-anim animation"
    root = UsdSkel.Root.Define(stage, _ROOT)
    stage.SetDefaultPrim(root.GetPrim())
    skel = UsdSkel.Skeleton.Define(stage, _SKEL)
    skel.CreateJointsAttr(Vt.TokenArray(tokens))
    skel.CreateJointNamesAttr(Vt.TokenArray(list(anim.joint_names)))
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray.FromNumpy(_row_major(bind)))
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray.FromNumpy(_row_major(rest_local)))
    skel_anim = UsdSkel.Animation.Define(stage, _ANIM)
    skel_anim.CreateJointsAttr(Vt.TokenArray([tokens[b] for b in moving]))
    t_attr = skel_anim.CreateTranslationsAttr()
    r_attr = skel_anim.CreateRotationsAttr()
    s_attr = skel_anim.CreateScalesAttr()
    ones = Vt.Vec3hArray.FromNumpy(np.ones((len(moving), 3), dtype=np.float16))
    t_path, r_path, s_path = t_attr.GetPath(), r_attr.GetPath(), s_attr.GetPath()
    with Sdf.ChangeBlock():  # samples go straight into the layer (Sdf), much faster than Usd's Set
        for f in range(num_frames):
            layer.SetTimeSample(t_path, float(f), Vt.Vec3fArray.FromNumpy(trans32[f]))
            layer.SetTimeSample(r_path, float(f), Vt.QuatfArray.FromNumpy(xyzw[f]))
            layer.SetTimeSample(s_path, float(f), ones)
    binding = UsdSkel.BindingAPI.Apply(skel.GetPrim())
    binding.CreateAnimationSourceRel().SetTargets([Sdf.Path(_ANIM)])

    body = body_mesh(anim) if mesh else None
    if body is not None:
        pts = k * (body.positions.astype(np.float64) @ axes.T)
        nrm = body.normals.astype(np.float64) @ axes.T
        geom = UsdGeom.Mesh.Define(stage, _BODY)
        geom.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        geom.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
        geom.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(pts.astype(np.float32)))
        geom.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(nrm.astype(np.float32)))
        geom.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
        geom.CreateFaceVertexCountsAttr(Vt.IntArray([3] * (len(body.indices) // 3)))
        geom.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(body.indices.astype(np.int32)))
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        geom.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))]))
        mb = UsdSkel.BindingAPI.Apply(geom.GetPrim())
        mb.CreateSkeletonRel().SetTargets([Sdf.Path(_SKEL)])
        mb.CreateJointIndicesPrimvar(constant=False, elementSize=1).Set(
            Vt.IntArray.FromNumpy(body.joints.astype(np.int32))
        )
        mb.CreateJointWeightsPrimvar(constant=False, elementSize=1).Set(
            Vt.FloatArray.FromNumpy(np.ones(body.num_vertices, dtype=np.float32))
        )
        mb.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))
    return stage


def write_usd(
    anim: Animation,
    kind: str = "usda",
    *,
    units: str = "m",
    up_axis: str = "Y",
    mesh: bool = True,
    **_: Any,
) -> bytes:
    """Serialise ``anim`` as USD.

    Args:
        anim: the animation (metres, Y up).
        kind: ``"usda"`` (text), ``"usdc"`` (crate binary) or ``"usdz"`` (zip package of a usdc);
            ``"usd"`` is written as crate.
        units: ``"m"`` or ``"cm"``.
        up_axis: ``"Y"`` or ``"Z"``.
        mesh: include the capsule body mesh.

    Returns:
        The file's bytes.
    """
    from pxr import UsdUtils

    kind = kind.lower()
    if f".{kind}" not in USD_EXTENSIONS:
        raise FormatError(f"USD: unknown kind '{kind}'; use usda, usdc or usdz")
    stage = build_stage(anim, units=units, up_axis=up_axis, mesh=mesh)
    layer = stage.GetRootLayer()
    if kind == "usda":
        return layer.ExportToString().encode("utf-8")
    from pxr import Tf

    # usd-core writes crate files and packages only to disk: go through a private temporary folder
    try:
        with tempfile.TemporaryDirectory(prefix="mocanet-usd-") as tmp:
            crate = Path(tmp) / "character.usdc"
            if not layer.Export(str(crate)):
                raise FormatError("USD: the crate file could not be serialised; nothing was written")
            if kind in ("usdc", "usd"):
                return crate.read_bytes()
            package = Path(tmp) / "character.usdz"
            if not UsdUtils.CreateNewUsdzPackage(str(crate), str(package)):
                raise FormatError("USD: the usdz package could not be serialised; nothing was written")
            return _fixed_zip_times(package.read_bytes())
    except (Tf.ErrorException, OSError) as exc:
        found = re.search(r"writing file: ([^'\n]+)", str(exc))
        reason = found.group(1).strip() if found else (getattr(exc, "strerror", None) or "write error")
        raise FormatError(
            f"USD: could not serialise the {kind} file in the temporary folder ({reason}); nothing was written: "
            "check free space there (TMPDIR) and in the output folder"
        ) from None


#: DOS time and date of 1980-01-01 00:00:00, the earliest a zip entry can carry.
_DOS_EPOCH = struct.pack("<HH", 0, (1 << 5) | 1)


def _fixed_zip_times(data: bytes) -> bytes:
    """Set every entry's modification time in a zip (usdz) to 1980-01-01, so output depends only on input.

    The bytes are patched in place (time fields are outside the CRC), which keeps the 64-byte data
    alignment usdz requires.
    """
    buf = bytearray(data)
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        offsets = [info.header_offset for info in zf.infolist()]
    for off in offsets:
        if buf[off : off + 4] == b"PK\x03\x04":
            buf[off + 10 : off + 14] = _DOS_EPOCH
    end = data.rfind(b"PK\x05\x06")
    if end >= 0:
        size, start = struct.unpack_from("<II", data, end + 12)
        p = start
        while p < start + size and buf[p : p + 4] == b"PK\x01\x02":
            buf[p + 12 : p + 16] = _DOS_EPOCH
            n, m, k = struct.unpack_from("<HHH", data, p + 28)
            p += 46 + n + m + k
    return bytes(buf)


# --------------------------------------------------------------------------------------------
# reader


#: At most this many layers (sublayers, references, payloads) a USD file may pull in.
MAX_USD_LAYERS = 256


def _check_asset_paths(path: Path, where: str, Sdf, Tf) -> None:
    """Every layer a USD file composes (sublayers, references, payloads, followed transitively)
    must be a regular file inside the file's own folder: no absolute path, no scheme, no ``..``
    out of the folder. Each layer's text is read only after its path was checked."""
    import re  # noqa: PLC0415

    folder = path.resolve().parent
    todo, seen = [path.resolve()], set()
    while todo:
        layer_path = todo.pop()
        if layer_path in seen:
            continue
        seen.add(layer_path)
        if len(seen) > MAX_USD_LAYERS:
            raise FormatError(f"{where}: composes more than {MAX_USD_LAYERS} layers")
        try:
            layer = Sdf.Layer.OpenAsAnonymous(str(layer_path))
        except Tf.ErrorException:
            layer = None
        if layer is None:
            if layer_path == path.resolve():
                return  # unreadable: Stage.Open below gives the message
            raise FormatError(f"{where}: the layer '{layer_path.name}' it composes cannot be read")
        for asset in layer.GetCompositionAssetDependencies():
            text = str(asset)
            if not text:
                continue
            bad = re.match(r"^[A-Za-z][A-Za-z0-9+.-]*:", text) or text.startswith(("/", "\\")) or "\0" in text
            dep = (layer_path.parent / text).resolve() if not bad else None
            if bad or dep is None or not dep.is_relative_to(folder):
                raise FormatError(
                    f"{where}: refers to the asset '{text[:80]}', outside the file's folder; "
                    "composed layers must sit in its folder (relative paths, no '..')"
                )
            if not dep.is_file():
                raise FormatError(f"{where}: the layer '{text[:80]}' it composes is missing or not a regular file")
            todo.append(dep)


def _open_stage(path: Path, where: str):
    Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt = _pxr()
    from pxr import Tf

    head = path.read_bytes()[:8] if path.is_file() else b""
    ext = path.suffix.lower()
    if ext == ".usdc" and not head.startswith(b"PXR-USDC"):
        raise FormatError(f"{where}: not a USD crate file (no PXR-USDC header); is it another kind of file?")
    if ext == ".usdz" and not head.startswith(b"PK"):
        raise FormatError(f"{where}: not a usdz package (not a zip archive)")
    if ext == ".usda" and not head.startswith(b"#usda"):
        raise FormatError(f"{where}: not a USD text file (no '#usda' header)")
    if ext != ".usdz":
        _check_asset_paths(path, where, Sdf, Tf)
    try:
        forget_cached_layer(path)
        stage = Usd.Stage.Open(str(path), Usd.Stage.LoadAll)
    except Tf.ErrorException as exc:
        first = str(exc).strip().splitlines()
        detail = next((ln.strip() for ln in first if ln.strip() and not ln.strip().startswith("Error")), "")
        raise FormatError(
            f"{where}: not a readable USD file (truncated or corrupt{': ' + detail[:120] if detail else ''})"
        ) from None
    if stage is None:
        raise FormatError(f"{where}: not a readable USD file")
    return stage


def read_usd(path: str | Path) -> Animation:
    """Read the first Skeleton of a USD stage and its bound SkelAnimation into an :class:`Animation`.

    Joint names come from ``jointNames`` when authored, else from the joint paths' last element.
    The Skeleton prim's placement in the stage (its and its ancestors' transforms) is folded into
    the root joint.
    Lengths are converted to metres by ``metersPerUnit`` and a Z-up stage is turned back to Y up.
    Frames are the animation's time samples (or the rest pose when it has none); fps is
    ``timeCodesPerSecond``.

    Raises:
        FormatError: not a readable USD file, or no Skeleton in it.
    """
    Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt = _pxr()
    path = Path(path)
    where = str(path)
    stage = _open_stage(path, where)
    skel_prim = next((p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton)), None)
    if skel_prim is None:
        raise FormatError(f"{where}: the USD file has no Skeleton prim, so no skeleton to read")
    skel = UsdSkel.Skeleton(skel_prim)
    cache = UsdSkel.Cache()
    query = cache.GetSkelQuery(skel)
    if not query or not query.GetTopology().Validate()[0]:
        raise FormatError(f"{where}: the Skeleton {skel_prim.GetPath()} is invalid (bad joints or transforms)")
    topo = query.GetTopology()
    tokens = [str(t) for t in query.GetJointOrder()]
    num_bones = len(tokens)
    if num_bones == 0:
        raise FormatError(f"{where}: the Skeleton {skel_prim.GetPath()} has no joints")
    parents = np.array([topo.GetParent(i) for i in range(num_bones)], dtype=np.int64)
    roots = np.flatnonzero(parents < 0)
    if len(roots) != 1 or parents[0] != -1 or np.any(parents[1:] >= np.arange(1, num_bones)):
        raise FormatError(
            f"{where}: the Skeleton has {len(roots)} roots or is not ordered parents first; one root is needed"
        )
    names_attr = skel.GetJointNamesAttr().Get()
    names = (
        [str(n) for n in names_attr]
        if names_attr is not None and len(names_attr) == num_bones
        else [t.rsplit("/", 1)[-1] for t in tokens]
    )

    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    up = UsdGeom.GetStageUpAxis(stage)
    to_y = Y_TO_Z.T if up == UsdGeom.Tokens.z else np.eye(3)
    to_y_q = Y_TO_Z_QUAT * np.array([1.0, -1.0, -1.0, -1.0]) if up == UsdGeom.Tokens.z else np.array([1.0, 0, 0, 0])

    rest = np.array(query.ComputeJointLocalTransforms(Usd.TimeCode.Default(), atRest=True), dtype=np.float64)
    rest = np.swapaxes(rest.reshape(num_bones, 4, 4), -1, -2)
    anim_query = query.GetAnimQuery()
    times: list[float] = []
    if anim_query:
        times = sorted(set(anim_query.GetJointTransformTimeSamples()))
    fps = float(stage.GetTimeCodesPerSecond() or 24.0)
    if not times:
        times = [stage.GetStartTimeCode() if stage.HasAuthoredTimeCodeRange() else 0.0]
    local = np.empty((len(times), num_bones, 4, 4))
    imageable = UsdGeom.Imageable(skel_prim)
    # the Skeleton prim's own placement in the stage (its and its ancestors' xformOps) moves the
    # root; a uniform scale there (Blender's 0.01 armature) is baked into every joint's offset,
    # since an Animation holds no scales
    above_rest = np.array(imageable.ComputeLocalToWorldTransform(Usd.TimeCode.Default()), dtype=np.float64).T
    rest[0] = above_rest @ rest[0]
    above_scale = np.ones(len(times))
    for i, tc in enumerate(times):
        m = query.ComputeJointLocalTransforms(Usd.TimeCode(tc))
        local[i] = np.swapaxes(np.array(m, dtype=np.float64).reshape(num_bones, 4, 4), -1, -2)
        above = np.array(imageable.ComputeLocalToWorldTransform(Usd.TimeCode(tc)), dtype=np.float64).T
        if not np.allclose(above, np.eye(4), atol=1e-12):
            local[i, 0] = above @ local[i, 0]
            above_scale[i] = float(np.cbrt(abs(np.linalg.det(above[:3, :3]))))
    rest_t, rest_q, _ = decompose(rest)
    t, q, _ = decompose(local)
    rest_scale = float(np.cbrt(abs(np.linalg.det(above_rest[:3, :3]))))
    rest_t[1:] *= rest_scale
    t[:, 1:] *= above_scale[:, None, None]
    rest_t *= mpu
    t *= mpu
    rest_t[0] = rest_t[0] @ to_y.T
    rest_q[0] = quat_mul(to_y_q, rest_q[0])
    root_t = t[:, 0] @ to_y.T
    q[:, 0] = quat_mul(to_y_q[None], q[:, 0])
    anim = Animation(
        joint_names=tuple(names),
        parents=parents,
        rest_translations=rest_t,
        rest_rotations=quat_normalize(rest_q),
        rotations=quat_continuous(quat_normalize(q)),
        root_translation=root_t,
        fps=fps,
        meta={"format": "USD", "joint_paths": tokens, "meters_per_unit": mpu, "up_axis": str(up)},
    )
    return anim.validate(where)


def validate_stage(path: str | Path) -> list[str]:
    """Run every registered ``pxr.UsdValidation`` validator on a USD file.

    Returns:
        One line per error: ``"<validator>: <message>"`` (empty when the file passes).
    """
    from pxr import Usd, UsdValidation

    forget_cached_layer(Path(path))
    stage = Usd.Stage.Open(str(path))
    registry = UsdValidation.ValidationRegistry()
    ctx = UsdValidation.ValidationContext(registry.GetOrLoadAllValidators())
    out = []
    for err in ctx.Validate(stage):
        if err.GetType() == UsdValidation.ValidationErrorType.Error:
            out.append(f"{err.GetValidator().GetMetadata().name if err.GetValidator() else '?'}: {err.GetMessage()}")
    return out
