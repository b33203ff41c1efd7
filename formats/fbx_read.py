"""FBX reader (binary and ASCII FBX, any version ufbx reads) through PyPI ``ufbx``.

The file is loaded with ufbx converting it to the toolkit's frame (right-handed, Y up, metres:
``target_axes`` / ``target_unit_meters``, geometry and transforms modified in place), so the
file's ``UpAxis``/``FrontAxis`` and ``UnitScaleFactor`` are honoured. Then:

* the **skeleton** is the largest tree of bone (``LimbNode``) nodes; nodes above its root (an
  ``Armature`` null with a 0.01 scale, as in Mixamo downloads and Blender exports) are folded into
  the root, so the skeleton comes out at its real size in metres;
* the **rest pose** is the bind pose: a bone's skin-cluster bind matrix where it has one, else
  the bind ``Pose``'s matrix, else its default transform relative to its parent's; local rest
  rotations are kept (bone rolls, A-poses);
* the **animation** is the first animation stack, baked by ufbx (pre/post rotations, pivots and
  inherit modes composited) and sampled at the file's frame rate from the stack's start to its end.

World matrices are computed with every scale, then each joint's world rotation is
orthonormalised and its local translation taken in the parent's unscaled frame, so scale is baked
into the bone offsets (the :class:`~mocanet_anim.types.Animation` type has no scale).

ufbx 0.0.5's Python bindings cache one wrapper object per scene element without owning it: once a
wrapper is garbage-collected, fetching that element again (or an element later allocated at the
same address, in another scene) returns a freed object and crashes the interpreter, and so does
freeing them in the garbage collector's order at exit. So every wrapper this module touches is kept
in :data:`_ALIVE`, together with its scene, for the life of the process and past its shutdown (a
read leaks the loaded scene: a few MB for a typical clip; tens of MB for a 10-minute one). ``Node.parent`` is never used
(it is unreliable in 0.0.5); the hierarchy comes from ``children`` lists.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from mocanet_anim.errors import FormatError, InputError
from mocanet_anim.formats._math import matrix_to_quat, quat_continuous, quat_to_matrix
from mocanet_anim.types import Animation

__all__ = ["read_fbx", "FBX_REQUIREMENT"]

#: The requirement line to add to the project's dependencies.
FBX_REQUIREMENT = "ufbx==0.0.5"
#: every ufbx scene and wrapper object ever touched (see the module docstring)
_ALIVE: list = []


def _immortal(obj) -> None:
    """Hold one reference to ``obj`` that is never released, so not even interpreter shutdown frees it.

    Tearing ufbx 0.0.5's scenes and wrappers down in the garbage collector's order at exit
    crashes the interpreter; left alone, the operating system reclaims them with the process.
    """
    import ctypes

    ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))


_immortal(_ALIVE)


def _k(obj):
    """Keep a ufbx wrapper alive for good, and return it."""
    _ALIVE.append(obj)
    return obj


def _klist(seq) -> list:
    """A ufbx list as a Python list, the list and every element kept alive."""
    _ALIVE.append(seq)
    items = [seq[i] for i in range(len(seq))]
    _ALIVE.append(items)
    return items


def _ufbx():
    try:
        import ufbx  # noqa: PLC0415
    except ImportError:  # pragma: no cover - a declared dependency
        raise FormatError("reading FBX needs the 'ufbx' package: pip install 'ufbx>=0.0.5'") from None
    return ufbx


def _mat(m) -> np.ndarray:
    """A ufbx Matrix (four column Vec3s) as a 4x4 column-vector matrix."""
    out = np.eye(4)
    out[:3, :4] = np.array([list(m.c0), list(m.c1), list(m.c2), list(m.c3)], dtype=np.float64).T
    return out


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _load(ufbx, data: bytes, where: str):
    head = data[:64]
    if len(data) == 0:
        raise FormatError(f"{where}: the file is empty; export it again")
    if not head.startswith(b"Kaydara FBX Binary") and b"FBX" not in data[:4096]:
        raise FormatError(f"{where}: not an FBX file (no FBX header); give a binary or ASCII .fbx")
    try:
        scene = ufbx.load_memory(
            data,
            target_axes=ufbx.axes_right_handed_y_up,
            target_unit_meters=1.0,
            space_conversion=ufbx.SpaceConversion.MODIFY_GEOMETRY,
            ignore_embedded=True,
            load_external_files=False,
        )
    except ufbx.UfbxError as exc:
        kind = type(exc).__name__.replace("Error", "").lower() or "error"
        detail = _one_line(exc) or kind
        raise FormatError(f"{where}: not a readable FBX file ({detail}); re-export it") from None
    return _k(scene)


def _tree(scene) -> tuple[list, dict[int, int]]:
    """Every node reachable from the scene root, parents first, and ``{element_id: parent element_id}``.

    Built from ``children`` lists only: ``Node.parent`` of ufbx 0.0.5's bindings is unreliable.
    """
    nodes, parent_of, stack = [], {}, [(_k(scene.root_node), None)]
    while stack:
        n, p = stack.pop()
        nodes.append(n)
        if p is not None:
            parent_of[n.element_id] = p
        stack.extend((c, n.element_id) for c in reversed(_klist(n.children)))
    return nodes, parent_of


def _skeleton(nodes: list, parent_of: dict[int, int], where: str) -> list:
    """The bones of the largest bone tree, parents first: in the file's order when it has parents first, else depth first."""
    bones = [n for n in nodes if _k(n.bone) is not None]
    if not bones:
        raise FormatError(
            f"{where}: the FBX file has no skeleton (no LimbNode bones); export the character with its armature"
        )
    ids = {n.element_id for n in bones}
    kids: dict[int, list] = {n.element_id: [] for n in bones}
    roots = []
    for n in bones:
        p = _bone_parent(n.element_id, parent_of, ids)
        (roots.append(n) if p is None else kids[p].append(n))

    def walk(root) -> list:
        out, stack = [], [root]
        while stack:
            n = stack.pop()
            out.append(n)
            stack.extend(reversed(kids[n.element_id]))
        return out

    tree = max((walk(r) for r in roots), key=len)
    in_file = sorted(tree, key=lambda n: n.element_id)  # element ids follow the file's object order
    pos = {n.element_id: i for i, n in enumerate(in_file)}
    if in_file[0] is tree[0] and all(
        pos[_bone_parent(n.element_id, parent_of, ids)] < pos[n.element_id] for n in in_file[1:]
    ):
        return in_file  # parents already first: keep the file's order
    return tree


