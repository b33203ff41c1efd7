"""Read a character file's skeleton into a :class:`~mocanet_anim.rigs.Rig`.

A character file is a ``.glb``/``.gltf`` (the first skin's joints), a ``.usda``/``.usdc``/``.usdz``
(the first UsdSkel Skeleton), a ``.fbx`` (its largest LimbNode tree, read with ufbx) or a ``.bvh``
(its hierarchy). The skeleton is read with its rest local
transforms, rest *rotations* included (bone rolls, A-poses), converted to the project's frame (Y up,
metres, facing +Z); whatever sits above the skeleton (an ``Armature`` node or Xform with a 0.01
scale, a Z-up stage) is folded into the root, so a character at 0.01 object scale comes out at its
real size. The bones are then mapped onto the canonical joints (:mod:`mocanet_anim.rigs.mapping`).
"""

from __future__ import annotations

import base64
import json
import os
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mocanet_anim.errors import FormatError, InputError, RigError
from mocanet_anim.formats import gltf as fg
from mocanet_anim.formats import registry
from mocanet_anim.formats._commit import write_files
from mocanet_anim.formats._math import decompose, quat_conj, quat_mul, trs_matrix
from mocanet_anim.formats._usd_common import LAYER_EXTENSIONS, Y_TO_Z
from mocanet_anim.formats.bvh_read import bvh_to_animation, read_bvh
from mocanet_anim.formats.usd_author import add_animation_layer
from mocanet_anim.rigs import mapping as rmap
from mocanet_anim.rigs import rotations as rot
from mocanet_anim.rigs.rig import Rig
from mocanet_anim.types import Animation

__all__ = ["CHARACTER_EXTENSIONS", "CharacterSkeleton", "read_character_skeleton", "read_character"]

#: Extensions accepted as character files: every format that holds a skeleton (the registry's
#: animation formats; not the toolkit's ``.npz``).
CHARACTER_EXTENSIONS = registry.extensions(kind="animation", readable=True)


@dataclass
class CharacterSkeleton:
    """The skeleton of a character file, in the project frame.

    Attributes:
        path: the file.
        format: ``"glTF"``, ``"USD"`` or ``"BVH"``.
        names: ``(B,)`` joint names, parents first.
        parents: ``(B,)`` parent indices (-1 for the root).
        offsets: ``(B, 3)`` rest local translations, metres (the root's: its rest position).
        rest_rotations: ``(B, 4)`` rest local rotations (w, x, y, z).
        units: the file's length unit as written (``"m"`` or ``"cm"``).
        scale_above: scale of the nodes/prims above the skeleton that was folded in (0.01 for a
            Blender armature imported from FBX).
    """

    path: Path
    format: str
    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    rest_rotations: np.ndarray
    units: str
    scale_above: float = 1.0


def _check_file(path: Path) -> None:
    if not path.exists():
        raise InputError(f"{path}: character file not found")
    if path.is_dir():
        raise InputError(f"{path}: is a folder; give a character file ({', '.join(CHARACTER_EXTENSIONS)})")
    try:
        with open(path, "rb") as fh:
            fh.read(1)
    except OSError as exc:
        raise InputError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if path.stat().st_size == 0:
        raise FormatError(f"{path}: the file is empty; export the character again")


def _gltf_duplicates(path: Path) -> None:
    """Reject a glTF skin whose joints share a name (a mapping by name would be ambiguous)."""
    data = path.read_bytes()
    doc, _ = fg._load(data, path.parent, str(path))
    if not doc.skins:
        raise FormatError(
            f"{path}: the glTF file has no skin, so no skeleton to use as a rig; export the character with its armature"
        )
    seen: dict[str, int] = {}
    for n in doc.skins[0].joints or []:
        name = doc.nodes[n].name or f"joint{n}"
        if name in seen:
            raise RigError(f"{path}: two joints of the skin are both named '{name}'; give every bone a unique name")
        seen[name] = n


