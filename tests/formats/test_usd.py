"""USD writer and reader: UsdValidation, UsdSkel layout, stage metadata, units/axes, round trip."""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Usd, UsdGeom, UsdSkel

from mocanet_anim import formats
from mocanet_anim.formats import checks, usd
from mocanet_anim.formats._math import world_matrices
from mocanet_anim.formats._usd_common import forget_cached_layer


@pytest.mark.parametrize("ext", ["usda", "usdc", "usdz"])
@pytest.mark.parametrize(("units", "up"), [("m", "Y"), ("cm", "Z")])
def test_every_registered_validator_passes(tmp_path, anim, ext, units, up):
    out = tmp_path / f"clip.{ext}"
    formats.write(anim, out, units=units, up_axis=up)
    assert checks.validate_usd(out) == []


def test_validators_do_catch_a_bad_stage(tmp_path):
    bad = tmp_path / "bad.usda"
    bad.write_text('#usda 1.0\n\ndef Xform "A" { rel skel:skeleton = </Nowhere>\n}\n')
    assert checks.validate_usd(bad)  # no metersPerUnit, upAxis, defaultPrim, ...


def test_stage_layout_and_metadata(tmp_path, anim):
    out = tmp_path / "clip.usda"
    formats.write(anim, out)
    stage = Usd.Stage.Open(str(out))
    assert stage.GetDefaultPrim().GetPath() == "/Character"
    assert stage.GetDefaultPrim().IsA(UsdSkel.Root)
    assert UsdGeom.GetStageUpAxis(stage) == "Y"
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert "metersPerUnit = 1" in out.read_text()  # authored, never left to the 0.01 fallback
    assert stage.GetTimeCodesPerSecond() == 30.0 and stage.GetFramesPerSecond() == 30.0
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0.0, anim.num_frames - 1.0)
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Character/Skeleton"))
    joints = list(skel.GetJointsAttr().Get())
    assert all(":" not in j for j in joints)
    assert joints[:3] == ["Hips", "Hips/Spine", "Hips/Spine/Head"]
    assert list(skel.GetJointNamesAttr().Get()) == list(anim.joint_names)
    assert UsdSkel.Topology(skel.GetJointsAttr().Get()).Validate()[0]
    src = UsdSkel.BindingAPI(skel.GetPrim()).GetAnimationSourceRel().GetTargets()
    assert [str(p) for p in src] == ["/Character/Skeleton/Animation"]
    skel_anim = UsdSkel.Animation(stage.GetPrimAtPath(src[0]))
    for attr in (skel_anim.GetTranslationsAttr(), skel_anim.GetRotationsAttr(), skel_anim.GetScalesAttr()):
        assert attr.GetNumTimeSamples() == anim.num_frames
        assert len(attr.Get(0)) == anim.num_bones
    # bindTransforms = rest world matrices (row-vector layout in USD)
    bind = np.array(skel.GetBindTransformsAttr().Get()).reshape(-1, 4, 4).transpose(0, 2, 1)
    np.testing.assert_allclose(bind, world_matrices(anim, rest=True), atol=1e-9)
    body = UsdSkel.BindingAPI(stage.GetPrimAtPath("/Character/Body"))
    assert [str(p) for p in body.GetSkeletonRel().GetTargets()] == ["/Character/Skeleton"]
    assert len(body.GetJointIndicesAttr().Get()) == len(UsdGeom.Mesh(body.GetPrim()).GetPointsAttr().Get())


def test_no_mesh_leaves_only_the_skeleton(tmp_path, anim):
    out = tmp_path / "clip.usdc"
    formats.write(anim, out, mesh=False)
    stage = Usd.Stage.Open(str(out))
    assert not stage.GetPrimAtPath("/Character/Body")
    assert checks.validate_usd(out) == []


def _skel_world_positions(path, frame):
    stage = Usd.Stage.Open(str(path))
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath("/Character/Skeleton"))
    q = UsdSkel.Cache().GetSkelQuery(skel)
    m = np.array(q.ComputeJointSkelTransforms(Usd.TimeCode(frame))).reshape(-1, 4, 4)
    return m[:, 3, :3], UsdGeom.GetStageMetersPerUnit(stage)


@pytest.mark.parametrize(("units", "up"), [("cm", "Y"), ("m", "Z"), ("cm", "Z")])
def test_units_and_up_axis_are_converted_at_the_edge(tmp_path, anim, units, up):
    out = tmp_path / "clip.usdc"
    formats.write(anim, out, units=units, up_axis=up)
    pos, mpu = _skel_world_positions(out, 5)
    assert mpu == {"m": 1.0, "cm": 0.01}[units]
    want = world_matrices(anim)[5, :, :3, 3]  # metres, Y up, facing +Z
    if up == "Z":
        want = np.stack([want[:, 0], -want[:, 2], want[:, 1]], axis=-1)  # Z up, facing -Y
    np.testing.assert_allclose(pos * mpu, want, atol=1e-5)
    head, hips = anim.joint_names.index("rig:Head"), 0
    up_i = 1 if up == "Y" else 2
    assert pos[head, up_i] > pos[hips, up_i]


