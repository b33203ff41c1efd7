"""glTF 2.0 writer and reader (``.gltf`` + ``.bin``, and binary ``.glb``), built with pygltflib.

What is written (glTF's own frame: right-handed, +Y up, metres, the character faces +Z):

* one node per joint, named as in the rig (``mixamorig:Hips`` kept; some viewers strip ``:``),
  carrying the joint's rest translation and rotation (``[x, y, z, w]``); no ``matrix``;
* one skin over those nodes whose inverse bind matrices are the inverse rest world matrices, so
  the bind pose is the rest pose and importers need not guess it;
* unless ``mesh=False``, a ``Body`` mesh node at the scene root: one capsule per bone, rigidly
  skinned (``JOINTS_0``/``WEIGHTS_0``), so a viewer shows a character;
* one animation: a LINEAR rotation channel per animated joint and a LINEAR translation channel for
  the root, keyed at ``frame / fps`` seconds, quaternion signs made continuous, every accessor of
  the animation with ``min``/``max``; the source fps is kept in the animation's ``extras``
  (``{"fps": ...}``).

Floats are stored as float32. Output depends only on the input (byte-identical re-runs).
"""

from __future__ import annotations

import base64
import json
import re
import stat
import struct
import urllib.parse
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
import pygltflib as g

from mocanet_anim._version import __version__
from mocanet_anim.errors import FormatError
from mocanet_anim.formats._gltf_doc import document as _document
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
from mocanet_anim.timeseries import interp_times
from mocanet_anim.types import Animation

GENERATOR = f"mocanet-anim {__version__}"
_FLOAT = 5126
_UBYTE, _USHORT, _UINT = 5121, 5123, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_DTYPES = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}