def _usd_above(path: Path) -> tuple[np.ndarray, float, np.ndarray] | None:
    """The Skeleton prim's rest placement in the stage: (rotation 3x3, scale, translation m) in Y-up metres."""
    from pxr import Usd, UsdGeom, UsdSkel

    stage = Usd.Stage.Open(str(path), Usd.Stage.LoadAll)
    prim = next((p for p in stage.Traverse() if p.IsA(UsdSkel.Skeleton)), None)
    if prim is None:
        return None
    m = np.array(UsdGeom.Imageable(prim).ComputeLocalToWorldTransform(Usd.TimeCode.Default()), dtype=np.float64).T
    if np.allclose(m, np.eye(4), atol=1e-12):
        return None
    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    up = UsdGeom.GetStageUpAxis(stage)
    to_y = Y_TO_Z.T if up == UsdGeom.Tokens.z else np.eye(3)
    lin = m[:3, :3]
    s = float(np.cbrt(abs(np.linalg.det(lin))))
    r = lin / max(s, 1e-12)
    u, _, vt = np.linalg.svd(r)
    r = u @ vt
    return to_y @ r @ to_y.T, s, to_y @ m[:3, 3] * mpu


def read_character_skeleton(path: str | os.PathLike[str]) -> CharacterSkeleton:
    """Read the skeleton of a character file (see the module docstring).

    Raises:
        InputError: missing or unreadable file.
        FormatError: unknown extension, a corrupt file, a glTF without a skin, a USD without a
            Skeleton.
        RigError: duplicate joint names.
    """
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in CHARACTER_EXTENSIONS:
        raise FormatError(
            f"{path}: '{ext or 'no extension'}' is not a character file; use {', '.join(CHARACTER_EXTENSIONS)}"
        )
    _check_file(path)
    scale_above = 1.0
    if ext in (".glb", ".gltf"):
        _gltf_duplicates(path)
        anim = registry.read(path)
        fmt, units = "glTF", "m"
        # read_gltf folds the nodes above the root into it; report the scale it folded
        scale_above = _gltf_scale_above(path)
    elif ext == ".fbx":  # ufbx folds the nodes above the skeleton (a 0.01 Armature) into the root
        anim = registry.read(path)
        fmt = "FBX"
        units = "cm" if abs(float(anim.meta.get("meters_per_unit", 1.0)) - 0.01) < 1e-6 else "m"
        scale_above = float(anim.meta.get("scale_above", 1.0))
    elif ext == ".bvh":
        data = read_bvh(path)
        anim = bvh_to_animation(data)
        fmt, units = "BVH", data.units
    else:
        anim = registry.read(path)
        fmt = "USD"
        mpu = float(anim.meta.get("meters_per_unit", 1.0) or 1.0)
        units = "cm" if abs(mpu - 0.01) < 1e-6 else "m"
    names = tuple(anim.joint_names)
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise RigError(f"{path}: two joints are both named '{dup}'; give every bone a unique name")
    offsets = np.array(anim.rest_translations, dtype=np.float64)
    rq = np.array(anim.rest_rotations, dtype=np.float64)
    if fmt == "USD":
        # read_usd has already folded the Skeleton prim's placement (and its scale) into the rest
        # pose; report the scale it folded
        above = _usd_above(path)
        if above is not None:
            scale_above = above[1]
    return CharacterSkeleton(
        path=path,
        format=fmt,
        names=names,
        parents=np.asarray(anim.parents, dtype=np.int64),
        offsets=offsets,
        rest_rotations=rot.quat_normalize(rq),
        units=units,
        scale_above=scale_above,
    )


def _gltf_scale_above(path: Path) -> float:
    doc, _ = fg._load(path.read_bytes(), path.parent, str(path))
    parent_of = {c: i for i, n in enumerate(doc.nodes) for c in (n.children or [])}
    joints = set(doc.skins[0].joints)
    root = next((j for j in doc.skins[0].joints if not _has_joint_ancestor(j, parent_of, joints)), None)
    s = 1.0
    p = parent_of.get(root) if root is not None else None
    while p is not None:
        _, _, sc = fg._node_trs(doc.nodes[p])
        s *= float(np.mean(sc))
        p = parent_of.get(p)
    return s


def _has_joint_ancestor(j: int, parent_of: dict[int, int], joints: set[int]) -> bool:
    p = parent_of.get(j)
    seen = set()
    while p is not None and p not in seen:
        if p in joints:
            return True
        seen.add(p)
        p = parent_of.get(p)
    return False