def _bone_parent(eid: int, parent_of: dict[int, int], ids) -> int | None:
    p = parent_of.get(eid)
    while p is not None and p not in ids:
        p = parent_of.get(p)
    return p


def _rest_world(scene, order: list, parent_of: dict[int, int], by_id: dict) -> np.ndarray:
    """Rest (bind) world matrices ``(B, 4, 4)`` of the skeleton's bones, with scale."""
    bind: dict[int, np.ndarray] = {}
    for pose in _klist(scene.poses):
        if pose.is_bind_pose:
            for bp in _klist(pose.bone_poses):
                node = _k(bp.bone_node)
                if node is not None:
                    bind.setdefault(node.element_id, _mat(bp.bone_to_world))
    for cl in _klist(scene.skin_clusters):  # a skin's bind matrices win over a Pose's
        node = _k(cl.bone_node)
        if node is not None:
            bind[node.element_id] = _mat(cl.bind_to_world)
    index = {n.element_id: i for i, n in enumerate(order)}
    rest = np.zeros((len(order), 4, 4))
    for i, n in enumerate(order):
        if n.element_id in bind:
            rest[i] = bind[n.element_id]
            continue
        default = _mat(n.node_to_world)
        p = _bone_parent(n.element_id, parent_of, index)
        if p is None:
            rest[i] = default
        else:
            rest[i] = rest[index[p]] @ np.linalg.inv(_mat(by_id[p].node_to_world)) @ default
    return rest


