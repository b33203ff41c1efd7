"""Characters built in Blender (bpy) and exported with Blender's own glTF and USD exporters.

Four armatures, in Blender's frame (Z up, the character faces -Y, its left is +X), each with a
small skinned mesh: a Mixamo-named rig (``mixamorig:``) with random bone rolls, slightly bent
knees and an A-pose; a Rigify-like rig of ``DEF-`` bones with twist segments
(``DEF-upper_arm.L.001``...); a rig with meaningless bone names (topology fallback); and the
Mixamo rig in centimetres under a 0.01 object scale (an FBX import). For each, the automatic
mapping must find the expected bone for every required role, the rest pose kind and the height
must be right, and ``convert`` of a known motion onto the character, imported back into Blender,
must give world joint positions whose limb directions match the motion within 5° (median).
``export`` of a video rendered from held-out mocap onto each character is measured end to end the same way.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from _characters import bone_direction_errors, synthetic_joints
from conftest import missing

from _helpers import held_out_walk, invoke
from mocanet_anim import skeleton
from mocanet_anim.characters import resolve_rig
from mocanet_anim.rigs import mapping as rmap
from mocanet_anim.types import Joints3D

pytestmark = pytest.mark.slow

ARM_DOWN = np.radians(40.0)  # A-pose: upper arms 40° below horizontal


def _layout(style: str, a_pose: bool) -> list[tuple[str, tuple, tuple, str | None]]:
    """Bones as (name, head, tail, parent) in Blender metres; names by ``style``."""
    ca, sa = (np.cos(ARM_DOWN), np.sin(ARM_DOWN)) if a_pose else (1.0, 0.0)
    out = []
    spine = [(0, 0, 1.00), (0, 0, 1.10), (0, 0, 1.22), (0, 0, 1.34), (0, 0.01, 1.50), (0, 0.0, 1.60), (0, 0, 1.80)]
    if style == "mixamo":
        names = ["Hips", "Spine", "Spine1", "Spine2", "Neck", "Head"]
    else:  # rigify-like
        names = ["DEF-spine", "DEF-spine.001", "DEF-spine.002", "DEF-spine.003", "DEF-spine.004", "DEF-spine.006"]
    for i, n in enumerate(names):
        out.append((n, spine[i], spine[i + 1], names[i - 1] if i else None))
    chest = names[3]
    for side, sx in (("Left", 1.0), ("Right", -1.0)):
        s = "L" if side == "Left" else "R"
        sh = np.array([0.05 * sx, 0.0, 1.45])
        arm0 = np.array([0.17 * sx, 0.0, 1.45])
        d = np.array([ca * sx, 0.0, -sa])
        elbow = arm0 + 0.28 * d
        wrist = elbow + 0.26 * d
        hand_end = wrist + 0.09 * d
        hip = np.array([0.09 * sx, 0.0, 0.98])
        knee = np.array([0.09 * sx, -0.02, 0.54])
        ankle = np.array([0.09 * sx, 0.02, 0.09])
        toe = np.array([0.09 * sx, -0.10, 0.02])
        toe_end = np.array([0.09 * sx, -0.18, 0.02])
        if style == "mixamo":
            p = f"{side}"
            out += [
                (f"{p}Shoulder", sh, arm0, chest),
                (f"{p}Arm", arm0, elbow, f"{p}Shoulder"),
                (f"{p}ForeArm", elbow, wrist, f"{p}Arm"),
                (f"{p}Hand", wrist, hand_end, f"{p}ForeArm"),
                (f"{p}UpLeg", hip, knee, names[0]),
                (f"{p}Leg", knee, ankle, f"{p}UpLeg"),
                (f"{p}Foot", ankle, toe, f"{p}Leg"),
                (f"{p}ToeBase", toe, toe_end, f"{p}Foot"),
            ]
        else:
            mid_u, mid_f = 0.5 * (arm0 + elbow), 0.5 * (elbow + wrist)
            mid_t, mid_s = 0.5 * (hip + knee), 0.5 * (knee + ankle)
            out += [
                (f"DEF-shoulder.{s}", sh, arm0, chest),
                (f"DEF-upper_arm.{s}", arm0, mid_u, f"DEF-shoulder.{s}"),
                (f"DEF-upper_arm.{s}.001", mid_u, elbow, f"DEF-upper_arm.{s}"),
                (f"DEF-forearm.{s}", elbow, mid_f, f"DEF-upper_arm.{s}.001"),
                (f"DEF-forearm.{s}.001", mid_f, wrist, f"DEF-forearm.{s}"),
                (f"DEF-hand.{s}", wrist, hand_end, f"DEF-forearm.{s}.001"),
                (f"DEF-thigh.{s}", hip, mid_t, names[0]),
                (f"DEF-thigh.{s}.001", mid_t, knee, f"DEF-thigh.{s}"),
                (f"DEF-shin.{s}", knee, mid_s, f"DEF-thigh.{s}.001"),
                (f"DEF-shin.{s}.001", mid_s, ankle, f"DEF-shin.{s}"),
                (f"DEF-foot.{s}", ankle, toe, f"DEF-shin.{s}.001"),
                (f"DEF-toe.{s}", toe, toe_end, f"DEF-foot.{s}"),
            ]
    return out


def _build(
    bpy,
    style: str,
    *,
    prefix: str = "",
    a_pose: bool = False,
    scale: float = 1.0,
    anonymous: bool = False,
    seed: int = 0,
):
    """Build the armature and a skinned mesh; return {layout name: Blender bone name}."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    layout = _layout(style, a_pose)
    rename = {n: (f"bone_{i:02d}" if anonymous else prefix + n) for i, (n, *_rest) in enumerate(layout)}
    arm = bpy.data.armatures.new("Armature")
    obj = bpy.data.objects.new("Armature", arm)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    rng = np.random.default_rng(seed)
    k = 1.0 / scale
    for name, head, tail, parent in layout:
        b = arm.edit_bones.new(rename[name])
        b.head = tuple(k * np.asarray(head, dtype=float))
        b.tail = tuple(k * np.asarray(tail, dtype=float))
        b.roll = float(rng.uniform(-np.pi, np.pi))  # bone rolls: local axes not world-aligned
        if parent is not None:
            b.parent = arm.edit_bones[rename[parent]]
    bpy.ops.object.mode_set(mode="OBJECT")
    obj.scale = (scale, scale, scale)
    # a small mesh: one triangle per bone, weighted fully to that bone
    verts, faces = [], []
    for _name, head, tail, _ in layout:
        h, t = k * np.asarray(head, dtype=float), k * np.asarray(tail, dtype=float)
        i = len(verts)
        verts += [tuple(h), tuple(t), tuple(0.5 * (h + t) + np.array([0.0, 0.02 * k, 0.0]))]
        faces.append((i, i + 1, i + 2))
    me = bpy.data.meshes.new("Body")
    me.from_pydata(verts, [], faces)
    body = bpy.data.objects.new("Body", me)
    bpy.context.scene.collection.objects.link(body)
    body.parent = obj
    mod = body.modifiers.new("Armature", "ARMATURE")
    mod.object = obj
    for j, (name, *_r) in enumerate(layout):
        vg = body.vertex_groups.new(name=rename[name])
        vg.add([3 * j, 3 * j + 1, 3 * j + 2], 1.0, "REPLACE")
    return rename


