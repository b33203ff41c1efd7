"""FBX writer (binary FBX 7.4, written with numpy) and the entry point of the FBX reader.

Why hand-written: no maintained Python FBX writer exists on PyPI (``ufbx`` and ``pufbx`` only
read; Autodesk's FBX SDK Python bindings are not on PyPI and cannot be installed here), so the
binary container is encoded in :mod:`mocanet_anim.formats._fbx_binary` and the scene is built
here. Reading goes through PyPI ``ufbx`` (:mod:`mocanet_anim.formats.fbx_read`).

What is written (the objects and connections the FBX SDK, Blender, ufbx and Assimp expect):

* ``FBXHeaderExtension``, a fixed ``FileId`` / ``CreationTime`` (no clock: identical bytes on every
  run), ``GlobalSettings`` with ``UpAxis``/``FrontAxis``/``CoordAxis`` (and signs),
  ``UnitScaleFactor`` (centimetres per file unit: 100 for ``m``, 1 for ``cm``), ``TimeMode`` /
  ``CustomFrameRate`` (the animation's fps) and the time span;
* one ``LimbNode`` ``Model`` (with its ``NodeAttribute``) per joint, named as in the rig, parented as
  in the rig, carrying the joint's rest local transform (``Lcl Translation`` / ``Lcl Rotation`` as
  XYZ Euler degrees, rotation order ``eEulerXYZ``: R = Rz · Ry · Rx);
* a ``BindPose`` with every joint's rest world matrix (the bind pose is the rest pose);
* unless ``mesh=False``, a ``Body`` mesh (the capsule body of :mod:`mocanet_anim.formats._mesh`,
  with per-vertex normals and one grey Lambert material) skinned by a ``Skin`` deformer with one ``Cluster`` per bone that has
  vertices (``TransformLink`` = the bone's rest world matrix);
* one ``AnimationStack`` ``"Take"`` (its name is the clip's ``meta["name"]`` when set) with one
  ``AnimationLayer`` holding an ``R`` curve node (three Euler curves) for every joint that moves and
  a ``T`` curve node for the root, keyed at every frame (KTime = frame / fps · 46186158000),
  Euler angles unwrapped frame to frame so interpolated keys do not spin.

Frame and units: the toolkit's frame (Y up, metres, facing +Z) is turned into the file's at this
edge only. ``up_axis="Y"`` keeps the axes (FBX's Y-up right-handed system, front +Z);
``up_axis="Z"`` turns the character +90° about X (Z up, facing -Y: Blender's and Unreal's
convention once their importers convert); lengths are multiplied by 100 for ``units="cm"``. The
turn is folded into the root joint, so only the root's rest and animated transforms change.
Large arrays are zlib-compressed (level 1), apart from the key values (float curves that zlib
shrinks by only ~10 %, at a third of the writer's time).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from mocanet_anim._version import __version__
from mocanet_anim.errors import FormatError
from mocanet_anim.formats import _fbx_binary as fb
from mocanet_anim.formats._fbx_binary import I64, Node, name_class
from mocanet_anim.formats._math import (
    animated_joints,
    quat_continuous,
    quat_mul,
    quat_normalize,
    quat_to_matrix,
    world_matrices,
)
from mocanet_anim.formats._mesh import body_mesh
from mocanet_anim.types import Animation

__all__ = ["write_fbx", "read_fbx", "FBX_KTIME", "to_euler_xyz", "SkinnedMesh", "capsule_mesh"]

#: FBX 7.x time units per second.
FBX_KTIME = 46186158000
CREATOR = f"mocanet-anim {__version__}"
_Y_TO_Z = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
_Y_TO_Z_QUAT = np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0])
#: (axis, sign) of (up, front, coord) per up axis, as FBX's GlobalSettings spell them
_AXES = {"Y": ((1, 1), (2, 1), (0, 1)), "Z": ((2, 1), (1, -1), (0, 1))}
#: FBX TimeMode enum values of the standard frame rates (14 = custom, given by CustomFrameRate)
_TIME_MODES = (
    (120.0, 1),
    (100.0, 2),
    (60.0, 3),
    (50.0, 4),
    (48.0, 5),
    (30.0, 6),
    (30.0 / 1.001, 9),
    (25.0, 10),
    (24.0, 11),
    (24.0 / 1.001, 13),
    (96.0, 15),
    (72.0, 16),
    (60.0 / 1.001, 17),
    (120.0 / 1.001, 18),
)
#: key attribute flags and data of linear keys (the values Blender's exporter writes)
_KEY_FLAGS = np.array([(1 << 2) | (1 << 8) | (1 << 13) | (1 << 14)], dtype=np.int32)
_KEY_DATA = np.array([0.0, 0.0, 9.419963346924634e-30, 0.0], dtype=np.float32)
_UNITS = {"m": 100.0, "cm": 1.0}  # centimetres per file unit


def to_euler_xyz(r: np.ndarray) -> np.ndarray:
    """FBX ``eEulerXYZ`` angles in degrees ``(..., 3)`` of rotation matrices ``(..., 3, 3)``: R = Rz(z) Ry(y) Rx(x)."""
    r = np.asarray(r, dtype=np.float64)
    cy = np.hypot(r[..., 0, 0], r[..., 1, 0])
    regular = cy > 1e-9
    x = np.where(regular, np.arctan2(r[..., 2, 1], r[..., 2, 2]), np.arctan2(-r[..., 1, 2], r[..., 1, 1]))
    y = np.arctan2(-r[..., 2, 0], cy)
    z = np.where(regular, np.arctan2(r[..., 1, 0], r[..., 0, 0]), 0.0)
    return np.degrees(np.stack([x, y, z], axis=-1))


def _fbx_matrix(m: np.ndarray) -> np.ndarray:
    """Column-vector 4x4 -> FBX's 16 doubles (translation at 12..14)."""
    return np.ascontiguousarray(np.asarray(m, dtype=np.float64).T).reshape(16)


