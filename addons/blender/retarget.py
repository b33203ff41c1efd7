"""Bake the motion of one armature onto another, bone by bone (runs inside Blender).

For every frame, each matched target bone gets the source bone's rotation *relative to its rest
pose, in world space*: ``R_target = (R_source · R_source_rest⁻¹) · R_target_rest``. So the artist's
rest pose and bone rolls are kept (a bone that points or rolls differently at rest turns by the same
world-space amount), and heads of matched bones follow the source when the proportions agree. The
top-most matched bone (the hips) also takes the source's translation from its rest position, scaled
by the ratio of the two hips' rest heights above each armature's origin. Unmatched bones stay in
their rest pose. Keys are quaternions (sign-aligned frame to frame) and, for the top bone, locations.

All matrices are Blender's (column vectors, Z up); armature space is the armature object's local
space.
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy
from mathutils import Matrix, Quaternion

from . import bonemap


@dataclass
class BakeResult:
    """What a bake did: the action, the matched pairs, the target bones left unmatched."""

    action: bpy.types.Action
    mapping: dict[str, str]
    unmapped: list[str]
    frames: tuple[int, int]


def _rot(m: Matrix) -> Matrix:
    """The rotation part (3x3, scale removed) of a 4x4 matrix."""
    return m.to_quaternion().to_matrix()


def _depth(bone: bpy.types.Bone) -> int:
    d = 0
    while bone.parent is not None:
        bone, d = bone.parent, d + 1
    return d


def frame_range_of(obj: bpy.types.Object) -> tuple[int, int]:
    """First and last frame of the object's action (the scene range if it has none)."""
    ad = obj.animation_data
    if ad is not None and ad.action is not None:
        a, b = ad.action.frame_range
        return int(round(a)), int(round(b))
    scene = bpy.context.scene
    return scene.frame_start, scene.frame_end


def bake(
    source: bpy.types.Object,
    target: bpy.types.Object,
    *,
    user_map: dict[str, str] | None = None,
    frames: tuple[int, int] | None = None,
    action_name: str | None = None,
) -> BakeResult:
    """Bake ``source``'s animation onto ``target`` (both armature objects).

    Raises:
        ValueError: no bone of the target matches a bone of the source.
    """
    scene = bpy.context.scene
    mapping, unmapped = bonemap.match_bones(
        [b.name for b in target.data.bones], [b.name for b in source.data.bones], user_map
    )
    if not mapping:
        raise ValueError(
            f"no bone of '{target.name}' matches a bone of '{source.name}': add pairs to the bone map in the add-on preferences"
        )
    f0, f1 = frames if frames is not None else frame_range_of(source)
    tbones = sorted(target.data.bones, key=_depth)  # parents first
    top = min((target.data.bones[t] for t in mapping), key=_depth).name
    # rest (armature space) and fixed world rotations
    src_w, tgt_w = source.matrix_world.copy(), target.matrix_world.copy()
    tgt_wr = _rot(tgt_w)
    tgt_wr_inv = tgt_wr.inverted()
    rest = {b.name: b.matrix_local.copy() for b in tbones}
    src_rest_world = {s: src_w @ source.data.bones[s].matrix_local for s in mapping.values()}
    src_rest_rot_inv = {s: _rot(m).inverted() for s, m in src_rest_world.items()}
    # root translation scale: hips rest height above each armature's origin (world units)
    s_top = mapping[top]
    h_src = (src_rest_world[s_top].translation - src_w.translation).length
    h_tgt = ((tgt_w @ rest[top]).translation - tgt_w.translation).length
    k = h_tgt / h_src if h_src > 1e-9 else 1.0
    tgt_top_rest_world = (tgt_w @ rest[top]).translation

    if target.animation_data is None:
        target.animation_data_create()
    action = bpy.data.actions.new(action_name or f"{target.name}Action")
    target.animation_data.action = action
    pbs = target.pose.bones
    for b in tbones:
        pbs[b.name].rotation_mode = "QUATERNION"
    prev_q: dict[str, Quaternion] = {}
    frame_was = scene.frame_current
    try:
        for f in range(f0, f1 + 1):
            scene.frame_set(f)
            pose: dict[str, Matrix] = {}
            for b in tbones:
                name = b.name
                parent = b.parent
                offset = rest[parent.name].inverted() @ rest[name] if parent is not None else rest[name]
                chain = pose[parent.name] @ offset if parent is not None else offset
                if name not in mapping:
                    pose[name] = chain
                    basis = Matrix.Identity(4)
                else:
                    s = mapping[name]
                    s_world = src_w @ source.pose.bones[s].matrix
                    delta = _rot(s_world) @ src_rest_rot_inv[s]  # world-space turn from rest
                    rot_arm = tgt_wr_inv @ delta @ tgt_wr @ _rot(rest[name])
                    if name == top:
                        head_world = tgt_top_rest_world + (s_world.translation - src_rest_world[s].translation) * k
                        head = tgt_w.inverted() @ head_world
                    else:
                        head = chain.translation
                    p = rot_arm.to_4x4()
                    p.translation = head
                    pose[name] = p
                    basis = (
                        (offset.inverted() @ pose[parent.name].inverted() @ p)
                        if parent is not None
                        else rest[name].inverted() @ p
                    )
                pb = pbs[name]
                loc, q, _scale = basis.decompose()
                q.normalize()
                if name in prev_q and prev_q[name].dot(q) < 0:
                    q.negate()
                prev_q[name] = q
                pb.rotation_quaternion = q
                pb.scale = (1.0, 1.0, 1.0)
                if name in mapping:
                    pb.keyframe_insert("rotation_quaternion", frame=f, group=name)
                if name == top:
                    pb.location = loc
                    pb.keyframe_insert("location", frame=f, group=name)
                else:
                    pb.location = (0.0, 0.0, 0.0)
    finally:
        scene.frame_set(frame_was)
    return BakeResult(action, mapping, unmapped, (f0, f1))
