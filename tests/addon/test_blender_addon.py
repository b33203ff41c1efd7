"""The extension inside Blender (bpy 5.0.1, headless), installed from the built zip.

Background mode runs no timers, so the tests call the timer's function (``operators.tick``)
themselves until it stops, exactly as ``bpy.app.timers`` would in the UI.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow


def _import(bpy, addon, helpers, video, model_file, **opts):
    """Run the import operator (timer path) and drive the timer until it stops."""
    ops = addon.operators
    result = bpy.ops.mocanet.import_video(filepath=str(video), model_path=str(model_file), **opts)
    assert result == {"FINISHED"}
    assert bpy.app.timers.is_registered(ops.tick)
    assert ops.current_job() is not None and bpy.context.window_manager.mocanet_motion.running
    calls = helpers.drive(ops)
    assert ops.current_job() is None and not bpy.context.window_manager.mocanet_motion.running
    return calls


# ------------------------------------------------------------------------------------------
# install and registration


def test_installs_from_zip_and_registers(bpy_module, addon, _installed, blender_helpers, cli_exe):
    bpy = bpy_module
    assert Path(addon.__file__).parent == _installed
    assert Path(bpy.utils.user_resource("EXTENSIONS")) in _installed.parents
    assert blender_helpers.PACKAGE in bpy.context.preferences.addons
    for idname in (
        "MOCANET_OT_import_video",
        "MOCANET_OT_cancel",
        "MOCANET_OT_apply_to_armature",
        "MOCANET_OT_check_cli",
    ):
        assert hasattr(bpy.types, idname), idname
    panel = bpy.types.MOCANET_PT_motion_from_video
    assert (panel.bl_space_type, panel.bl_region_type, panel.bl_category) == ("VIEW_3D", "UI", "Mocap")
    prefs = bpy.context.preferences.addons[blender_helpers.PACKAGE].preferences
    assert type(prefs).__name__ == "MocanetPreferences"
    for name in ("executable", "default_rig", "default_format", "model_path", "bone_map"):
        assert name in prefs.bl_rna.properties, name
    assert addon.operators.menu_import in bpy.types.TOPBAR_MT_file_import._dyn_ui_initialize()
    assert bpy.ops.mocanet.check_cli() == {"FINISHED"}
    assert prefs.last_check.startswith("mocanet-anim, version ") and str(cli_exe) in prefs.last_check


# ------------------------------------------------------------------------------------------
# import with the real CLI


def test_import_with_real_cli(real_imports, blender_helpers, clip):
    """The operator, the real CLI and the timer (the ``real_imports`` run; GLB here, FBX in ``test_blender_fbx``)."""
    from mocanet_anim.rigs import load_rig  # noqa: PLC0415

    rec = real_imports["GLB"]
    assert rec["calls"] >= 2  # polled while the child ran, then once more to import
    assert rec["name"] == clip.stem and rec["action"] == clip.stem
    assert set(rec["bones"]) == set(load_rig("mixamo").bone_names)
    n = blender_helpers.CLIP_FRAMES
    assert rec["keys_per_curve"] == {n}
    frames = rec["keyed_frames"]
    assert frames == list(range(frames[0], frames[0] + n))  # one key per frame
    assert rec["fps"] == pytest.approx(blender_helpers.FPS)  # the scene was at 24 fps
    assert rec["scene_range"] == (frames[0], frames[-1])
    assert rec["log"].startswith("$ ") and rec["file"].is_file()


def test_apply_to_selected_mixamo_armature(bpy_module, addon, blender_helpers, clip, model_file):
    bpy = bpy_module
    _import(bpy, addon, blender_helpers, clip, model_file, rig="mixamo")
    src = bpy.data.objects[bpy.context.window_manager.mocanet_motion.last_armature]
    tgt = blender_helpers.artist_armature(bpy, src)
    rest_before = {b.name: b.matrix_local.copy() for b in tgt.data.bones}
    for o in bpy.context.view_layer.objects:
        o.select_set(o in (src, tgt))
    bpy.context.view_layer.objects.active = tgt
    assert bpy.ops.mocanet.apply_to_armature() == {"FINISHED"}
    assert tgt.animation_data.action is not None
    assert {b.name: b.matrix_local for b in tgt.data.bones} == rest_before  # rest pose and rolls kept
    scene = bpy.context.scene
    heads = [src.matrix_world @ b.head_local for b in src.data.bones]
    height = max(h.z for h in heads) - min(h.z for h in heads)
    assert height > 0.5
    worst = moved = 0.0
    n = 0
    for f in range(scene.frame_start, scene.frame_end + 1):
        scene.frame_set(f)
        for pb in src.pose.bones:
            t = tgt.pose.bones["mixamorig1:" + pb.name.split(":", 1)[-1]]
            worst = max(worst, ((tgt.matrix_world @ t.head) - (src.matrix_world @ pb.head)).length)
            moved = max(moved, ((src.matrix_world @ pb.head) - (src.matrix_world @ pb.bone.head_local)).length)
            n += 1
    assert n == blender_helpers.CLIP_FRAMES * len(src.pose.bones)
    print(f"apply: worst {worst:.5f} m, height {height:.3f} m, largest move from rest {moved:.3f} m")
    assert moved > 0.05 * height  # the motion is far from the rest pose, so the check means something
    assert worst < 0.01 * height, f"worst bone position error {worst:.4f} m, height {height:.3f} m"
    keyed = {fc.data_path for fc in blender_helpers.fcurves(tgt)}
    assert 'pose.bones["mixamorig1:Hips"].location' in keyed and 'pose.bones["Prop"].rotation_quaternion' not in keyed
    assert all(len(fc.keyframe_points) == blender_helpers.CLIP_FRAMES for fc in blender_helpers.fcurves(tgt))

    # the same in one step: rig "Selected Armature" animates and bakes onto the active armature
    first_action = tgt.animation_data.action
    objects_before = {o.name for o in bpy.data.objects}
    _import(bpy, addon, blender_helpers, clip, model_file, rig="SELECTED")
    assert bpy.context.window_manager.mocanet_motion.last_error == ""
    assert bpy.context.window_manager.mocanet_motion.last_armature == tgt.name
    assert {o.name for o in bpy.data.objects} == objects_before  # the helper import is removed
    assert tgt.animation_data.action not in (None, first_action)
    assert tgt.animation_data.action.name == f"{clip.stem}.001"  # the first import's action keeps "walk_clip"
    assert len(bpy.data.armatures) == 2  # nothing of the helper import is left
    worst = 0.0
    for f in range(scene.frame_start, scene.frame_end + 1):
        scene.frame_set(f)
        for pb in src.pose.bones:
            t = tgt.pose.bones["mixamorig1:" + pb.name.split(":", 1)[-1]]
            worst = max(worst, ((tgt.matrix_world @ t.head) - (src.matrix_world @ pb.head)).length)
    assert worst < 0.01 * height, f"Selected Armature: worst bone position error {worst:.4f} m"


def test_bone_map_names_and_conventions(addon):
    bm = addon.bonemap
    mapping, unmapped = bm.match_bones(
        ["mixamorig1:LeftArm", "upperarm_r", "Tail"], ["mixamorig:LeftArm", "mixamorig:RightArm"]
    )
    assert mapping == {"mixamorig1:LeftArm": "mixamorig:LeftArm", "upperarm_r": "mixamorig:RightArm"} and unmapped == [
        "Tail"
    ]
    assert bm.match_bones(["left_shoulder"], ["mixamorig:LeftArm"])[0] == {"left_shoulder": "mixamorig:LeftArm"}  # SMPL
    user = bm.parse_user_map("Tail = mixamorig:Hips; Other=mixamorig:Spine")
    assert bm.match_bones(["Tail"], ["mixamorig:Hips"], user)[0] == {"Tail": "mixamorig:Hips"}
    with pytest.raises(ValueError, match="no '='"):
        bm.parse_user_map("Tail mixamorig:Hips")
    assert bm.detect_convention(["pelvis", "spine_01", "upperarm_l", "thigh_l"]) == "ue5_mannequin"
    assert bm.detect_convention(["mixamorig:Hips", "mixamorig:LeftUpLeg", "mixamorig:LeftArm"]) == "mixamo"


# ------------------------------------------------------------------------------------------
# failures: a readable report, nothing half-imported


def test_cli_missing(bpy_module, addon, blender_helpers, clip, model_file):
    bpy = bpy_module
    prefs = bpy.context.preferences.addons[blender_helpers.PACKAGE].preferences
    prefs.executable = "/no/such/dir/mocanet-anim"
    before = blender_helpers.snapshot(bpy)
    with pytest.raises(RuntimeError, match="mocanet-anim not found at '/no/such/dir/mocanet-anim'"):
        bpy.ops.mocanet.import_video(filepath=str(clip), model_path=str(model_file))
    assert "Preferences" in bpy.context.window_manager.mocanet_motion.last_error
    assert addon.operators.current_job() is None and not bpy.app.timers.is_registered(addon.operators.tick)
    assert blender_helpers.snapshot(bpy) == before


def test_cli_fails_on_a_bad_video(bpy_module, addon, blender_helpers, bad_video, model_file):
    bpy = bpy_module
    before = blender_helpers.snapshot(bpy)
    _import(bpy, addon, blender_helpers, bad_video, model_file)
    err = bpy.context.window_manager.mocanet_motion.last_error
    assert "Error: " in err and "not a video file ffmpeg can read" in err  # the CLI's own message
    log = err.rsplit("(log: ", 1)[1].rstrip(")")
    assert Path(log).is_file() and "not a video file" in Path(log).read_text()
    assert blender_helpers.snapshot(bpy) == before


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="POSIX signals")
def test_cli_killed_mid_run(bpy_module, addon, blender_helpers, clip, model_file):
    bpy = bpy_module
    ops = addon.operators
    before = blender_helpers.snapshot(bpy)
    assert bpy.ops.mocanet.import_video(filepath=str(clip), model_path=str(model_file)) == {"FINISHED"}
    assert ops.tick() is not None  # the timer keeps running while the child works
    os.kill(ops.current_job().cli.proc.pid, signal.SIGKILL)
    blender_helpers.drive(ops)
    err = bpy.context.window_manager.mocanet_motion.last_error
    assert "killed (SIGKILL)" in err and "(log: " in err
    assert blender_helpers.snapshot(bpy) == before


def test_cancel_kills_the_child(bpy_module, addon, blender_helpers, clip, model_file):
    bpy = bpy_module
    ops = addon.operators
    before = blender_helpers.snapshot(bpy)
    assert bpy.ops.mocanet.import_video(filepath=str(clip), model_path=str(model_file)) == {"FINISHED"}
    proc = ops.current_job().cli.proc
    assert bpy.ops.mocanet.cancel() == {"FINISHED"}
    assert proc.poll() is not None and ops.current_job() is None
    assert "cancelled" in bpy.context.window_manager.mocanet_motion.status
    assert ops.tick() is None
    assert blender_helpers.snapshot(bpy) == before


def test_failure_after_import_leaves_nothing_behind(bpy_module, addon, blender_helpers, clip, model_file):
    """'Selected Armature' whose armature is deleted while the CLI runs: the import is rolled back."""
    bpy = bpy_module
    ops = addon.operators
    data = bpy.data.armatures.new("Gone")
    obj = bpy.data.objects.new("Gone", data)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    before = blender_helpers.snapshot(bpy)
    assert bpy.ops.mocanet.import_video(filepath=str(clip), model_path=str(model_file), rig="SELECTED") == {"FINISHED"}
    bpy.data.objects.remove(obj, do_unlink=True)
    bpy.data.armatures.remove(data)
    blender_helpers.drive(ops)
    err = bpy.context.window_manager.mocanet_motion.last_error
    assert "the armature 'Gone' to bake onto is gone" in err and "(log: " in err
    after = blender_helpers.snapshot(bpy)
    for coll in after:
        assert after[coll] <= before[coll], (coll, after[coll] - before[coll])
    assert not [a for a in bpy.data.actions if a.name.startswith(clip.stem)]


def test_wait_option_for_scripts(bpy_module, addon, blender_helpers, bad_video, model_file):
    """``wait=True`` blocks until the CLI ends and raises with its message (for headless scripts)."""
    bpy = bpy_module
    before = blender_helpers.snapshot(bpy)
    with pytest.raises(RuntimeError, match="not a video file ffmpeg can read"):
        bpy.ops.mocanet.import_video(filepath=str(bad_video), model_path=str(model_file), wait=True)
    assert addon.operators.current_job() is None
    assert blender_helpers.snapshot(bpy) == before