def _p(name: str, type1: str, type2: str, flags: str, *values: Any) -> tuple:
    return (name, type1, type2, flags) + values


def _props70(parent: Node, props: list[tuple]) -> None:
    p70 = parent.add("Properties70")
    for entry in props:
        p70.add("P", *entry)


def _file_animation(anim: Animation, units: str, up_axis: str) -> Animation:
    """``anim`` in the file's frame: lengths scaled, the axis turn folded into the root."""
    k = 100.0 if units == "cm" else 1.0  # file units per metre
    turn = _Y_TO_Z if up_axis == "Z" else np.eye(3)
    turn_q = _Y_TO_Z_QUAT if up_axis == "Z" else np.array([1.0, 0.0, 0.0, 0.0])
    rest_t = np.asarray(anim.rest_translations, dtype=np.float64) * k
    rest_t[0] = turn @ rest_t[0]
    rest_q = quat_normalize(anim.rest_rotations).copy()
    rest_q[0] = quat_mul(turn_q, rest_q[0])
    rots = quat_normalize(anim.rotations).copy()
    rots[:, 0] = quat_mul(turn_q[None], rots[:, 0])
    root = (np.asarray(anim.root_translation, dtype=np.float64) * k) @ turn.T
    return Animation(anim.joint_names, anim.parents, rest_t, rest_q, rots, root, anim.fps, meta=dict(anim.meta))


class _Ids:
    """Deterministic object ids: consecutive int64s from a fixed base (0 is the scene root)."""

    def __init__(self) -> None:
        self.next = 1_000_000

    def __call__(self) -> I64:
        self.next += 1
        return I64(self.next)