def test_units_default_to_the_rigs(tmp_path, anim):
    class CmRig:
        units = "cm"
        up_axis = "Z"

    out = tmp_path / "clip.usda"
    formats.write(anim, out, rig=CmRig())
    stage = Usd.Stage.Open(str(out))
    assert UsdGeom.GetStageMetersPerUnit(stage) == 0.01 and UsdGeom.GetStageUpAxis(stage) == "Z"
    out = tmp_path / "explicit.usda"
    formats.write(anim, out, rig=CmRig(), units="m", up_axis="Y")  # explicit options win
    stage = Usd.Stage.Open(str(out))
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0 and UsdGeom.GetStageUpAxis(stage) == "Y"


@pytest.mark.parametrize("ext", ["usda", "usdc", "usdz"])
@pytest.mark.parametrize(("units", "up"), [("m", "Y"), ("cm", "Z")])
def test_reader_gives_back_the_animation(tmp_path, anim, same_animation, ext, units, up):
    out = tmp_path / f"clip.{ext}"
    formats.write(anim, out, units=units, up_axis=up)
    same_animation(formats.read(out), anim, rot_tol=1e-5, pos_tol=1e-5)


def test_joint_path_names_are_sanitised_and_unique():
    names = ("mixamorig:Hips", "a b", "9lives", "x:y:Spine", "L", "L")
    parents = np.array([-1, 0, 0, 0, 3, 3])
    assert usd.joint_tokens(names, parents) == [
        "Hips",
        "Hips/a_b",
        "Hips/_9lives",
        "Hips/Spine",
        "Hips/Spine/L",
        "Hips/Spine/L_1",
    ]


@pytest.mark.parametrize("ext", ["usda", "usdc", "usdz"])
def test_same_input_gives_identical_bytes(tmp_path, make_anim, ext):
    formats.write(make_anim(seed=5), tmp_path / f"one.{ext}")
    formats.write(make_anim(seed=5), tmp_path / f"two.{ext}")
    assert (tmp_path / f"one.{ext}").read_bytes() == (tmp_path / f"two.{ext}").read_bytes()


def test_reading_a_rewritten_file_gives_the_new_content(tmp_path, make_anim):
    out = tmp_path / "clip.usdc"
    formats.write(make_anim(frames=10), out)
    assert formats.read(out).num_frames == 10
    formats.write(make_anim(frames=7), out)
    assert formats.read(out).num_frames == 7


def test_only_moving_joints_are_animated(tmp_path, make_anim, same_animation):
    a = make_anim(frames=8)
    a.rotations[:, 3] = a.rest_rotations[3]  # a leaf that never moves
    out = tmp_path / "clip.usda"
    formats.write(a, out)
    stage = Usd.Stage.Open(str(out))
    anim_joints = list(UsdSkel.Animation(stage.GetPrimAtPath("/Character/Skeleton/Animation")).GetJointsAttr().Get())
    skel_joints = list(UsdSkel.Skeleton(stage.GetPrimAtPath("/Character/Skeleton")).GetJointsAttr().Get())
    assert skel_joints[3] not in anim_joints and len(anim_joints) == a.num_bones - 1
    assert checks.validate_usd(out) == []
    same_animation(formats.read(out), a)  # the still joint comes back from restTransforms


def test_a_scaled_skeleton_placement_is_baked_into_the_offsets(tmp_path):
    """A Skeleton under a 0.01-scaled prim (Blender's armature scale) reads back at its real size."""
    from pxr import Gf, Usd, UsdGeom

    from mocanet_anim import formats
    from mocanet_anim.rigs import forward_kinematics, load_rig, solve_ik
    from mocanet_anim.types import Joints3D

    rig = load_rig("mixamo")
    rng = np.random.default_rng(3)
    joints = rig.canonical_rest_joints()[None].repeat(4, 0) + rng.normal(scale=0.01, size=(4, 15, 3))
    anim = solve_ik(Joints3D(joints, 30.0), rig)
    path = tmp_path / "scaled.usda"
    formats.write(anim, path, rig=rig, units="m", mesh=False)
    stage = Usd.Stage.Open(str(path))
    UsdGeom.Xformable(stage.GetDefaultPrim()).AddScaleOp().Set(Gf.Vec3f(0.01, 0.01, 0.01))
    stage.GetRootLayer().Save()
    forget_cached_layer(path)
    back = formats.read(path)
    want, _ = forward_kinematics(anim)
    got, _ = forward_kinematics(back)
    rest_want, _ = forward_kinematics(
        anim.__class__(
            anim.joint_names,
            anim.parents,
            anim.rest_translations,
            anim.rest_rotations,
            anim.rest_rotations[None],
            anim.rest_translations[:1],
            anim.fps,
        )
    )
    rest_got, _ = forward_kinematics(
        back.__class__(
            back.joint_names,
            back.parents,
            back.rest_translations,
            back.rest_rotations,
            back.rest_rotations[None],
            back.rest_translations[:1],
            back.fps,
        )
    )
    np.testing.assert_allclose(got, 0.01 * want, atol=1e-6)
    np.testing.assert_allclose(rest_got, 0.01 * rest_want, atol=1e-6)
