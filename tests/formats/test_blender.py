"""Round trips through Blender's own importers (bpy 5.0.1, default options).

The checks themselves live in ``conftest.py`` (fixture ``blender_check``): each file is imported
with its importer's defaults (plus ``global_scale=0.01`` for a cm BVH, and the scene fps set before
a glTF import, since that importer has no fps option); the imported armature must have our frame
count, and for every frame and every joint its world joint positions must equal ours after the
importer's axis conversion (ours: Y up, facing +Z; Blender: Z up, facing -Y, so (x, y, z) ->
(x, -z, y)) within 0.5 % of the character's height; the head is above the hips and the character
faces -Y in Blender's rest pose.
"""

from __future__ import annotations

import pytest

from mocanet_anim import formats

pytestmark = pytest.mark.slow


@pytest.mark.parametrize(
    ("ext", "opts"),
    [
        (".bvh", {"units": "cm"}),
        (".bvh", {"units": "m"}),
        (".glb", {}),
        (".gltf", {"mesh": False}),
        (".usda", {}),
        (".usdc", {"units": "cm", "up_axis": "Z"}),
        (".usdz", {}),
    ],
)
def test_synthetic_round_trip(tmp_path, bpy_module, blender_check, anim, ext, opts):
    out = tmp_path / f"clip{ext}"
    formats.write(anim, out, **opts)
    scale = 0.01 if opts.get("units") == "cm" and ext == ".bvh" else None  # the scale option for cm BVH
    names, _, rest = blender_check.round_trip(bpy_module, anim, out, bvh_scale=scale)
    blender_check.facing_and_up(anim, rest, names, "rig:Head", "rig:Hips", "rig:LeftUpLeg", "rig:RightUpLeg")


@pytest.mark.parametrize("ext", [".glb", ".usda"])
def test_our_readers_read_blenders_exports(tmp_path, bpy_module, blender_check, anim, ext):
    """A user's own file: Blender re-exports our animation and our reader gets the same motion back."""
    import numpy as np

    from mocanet_anim.formats._math import character_height, world_matrices

    bpy = bpy_module
    ours = tmp_path / "ours.glb"
    formats.write(anim, ours)
    blender_check.round_trip(bpy, anim, ours)  # imported (checked), now export it with Blender
    bpy.context.scene.frame_start, bpy.context.scene.frame_end = 0, anim.num_frames - 1
    theirs = tmp_path / f"blender{ext}"
    if ext == ".glb":
        bpy.ops.export_scene.gltf(filepath=str(theirs), export_format="GLB", export_animations=True)
    else:
        bpy.ops.wm.usd_export(filepath=str(theirs), export_animation=True, export_armatures=True)
    back = formats.read(theirs)
    assert back.num_bones == anim.num_bones and back.num_frames == anim.num_frames
    assert back.fps == pytest.approx(anim.fps)
    plain = [n.replace(":", "_") for n in back.joint_names]  # Blender's USD export writes rig_Hips
    idx = [
        back.joint_names.index(n) if n in back.joint_names else plain.index(n.replace(":", "_"))
        for n in anim.joint_names
    ]
    got = world_matrices(back)[..., :3, 3][:, idx]
    want = world_matrices(anim)[..., :3, 3]
    assert np.abs(got - want).max() < 0.005 * character_height(anim)