class _BinaryBuilder:
    """Collects buffer views and accessors into one little-endian binary buffer."""

    def __init__(self) -> None:
        self.chunks: list[bytes] = []
        self.size = 0
        self.views: list[g.BufferView] = []
        self.accessors: list[g.Accessor] = []

    def add(
        self,
        array: np.ndarray,
        kind: str,
        component: int,
        target: int | None = None,
        bounds: bool = False,
    ) -> int:
        dtype = _DTYPES[component]
        arr = np.ascontiguousarray(array, dtype=np.dtype(dtype).newbyteorder("<"))
        count = arr.shape[0]
        data = arr.tobytes()
        pad = (-self.size) % 4
        if pad:
            self.chunks.append(b"\0" * pad)
            self.size += pad
        self.views.append(g.BufferView(buffer=0, byteOffset=self.size, byteLength=len(data), target=target))
        self.chunks.append(data)
        self.size += len(data)
        acc = g.Accessor(bufferView=len(self.views) - 1, componentType=component, count=count, type=kind)
        if bounds:
            flat = arr.reshape(count, -1)
            if component == _FLOAT:
                acc.min = [float(x) for x in flat.min(axis=0)]
                acc.max = [float(x) for x in flat.max(axis=0)]
            else:
                acc.min = [int(x) for x in flat.min(axis=0)]
                acc.max = [int(x) for x in flat.max(axis=0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1

    def blob(self) -> bytes:
        data = b"".join(self.chunks)
        return data + b"\0" * ((-len(data)) % 4)


def _check_options(units: str | None, up_axis: str | None) -> None:
    if units not in (None, "m"):
        raise FormatError(f"glTF is always in metres; --units {units} applies to BVH, USD and FBX only")
    if up_axis not in (None, "Y", "y"):
        raise FormatError(f"glTF is always +Y up; --up-axis {up_axis} applies to USD and FBX only")


def _build(anim: Animation, mesh: bool, buffer_uri: str | None) -> tuple[g.GLTF2, bytes]:
    anim.validate()
    num_bones = anim.num_bones
    builder = _BinaryBuilder()
    children: list[list[int]] = [[] for _ in range(num_bones)]
    for b, p in enumerate(anim.parents.tolist()):
        if p >= 0:
            children[p].append(b)
    rest_rot = quat_normalize(anim.rest_rotations)
    nodes = []
    for b, name in enumerate(anim.joint_names):
        w, x, y, z = (float(v) for v in rest_rot[b])
        nodes.append(
            g.Node(
                name=name,
                translation=[float(v) for v in anim.rest_translations[b]],
                rotation=[x, y, z, w],
                children=children[b] or [],
            )
        )

    # the skin is written even without a mesh, so importers build an armature from the joints
    ibm = np.linalg.inv(world_matrices(anim, rest=True))  # (B, 4, 4), column-vector convention
    ibm_acc = builder.add(np.transpose(ibm, (0, 2, 1)).reshape(num_bones, 16), "MAT4", _FLOAT)  # column-major
    skins = [g.Skin(name="Skeleton", joints=list(range(num_bones)), inverseBindMatrices=ibm_acc, skeleton=0)]
    scene_nodes = [0]
    meshes: list[g.Mesh] = []
    body = body_mesh(anim) if mesh else None
    if body is not None:
        small = num_bones <= 256
        joints4 = np.zeros((body.num_vertices, 4), dtype=np.uint8 if small else np.uint16)
        joints4[:, 0] = body.joints
        weights4 = np.zeros((body.num_vertices, 4), dtype=np.float32)
        weights4[:, 0] = 1.0  # rigid: one joint per vertex
        pos = builder.add(body.positions, "VEC3", _FLOAT, _ARRAY_BUFFER, bounds=True)
        nrm = builder.add(body.normals, "VEC3", _FLOAT, _ARRAY_BUFFER)
        jnt = builder.add(joints4, "VEC4", _UBYTE if small else _USHORT, _ARRAY_BUFFER)
        wgt = builder.add(weights4, "VEC4", _FLOAT, _ARRAY_BUFFER)
        idx = builder.add(body.indices, "SCALAR", _UINT, _ELEMENT_ARRAY_BUFFER)
        attrs = g.Attributes(POSITION=pos, NORMAL=nrm, JOINTS_0=jnt, WEIGHTS_0=wgt)
        meshes.append(g.Mesh(name="Body", primitives=[g.Primitive(attributes=attrs, indices=idx, mode=4)]))
        # at the scene root, not under the skeleton: a skinned mesh's own transform is ignored
        nodes.append(g.Node(name="Body", mesh=0, skin=0))
        scene_nodes.append(len(nodes) - 1)

    times = (np.arange(anim.num_frames, dtype=np.float64) / anim.fps).astype(np.float32)
    time_acc = builder.add(times, "SCALAR", _FLOAT, bounds=True)
    moving = animated_joints(anim)
    rots = quat_continuous(quat_normalize(anim.rotations[:, moving]))  # (T, M, 4) wxyz
    samplers: list[g.AnimationSampler] = []
    channels: list[g.AnimationChannel] = []
    for m, b in enumerate(moving):
        xyzw = rots[:, m][:, [1, 2, 3, 0]].astype(np.float32)
        xyzw /= np.linalg.norm(xyzw, axis=-1, keepdims=True)
        out = builder.add(xyzw, "VEC4", _FLOAT, bounds=True)
        samplers.append(g.AnimationSampler(input=time_acc, output=out, interpolation="LINEAR"))
        channels.append(
            g.AnimationChannel(sampler=len(samplers) - 1, target=g.AnimationChannelTarget(node=b, path="rotation"))
        )
    out = builder.add(anim.root_translation.astype(np.float32), "VEC3", _FLOAT, bounds=True)
    samplers.append(g.AnimationSampler(input=time_acc, output=out, interpolation="LINEAR"))
    channels.append(
        g.AnimationChannel(sampler=len(samplers) - 1, target=g.AnimationChannelTarget(node=0, path="translation"))
    )
    clip_name = str(anim.meta.get("name") or "Take")
    animation = g.Animation(name=clip_name, samplers=samplers, channels=channels, extras={"fps": float(anim.fps)})

    blob = builder.blob()
    gltf = g.GLTF2(
        asset=g.Asset(version="2.0", generator=GENERATOR),
        scene=0,
        scenes=[g.Scene(name="Scene", nodes=scene_nodes)],
        nodes=nodes,
        meshes=meshes,
        skins=skins,
        animations=[animation],
        accessors=builder.accessors,
        bufferViews=builder.views,
        buffers=[g.Buffer(byteLength=len(blob), uri=buffer_uri)],
    )
    return gltf, blob


def _json_bytes(gltf: g.GLTF2) -> bytes:
    text = gltf.to_json(allow_nan=False, separators=(",", ":"))
    return text.encode("utf-8")


def write_glb(
    anim: Animation, *, mesh: bool = True, units: str | None = None, up_axis: str | None = None, **_: Any
) -> bytes:
    """Serialise ``anim`` as a binary glTF (``.glb``).

    Args:
        anim: the animation (metres, Y up).
        mesh: include the capsule body mesh.
        units: only ``"m"`` (or ``None``) is accepted: glTF is always metres.
        up_axis: only ``"Y"`` (or ``None``) is accepted: glTF is always +Y up.

    Returns:
        The file's bytes.
    """
    _check_options(units, up_axis)
    gltf, blob = _build(anim, mesh, buffer_uri=None)
    js = _json_bytes(gltf)
    js += b" " * ((-len(js)) % 4)
    total = 12 + 8 + len(js) + 8 + len(blob)
    return b"".join(
        [
            struct.pack("<4sII", b"glTF", 2, total),
            struct.pack("<I4s", len(js), b"JSON"),
            js,
            struct.pack("<I4s", len(blob), b"BIN\0"),
            blob,
        ]
    )


def write_gltf(
    anim: Animation,
    *,
    bin_name: str = "scene.bin",
    mesh: bool = True,
    units: str | None = None,
    up_axis: str | None = None,
    **_: Any,
) -> dict[str, bytes]:
    """Serialise ``anim`` as a JSON ``.gltf`` and its external ``.bin`` buffer.

    Args:
        anim: the animation (metres, Y up).
        bin_name: file name of the buffer, referenced from the JSON (beside the ``.gltf``).
        mesh: include the capsule body mesh.
        units: only ``"m"`` (or ``None``).
        up_axis: only ``"Y"`` (or ``None``).

    Returns:
        ``{"gltf": json bytes, "bin": buffer bytes}``.
    """
    _check_options(units, up_axis)
    gltf, blob = _build(anim, mesh, buffer_uri=bin_name)
    return {"gltf": _json_bytes(gltf) + b"\n", "bin": blob}


# --------------------------------------------------------------------------------------------
# reader


#: The largest buffer a glTF file may declare (and an external buffer file may be), in bytes.
MAX_BUFFER_BYTES = 1 << 30


def _inside(base_dir: Path, uri: str, where: str, what: str) -> Path:
    """The file an external ``uri`` names, checked to lie inside ``base_dir`` (the glTF's folder).

    Refused: a URI with a scheme (``file:``, ``http:``), an absolute path, a ``..`` that leaves the
    folder, a symbolic link pointing out of it.
    """
    text = urllib.parse.unquote(uri)
    rel = PurePosixPath(text.replace("\\", "/"))
    scheme = re.match(r"^[A-Za-z][A-Za-z0-9+.-]*:", text)
    if scheme or rel.is_absolute() or ".." in rel.parts or "\0" in text:
        raise FormatError(
            f"{where}: {what} refers to '{_short(uri)}', outside the file's folder; "
            "external files must sit beside the .gltf (a relative name, no '..')"
        )
    file = base_dir / Path(*rel.parts)
    try:
        real, folder = file.resolve(), base_dir.resolve()
    except (OSError, RuntimeError):
        raise FormatError(f"{where}: {what} refers to '{_short(uri)}', which cannot be resolved") from None
    if not real.is_relative_to(folder):
        raise FormatError(f"{where}: {what} refers to '{_short(uri)}', a link out of the file's folder")
    return file


def _short(text: str, n: int = 60) -> str:
    text = text.encode("ascii", "backslashreplace").decode("ascii")
    return text if len(text) <= n else text[: n - 3] + "..."


def _read_external(base_dir: Path, uri: str, byte_length: int | None, where: str, what: str) -> bytes:
    """The first ``byte_length`` bytes of an external buffer file (regular file inside the folder)."""
    file = _inside(base_dir, uri, where, what)
    try:
        st = file.stat()
    except OSError:
        raise FormatError(f"{where}: its {what} file '{_short(uri)}' is missing; keep it beside the .gltf") from None
    if not stat.S_ISREG(st.st_mode):
        raise FormatError(f"{where}: its {what} file '{_short(uri)}' is not a regular file")
    want = int(byte_length or 0)
    if st.st_size < want:
        raise FormatError(f"{where}: {what} is shorter than declared ({st.st_size} < {want} bytes)")
    try:
        with open(file, "rb") as fh:
            return fh.read(want)
    except OSError as exc:
        raise FormatError(f"{where}: its {what} file '{_short(uri)}' cannot be read ({exc.strerror or exc})") from None


def _load(data: bytes, base_dir: Path | None, where: str) -> tuple[g.GLTF2, list[bytes]]:
    """Parse glTF JSON or GLB bytes; return the document and the bytes of each buffer."""
    blob = None
    if data[:4] == b"glTF":
        if len(data) < 20:
            raise FormatError(f"{where}: truncated GLB file (no header); re-export it")
        magic, version, total = struct.unpack_from("<4sII", data, 0)
        if version != 2:
            raise FormatError(f"{where}: GLB version {version}; only glTF 2.0 is supported")
        if total > len(data):
            raise FormatError(f"{where}: truncated GLB file ({len(data)} of {total} bytes); re-export it")
        jlen, jtype = struct.unpack_from("<I4s", data, 12)
        if jtype != b"JSON" or 20 + jlen > len(data):
            raise FormatError(f"{where}: corrupt GLB file (bad JSON chunk); re-export it")
        text = data[20 : 20 + jlen]
        off = 20 + jlen
        if off + 8 <= len(data):
            blen, btype = struct.unpack_from("<I4s", data, off)
            if btype == b"BIN\0":
                if off + 8 + blen > len(data):
                    raise FormatError(f"{where}: truncated GLB file (binary chunk cut short); re-export it")
                blob = data[off + 8 : off + 8 + blen]
    else:
        text = data
    try:
        doc = json.loads(text.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FormatError(
            f"{where}: not a glTF file (its JSON cannot be parsed: {exc.msg if hasattr(exc, 'msg') else exc})"
        ) from None
    if not isinstance(doc, dict) or "asset" not in doc:
        raise FormatError(f"{where}: not a glTF file (no 'asset' object)")
    version = str(doc.get("asset", {}).get("version", ""))
    if not version.startswith("2."):
        raise FormatError(f"{where}: glTF version {version or 'unknown'}; only glTF 2.0 is supported")
    try:
        gltf = _document(doc)
    except Exception as exc:  # noqa: BLE001 - pygltflib raises many kinds on bad documents
        raise FormatError(f"{where}: malformed glTF document ({type(exc).__name__}: {exc})") from None
    for what, items in (("buffer", gltf.buffers or []), ("image", gltf.images or [])):
        for i, item in enumerate(items):
            if getattr(item, "uri", None) is not None and not isinstance(item.uri, str):
                raise FormatError(f"{where}: {what} {i} has a 'uri' that is not a string")
    for i, img in enumerate(gltf.images or []):
        if img.uri and not img.uri.startswith("data:"):
            _inside(base_dir or Path("."), img.uri, where, f"image {i}")
    buffers = []
    for i, buf in enumerate(gltf.buffers):
        if buf.byteLength is not None and (
            not isinstance(buf.byteLength, int) or not (0 <= buf.byteLength <= MAX_BUFFER_BYTES)
        ):
            raise FormatError(
                f"{where}: buffer {i} declares {buf.byteLength} bytes, outside 0..{MAX_BUFFER_BYTES} (1 GiB)"
            )
        if buf.uri is None:
            if blob is None:
                raise FormatError(f"{where}: buffer {i} has no data (GLB binary chunk missing)")
            buffers.append(blob)
        elif buf.uri.startswith("data:"):
            try:
                buffers.append(base64.b64decode(buf.uri.split(",", 1)[1]))
            except (IndexError, ValueError):
                raise FormatError(f"{where}: buffer {i} has a malformed data URI") from None
        else:
            if base_dir is None:
                raise FormatError(f"{where}: buffer {i} refers to external file '{buf.uri}' but no folder is known")
            buffers.append(_read_external(base_dir, buf.uri, buf.byteLength, where, f"buffer {i}"))
        if len(buffers[-1]) < (buf.byteLength or 0):
            raise FormatError(
                f"{where}: buffer {i} is shorter than declared ({len(buffers[-1])} < {buf.byteLength} bytes)"
            )
    return gltf, buffers


def _accessor(gltf: g.GLTF2, buffers: list[bytes], index: int, where: str) -> np.ndarray:
    """Read accessor ``index`` as a float64 ``(count, components)`` array (normalised ints scaled)."""
    try:
        acc = gltf.accessors[index]
    except (IndexError, TypeError):
        raise FormatError(f"{where}: accessor {index} does not exist") from None
    ncomp = _COMPONENTS.get(acc.type)
    dtype = _DTYPES.get(acc.componentType)
    if ncomp is None or dtype is None:
        raise FormatError(f"{where}: accessor {index} has an unknown type {acc.type}/{acc.componentType}")
    if acc.sparse is not None:
        raise FormatError(f"{where}: accessor {index} is sparse, which this reader does not support")
    if acc.bufferView is None:
        return np.zeros((acc.count, ncomp))
    view = gltf.bufferViews[acc.bufferView]
    data = buffers[view.buffer]
    itemsize = np.dtype(dtype).itemsize
    elem = itemsize * ncomp
    stride = view.byteStride or elem
    start = (view.byteOffset or 0) + (acc.byteOffset or 0)
    need = start + stride * (acc.count - 1) + elem if acc.count else start
    if need > len(data) or need > (view.byteOffset or 0) + view.byteLength:
        raise FormatError(f"{where}: accessor {index} reaches past the end of its buffer (file truncated?)")
    raw = np.frombuffer(data, dtype=np.uint8, count=need - start, offset=start)
    if stride == elem:
        arr = raw[: elem * acc.count].view(np.dtype(dtype).newbyteorder("<")).reshape(acc.count, ncomp)
    else:
        rows = np.lib.stride_tricks.as_strided(raw, shape=(acc.count, elem), strides=(stride, 1))
        arr = np.ascontiguousarray(rows).view(np.dtype(dtype).newbyteorder("<")).reshape(acc.count, ncomp)
    out = arr.astype(np.float64)
    if acc.normalized and acc.componentType != _FLOAT:
        out /= float(np.iinfo(dtype).max)
        out = np.maximum(out, -1.0)
    return out


#: Node translations, rotations, scales and matrix entries must lie within +-MAX_VALUE.
MAX_VALUE = 1e6


def _node_trs(node: g.Node) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    for what, values in (
        ("matrix", node.matrix),
        ("translation", node.translation),
        ("rotation", node.rotation),
        ("scale", node.scale),
    ):
        if values is not None:
            arr = np.asarray(values, dtype=np.float64)
            if not np.all(np.isfinite(arr)) or np.any(np.abs(arr) > MAX_VALUE):
                raise FormatError(
                    f"node '{node.name}': its {what} holds a value that is not finite or beyond +-{MAX_VALUE:g}"
                )
    if node.matrix is not None:
        m = np.asarray(node.matrix, dtype=np.float64).reshape(4, 4).T  # column-major in the file
        return decompose(m)
    t = np.asarray(node.translation if node.translation is not None else [0.0, 0.0, 0.0], dtype=np.float64)
    x, y, z, w = node.rotation if node.rotation is not None else [0.0, 0.0, 0.0, 1.0]
    s = np.asarray(node.scale if node.scale is not None else [1.0, 1.0, 1.0], dtype=np.float64)
    return t, quat_normalize(np.array([w, x, y, z], dtype=np.float64)), s


def _resample(times: np.ndarray, values: np.ndarray, grid: np.ndarray, interpolation: str, quat: bool) -> np.ndarray:
    if interpolation == "CUBICSPLINE":
        values = values.reshape(len(times), 3, -1)[:, 1]  # keep the key values, drop the tangents
    if len(times) == len(grid) and np.allclose(times, grid, atol=1e-6):
        out = values.copy()
    elif interpolation == "STEP":
        idx = np.clip(np.searchsorted(times, grid + 1e-6, side="right") - 1, 0, len(times) - 1)
        out = values[idx]
    else:
        if quat:
            values = quat_continuous(values)
        out = interp_times(grid, times, values)
    if quat:
        out = out / np.linalg.norm(out, axis=-1, keepdims=True)
    return out


def read_gltf(data: bytes, *, base_dir: str | Path | None = None, where: str = "glTF file") -> Animation:
    """Read the first skin and first animation of a glTF/GLB into an :class:`Animation`.

    The skeleton is the first skin's joints (in the skin's order when parents come first, else depth first); nodes above the skeleton's
    root are folded into the root's transform. Joints without a channel keep their node TRS.
    Frames are the keys of the longest sampler (others resampled onto them); fps is read from the
    animation's ``extras.fps`` when present, otherwise from the key spacing.

    Args:
        data: the ``.glb`` bytes or the ``.gltf`` JSON bytes.
        base_dir: the folder of a ``.gltf`` file, for its external buffers.
        where: the file's name, for messages.

    Raises:
        FormatError: the bytes are not a readable glTF 2.0 file with a skin.
    """
    gltf, buffers = _load(data, Path(base_dir) if base_dir is not None else None, where)
    try:
        return _to_animation(gltf, buffers, where)
    except FormatError as exc:
        if not str(exc).startswith(where):
            raise FormatError(f"{where}: {exc}") from None
        raise
    except (IndexError, KeyError, TypeError, ValueError, AttributeError) as exc:
        raise FormatError(f"{where}: malformed glTF document ({type(exc).__name__}: {exc})") from None


def _to_animation(gltf: g.GLTF2, buffers: list[bytes], where: str) -> Animation:
    if not gltf.skins:
        raise FormatError(f"{where}: the glTF file has no skin, so no skeleton to read")
    skin_joints = list(gltf.skins[0].joints)
    if not skin_joints:
        raise FormatError(f"{where}: the glTF file's skin has no joints")
    parent_of: dict[int, int] = {}
    for i, node in enumerate(gltf.nodes):
        for c in node.children or []:
            parent_of[c] = i
    joint_set = set(skin_joints)

    def joint_parent(n: int) -> int | None:
        p = parent_of.get(n)
        while p is not None and p not in joint_set:
            p = parent_of.get(p)
        return p

    roots = [j for j in skin_joints if joint_parent(j) is None]
    if len(roots) != 1:
        raise FormatError(f"{where}: the skin has {len(roots)} root joints; one skeleton root is needed")
    order: list[int] = []
    kids: dict[int, list[int]] = {j: [] for j in skin_joints}
    for j in skin_joints:
        p = joint_parent(j)
        if p is not None:
            kids[p].append(j)
    position = {j: i for i, j in enumerate(skin_joints)}
    if skin_joints[0] == roots[0] and all(position[joint_parent(j)] < position[j] for j in skin_joints[1:]):
        order = list(skin_joints)  # already parents first: keep the file's order
    else:
        stack = [roots[0]]
        while stack:
            j = stack.pop()
            order.append(j)
            stack.extend(reversed(kids[j]))
    index = {n: i for i, n in enumerate(order)}
    names = []
    for n in order:
        name = gltf.nodes[n].name or f"joint{n}"
        names.append(name if name not in names else f"{name}.{n}")
    parents = np.array([-1] + [index[joint_parent(n)] for n in order[1:]], dtype=np.int64)
    trs = [_node_trs(gltf.nodes[n]) for n in order]
    rest_t = np.array([t for t, _, _ in trs])
    rest_q = np.array([q for _, q, _ in trs])

    # fold non-joint ancestors (e.g. an "Armature" node) into the root
    above = np.eye(4)
    p = parent_of.get(roots[0])
    while p is not None:
        t, q, s = _node_trs(gltf.nodes[p])
        above = trs_matrix(t, q, s) @ above
        p = parent_of.get(p)
    a_t, a_q, a_s = decompose(above)
    scale = float(np.mean(a_s))

    anim_doc = gltf.animations[0] if gltf.animations else None
    track: dict[tuple[int, str], tuple[np.ndarray, np.ndarray, str]] = {}
    grid = np.zeros(1)
    fps = None
    if anim_doc is not None:
        for ch in anim_doc.channels:
            if ch.target is None or ch.target.node not in index or ch.target.path not in ("rotation", "translation"):
                continue
            smp = anim_doc.samplers[ch.sampler]
            times = _accessor(gltf, buffers, smp.input, where)[:, 0]
            values = _accessor(gltf, buffers, smp.output, where)
            track[(index[ch.target.node], ch.target.path)] = (times, values, smp.interpolation or "LINEAR")
            if len(times) > len(grid):
                grid = times
        extras = anim_doc.extras or {}
        if isinstance(extras, dict) and isinstance(extras.get("fps"), (int, float)) and extras["fps"] > 0:
            fps = float(extras["fps"])
    if fps is None:
        fps = float(round((len(grid) - 1) / (grid[-1] - grid[0]), 3)) if len(grid) > 1 and grid[-1] > grid[0] else 30.0
    num_frames = len(grid)
    rotations = np.broadcast_to(rest_q, (num_frames,) + rest_q.shape).copy()
    root_t = np.broadcast_to(rest_t[0], (num_frames, 3)).copy()
    for (b, path), (times, values, interp) in track.items():
        if path == "rotation":
            q = _resample(times, values, grid, interp, quat=True)[:, [3, 0, 1, 2]]
            rotations[:, b] = q
        elif b == 0:
            root_t = _resample(times, values, grid, interp, quat=False)
    if not np.allclose(above, np.eye(4), atol=1e-9):
        root_t = (np.einsum("ij,tj->ti", above[:3, :3], root_t)) + a_t
        rotations[:, 0] = quat_mul(a_q, rotations[:, 0])
        rest_t = rest_t.copy()
        rest_t[0] = above[:3, :3] @ rest_t[0] + a_t
        rest_q = rest_q.copy()
        rest_q[0] = quat_mul(a_q, rest_q[0])
        rest_t[1:] *= scale  # the root's own translation already went through the scale above
    anim = Animation(
        joint_names=tuple(names),
        parents=parents,
        rest_translations=rest_t,
        rest_rotations=rest_q,
        rotations=rotations,
        root_translation=root_t,
        fps=fps,
        meta={"format": "glTF", "name": (anim_doc.name if anim_doc is not None else None)},
    )
    return anim.validate(where)