def _split(world: np.ndarray, parents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Local translations ``(..., B, 3)`` and rotations ``(..., B, 4)`` of world matrices with scale."""
    lin = world[..., :3, :3]
    u, _, vt = np.linalg.svd(lin)
    rot = u @ vt  # nearest rotation: scale and reflection-free part
    flip = np.linalg.det(rot) < 0
    if np.any(flip):
        u[flip, :, -1] *= -1
        rot = u @ vt
    pos = world[..., :3, 3]
    local_r = rot.copy()
    local_t = pos.copy()
    p = parents
    child = np.flatnonzero(p >= 0)
    pr = rot[..., p[child], :, :]
    local_r[..., child, :, :] = np.swapaxes(pr, -1, -2) @ rot[..., child, :, :]
    local_t[..., child, :] = np.einsum("...ji,...j->...i", pr, pos[..., child, :] - pos[..., p[child], :])
    return local_t, matrix_to_quat(local_r)


def _sample(keys, times: np.ndarray, width: int, default) -> np.ndarray:
    """A baked key list resampled at ``times`` (the keys are plain values: they need no keeping alive)."""
    if len(keys) == 0:
        return np.broadcast_to(np.asarray(default, dtype=np.float64), (len(times), width)).copy()
    items = [keys[i] for i in range(len(keys))]
    kt = np.array([k.time for k in items], dtype=np.float64)
    kv = np.array([tuple(k.value) for k in items], dtype=np.float64)
    if len(kt) == 1:
        return np.broadcast_to(kv[0], (len(times), width)).copy()
    if width == 4:
        kv = quat_continuous(kv)
    out = np.stack([np.interp(times, kt, kv[:, c]) for c in range(width)], axis=-1)
    if width == 4:
        out /= np.linalg.norm(out, axis=-1, keepdims=True)
    return out


def read_fbx(path: str | os.PathLike[str], data: bytes | None = None) -> Animation:
    """Read the skeleton and first animation stack of an FBX file (see the module docstring).

    Args:
        path: the file (also used in messages).
        data: its bytes, when already read.

    Returns:
        The animation in metres, Y up; ``meta`` holds ``format``, ``name`` (the stack's),
        ``meters_per_unit`` (the file's unit), ``up_axis`` (the file's, ``"Y"`` or ``"Z"``), ``scale_above`` (the scale folded in from the nodes
        above the skeleton) and ``warnings`` (ufbx's, as text).

    Raises:
        InputError: the file cannot be read.
        FormatError: not FBX, truncated or corrupt, or no skeleton.
    """
    ufbx = _ufbx()
    path = Path(path)
    where = str(path)
    if data is None:
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise InputError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    scene = _load(ufbx, data, where)
    # no explicit scene.free(): with wrappers still alive it crashes ufbx 0.0.5; garbage collection frees it
    return _to_animation(ufbx, scene, where)


def _to_animation(ufbx, scene, where: str) -> Animation:
    nodes, parent_of = _tree(scene)
    by_id = {n.element_id: n for n in nodes}
    order = _skeleton(nodes, parent_of, where)
    index = {n.element_id: i for i, n in enumerate(order)}
    parents = np.full(len(order), -1, dtype=np.int64)
    for i, n in enumerate(order):
        p = _bone_parent(n.element_id, parent_of, index)
        if p is not None:
            parents[i] = index[p]
    names: list[str] = []
    for n in order:
        name = n.name or f"bone{n.typed_id}"
        names.append(name if name not in names else f"{name}.{n.typed_id}")

    rest_world = _rest_world(scene, order, parent_of, by_id)
    rest_t, rest_q = _split(rest_world, parents)
    root_parent = parent_of.get(order[0].element_id)
    above = _mat(by_id[root_parent].node_to_world) if root_parent is not None else np.eye(4)
    scale_above = float(np.cbrt(abs(np.linalg.det(above[:3, :3]))))

    settings = _k(scene.settings)
    fps = float(settings.frames_per_second) or 30.0
    stacks = _klist(scene.anim_stacks)
    name = None
    if stacks:
        stack = stacks[0]
        name = stack.name
        t0, t1 = float(stack.time_begin), float(stack.time_end)
        frames = max(int(round((t1 - t0) * fps)) + 1, 1)
        times = t0 + np.arange(frames) / fps
        world = _animated_world(ufbx, scene, _k(stack.anim), order, parent_of, by_id, times, fps)
        loc_t, loc_q = _split(world, parents)
        root_t = loc_t[:, 0]
        rotations = quat_continuous(loc_q)
    else:
        root_t = rest_t[None, 0].copy()
        rotations = rest_q[None].copy()
    anim = Animation(
        joint_names=tuple(names),
        parents=parents,
        rest_translations=rest_t,
        rest_rotations=rest_q,
        rotations=rotations,
        root_translation=root_t,
        fps=fps,
        meta={
            "format": "FBX",
            "name": name,
            "meters_per_unit": float(settings.unit_meters),
            "up_axis": "Z" if "_Z" in str(settings.axes.up.name) else "Y",
            "scale_above": scale_above,
            "warnings": [_one_line(w.description) for w in _klist(_k(scene.metadata).warnings)],
        },
    )
    return anim.validate(where)


def _animated_world(
    ufbx, scene, anim, order: list, parent_of: dict[int, int], by_id: dict, times: np.ndarray, fps: float
) -> np.ndarray:
    """World matrices ``(T, B, 4, 4)`` of the skeleton's bones at ``times``, with every ancestor's transform."""
    baked = _k(ufbx.bake_anim(scene, anim, resample_rate=fps, minimum_sample_rate=fps, trim_start_time=False))
    baked_by_typed = {bn.typed_id: bn for bn in _klist(baked.nodes)}
    chain: list[int] = []  # the bones and every node above the skeleton's root, parents first
    seen: set[int] = set()
    for n in order:
        up, p = [], n.element_id
        while p is not None and p not in seen:
            seen.add(p)
            up.append(p)
            p = parent_of.get(p)
        chain.extend(reversed(up))
    world: dict[int, np.ndarray] = {}
    nt = len(times)
    for eid in chain:
        n = by_id[eid]
        bn = baked_by_typed.get(n.typed_id)
        lt = n.local_transform
        if bn is None:
            t = np.broadcast_to(np.array(list(lt.translation)), (nt, 3))
            q = np.broadcast_to(np.array(list(lt.rotation)), (nt, 4))
            s = np.broadcast_to(np.array(list(lt.scale)), (nt, 3))
        else:
            t = _sample(_k(bn.translation_keys), times, 3, list(lt.translation))
            q = _sample(_k(bn.rotation_keys), times, 4, list(lt.rotation))
            s = _sample(_k(bn.scale_keys), times, 3, list(lt.scale))
        m = np.zeros((nt, 4, 4))
        m[:, :3, :3] = quat_to_matrix(q[:, [3, 0, 1, 2]]) * s[:, None, :]
        m[:, :3, 3] = t
        m[:, 3, 3] = 1.0
        parent = parent_of.get(eid)
        world[eid] = m if parent is None else world[parent] @ m
    return np.stack([world[n.element_id] for n in order], axis=1)


def _numbers(seq, dtype) -> np.ndarray:
    """A ufbx list of numbers as an array (through the buffer protocol where the list has it)."""
    try:
        return np.array(memoryview(seq)).astype(dtype).reshape(-1)
    except TypeError:
        return np.array([seq[i] for i in range(len(seq))], dtype=dtype)


def read_fbx_meshes(path: str | os.PathLike[str], joint_names: tuple[str, ...] | list[str]) -> list:
    """The skinned meshes of an FBX character, bound to ``joint_names`` (for ``--embed``).

    Each mesh comes back in its bind pose, in world space (metres, Y up, as :func:`read_fbx`),
    with its skin weights per joint. Meshes without a skin, and weights of bones that are not in
    ``joint_names``, are left out.

    Returns:
        A list of :class:`mocanet_anim.formats.fbx.SkinnedMesh`.

    Raises:
        FormatError: the file cannot be read.
    """
    from mocanet_anim.formats.fbx import SkinnedMesh

    ufbx = _ufbx()
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    scene = _load(ufbx, data, str(path))
    index = {n: i for i, n in enumerate(joint_names)}
    out = []
    for m in _klist(scene.meshes):
        deformers = _klist(m.skin_deformers)
        if not deformers:
            continue
        clusters = _klist(deformers[0].clusters)
        if not clusters:
            continue
        verts = np.array(memoryview(_k(m.vertices)), dtype=np.float64).reshape(-1, 3)
        bind = _mat(clusters[0].geometry_to_world)  # the geometry at bind time, to world
        positions = verts @ bind[:3, :3].T + bind[:3, 3]
        corners = _numbers(_k(m.vertex_indices), np.int64)
        fl = _k(m.faces)
        faces = np.array([tuple(fl[i]) for i in range(len(fl))], dtype=np.int64).reshape(-1, 2)  # (index_begin, count)
        faces = faces[faces[:, 1] >= 3]
        polygons = np.concatenate([corners[b : b + n] for b, n in faces]).astype(np.int32)
        ends = np.cumsum(faces[:, 1]) - 1
        polygons[ends] = -polygons[ends] - 1
        weights: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for cl in clusters:
            node = _k(cl.bone_node)
            if node is None or node.name not in index:
                continue
            idx = _numbers(_k(cl.vertices), np.int32)
            w = _numbers(_k(cl.weights), np.float64)
            if len(idx):
                weights[index[node.name]] = (idx, w)
        if weights:
            out.append(SkinnedMesh(m.name or "Mesh", positions, polygons, None, weights))
    return out