def _global_settings(units: str, up_axis: str, fps: float, stop: int) -> Node:
    (up, up_s), (front, front_s), (coord, coord_s) = _AXES[up_axis]
    scale = _UNITS[units]
    mode = next((m for f, m in _TIME_MODES if abs(f - fps) < 1e-6), 14)
    gs = Node("GlobalSettings")
    gs.add("Version", 1000)
    _props70(
        gs,
        [
            _p("UpAxis", "int", "Integer", "", up),
            _p("UpAxisSign", "int", "Integer", "", up_s),
            _p("FrontAxis", "int", "Integer", "", front),
            _p("FrontAxisSign", "int", "Integer", "", front_s),
            _p("CoordAxis", "int", "Integer", "", coord),
            _p("CoordAxisSign", "int", "Integer", "", coord_s),
            _p("OriginalUpAxis", "int", "Integer", "", up),
            _p("OriginalUpAxisSign", "int", "Integer", "", up_s),
            _p("UnitScaleFactor", "double", "Number", "", scale),
            _p("OriginalUnitScaleFactor", "double", "Number", "", scale),
            _p("AmbientColor", "ColorRGB", "Color", "", 0.0, 0.0, 0.0),
            _p("DefaultCamera", "KString", "", "", "Producer Perspective"),
            _p("TimeMode", "enum", "", "", mode),
            _p("TimeProtocol", "enum", "", "", 2),
            _p("SnapOnFrameMode", "enum", "", "", 0),
            _p("TimeSpanStart", "KTime", "Time", "", I64(0)),
            _p("TimeSpanStop", "KTime", "Time", "", I64(stop)),
            _p("CustomFrameRate", "double", "Number", "", float(fps)),
            _p("CurrentTimeMarker", "int", "Integer", "", -1),
        ],
    )
    return gs


def _header() -> list[Node]:
    ext = Node("FBXHeaderExtension")
    ext.add("FBXHeaderVersion", 1003)
    ext.add("FBXVersion", fb.VERSION)
    ext.add("EncryptionType", 0)
    ts = ext.add("CreationTimeStamp")
    for key, value in (
        ("Version", 1000),
        ("Year", 1970),
        ("Month", 1),
        ("Day", 1),
        ("Hour", 10),
        ("Minute", 0),
        ("Second", 0),
        ("Millisecond", 0),
    ):
        ts.add(key, value)
    ext.add("Creator", CREATOR)
    return [
        ext,
        Node("FileId", [fb.Raw(fb.FILE_ID)]),
        Node("CreationTime", [fb.CREATION_TIME]),
        Node("Creator", [CREATOR]),
    ]


def _model(objects: Node, mid: I64, name: str, kind: str, t: np.ndarray, euler: np.ndarray) -> None:
    model = objects.add("Model", mid, name_class(name, "Model"), kind)
    model.add("Version", 232)
    _props70(
        model,
        [
            _p("RotationActive", "bool", "", "", 1),
            _p("InheritType", "enum", "", "", 1),
            _p("ScalingMax", "Vector3D", "Vector", "", 0.0, 0.0, 0.0),
            _p("DefaultAttributeIndex", "int", "Integer", "", 0),
            _p("Lcl Translation", "Lcl Translation", "", "A", *(float(v) for v in t)),
            _p("Lcl Rotation", "Lcl Rotation", "", "A", *(float(v) for v in euler)),
            _p("Lcl Scaling", "Lcl Scaling", "", "A", 1.0, 1.0, 1.0),
        ],
    )
    model.add("Shading", True)
    model.add("Culling", "CullingOff")


@dataclass
class SkinnedMesh:
    """A mesh to write, bound to the skeleton in its rest pose.

    Attributes:
        name: the mesh's name.
        positions: ``(V, 3)`` rest-pose world positions, metres, the toolkit's frame (Y up).
        polygons: flat ``int32`` vertex indices, the last corner of each polygon stored as
            ``-(index) - 1`` (FBX's ``PolygonVertexIndex``).
        normals: ``(V, 3)`` per-vertex unit normals, or ``None``.
        weights: ``{joint index: (vertex indices int32, weights float64)}``.
    """

    name: str
    positions: np.ndarray
    polygons: np.ndarray
    normals: np.ndarray | None
    weights: dict[int, tuple[np.ndarray, np.ndarray]]


def capsule_mesh(body) -> SkinnedMesh:
    """The capsule body of :mod:`mocanet_anim.formats._mesh` as a :class:`SkinnedMesh`."""
    tri = body.indices.astype(np.int32).reshape(-1, 3).copy()
    tri[:, 2] = -tri[:, 2] - 1
    weights = {}
    for b in np.unique(body.joints).tolist():
        verts = np.flatnonzero(body.joints == b).astype(np.int32)
        weights[int(b)] = (verts, np.ones(len(verts), dtype=np.float64))
    return SkinnedMesh(
        "Body", body.positions.astype(np.float64), tri.reshape(-1), body.normals.astype(np.float64), weights
    )


