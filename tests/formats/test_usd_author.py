"""formats.usd_author: an animation composed onto a referenced character asset (author, add_animation_layer)."""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdGeom, UsdSkel

from mocanet_anim.errors import FormatError, InputError, MocanetError, RigError
from mocanet_anim.formats import checks, usd
from mocanet_anim.formats._math import character_height
from mocanet_anim.rigs import forward_kinematics

SKEL = "/World/Hero/Skeleton"


def world_joints(stage, time_code, path=SKEL):
    """``(B, 4, 4)`` joint world transforms (column-vector layout) from ``UsdSkel.Cache``."""
    cache = UsdSkel.Cache()
    root = UsdSkel.Root(stage.GetPrimAtPath("/World/Hero"))
    cache.Populate(root, Usd.TraverseInstanceProxies())
    query = cache.GetSkelQuery(UsdSkel.Skeleton(stage.GetPrimAtPath(path)))
    assert query.GetAnimQuery(), "the Skeleton has no bound animation"
    xf = UsdGeom.XformCache(Usd.TimeCode(time_code))
    m = np.array(query.ComputeJointWorldTransforms(xf), dtype=np.float64).reshape(-1, 4, 4)
    return np.swapaxes(m, -1, -2)


def fk(anim):
    pos, rot = forward_kinematics(anim)
    return pos, rot


def test_joint_world_transforms_match_fk_at_several_time_codes(shot, clip):
    stage, asset = shot
    asset_bytes = asset.read_bytes()
    info = usd.author(clip, stage)
    assert info.skeleton_path == SKEL and info.animation_path == SKEL + "/Animation"
    assert len(info.joints) == clip.num_bones and info.dropped == ()
    pos, rot = fk(clip)
    tol = 1e-4 * character_height(clip)
    ratio = stage.GetTimeCodesPerSecond() / clip.fps  # 24 / 30
    for frame in (0, 3, 7, clip.num_frames - 1):
        m = world_joints(stage, frame * ratio)
        assert np.abs(m[:, :3, 3] - pos[frame]).max() < tol, frame
        assert np.abs(m[:, :3, :3] - rot[frame]).max() < 1e-4, frame
    # the skinned mesh follows: a quad's centre sits on its joint
    mesh = stage.GetPrimAtPath("/World/Hero/Body")
    skinning = UsdSkel.Cache()
    skinning.Populate(UsdSkel.Root(stage.GetPrimAtPath("/World/Hero")), Usd.TraverseInstanceProxies())
    query = skinning.GetSkelQuery(UsdSkel.Skeleton(stage.GetPrimAtPath(SKEL)))
    skinq = skinning.GetSkinningQuery(mesh)
    tc = Usd.TimeCode(5 * ratio)
    xforms = query.ComputeSkinningTransforms(tc)
    points = UsdGeom.Mesh(mesh).GetPointsAttr().Get()
    assert skinq.ComputeSkinnedPoints(xforms, points, tc)
    centres = np.array(points, dtype=np.float64).reshape(-1, 4, 3).mean(axis=1)
    assert np.abs(centres - pos[5]).max() < tol
    # the asset's layer is untouched, in memory and on disk
    assert asset.read_bytes() == asset_bytes
    assert not Sdf.Layer.Find(str(asset)).dirty
    stage.GetRootLayer().Save()
    assert asset.read_bytes() == asset_bytes


def test_only_the_edit_target_gets_opinions(shot, clip, tmp_path):
    stage, asset = shot
    before = stage.GetRootLayer().ExportToString()
    side = Sdf.Layer.CreateAnonymous("side.usda")
    stage.GetRootLayer().subLayerPaths.append(side.identifier)
    stage.SetEditTarget(Usd.EditTarget(side))
    root_before = stage.GetRootLayer().ExportToString()
    usd.author(clip, stage)
    assert stage.GetRootLayer().ExportToString() == root_before
    assert side.GetPrimAtPath(SKEL + "/Animation").typeName == "SkelAnimation"
    assert "SkelBindingAPI" in stage.GetPrimAtPath(SKEL).GetAppliedSchemas()
    assert before != root_before  # only the sublayer arc the test itself added