def _export(bpy, path):
    if path.suffix == ".glb":
        bpy.ops.export_scene.gltf(filepath=str(path), export_format="GLB", export_animations=False)
    else:
        bpy.ops.wm.usd_export(filepath=str(path), export_armatures=True, export_animation=False)


def _imported_joints(bpy, path, rig, num_frames: int) -> np.ndarray:
    """Import ``path`` into an empty Blender scene; the canonical joints (no nose) per frame, our frame."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.context.scene.render.fps = 30
    bpy.ops.import_scene.gltf(filepath=str(path))
    arm = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    pbones = [arm.pose.bones[n] for n in rig.bone_names]
    out = np.zeros((num_frames, skeleton.NUM_JOINTS, 3))
    start = int(round(arm.animation_data.action.frame_range[0]))  # the importer keys from frame 0
    for t in range(num_frames):
        bpy.context.scene.frame_set(start + t)
        heads = np.array([tuple(arm.matrix_world @ pb.head) for pb in pbones])
        heads = np.stack([heads[:, 0], heads[:, 2], -heads[:, 1]], axis=-1)  # Blender Z up -> ours Y up
        for j, site in enumerate(rig.sites):
            out[t, j] = heads[list(site.bones)].mean(axis=0)
    return out


CASES = {
    "mixamo_a_pose_rolls": dict(style="mixamo", prefix="mixamorig:", a_pose=True),
    "rigify_def": dict(style="rigify"),
    "unknown_names": dict(style="mixamo", anonymous=True, a_pose=True),
    "mixamo_scale_0.01": dict(style="mixamo", prefix="mixamorig:", scale=0.01),
}


#: The bone each major role must map to, by naming style (the layout's names, before any renaming).
EXPECTED_BONES = {
    "mixamo": {
        "pelvis": "Hips",
        "head": "Head",
        "l_upper_arm": "LeftArm",
        "r_forearm": "RightForeArm",
        "l_hand": "LeftHand",
        "r_thigh": "RightUpLeg",
        "l_shin": "LeftLeg",
        "r_foot": "RightFoot",
    },
    "rigify": {
        "pelvis": "DEF-spine",
        "head": "DEF-spine.006",
        "l_upper_arm": "DEF-upper_arm.L",
        "r_forearm": "DEF-forearm.R",
        "l_hand": "DEF-hand.L",
        "r_thigh": "DEF-thigh.R",
        "l_shin": "DEF-shin.L",
        "r_foot": "DEF-foot.R",
    },
}


@pytest.mark.parametrize("ext", [".glb", ".usda"])
@pytest.mark.parametrize("case", list(CASES))
def test_blender_character_maps_every_major_bone(tmp_path, bpy_module, case, ext):
    opts = CASES[case]
    rename = _build(bpy_module, **opts)
    path = tmp_path / f"char{ext}"
    _export(bpy_module, path)
    rig = resolve_rig(path)
    m = rmap.auto_map(rig.bone_names, rig.parents, rig.offsets, rig.rest_rotations)
    expect = EXPECTED_BONES["rigify" if opts["style"] == "rigify" else "mixamo"]
    assert not m.missing()
    plain = [re.sub(r"[^0-9A-Za-z]", "_", n) for n in rig.bone_names]  # Blender's USD export: mixamorig_Hips, DEF_spine
    for role, layout_name in expect.items():
        want = re.sub(r"[^0-9A-Za-z]", "_", rename[layout_name])
        assert plain[m.bones[role]] == want, (role, rig.bone_names[m.bones[role]])
    assert m.profile == ("topology" if opts.get("anonymous") else ("rigify" if opts["style"] == "rigify" else "mixamo"))
    assert rmap.rest_pose_kind(rig.canonical_rest_joints()) == ("A-pose" if opts.get("a_pose") else "T-pose")
    pos, _ = rig.rest_world()
    assert pos[:, 1].max() - pos[:, 1].min() == pytest.approx(
        1.58, abs=0.005
    )  # the head joint (1.6 m) to the toes (0.02 m)


def convert_and_measure(bpy, cli_runner, tmp_path, char, out, imported_joints) -> np.ndarray:
    """``convert`` a known 24-frame clip onto the character file ``char`` as ``out``, read it back in
    Blender (``imported_joints(bpy, out, rig, frames)``) and return the bone direction errors (degrees,
    ``(T, bones)``, the nose left out: it is a point on the head, not a joint)."""
    joints = synthetic_joints(24, seed=3)
    src = tmp_path / "clip.npz"
    Joints3D(joints=joints, fps=30.0).save(src)
    res = invoke(cli_runner, ["convert", src, "--rig", char, "-o", out, "--no-mesh", "--json"])
    assert json.loads(res.stdout)["frames"] == 24
    got = imported_joints(bpy, out, resolve_rig(char), 24)
    return bone_direction_errors(got, joints)[:, 1:]


@pytest.mark.parametrize("case", list(CASES))
def test_convert_onto_blender_character_plays_in_blender(tmp_path, bpy_module, cli_runner, case):
    opts = CASES[case]
    _build(bpy_module, **opts)
    char = tmp_path / "char.glb"
    _export(bpy_module, char)
    err = convert_and_measure(bpy_module, cli_runner, tmp_path, char, tmp_path / "anim.glb", _imported_joints)
    assert np.median(err) < 5.0, np.median(err, axis=0)
    legs_arms = err[:, [1, 2, 4, 5, 8, 9, 11, 12]]  # arm, forearm, thigh, shin on both sides
    assert np.median(legs_arms) < 2.0


def _glb_parts(path):
    from mocanet_anim.formats.character import _glb_chunks

    return _glb_chunks(path.read_bytes(), str(path))


@pytest.mark.parametrize("case", ["mixamo_a_pose_rolls", "mixamo_scale_0.01"])
def test_embed_adds_the_animation_to_a_copy_of_the_character(tmp_path, bpy_module, cli_runner, node_exe, case):
    """--embed: mesh, materials, skin and the existing animation unchanged; validator clean; plays in Blender."""
    from mocanet_anim.formats.checks import ValidatorUnavailable, validate_gltf

    bpy = bpy_module
    _build(bpy, **CASES[case])
    # an existing animation on the character, which must survive
    arm = bpy.data.objects["Armature"]
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="POSE")
    pb = arm.pose.bones[0]
    pb.rotation_mode = "XYZ"
    for f, ang in ((1, 0.0), (10, 0.5)):
        pb.rotation_euler = (ang, 0.0, 0.0)
        pb.keyframe_insert("rotation_euler", frame=f)
    bpy.ops.object.mode_set(mode="OBJECT")
    mat = bpy.data.materials.new("Skin")
    bpy.data.objects["Body"].data.materials.append(mat)
    char = tmp_path / "char.glb"
    bpy.ops.export_scene.gltf(filepath=str(char), export_format="GLB", export_animations=True)
    before_doc, before_bin = _glb_parts(char)
    assert before_doc.get("animations"), "Blender exported no animation"
    joints = synthetic_joints(24, seed=4)
    src = tmp_path / "clip.npz"
    Joints3D(joints=joints, fps=30.0).save(src)
    out = tmp_path / "embedded.glb"
    invoke(cli_runner, ["convert", src, "--rig", char, "--embed", "-o", out])
    doc, blob = _glb_parts(out)
    for key in ("meshes", "materials", "skins", "nodes", "scenes", "textures", "images"):
        assert doc.get(key) == before_doc.get(key), key
    assert doc["animations"][: len(before_doc["animations"])] == before_doc["animations"]
    assert len(doc["animations"]) == len(before_doc["animations"]) + 1
    assert doc["accessors"][: len(before_doc["accessors"])] == before_doc["accessors"]
    assert blob[: len(before_bin)] == before_bin  # the character's binary data, byte for byte
    try:
        report = validate_gltf(out, node=node_exe)
    except ValidatorUnavailable as exc:
        missing(str(exc))  # a skip, or a failure under MOCANET_REQUIRE_SHARED=1
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"][:5]
    # plays on the character in Blender: import, pick the new action, compare limb directions
    rig = resolve_rig(char)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.context.scene.render.fps = 30  # the glTF importer turns seconds into frames at the scene's rate
    bpy.ops.import_scene.gltf(filepath=str(out))
    arm = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    action = next(a for a in bpy.data.actions if a.name.startswith("embedded"))
    arm.animation_data.action = action
    start = int(round(action.frame_range[0]))
    pbones = [arm.pose.bones[n] for n in rig.bone_names]
    got = np.zeros((24, skeleton.NUM_JOINTS, 3))
    for t in range(24):
        bpy.context.scene.frame_set(start + t)
        heads = np.array([tuple(arm.matrix_world @ p.head) for p in pbones])
        heads = np.stack([heads[:, 0], heads[:, 2], -heads[:, 1]], axis=-1)
        for j, site in enumerate(rig.sites):
            got[t, j] = heads[list(site.bones)].mean(axis=0)
    err = bone_direction_errors(got, joints)[:, 1:]
    assert np.median(err) < 5.0, np.median(err, axis=0).round(2)


@pytest.mark.parametrize("case", ["mixamo_a_pose_rolls", "mixamo_scale_0.01"])
def test_embed_with_a_usd_character_writes_a_layer_for_its_skeleton(tmp_path, bpy_module, cli_runner, case):
    """--embed with a Blender USD character: an animation layer that, sublayered over the character, plays on it."""
    from pxr import Usd, UsdGeom

    from mocanet_anim import formats
    from mocanet_anim.rigs import animation_joints

    _build(bpy_module, **CASES[case])
    char = tmp_path / "char.usda"
    _export(bpy_module, char)
    before = char.read_bytes()
    joints = synthetic_joints(24, seed=5)
    src = tmp_path / "clip.npz"
    Joints3D(joints=joints, fps=30.0).save(src)
    layer = tmp_path / "anim.usda"
    invoke(cli_runner, ["convert", src, "--rig", char, "--embed", "-o", layer])
    assert char.read_bytes() == before  # the character is not touched
    # a shot: the animation layer over the character, in the character's units and axes
    ref = Usd.Stage.Open(str(char))
    shot = tmp_path / "shot.usda"
    stage = Usd.Stage.CreateNew(str(shot))
    stage.SetTimeCodesPerSecond(30.0)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.GetStageUpAxis(ref))
    UsdGeom.SetStageMetersPerUnit(stage, UsdGeom.GetStageMetersPerUnit(ref))
    stage.GetRootLayer().subLayerPaths.append(layer.name)
    stage.GetRootLayer().subLayerPaths.append(char.name)
    stage.GetRootLayer().Save()
    back = formats.read(shot)
    assert back.num_frames == 24
    err = bone_direction_errors(animation_joints(back, resolve_rig(shot)), joints)
    assert np.median(err) < 5.0
    assert np.median(err[:, [2, 3, 5, 6, 9, 10, 12, 13]]) < 0.5  # arms and legs


@pytest.fixture(scope="module")
def rendered_clip(tmp_path_factory, shared_data):
    """A held-out mocap motion (test split) rendered to video from a 3/4 view, its pose track, and its 3D truth
    facing +Z the way ``export`` turns its result."""
    from mocanet_anim import render
    from mocanet_anim.api import extract
    from mocanet_anim.motion.world import facing_yaw, rot_y
    from mocanet_anim.types import PoseTrack2D

    truth = held_out_walk(shared_data)
    folder = tmp_path_factory.mktemp("rendered")
    cam = render.fit_camera(truth.joints, 384, 384, yaw=-40.0, pitch=10.0)
    video = folder / "clip.mp4"
    render.render_video(truth, video, cam, 30.0)
    track = folder / "clip.npz"
    extract(video).save(track)
    clean = folder / "clean.npz"  # the same view's exact 2D (what a perfect detector would give)
    px = render.project(truth, cam)
    PoseTrack2D(px.astype(np.float32), np.ones(px.shape[:2], np.float32), 30.0, (384, 384)).save(clean)
    j = truth.joints.astype(np.float64)
    return track, clean, j @ rot_y(facing_yaw(j, 15)).T


def _export_onto_character(bpy_module, cli_runner, tmp_path, case, track, truth):
    """``export`` of ``track`` onto the ``case`` character built in Blender, imported back into Blender:
    the bone direction errors (degrees, ``(T, 13)``, the nose left out) against ``truth``."""
    _build(bpy_module, **CASES[case])
    char = tmp_path / "char.glb"
    _export(bpy_module, char)
    out = tmp_path / "anim.glb"
    res = invoke(
        cli_runner, ["export", track, "--rig", char, "-o", out, "--no-mesh", "--root-motion", "in-place", "--json"]
    )
    frames = json.loads(res.stdout)["frames"]
    assert frames == len(truth)
    got = _imported_joints(bpy_module, out, resolve_rig(char), frames)
    return bone_direction_errors(got, truth)[:, 1:]  # the nose is a point on the head, not a joint


@pytest.mark.parametrize("case", list(CASES))
def test_export_video_onto_blender_character_end_to_end(tmp_path, bpy_module, cli_runner, rendered_clip, case):
    """``export`` of a rendered clip with the shipped model onto each character, imported into Blender.

    The whole chain — MediaPipe, the model blended with MediaPipe's 3D, world recovery, IK on the
    character, glTF, Blender — against the clip's known 3D. Monocular 3D is the limit here (about 15°
    median on held-out motion, docs/RESULTS.md and bench_export --accuracy), far above the chain from
    known 3D onto the character (< 5° above, < 2° on arms and legs); the bar catches a mapping,
    rest-pose or axis error, which shows as tens of degrees.
    """
    track, _, truth = rendered_clip
    err = _export_onto_character(bpy_module, cli_runner, tmp_path, case, track, truth)
    print(f"{case}: median limb direction error {np.median(err):.1f} deg")
    assert np.median(err) < 20.0, np.median(err, axis=0).round(1)


@pytest.mark.parametrize("case", list(CASES))
def test_clean_2d_of_held_out_motion_drives_a_blender_character(tmp_path, bpy_module, cli_runner, rendered_clip, case):
    """``export`` of the held-out clip's exact 2D (no detector error; every confidence 1, so the packaged
    exact-2D lifter lifts it) onto each Blender-made character (A-pose, bone rolls), imported into
    Blender, against the clip's known 3D.

    Measured: 8.9 degrees median bone direction error, with the exact-2D lifter's mirror average, its
    up head and the levelled path (10.1 before them, 10.9 with the previous 128-channel lifter, 11.3
    with the one before it and the previous chain; ``--lift mocanet``: 16.3 then). The bar is the
    10 degrees the product aims at (docs/RESULTS_lift.md)."""
    _, clean, truth = rendered_clip
    err = _export_onto_character(bpy_module, cli_runner, tmp_path, case, clean, truth)
    print(f"{case}: median bone direction error from clean 2D {np.median(err):.1f} deg")
    assert np.median(err) <= 10.0, np.median(err, axis=0).round(1)