def _write_mesh(
    objects: Node,
    ids,
    oo,
    count,
    sm: SkinnedMesh,
    k: float,
    turn: np.ndarray,
    model_ids: list,
    rest_world: np.ndarray,
    joint_names,
) -> I64:
    """Geometry, mesh Model, Material, Skin and Clusters of one skinned mesh; returns the Model's id."""
    geo_id, mesh_id, skin_id, mat_id = ids(), ids(), ids(), ids()
    geo = objects.add("Geometry", geo_id, name_class(sm.name, "Geometry"), "Mesh")
    geo.add("GeometryVersion", 124)
    geo.add("Vertices", np.ascontiguousarray((np.asarray(sm.positions, dtype=np.float64) * k) @ turn.T).reshape(-1))
    geo.add("PolygonVertexIndex", np.ascontiguousarray(sm.polygons, dtype=np.int32))
    layers = []
    if sm.normals is not None:
        le = geo.add("LayerElementNormal", 0)
        le.add("Version", 101)
        le.add("Name", "")
        le.add("MappingInformationType", "ByVertice")
        le.add("ReferenceInformationType", "Direct")
        le.add("Normals", np.ascontiguousarray(np.asarray(sm.normals, dtype=np.float64) @ turn.T).reshape(-1))
        layers.append("LayerElementNormal")
    lem = geo.add("LayerElementMaterial", 0)
    lem.add("Version", 101)
    lem.add("Name", "")
    lem.add("MappingInformationType", "AllSame")
    lem.add("ReferenceInformationType", "IndexToDirect")
    lem.add("Materials", np.zeros(1, dtype=np.int32))
    layers.append("LayerElementMaterial")
    layer = geo.add("Layer", 0)
    layer.add("Version", 100)
    for kind in layers:
        lel = layer.add("LayerElement")
        lel.add("Type", kind)
        lel.add("TypedIndex", 0)
    _model(objects, mesh_id, sm.name, "Mesh", np.zeros(3), np.zeros(3))
    mat = objects.add("Material", mat_id, name_class(sm.name, "Material"), "")
    mat.add("Version", 102)
    mat.add("ShadingModel", "lambert")
    mat.add("MultiLayer", 0)
    _props70(mat, [_p("DiffuseColor", "Color", "", "A", 0.8, 0.8, 0.8)])
    oo(geo_id, mesh_id)
    oo(mat_id, mesh_id)
    oo(mesh_id, I64(0))
    skin = objects.add("Deformer", skin_id, name_class(sm.name, "Deformer"), "Skin")
    skin.add("Version", 101)
    skin.add("Link_DeformAcuracy", 50.0)
    oo(skin_id, geo_id)
    for b in sorted(sm.weights):
        verts, w = sm.weights[b]
        if not len(verts):
            continue
        cid = ids()
        cl = objects.add("Deformer", cid, name_class(joint_names[b], "SubDeformer"), "Cluster")
        cl.add("Version", 100)
        cl.add("UserData", "", "")
        cl.add("Indexes", np.ascontiguousarray(verts, dtype=np.int32))
        cl.add("Weights", np.ascontiguousarray(w, dtype=np.float64))
        cl.add("Transform", _fbx_matrix(np.linalg.inv(rest_world[b])))  # the mesh (at the origin) relative to the bone
        cl.add("TransformLink", _fbx_matrix(rest_world[b]))
        oo(cid, skin_id)
        oo(model_ids[b], cid)
        count("Deformer")
    count("Geometry")
    count("Model")
    count("Material")
    count("Deformer")
    return mesh_id