def test_two_takes_are_a_variant_set_and_switch(shot, clip, make_clip):
    stage, asset = shot
    other = make_clip(seed=7)
    usd.author(clip, stage, take="walk")
    info = usd.author(other, stage, take="run")
    assert info.variant_set == "take" and info.variant_prim == SKEL
    vset = stage.GetPrimAtPath(SKEL).GetVariantSets().GetVariantSet("take")
    assert vset.GetVariantNames() == ["run", "walk"]
    assert vset.GetVariantSelection() == "run"
    tol = 1e-4 * character_height(clip)
    ratio = stage.GetTimeCodesPerSecond() / clip.fps
    pos_walk, _ = fk(clip)
    pos_run, _ = fk(other)
    assert np.abs(pos_walk[6] - pos_run[6]).max() > 10 * tol  # the takes differ
    assert np.abs(world_joints(stage, 6 * ratio)[:, :3, 3] - pos_run[6]).max() < tol
    vset.SetVariantSelection("walk")
    assert np.abs(world_joints(stage, 6 * ratio)[:, :3, 3] - pos_walk[6]).max() < tol
    # a third take, not selected
    usd.author(clip, stage, take="idle", select=False)
    assert vset.GetVariantSelection() == "walk"
    assert "idle" in vset.GetVariantNames()


def test_a_30fps_clip_on_a_24fps_shot_lands_on_the_right_time_codes(shot, clip):
    stage, asset = shot
    assert stage.GetTimeCodesPerSecond() == 24.0
    stage.SetStartTimeCode(0.0)
    stage.SetEndTimeCode(48.0)
    info = usd.author(clip, stage, time_offset=101.0)
    attr = UsdSkel.Animation(stage.GetPrimAtPath(SKEL + "/Animation")).GetRotationsAttr()
    expected = 101.0 + np.arange(clip.num_frames) * 24.0 / 30.0
    np.testing.assert_allclose(attr.GetTimeSamples(), expected, atol=1e-9)
    assert info.time_codes == pytest.approx((101.0, 101.0 + 11 * 0.8))
    # the shot's range is widened to cover the clip (its start stays)
    assert stage.GetStartTimeCode() == 0.0 and stage.GetEndTimeCode() == pytest.approx(101.0 + 8.8)
    # one second into the clip (frame 30 would be; frame 10 at 1/3 s) = time code 101 + 8
    pos, _ = fk(clip)
    tol = 1e-4 * character_height(clip)
    assert np.abs(world_joints(stage, 101.0 + 8.0)[:, :3, 3] - pos[10]).max() < tol


def test_time_scale_stretches_the_clip(make_shot, clip, tmp_path):
    stage2, _ = make_shot(tmp_path)
    usd.author(clip, stage2, time_scale=2.0)  # half speed
    attr2 = UsdSkel.Animation(stage2.GetPrimAtPath(SKEL + "/Animation")).GetRotationsAttr()
    np.testing.assert_allclose(attr2.GetTimeSamples(), np.arange(clip.num_frames) * 1.6, atol=1e-9)


@pytest.mark.parametrize("mode", ["sublayer", "reference"])
def test_animation_only_layer_added_to_the_shot(shot, clip, tmp_path, mode):
    stage, asset = shot
    asset_bytes = asset.read_bytes()
    out = tmp_path / f"clip_{mode}.usda"
    layer, info = usd.add_animation_layer(stage, clip, out, mode=mode, time_offset=10.0, take="walk")
    # adding the same file again replaces it rather than stacking a second copy
    layer, info = usd.add_animation_layer(stage, clip, out, mode=mode, time_offset=10.0, take="walk")
    assert len(stage.GetRootLayer().subLayerPaths) == (1 if mode == "sublayer" else 0)
    assert out.is_file() and layer.realPath == str(out)
    assert layer.timeCodesPerSecond == clip.fps
    text = out.read_text()
    assert "asset.usda" not in text and "restTransforms" not in text  # animation only
    ratio = 24.0 / 30.0
    pos, _ = fk(clip)
    tol = 1e-4 * character_height(clip)
    for frame in (0, 5, 11):
        assert np.abs(world_joints(stage, 10.0 + frame * ratio)[:, :3, 3] - pos[frame]).max() < tol
    # reopening the saved shot composes the same
    stage.GetRootLayer().Save()
    again = Usd.Stage.Open(stage.GetRootLayer().realPath)
    assert np.abs(world_joints(again, 10.0 + 5 * ratio)[:, :3, 3] - pos[5]).max() < tol
    assert asset.read_bytes() == asset_bytes
    vset = again.GetPrimAtPath(SKEL).GetVariantSets().GetVariantSet("take")
    assert vset.GetVariantSelection() == "walk"
    # both files pass every registered UsdValidation validator
    assert checks.validate_usd(out) == []
    assert checks.validate_usd(stage.GetRootLayer().realPath) == []


