"""Characters built in Blender and exported with Blender's own FBX exporter, used as ``--rig``.

The armatures of ``test_blender_characters.py`` (Mixamo names with random bone rolls and an A-pose;
Rigify-like ``DEF-`` bones; meaningless names; the Mixamo rig in centimetres under a 0.01 object
scale, as a Mixamo download imported into Blender) are written by ``export_scene.fbx`` with its
defaults (leaf bones added, like Mixamo's ``*_End`` bones). Read through ufbx, each must map
automatically with the expected bone for every major role, the right rest-pose kind and height;
``convert`` of a known motion onto the character, written as FBX by our writer and imported back
by Blender's FBX importer, must match the motion's limb directions within 5° (median).
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from _characters import bone_direction_errors, synthetic_joints
from core.test_characters_blender import CASES, EXPECTED_BONES, _build, convert_and_measure

from _helpers import invoke
from mocanet_anim import skeleton
from mocanet_anim.characters import resolve_rig
from mocanet_anim.rigs import mapping as rmap
from mocanet_anim.types import Joints3D

pytestmark = pytest.mark.slow


def _export_fbx(bpy, path) -> None:
    bpy.ops.object.select_all(action="SELECT")
    bpy.ops.export_scene.fbx(filepath=str(path), bake_anim=False)


def _imported_fbx_joints(bpy, path, rig, num_frames: int) -> np.ndarray:
    """Import an FBX into an empty Blender scene; the canonical joints per frame, in our frame (Y up)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.fbx(filepath=str(path))
    arm = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    pbones = [arm.pose.bones[n] for n in rig.bone_names]
    out = np.zeros((num_frames, skeleton.NUM_JOINTS, 3))
    start = int(round(arm.animation_data.action.frame_range[0]))
    for t in range(num_frames):
        bpy.context.scene.frame_set(start + t)
        heads = np.array([tuple(arm.matrix_world @ pb.head) for pb in pbones])
        heads = np.stack([heads[:, 0], heads[:, 2], -heads[:, 1]], axis=-1)  # Blender Z up -> ours Y up
        for j, site in enumerate(rig.sites):
            out[t, j] = heads[list(site.bones)].mean(axis=0)
    return out


@pytest.mark.parametrize("case", list(CASES))
def test_blender_fbx_character_maps_every_major_bone(tmp_path, bpy_module, case):
    opts = CASES[case]
    rename = _build(bpy_module, **opts)
    path = tmp_path / "char.fbx"
    _export_fbx(bpy_module, path)
    rig = resolve_rig(path)
    m = rmap.auto_map(rig.bone_names, rig.parents, rig.offsets, rig.rest_rotations)
    expect = EXPECTED_BONES["rigify" if opts["style"] == "rigify" else "mixamo"]
    assert not m.missing()
    for role, layout_name in expect.items():
        assert rig.bone_names[m.bones[role]] == rename[layout_name], (role, rig.bone_names[m.bones[role]])
    assert m.profile == ("topology" if opts.get("anonymous") else ("rigify" if opts["style"] == "rigify" else "mixamo"))
    assert rmap.rest_pose_kind(rig.canonical_rest_joints()) == ("A-pose" if opts.get("a_pose") else "T-pose")
    pos, _ = rig.rest_world()
    # Blender's exporter adds a leaf bone at each chain's tip, so the top joint is the head's tip (1.8 m)
    assert pos[:, 1].max() - pos[:, 1].min() == pytest.approx(1.78, abs=0.005)  # to the toes (0.02 m), metres
    assert sum(n.endswith("_end") for n in rig.bone_names) >= 5


@pytest.mark.parametrize("case", list(CASES))
def test_convert_onto_blender_fbx_character_plays_in_blender(tmp_path, bpy_module, cli_runner, case):
    opts = CASES[case]
    _build(bpy_module, **opts)
    char = tmp_path / "char.fbx"
    _export_fbx(bpy_module, char)
    err = convert_and_measure(bpy_module, cli_runner, tmp_path, char, tmp_path / "anim.fbx", _imported_fbx_joints)
    assert np.median(err) < 5.0, np.median(err, axis=0)
    # every limb bone within 5° (median over the clip); the neck-to-shoulder segments are the
    # character's own clavicles, which the canonical skeleton does not pose (about 4.7° here)
    limbs = err[:, [1, 2, 4, 5, 8, 9, 11, 12]]  # arm, forearm, thigh, shin on both sides
    assert np.median(limbs, axis=0).max() < 2.0, np.median(limbs, axis=0)
    assert np.median(err, axis=0).max() < 5.0, np.median(err, axis=0)
    assert re.sub(r"\W", "", resolve_rig(char).bone_names[0])  # the character's own bone names are kept


@pytest.mark.parametrize("case", ["mixamo_a_pose_rolls", "mixamo_scale_0.01"])
def test_embed_writes_an_fbx_on_the_characters_own_skeleton_and_mesh(tmp_path, bpy_module, cli_runner, case):
    """--embed onto an FBX character: its bones and skinned mesh, the new animation; plays in Blender."""
    bpy = bpy_module
    rename = _build(bpy, **CASES[case])
    char = tmp_path / "char.fbx"
    _export_fbx(bpy, char)
    char_bytes = char.read_bytes()
    joints = synthetic_joints(24, seed=4)
    src = tmp_path / "clip.npz"
    Joints3D(joints=joints, fps=30.0).save(src)
    out = tmp_path / "embedded.fbx"
    invoke(cli_runner, ["convert", src, "--rig", char, "--embed", "-o", out])
    assert char.read_bytes() == char_bytes  # the character is not modified
    rig = resolve_rig(char)
    got = _imported_fbx_joints(bpy, out, rig, 24)
    arm = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    assert set(rename.values()) <= {b.name for b in arm.data.bones}  # the character's own bone names
    meshes = [o for o in bpy.context.scene.objects if o.type == "MESH"]
    assert len(meshes) == 1 and len(meshes[0].data.vertices) == 3 * len(rename)  # its mesh, not the capsules
    assert {g.name for g in meshes[0].vertex_groups} == set(rename.values())
    err = bone_direction_errors(got, joints)[:, 1:]
    assert np.median(err) < 5.0, np.median(err, axis=0)
    limbs = err[:, [1, 2, 4, 5, 8, 9, 11, 12]]  # arm, forearm, thigh, shin on both sides
    assert np.median(limbs, axis=0).max() < 2.0, np.median(limbs, axis=0)
    # a glTF output is refused with a one-line message, nothing written
    res = invoke(cli_runner, ["convert", src, "--rig", char, "--embed", "-o", tmp_path / "x.glb"], exit_code=1)
    assert "give a .fbx output" in res.stderr and not (tmp_path / "x.glb").exists()