def write_fbx(
    anim: Animation,
    *,
    mesh: bool = True,
    units: str | None = "m",
    up_axis: str | None = "Y",
    meshes: list[SkinnedMesh] | None = None,
    **_: Any,
) -> bytes:
    """Serialise ``anim`` as a binary FBX 7.4 file (see the module docstring).

    Args:
        anim: the animation (metres, Y up, facing +Z).
        mesh: include the skinned capsule body.
        units: ``"m"`` or ``"cm"``: the file's length unit (``UnitScaleFactor`` 100 or 1).
        up_axis: ``"Y"`` or ``"Z"``.
        meshes: skinned meshes to write instead of the capsule body (a character's own meshes, see
            :func:`mocanet_anim.formats.fbx_read.read_fbx_meshes`); ``mesh`` is then ignored.

    Returns:
        The file's bytes (identical for identical input).

    Raises:
        FormatError: unknown units or up axis.
    """
    units = units or "m"
    up_axis = (up_axis or "Y").upper().lstrip("+")
    if units not in _UNITS:
        raise FormatError(f"FBX: unknown units '{units}'; use m or cm")
    if up_axis not in _AXES:
        raise FormatError(f"FBX: unknown up axis '{up_axis}'; use Y or Z")
    anim.validate()
    src = anim
    anim = _file_animation(anim, units, up_axis)
    k = 100.0 if units == "cm" else 1.0
    turn = _Y_TO_Z if up_axis == "Z" else np.eye(3)
    nb, nf, fps = anim.num_bones, anim.num_frames, float(anim.fps)
    key_times = np.rint(np.arange(nf, dtype=np.float64) * (FBX_KTIME / fps)).astype(np.int64)
    stop = int(key_times[-1])
    ids = _Ids()
    objects = Node("Objects")
    conns = Node("Connections")
    counts: dict[str, int] = {}

    def count(kind: str, n: int = 1) -> None:
        counts[kind] = counts.get(kind, 0) + n

    def oo(child: I64, parent: I64) -> None:
        conns.add("C", "OO", child, parent)

    def op(child: I64, parent: I64, prop: str) -> None:
        conns.add("C", "OP", child, parent, prop)

    # skeleton
    rest_euler = to_euler_xyz(quat_to_matrix(anim.rest_rotations))  # (B, 3)
    rest_world = world_matrices(anim, rest=True)  # (B, 4, 4), file frame
    height = float(np.ptp(world_matrices(src, rest=True)[:, 1, 3])) * k
    model_ids = [ids() for _ in range(nb)]
    parents = anim.parents.tolist()
    for b, name in enumerate(anim.joint_names):
        attr = ids()
        na = objects.add("NodeAttribute", attr, name_class(name, "NodeAttribute"), "LimbNode")
        _props70(na, [_p("Size", "double", "Number", "", max(height * 0.01, 1e-6))])
        na.add("TypeFlags", "Skeleton")
        t = anim.rest_translations[b]  # the rest pose (the root moves by its curves)
        _model(objects, model_ids[b], name, "LimbNode", t, rest_euler[b])
        oo(attr, model_ids[b])
        oo(model_ids[b], I64(0) if parents[b] < 0 else model_ids[parents[b]])
    count("NodeAttribute", nb)
    count("Model", nb)

    # skinned meshes: the capsule body, or the meshes given (a character's own, for --embed)
    pose_nodes: list[tuple[I64, np.ndarray]] = []
    if meshes is None:
        body = body_mesh(src) if mesh else None
        meshes = [] if body is None else [capsule_mesh(body)]
    for sm in meshes:
        mesh_id = _write_mesh(objects, ids, oo, count, sm, k, turn, model_ids, rest_world, anim.joint_names)
        pose_nodes.append((mesh_id, np.eye(4)))

    # bind pose
    pose_nodes.extend((model_ids[b], rest_world[b]) for b in range(nb))
    pose = objects.add("Pose", ids(), name_class("BindPose", "Pose"), "BindPose")
    pose.add("Type", "BindPose")
    pose.add("Version", 100)
    pose.add("NbPoseNodes", len(pose_nodes))
    for nid, m in pose_nodes:
        pn = pose.add("PoseNode")
        pn.add("Node", nid)
        pn.add("Matrix", _fbx_matrix(m))
    count("Pose")

    # animation
    take = str(anim.meta.get("name") or "Take")
    stack_id, layer_id = ids(), ids()
    stack = objects.add("AnimationStack", stack_id, name_class(take, "AnimStack"), "")
    _props70(
        stack,
        [
            _p(n, "KTime", "Time", "", I64(v))
            for n, v in (("LocalStart", 0), ("LocalStop", stop), ("ReferenceStart", 0), ("ReferenceStop", stop))
        ],
    )
    objects.add("AnimationLayer", layer_id, name_class("BaseLayer", "AnimLayer"), "")
    oo(layer_id, stack_id)
    count("AnimationStack")
    count("AnimationLayer")
    times_prop = fb.encode_property(key_times)
    moving = animated_joints(anim)
    rots = quat_continuous(anim.rotations[:, moving])  # (T, M, 4)
    euler = np.unwrap(to_euler_xyz(quat_to_matrix(rots)), period=360.0, axis=0)  # (T, M, 3), degrees
    tracks = [(b, "R", "Lcl Rotation", euler[:, m]) for m, b in enumerate(moving)]
    tracks.append((0, "T", "Lcl Translation", np.asarray(anim.root_translation, dtype=np.float64)))
    for b, short, prop, values in tracks:
        cn_id = ids()
        cn = objects.add("AnimationCurveNode", cn_id, name_class(short, "AnimCurveNode"), "")
        _props70(cn, [_p(f"d|{ax}", "Number", "", "A", float(values[0, i])) for i, ax in enumerate("XYZ")])
        oo(cn_id, layer_id)
        op(cn_id, model_ids[b], prop)
        count("AnimationCurveNode")
        vals32 = values.astype(np.float32)
        for i, ax in enumerate("XYZ"):
            cid = ids()
            curve = objects.add("AnimationCurve", cid, name_class("", "AnimCurve"), "")
            curve.add("Default", float(values[0, i]))
            curve.add("KeyVer", 4008)
            curve.add("KeyTime", fb.Encoded(times_prop))
            curve.add("KeyValueFloat", fb.Plain(np.ascontiguousarray(vals32[:, i])))
            curve.add("KeyAttrFlags", _KEY_FLAGS)
            curve.add("KeyAttrDataFloat", _KEY_DATA)
            curve.add("KeyAttrRefCount", np.array([nf], dtype=np.int32))
            op(cid, cn_id, f"d|{ax}")
            count("AnimationCurve")

    # documents, definitions, takes
    doc_id = ids()
    documents = Node("Documents")
    documents.add("Count", 1)
    document = documents.add("Document", doc_id, "Scene", "Scene")
    _props70(document, [_p("SourceObject", "object", "", ""), _p("ActiveAnimStackName", "KString", "", "", take)])
    document.add("RootNode", I64(0))
    definitions = Node("Definitions")
    definitions.add("Version", 100)
    kinds = ["GlobalSettings"] + [
        k
        for k in (
            "Model",
            "NodeAttribute",
            "Geometry",
            "Material",
            "Deformer",
            "Pose",
            "AnimationStack",
            "AnimationLayer",
            "AnimationCurveNode",
            "AnimationCurve",
        )
        if k in counts
    ]
    counts["GlobalSettings"] = 1
    definitions.add("Count", sum(counts[k] for k in kinds))
    for kind in kinds:
        definitions.add("ObjectType", kind).add("Count", counts[kind])
    takes = Node("Takes")
    takes.add("Current", take)
    tk = takes.add("Take", take)
    tk.add("FileName", f"{take}.tak")
    tk.add("LocalTime", I64(0), I64(stop))
    tk.add("ReferenceTime", I64(0), I64(stop))

    top = _header() + [
        _global_settings(units, up_axis, fps, stop),
        documents,
        Node("References"),
        definitions,
        objects,
        conns,
        takes,
    ]
    return fb.encode_document(top)


def read_fbx(path: Any) -> Animation:
    """Read an FBX file's skeleton and first animation stack (see :mod:`mocanet_anim.formats.fbx_read`)."""
    from mocanet_anim.formats.fbx_read import read_fbx as _read

    return _read(path)