def read_character(
    path: str | os.PathLike[str], explicit: dict[str, str] | None = None
) -> tuple[Rig, rmap.Mapping, CharacterSkeleton]:
    """Read a character file and build its rig.

    Args:
        path: the character file.
        explicit: ``{role: bone name}`` overrides (a ``--map`` file's table).

    Returns:
        ``(rig, mapping, skeleton)``.

    Raises:
        RigError: the skeleton cannot be mapped (the message lists what was found and missing
            and how to write ``--map``), or see :func:`read_character_skeleton`.
    """
    sk = read_character_skeleton(path)
    where = str(sk.path)
    m = rmap.auto_map(sk.names, sk.parents, sk.offsets, sk.rest_rotations, explicit=explicit, where=where)
    if m.missing():
        raise RigError(rmap.unresolved_message(where, sk.names, m))
    rig = rmap.build_rig(
        sk.path.stem,
        sk.names,
        sk.parents,
        sk.offsets,
        sk.rest_rotations,
        m,
        units=sk.units,
        description=f"character skeleton read from {sk.path.name} ({sk.format})",
        source=str(sk.path),
        path=sk.path,
        where=where,
    )
    return rig, m, sk


# --------------------------------------------------------------------------------------------
# --embed: a copy of a glTF character with one more animation


def _glb_chunks(data: bytes, where: str) -> tuple[dict, bytes]:
    if data[:4] != b"glTF" or len(data) < 20:
        raise FormatError(f"{where}: not a GLB file")
    jlen, _ = struct.unpack_from("<I4s", data, 12)
    doc = json.loads(data[20 : 20 + jlen].decode("utf-8"))
    off = 20 + jlen
    blob = b""
    if off + 8 <= len(data):
        blen, btype = struct.unpack_from("<I4s", data, off)
        if btype == b"BIN\0":
            blob = data[off + 8 : off + 8 + blen]
    return doc, blob


