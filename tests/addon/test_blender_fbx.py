"""The add-on's FBX path inside Blender (bpy 5.0.1, headless): the CLI writes ``.fbx`` with the
``blender`` preset and Blender's FBX importer reads it back.

One real CLI run per format (the ``real_imports`` fixture, through the operator and its timer): the
FBX import must give the armature the GLB import gives, joint for joint on every frame. The bake and
failure tests then reuse the FBX file that run wrote, through the same function the timer calls.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest

pytestmark = pytest.mark.slow

TOLERANCE = 0.005  # of the rig's height


def test_fbx_gives_the_glb_armature_on_every_frame(real_imports):
    glb, fbx = real_imports["GLB"], real_imports["FBX"]
    assert fbx["bones"] == glb["bones"]
    np.testing.assert_allclose(fbx["matrix_world"], glb["matrix_world"], atol=1e-6)  # same scale and orientation
    np.testing.assert_allclose(glb["matrix_world"], np.eye(4), atol=1e-6)
    height = glb["rest"][:, 2].max() - glb["rest"][:, 2].min()
    assert 1.0 < height < 2.5  # metres, Z up: neither cm nor Y up
    assert np.abs(fbx["rest"] - glb["rest"]).max() < TOLERANCE * height
    assert list(fbx["frames"]) == list(glb["frames"])
    worst = moved = 0.0
    for f, heads in glb["frames"].items():
        worst = max(worst, float(np.linalg.norm(fbx["frames"][f] - heads, axis=1).max()))
        moved = max(moved, float(np.linalg.norm(heads - glb["rest"], axis=1).max()))
    print(f"FBX vs GLB: worst joint {worst / height:.2e} of the height over {len(glb['frames'])} frames")
    assert moved > 0.05 * height  # the motion is far from the rest pose, so the comparison means something
    assert worst < TOLERANCE * height, f"worst joint {worst:.5f} m, height {height:.3f} m"


def test_fbx_names_fps_and_frame_range(real_imports, blender_helpers, clip):
    glb, fbx = real_imports["GLB"], real_imports["FBX"]
    n = blender_helpers.CLIP_FRAMES
    for rec in (glb, fbx):
        assert rec["name"] == clip.stem and rec["action"] == clip.stem
        assert rec["fps"] == pytest.approx(blender_helpers.FPS)  # the scene was at 24 fps
        assert rec["keys_per_curve"] == {n}
        assert rec["keyed_frames"] == list(range(rec["scene_range"][0], rec["scene_range"][0] + n))
        assert rec["scene_range"] == tuple(round(x) for x in rec["action_range"])
        assert rec["calls"] >= 2 and rec["progress"] == pytest.approx(1.0)
        assert rec["status"] == f"Imported {clip.name}: {n} frames at {blender_helpers.FPS} fps on '{clip.stem}'"
        assert rec["file"].is_file()
    assert fbx["scene_range"] == glb["scene_range"]  # the first key on the same frame from both importers
    fbx_cmd, glb_cmd = fbx["log"].splitlines()[0].split(), glb["log"].splitlines()[0].split()
    assert (
        fbx_cmd[fbx_cmd.index("-o") + 1] == str(fbx["file"]) and fbx["file"].read_bytes()[:18] == b"Kaydara FBX Binary"
    )
    assert fbx_cmd[fbx_cmd.index("--preset") + 1] == "blender"
    assert glb_cmd[glb_cmd.index("-o") + 1] == str(glb["file"]) and "--preset" not in glb_cmd  # GLB as before
    stages_fbx = [ln for ln in fbx["log"].splitlines() if '"event": "stage"' in ln]
    stages_glb = [ln for ln in glb["log"].splitlines() if '"event": "stage"' in ln]
    assert len(stages_fbx) == len(stages_glb) > 0  # the same progress events drive the bar


def _job(ops, clip, path, apply_to=""):
    return ops.ImportJob(None, clip, path, apply_to)


def _done(runner, path, log=""):
    return runner.JobState("done", 1.0, "Done", result={"output": str(path), "frames": 16, "fps": 30.0}, log_path=log)


def test_bake_from_fbx(bpy_module, addon, blender_helpers, real_imports, clip):
    """'Selected Armature' on an FBX import: the artist's armature follows the GLB import's joints."""
    bpy, ops = bpy_module, addon.operators
    glb, fbx = real_imports["GLB"], real_imports["FBX"]
    src = ops.import_result(_job(ops, clip, fbx["file"]), {"output": str(fbx["file"]), "fps": 30.0})
    tgt = blender_helpers.artist_armature(bpy, src)
    bpy.data.objects.remove(src, do_unlink=True)  # the bake below imports its own helper copy
    before = blender_helpers.snapshot(bpy)
    ops._finish(_job(ops, clip, fbx["file"], apply_to=tgt.name), _done(addon.runner, fbx["file"], "x.log"))
    st = bpy.context.window_manager.mocanet_motion
    assert st.last_error == "" and st.last_armature == tgt.name
    after = blender_helpers.snapshot(bpy)
    assert after["actions"] - before["actions"] == {tgt.animation_data.action.name}
    assert tgt.animation_data.action.name.startswith(clip.stem)
    assert {c: v for c, v in after.items() if c != "actions"} == {c: v for c, v in before.items() if c != "actions"}
    scene = bpy.context.scene
    height = glb["rest"][:, 2].max() - glb["rest"][:, 2].min()
    names = ["mixamorig1:" + n.split(":", 1)[-1] for n in glb["bones"]]
    worst = 0.0
    for f, heads in glb["frames"].items():
        scene.frame_set(f)
        got = np.array([tuple(tgt.matrix_world @ tgt.pose.bones[n].head) for n in names])
        worst = max(worst, float(np.linalg.norm(got - heads, axis=1).max()))
    print(f"bake from FBX: worst joint {worst / height:.2e} of the height")
    assert worst < 0.01 * height, f"worst bone position error {worst:.4f} m, height {height:.3f} m"
    assert all(len(fc.keyframe_points) == blender_helpers.CLIP_FRAMES for fc in blender_helpers.fcurves(tgt))


def test_failed_fbx_import_leaves_the_scene_clean(bpy_module, addon, blender_helpers, real_imports, clip, tmp_path):
    bpy, ops = bpy_module, addon.operators
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 24, 1.0
    before = blender_helpers.snapshot(bpy)
    # a file Blender's FBX importer cannot read
    broken = tmp_path / f"{clip.stem}.fbx"
    data = real_imports["FBX"]["file"].read_bytes()
    broken.write_bytes(data[: len(data) // 2])
    ops._finish(_job(ops, clip, broken), _done(addon.runner, broken, "x.log"))
    err = bpy.context.window_manager.mocanet_motion.last_error
    assert err.startswith(f"Could not import {broken.name}: Couldn't open file ") and err.endswith("(log: x.log)")
    assert "\n" not in err  # one line, for the panel and the popup
    assert blender_helpers.snapshot(bpy) == before and scene.render.fps == 24
    # a file it imports in full (armature, mesh, material, action), then the bake target is gone
    good = tmp_path / "whole" / broken.name
    good.parent.mkdir()
    shutil.copyfile(real_imports["FBX"]["file"], good)
    ops._finish(_job(ops, clip, good, apply_to="Gone"), _done(addon.runner, good, "x.log"))
    err = bpy.context.window_manager.mocanet_motion.last_error
    assert "the armature 'Gone' to bake onto is gone" in err
    assert blender_helpers.snapshot(bpy) == before and scene.render.fps == 24  # the importer had set 30


def test_fbx_importer_disabled(bpy_module, addon, blender_helpers, clip, model_file):
    import addon_utils  # noqa: PLC0415

    bpy = bpy_module
    prefs = bpy.context.preferences.addons[blender_helpers.PACKAGE].preferences
    assert prefs.default_format == "GLB" and {"GLB", "FBX"} == {
        i.identifier for i in prefs.bl_rna.properties["default_format"].enum_items
    }
    before = blender_helpers.snapshot(bpy)
    addon_utils.disable("io_scene_fbx")
    try:
        with pytest.raises(RuntimeError, match="FBX importer is not enabled: enable 'FBX format'"):
            bpy.ops.mocanet.import_video(filepath=str(clip), model_path=str(model_file), output_format="FBX")
    finally:
        addon_utils.enable("io_scene_fbx")
    assert addon.operators.current_job() is None
    assert blender_helpers.snapshot(bpy) == before