def test_units_and_z_up_of_the_shot(tmp_path, clip, make_shot):
    stage, _ = make_shot(tmp_path, units="cm", up_axis="Z")
    usd.author(clip, stage)
    pos, _ = fk(clip)
    z_from_y = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    got = world_joints(stage, 4 * 0.8)[:, :3, 3] * 0.01
    tol = 1e-4 * character_height(clip)
    assert np.abs(got - pos[4] @ z_from_y.T).max() < tol


def test_a_skeleton_with_a_joint_above_the_hips(tmp_path, clip, make_shot):
    """The clip's root binds to the hips below an armature joint; world poses still match its FK."""
    stage, _ = make_shot(tmp_path, root_joint="Armature")
    info = usd.author(clip, stage)
    assert info.joints[0] == "Armature/mixamorig_Hips"
    pos, rot = fk(clip)
    for frame in (2, 9):
        m = world_joints(stage, frame * 0.8)
        assert np.abs(m[1:, :3, 3] - pos[frame]).max() < 1e-4 * character_height(clip)
        assert np.abs(m[1:, :3, :3] - rot[frame]).max() < 1e-4
        np.testing.assert_allclose(m[0, :3, 3], (0.0, 0.5, 0.0), atol=1e-6)  # the armature keeps its rest pose


def test_sparse_animation_and_skeleton(shot, clip):
    """A Skeleton with joints the clip lacks keeps their rest pose; strict=False drops extra bones."""
    stage, _ = shot
    from mocanet_anim.types import Animation

    keep = [i for i, n in enumerate(clip.joint_names) if "Hand" not in n or n.endswith("Hand")]
    remap = {old: new for new, old in enumerate(keep)}
    sub = Animation(
        tuple(clip.joint_names[i] for i in keep),
        [-1 if clip.parents[i] < 0 else remap[int(clip.parents[i])] for i in keep],
        clip.rest_translations[keep],
        clip.rest_rotations[keep],
        clip.rotations[:, keep],
        clip.root_translation,
        clip.fps,
    )
    info = usd.author(sub, stage)
    assert len(info.joints) == len(keep) < clip.num_bones
    pos, _ = fk(sub)
    m = world_joints(stage, 0.8 * 3)
    tokens = [str(t) for t in UsdSkel.Skeleton(stage.GetPrimAtPath(SKEL)).GetJointsAttr().Get()]
    idx = [tokens.index(t) for t in info.joints]
    assert np.abs(m[idx, :3, 3] - pos[3]).max() < 1e-4 * character_height(clip)
    # extra bones: rename one so the Skeleton lacks it
    names = list(clip.joint_names)
    names[-1] = "mixamorig:Tail"
    extra = Animation(
        tuple(names),
        clip.parents,
        clip.rest_translations,
        clip.rest_rotations,
        clip.rotations,
        clip.root_translation,
        clip.fps,
    )
    with pytest.raises(RigError, match="Tail"):
        usd.author(extra, stage)
    info = usd.author(extra, stage, strict=False)
    assert info.dropped == ("mixamorig:Tail",)


def test_keep_rest_offsets_uses_the_characters_proportions(shot, clip):
    """A clip with other bone lengths: by default its own offsets, with keep_rest_offsets the asset's."""
    stage, _ = shot
    from mocanet_anim.types import Animation

    longer = Animation(
        clip.joint_names,
        clip.parents,
        clip.rest_translations * 1.2,
        clip.rest_rotations,
        clip.rotations,
        clip.root_translation,
        clip.fps,
    )
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath(SKEL))
    rest = np.array(skel.GetRestTransformsAttr().Get()).reshape(-1, 4, 4)[:, 3, :3]  # row-vector layout
    usd.author(longer, stage)
    attr = UsdSkel.Animation(stage.GetPrimAtPath(SKEL + "/Animation")).GetTranslationsAttr()
    np.testing.assert_allclose(np.array(attr.Get(0))[1:], longer.rest_translations[1:], atol=1e-6)
    usd.author(longer, stage, keep_rest_offsets=True)
    np.testing.assert_allclose(np.array(attr.Get(0))[1:], rest[1:], atol=1e-6)
    np.testing.assert_allclose(np.array(attr.Get(0))[0], longer.root_translation[0], atol=1e-6)