def embed_animation(
    character: str | os.PathLike[str], anim, out: str | os.PathLike[str], name: str | None = None
) -> Path:
    """Write a copy of a glTF character with ``anim`` added as one more animation.

    Everything already in the file (meshes, materials, skins, images, other animations, extensions)
    is kept: the JSON objects are unchanged apart from the appended animation, accessors and buffer
    view, and the binary data of a GLB keeps its bytes, the new data being appended after them. A
    ``.gltf`` copy gets the new data as an extra embedded (``data:``) buffer and keeps its other
    buffers' URIs (so it must be written beside the character when those are external files).

    Args:
        character: the ``.glb``/``.gltf`` character file the rig was read from.
        anim: an :class:`~mocanet_anim.types.Animation` on that character's rig (same joint names).
        out: the output path, same extension kind as ``character``.
        name: the new animation's name (default: the output's stem).

    Raises:
        RigError: the animation's joints are not the character's skin joints.
        FormatError: the output's kind (GLB or JSON glTF) differs from the character's.
    """
    src, out = Path(character), Path(out)
    where = str(src)
    if src.suffix.lower() != out.suffix.lower():
        raise FormatError(f"--embed keeps the character's format: write {src.suffix} (not {out.suffix}) for {src.name}")
    data = src.read_bytes()
    is_glb = src.suffix.lower() == ".glb"
    if is_glb:
        doc, blob = _glb_chunks(data, where)
    else:
        doc, blob = json.loads(data.decode("utf-8")), b""
        external = [
            b.get("uri") for b in doc.get("buffers", []) if b.get("uri") and not str(b["uri"]).startswith("data:")
        ]
        if external and out.resolve().parent != src.resolve().parent:
            raise FormatError(
                f"{where}: its buffers are separate files ({external[0]}); write the --embed copy in the same folder"
            )
    gdoc, _ = fg._load(data, src.parent, where)
    skin = gdoc.skins[0]
    by_name = {}
    for n in skin.joints:
        by_name[gdoc.nodes[n].name or f"joint{n}"] = n
    missing = [j for j in anim.joint_names if j not in by_name]
    if missing:
        raise RigError(f"{where}: the animation's joint '{missing[0]}' is not a joint of the character's skin")
    parent_of = {c: i for i, nd in enumerate(gdoc.nodes) for c in (nd.children or [])}
    root_node = by_name[anim.joint_names[0]]
    above = np.eye(4)
    p = parent_of.get(root_node)
    while p is not None:
        t, q, s = fg._node_trs(gdoc.nodes[p])
        above = trs_matrix(t, q, s) @ above
        p = parent_of.get(p)
    a_t, a_q, a_s = decompose(above)
    scale = float(np.mean(a_s))

    T = anim.num_frames
    times = (np.arange(T) / float(anim.fps)).astype(np.float32)
    root_t = np.asarray(anim.root_translation, dtype=np.float64)
    root_q = np.asarray(anim.rotations[:, 0], dtype=np.float64)
    # undo the fold of the nodes above the skeleton: local = above^-1 . world
    r_a = rot.quat_to_matrix(a_q)
    root_t_local = ((root_t - a_t) @ r_a) / max(scale, 1e-12)
    root_q_local = quat_mul(quat_conj(a_q)[None], root_q)

    pieces: list[bytes] = []
    views: list[dict] = []
    accessors: list[dict] = []
    base_view = len(doc.get("bufferViews", []))
    base_acc = len(doc.get("accessors", []))
    buf_index = 0 if is_glb else len(doc.get("buffers", []))
    offset0 = (len(blob) + 3) & ~3 if is_glb else 0
    cursor = offset0

    def add(arr: np.ndarray, kind: str, minmax: bool = False) -> int:
        nonlocal cursor
        raw = np.ascontiguousarray(arr, dtype="<f4").tobytes()
        views.append({"buffer": buf_index, "byteOffset": cursor, "byteLength": len(raw)})
        acc = {
            "bufferView": base_view + len(views) - 1,
            "componentType": 5126,
            "count": int(arr.shape[0]),
            "type": kind,
        }
        if minmax:
            acc["min"] = [float(arr.min())]
            acc["max"] = [float(arr.max())]
        accessors.append(acc)
        pad = (-len(raw)) % 4
        pieces.append(raw + b"\0" * pad)
        cursor += len(raw) + pad
        return base_acc + len(accessors) - 1

    t_acc = add(times[:, None], "SCALAR", minmax=True)
    samplers, channels = [], []
    for b, jname in enumerate(anim.joint_names):
        q = root_q_local if b == 0 else np.asarray(anim.rotations[:, b], dtype=np.float64)
        q = q / np.linalg.norm(q, axis=-1, keepdims=True)
        out_acc = add(q[:, [1, 2, 3, 0]], "VEC4")
        samplers.append({"input": t_acc, "output": out_acc, "interpolation": "LINEAR"})
        channels.append({"sampler": len(samplers) - 1, "target": {"node": by_name[jname], "path": "rotation"}})
    tr_acc = add(root_t_local, "VEC3")
    samplers.append({"input": t_acc, "output": tr_acc, "interpolation": "LINEAR"})
    channels.append(
        {"sampler": len(samplers) - 1, "target": {"node": by_name[anim.joint_names[0]], "path": "translation"}}
    )

    new_bytes = b"".join(pieces)
    doc.setdefault("bufferViews", []).extend(views)
    doc.setdefault("accessors", []).extend(accessors)
    doc.setdefault("animations", []).append(
        {"name": name or out.stem, "samplers": samplers, "channels": channels, "extras": {"fps": float(anim.fps)}}
    )
    if is_glb:
        body = blob + b"\0" * (offset0 - len(blob)) + new_bytes
        if doc.get("buffers"):
            doc["buffers"][0]["byteLength"] = len(body)
        else:
            doc["buffers"] = [{"byteLength": len(body)}]
        js = json.dumps(doc, separators=(",", ":")).encode("utf-8")
        js += b" " * ((-len(js)) % 4)
        body += b"\0" * ((-len(body)) % 4)
        total = 12 + 8 + len(js) + 8 + len(body)
        outb = struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(js), b"JSON") + js
        outb += struct.pack("<I4s", len(body), b"BIN\0") + body
    else:
        uri = "data:application/octet-stream;base64," + base64.b64encode(new_bytes).decode("ascii")
        doc.setdefault("buffers", []).append({"byteLength": len(new_bytes), "uri": uri})
        outb = json.dumps(doc, indent=2).encode("utf-8")
    return write_files({out: outb}, out)[0]


