"""``--preset`` in ``export`` and ``convert``: engine conventions reach the written files."""

from __future__ import annotations

import numpy as np

from _helpers import invoke
from mocanet_anim import formats
from mocanet_anim.rigs import forward_kinematics


def _usd_stage_facts(path):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(path))
    return UsdGeom.GetStageUpAxis(stage), UsdGeom.GetStageMetersPerUnit(stage)


def test_export_with_the_unreal_preset(tmp_path, cli_runner, model_file, walk_track):
    plain, unreal = tmp_path / "plain.usda", tmp_path / "unreal.usda"
    invoke(cli_runner, ["export", walk_track, "--rig", "mixamo", "-o", plain, "--model", model_file])
    invoke(
        cli_runner,
        [
            "export",
            walk_track,
            "--rig",
            "mixamo",
            "-o",
            unreal,
            "--model",
            model_file,
            "--preset",
            "unreal",
            "--report",
            tmp_path / "r.json",
        ],
    )
    assert _usd_stage_facts(unreal) == ("Z", 0.01)
    a, b = formats.read(plain), formats.read(unreal)
    assert b.joint_names[0] == "root" and b.joint_names[1:] == a.joint_names
    # the same world joints, with the ground-plane motion moved onto the root bone
    wa, _ = forward_kinematics(a)
    wb, _ = forward_kinematics(b)
    assert np.allclose(wa, wb[:, 1:], atol=1e-4)
    hips = b.joint_names.index("mixamorig:Hips")
    assert np.allclose(wb[:, 0, [0, 2]], wb[:, hips, [0, 2]], atol=1e-6)  # the root carries the ground-plane path


def test_convert_with_the_blender_preset_changes_only_the_usd_axes(tmp_path, cli_runner):
    from mocanet_anim import render
    from mocanet_anim.types import Joints3D

    src, out = tmp_path / "walk.npz", tmp_path / "b.usda"
    motion = render.synthetic_motion("walk", 40, 30.0)
    Joints3D(motion.joints.astype(np.float32), 30.0).save(src)
    invoke(cli_runner, ["convert", src, "--rig", "mixamo", "-o", out, "--preset", "blender"])
    assert _usd_stage_facts(out) == ("Z", 1.0)
    assert formats.read(out).joint_names[0] == "mixamorig:Hips"