# --------------------------------------------------------------------------------------------
# bad input: a clear error of the documented family, the stage unchanged


def _state(stage):
    return [layer.ExportToString() for layer in stage.GetLayerStack()] + [stage.GetSessionLayer().ExportToString()]


def test_missing_skeleton(shot, clip):
    stage, _ = shot
    before = _state(stage)
    with pytest.raises(InputError, match=r"no prim at /World/Nobody/Skeleton.*Skeletons: /World/Hero/Skeleton"):
        usd.author(clip, stage, skeleton_path="/World/Nobody/Skeleton")
    with pytest.raises(InputError, match="not a Skeleton"):
        usd.author(clip, stage, skeleton_path="/World/Hero")
    empty = Usd.Stage.CreateInMemory()
    with pytest.raises(InputError, match="no Skeleton"):
        usd.author(clip, empty)
    assert _state(stage) == before


def test_joint_names_that_do_not_match_are_listed(shot, clip, tmp_path):
    stage, _ = shot
    before = _state(stage)
    from mocanet_anim.rigs import load_rig

    ue5 = load_rig("ue5_mannequin").to_animation_rest(4)
    with pytest.raises(RigError) as err:
        usd.author(ue5, stage)
    msg = str(err.value)
    assert "\n" not in msg and ue5.joint_names[0] in msg and "mixamorig_Hips" in msg
    # a partial mismatch lists the bones the Skeleton lacks
    names = list(clip.joint_names)
    names[5], names[9] = "mixamorig:Skull", "mixamorig:Wing"
    from mocanet_anim.types import Animation

    bad = Animation(
        tuple(names),
        clip.parents,
        clip.rest_translations,
        clip.rest_rotations,
        clip.rotations,
        clip.root_translation,
        clip.fps,
    )
    with pytest.raises(RigError, match=r"mixamorig:Skull, mixamorig:Wing"):
        usd.author(bad, stage)
    for mode in ("sublayer", "reference"):
        with pytest.raises(RigError, match=r"mixamorig:Skull, mixamorig:Wing"):
            usd.add_animation_layer(stage, bad, tmp_path / "bad.usda", mode=mode)
        assert not (tmp_path / "bad.usda").exists()
    assert _state(stage) == before


def test_read_only_layer(shot, clip, tmp_path):
    stage, _ = shot
    before = _state(stage)
    stage.GetRootLayer().SetPermissionToEdit(False)
    try:
        with pytest.raises(FormatError, match="read-only"):
            usd.author(clip, stage)
        with pytest.raises(FormatError, match="read-only"):
            usd.add_animation_layer(stage, clip, tmp_path / "a.usda")
        assert not (tmp_path / "a.usda").exists()
    finally:
        stage.GetRootLayer().SetPermissionToEdit(True)
    assert _state(stage) == before


def test_bad_options(shot, clip, tmp_path):
    stage, _ = shot
    before = _state(stage)
    for kwargs, pattern in (
        ({"time_scale": 0}, "time_scale"),
        ({"time_offset": float("nan")}, "time_offset"),
        ({"take": "take 1"}, "not a valid USD name"),
        ({"animation_path": "Anim"}, "absolute"),
        ({"animation_path": "/World/Hero/Body"}, "Mesh"),
        ({"take": "a", "animation_path": "/Elsewhere/Anim"}, "share no prim"),
    ):
        with pytest.raises(InputError, match=pattern):
            usd.author(clip, stage, **kwargs)
    with pytest.raises(MocanetError):
        usd.author(clip, "shot.usda")  # type: ignore[arg-type]
    with pytest.raises(FormatError, match=r"\.usda, \.usdc or \.usd"):
        usd.add_animation_layer(stage, clip, tmp_path / "a.txt")
    with pytest.raises(InputError, match="mode"):
        usd.add_animation_layer(stage, clip, tmp_path / "a.usda", mode="payload")  # type: ignore[arg-type]
    assert _state(stage) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["asset.usda", "shot.usda"]


def test_authoring_into_a_layer_opens_its_stage(tmp_path, clip, make_shot):
    stage, _ = make_shot(tmp_path)
    layer = stage.GetRootLayer()
    info = usd.author(clip, layer)
    assert info.layer == layer.identifier
    assert layer.GetPrimAtPath(SKEL + "/Animation") is not None