def embed_usd_layer(character: str | os.PathLike[str], anim, out: str | os.PathLike[str]) -> Path:
    """Write ``anim`` as a USD animation layer for a USD character (``--embed`` with a USD character).

    The layer (``.usda``/``.usdc``/``.usd``) holds a SkelAnimation and ``over``\\ s that bind it to
    the character's Skeleton at its own prim path, in the character stage's units and up axis;
    add it as a sublayer of a stage that holds the character (or of the character file itself) to
    play the animation on it. The character file is not modified.

    Args:
        character: the USD character file the rig was read from.
        anim: an animation on that character's rig.
        out: the layer to write.

    Raises:
        FormatError: ``out`` is not a ``.usda``/``.usdc``/``.usd`` path.
        RigError: the animation's joints are not the Skeleton's.
    """
    from pxr import Sdf, Usd

    src, out = Path(character), Path(out)
    if out.suffix.lower() not in LAYER_EXTENSIONS:
        raise FormatError(
            f"--embed with a USD character writes an animation layer: give a .usda, .usdc or .usd output, not '{out.name}'"
        )
    anim_local = anim
    above = _usd_above(src)
    if above is not None:
        # the rig has the Skeleton prim's placement folded into its root; the layer's samples are skeleton-local
        r_a, s_a, t_a = above
        root_t = ((np.asarray(anim.root_translation) - t_a) @ r_a) / max(s_a, 1e-12)
        rots = np.array(anim.rotations, dtype=np.float64)
        rots[:, 0] = quat_mul(rot.matrix_to_quat(r_a.T)[None], rots[:, 0])
        rest_t = np.array(anim.rest_translations, dtype=np.float64)
        rest_t[1:] /= max(s_a, 1e-12)
        anim_local = Animation(
            joint_names=anim.joint_names,
            parents=anim.parents,
            rest_translations=rest_t,
            rest_rotations=anim.rest_rotations,
            rotations=rots,
            root_translation=root_t,
            fps=anim.fps,
            meta=dict(anim.meta),
        )
    layer = Sdf.Layer.OpenAsAnonymous(str(src))
    if layer is None:
        raise FormatError(f"{src}: not a readable USD file")
    stage = Usd.Stage.Open(layer)
    add_animation_layer(stage, anim_local, out, mode="sublayer", keep_rest_offsets=True, strict=True)
    return out


def embed_fbx(character: str | os.PathLike[str], anim, out: str | os.PathLike[str]) -> Path:
    """Write an FBX of ``anim`` on an FBX character's own skeleton, with the character's skinned meshes.

    The skeleton is the character's (its bone names and rest pose, as :func:`read_character_skeleton`
    reads them: nodes above it folded in), the meshes are the character's skinned meshes in their
    bind pose with their skin weights (read by ufbx; materials and textures are not copied), and the
    file keeps the character's units and up axis. The character file is not modified.

    Raises:
        FormatError: ``out`` is not an ``.fbx`` path, or the character cannot be read.
        RigError: the animation's joints are not the character's bones.
    """
    from mocanet_anim import formats
    from mocanet_anim._fsutil import write_bytes_atomic
    from mocanet_anim.formats.fbx import write_fbx
    from mocanet_anim.formats.fbx_read import read_fbx_meshes

    src, out = Path(character), Path(out)
    if out.suffix.lower() != ".fbx":
        raise FormatError(f"--embed with an FBX character writes an FBX: give a .fbx output, not '{out.name}'")
    skel = formats.read(src)
    missing = [j for j in anim.joint_names if j not in skel.joint_names]
    if missing:
        raise RigError(f"{src}: the animation's joint '{missing[0]}' is not a bone of the character")
    units = "cm" if abs(float(skel.meta.get("meters_per_unit", 1.0)) - 0.01) < 1e-6 else "m"
    meshes = read_fbx_meshes(src, anim.joint_names)
    data = write_fbx(anim, units=units, up_axis=str(skel.meta.get("up_axis", "Y")), meshes=meshes)
    return write_bytes_atomic(out, data)
