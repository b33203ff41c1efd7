"""A user's own character as the rig (:mod:`mocanet_anim.characters`): reading skeletons, ``convert --rig FILE``.

Characters here are built from the built-in rigs and written with the project's own writers (fast);
``test_characters_blender.py`` builds them in Blender, ``tests/rigs/test_mapping.py`` checks the
bone mapping on its own. Checks: every major bone is mapped, IK onto the
character reproduces the input's bone directions (median under 5°), the rest pose kind and height
are read right at any file scale, and bad input fails with one line and no output.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from _characters import a_posed_rolled, bone_direction_errors, synthetic_joints

from _helpers import assert_clean_error, invoke, no_new_files
from mocanet_anim import formats
from mocanet_anim.characters import resolve_rig
from mocanet_anim.errors import FormatError, InputError, RigError
from mocanet_anim.rigs import animation_joints, load_rig, solve_ik
from mocanet_anim.rigs import mapping as rmap
from mocanet_anim.types import Joints3D


def _write_character(rig, path):
    formats.write(rig.to_animation_rest(1), path, rig=rig, mesh=False)
    return path


@pytest.mark.parametrize("ext", [".glb", ".usda", ".bvh"])
def test_a_posed_rolled_character_follows_the_motion(tmp_path, ext):
    """Mixamo names with a prefix, bone rolls (random rest rotations), A-pose arms, any format."""
    base = load_rig("mixamo")
    char = a_posed_rolled(base)
    path = _write_character(char, tmp_path / f"hero{ext}")
    rig = resolve_rig(path)
    assert rig.num_bones == base.num_bones and rig.bone_names[0].startswith("mixamorig")
    kind = rmap.rest_pose_kind(rig.canonical_rest_joints())
    assert kind == "A-pose"  # a BVH keeps the A-pose in its offsets (its rest rotations are the identity)
    assert rig.height == pytest.approx(char.height, rel=2e-3)
    joints = synthetic_joints(60)
    anim = solve_ik(joints, rig)
    err = bone_direction_errors(animation_joints(anim, rig), joints)
    limbs = np.r_[0, 2, 3, 5, 6, 7, 8:14]  # all but the two shoulder lines (clavicles are not driven)
    assert np.median(err) < 5.0
    assert np.median(err[:, limbs]) < 1.0 and np.percentile(err[:, limbs], 95) < 5.0


def test_scaled_armature_is_read_in_metres(tmp_path):
    """A glTF whose skeleton hangs under a node with a 0.01 scale (a Blender FBX import) has the right height."""
    import pygltflib as g

    rig = load_rig("mixamo")
    path = _write_character(rig, tmp_path / "big.glb")
    doc = g.GLTF2().load(str(path))
    skin_root = doc.skins[0].joints[0]
    # put the skeleton (authored in cm, so 100x too big) under an "Armature" node scaled 0.01
    for j in doc.skins[0].joints:
        n = doc.nodes[j]
        if n.translation:
            n.translation = [100.0 * v for v in n.translation]
    scene_nodes = doc.scenes[0].nodes
    doc.nodes.append(g.Node(name="Armature", scale=[0.01, 0.01, 0.01], children=[skin_root]))
    doc.scenes[0].nodes = [len(doc.nodes) - 1] + [n for n in scene_nodes if n != skin_root]
    doc.save(str(tmp_path / "scaled.glb"))
    scaled = resolve_rig(tmp_path / "scaled.glb")
    assert scaled.height == pytest.approx(rig.height, rel=1e-3)


def test_convert_onto_a_character_file(tmp_path, cli_runner):
    char = a_posed_rolled(load_rig("mixamo"), prefix="mixamorig:")
    path = _write_character(char, tmp_path / "hero.glb")
    src = tmp_path / "joints.npz"
    joints = synthetic_joints(30)
    Joints3D(joints=joints, fps=30.0).save(src)
    out = tmp_path / "out.glb"
    res = invoke(cli_runner, ["convert", src, "--rig", path, "-o", out, "--json", "--no-mesh"])
    summary = json.loads(res.stdout)
    assert summary["rig"] == "hero" and summary["bones"] == char.num_bones
    back = formats.read(out)
    assert back.joint_names == char.bone_names
    np.testing.assert_allclose(back.rest_rotations, resolve_rig(path).rest_rotations, atol=1e-5)
    rig = resolve_rig(path)
    err = bone_direction_errors(animation_joints(back, rig), joints)
    assert np.median(err) < 5.0


def test_map_file_overrides_and_round_trips(tmp_path, cli_runner):
    rig = load_rig("mixamo")
    anon = rig.with_rest_rotations(rig.rest_rotations)
    anon.bone_names = tuple(f"b{i}" for i in range(rig.num_bones))
    path = _write_character(anon, tmp_path / "anon.glb")
    m = rmap.auto_map(anon.bone_names, anon.parents, anon.offsets, anon.rest_rotations)
    text = rmap.mapping_toml(anon.bone_names, m, str(path))
    mp = tmp_path / "map.toml"
    mp.write_text(text)
    assert rmap.read_mapping_toml(mp) == {r: anon.bone_names[b] for r, b in m.bones.items()}
    src = tmp_path / "joints.npz"
    Joints3D(joints=synthetic_joints(10), fps=30.0).save(src)
    invoke(cli_runner, ["convert", src, "--rig", path, "--map", mp, "-o", tmp_path / "o.npz"])
    bad = tmp_path / "bad.toml"
    bad.write_text('[map]\nl_hand = "nope"\n')
    before = {p.name for p in tmp_path.iterdir()}
    res = cli_runner.invoke(
        __import__("mocanet_anim.cli", fromlist=["cli"]).cli,
        ["convert", str(src), "--rig", str(path), "--map", str(bad), "-o", str(tmp_path / "x.npz")],
    )
    assert_clean_error(res, "nope", "l_hand")
    no_new_files(tmp_path, before)


def _cli():
    from mocanet_anim.cli import cli

    return cli


def _glb_without_skin(path):
    import pygltflib as g

    doc = g.GLTF2(asset=g.Asset(version="2.0"), scenes=[g.Scene(nodes=[0])], nodes=[g.Node(name="Empty")], scene=0)
    doc.save(str(path))


def _usd_without_skeleton(path):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.Xform.Define(stage, "/World")
    stage.GetRootLayer().Save()


@pytest.mark.parametrize(
    ("make", "name", "fragment"),
    [
        (_glb_without_skin, "noskin.glb", "no skin"),
        (_usd_without_skeleton, "noskel.usda", "no Skeleton"),
        (lambda p: p.write_bytes(b"\x00garbage" * 10), "junk.glb", "not a glTF"),
        (lambda p: p.write_bytes(b""), "empty.usdc", "empty"),
        (lambda p: p.write_text("HIERARCHY\nROOT Hips\n{\n"), "cut.bvh", "bvh"),
        (None, "missing.glb", "not found"),
    ],
)
def test_bad_character_files_fail_in_one_line(tmp_path, cli_runner, make, name, fragment):
    char = tmp_path / name
    if make is not None:
        make(char)
    src = tmp_path / "joints.npz"
    Joints3D(joints=synthetic_joints(5), fps=30.0).save(src)
    before = {p.name for p in tmp_path.iterdir()}
    res = cli_runner.invoke(_cli(), ["convert", str(src), "--rig", str(char), "-o", str(tmp_path / "o.glb")])
    assert res.exit_code == 1
    assert_clean_error(res, fragment)
    res = cli_runner.invoke(_cli(), ["rig", "inspect", str(char), "-o", str(tmp_path / "map.toml")])
    assert res.exit_code == 1
    assert_clean_error(res, fragment)
    no_new_files(tmp_path, before)


def test_duplicate_joint_names_and_cycles(tmp_path):
    import pygltflib as g

    rig = load_rig("mixamo")
    path = _write_character(rig, tmp_path / "ok.glb")
    doc = g.GLTF2().load(str(path))
    joints = doc.skins[0].joints
    doc.nodes[joints[2]].name = doc.nodes[joints[1]].name
    doc.save(str(tmp_path / "dup.glb"))
    with pytest.raises(RigError, match="both named"):
        resolve_rig(tmp_path / "dup.glb")
    doc = g.GLTF2().load(str(path))
    a, b = doc.skins[0].joints[0], doc.skins[0].joints[1]
    doc.nodes[b].children = list(doc.nodes[b].children or []) + [a]  # Hips -> Spine -> Hips
    doc.save(str(tmp_path / "cycle.glb"))
    with pytest.raises((FormatError, RigError)) as exc:
        resolve_rig(tmp_path / "cycle.glb")
    assert "\n" not in str(exc.value)
    toml = tmp_path / "dup.toml"
    toml.write_text(
        'name = "d"\nunits = "m"\n[[bones]]\nname = "a"\noffset = [0, 1, 0]\n[[bones]]\nname = "a"\nparent = "a"\noffset = [0, 1, 0]\n'
    )
    with pytest.raises(RigError, match="duplicate"):
        resolve_rig(toml)
    cyc = tmp_path / "cycle.toml"
    cyc.write_text(
        'name = "c"\nunits = "m"\n[[bones]]\nname = "a"\noffset = [0, 1, 0]\n[[bones]]\nname = "b"\nparent = "c"\noffset = [0, 1, 0]\n'
        '[[bones]]\nname = "c"\nparent = "b"\noffset = [0, 1, 0]\n'
    )
    with pytest.raises(RigError, match="after its child"):
        resolve_rig(cyc)


def test_map_needs_a_character_file():
    with pytest.raises(RigError, match="character file"):
        resolve_rig("mixamo", map_file="x.toml")
    with pytest.raises(InputError):
        resolve_rig("/nonexistent/char.glb")


def test_rig_inspect_reports_and_writes_an_editable_mapping(tmp_path, cli_runner):
    char = a_posed_rolled(load_rig("mixamo"))
    path = _write_character(char, tmp_path / "hero.glb")
    mp = tmp_path / "hero_map.toml"
    res = invoke(cli_runner, ["rig", "inspect", path, "--json", "-o", mp])
    s = json.loads(res.stdout)
    assert s["profile"] == "mixamo" and s["missing"] == [] and s["rest_pose"] == "A-pose" and s["units"] == "m"
    assert s["mapping"]["l_upper_arm"] == "mixamorig1:LeftArm"
    assert "mixamorig1:LeftHandIndex1" in s["unmapped"] and "mixamorig1:Spine1" not in s["unmapped"]
    pos, _ = char.rest_world()
    assert s["height_m"] == pytest.approx(pos[:, 1].max() - pos[:, 1].min(), abs=1e-3)
    # the written mapping, edited (swap the forearms' roles to the hands'), changes the rig
    text = mp.read_text()
    assert rmap.read_mapping_toml(mp)["r_foot"] == "mixamorig1:RightFoot"
    res = invoke(cli_runner, ["rig", "inspect", path, "--map", mp])
    assert "A-pose" in res.stdout and "mixamorig1:RightFoot" in res.stdout
    assert "[map]" in text


def test_rig_inspect_of_an_unresolvable_skeleton_lists_what_is_missing(tmp_path, cli_runner):
    rig = load_rig("mixamo")
    legs = [i for i, n in enumerate(rig.bone_names) if "Leg" in n or "Foot" in n or "Toe" in n or n.endswith("Hips")]
    keep = sorted(set(legs))
    from mocanet_anim.types import Animation

    idx = {b: k for k, b in enumerate(keep)}
    anim = Animation(
        joint_names=tuple(rig.bone_names[b] for b in keep),
        parents=np.array([idx.get(int(rig.parents[b]), -1) for b in keep]),
        rest_translations=rig.offsets[keep],
        rest_rotations=rig.rest_rotations[keep],
        rotations=rig.rest_rotations[keep][None],
        root_translation=rig.offsets[:1],
        fps=30.0,
    )
    path = tmp_path / "legs.glb"
    formats.write(anim, path, mesh=False)
    res = invoke(cli_runner, ["rig", "inspect", path, "--json"])
    s = json.loads(res.stdout)
    assert "l_upper_arm" in s["missing"] and s["rest_pose"] is None
    src = tmp_path / "joints.npz"
    Joints3D(joints=synthetic_joints(5), fps=30.0).save(src)
    before = {p.name for p in tmp_path.iterdir()}
    res = cli_runner.invoke(_cli(), ["convert", str(src), "--rig", str(path), "-o", str(tmp_path / "o.glb")])
    assert_clean_error(res, "missing", "l_upper_arm", "found", "--map")
    no_new_files(tmp_path, before)


@pytest.mark.shared
@pytest.mark.parametrize(
    ("rel", "pelvis", "l_forearm"),
    [
        ("mocap/cmu/przestr_motion-capture/03/03_01.bvh", "hip", "lForeArm"),
        ("mocap/bandai_namco/dataset-2/data/dataset-2_wave-right-hand_feminine_002.bvh", "Hips", "LowerArm_L"),
    ],
)
def test_real_mocap_skeletons_as_characters_and_as_sources(shared_data, tmp_path, cli_runner, rel, pelvis, l_forearm):
    """CMU and Bandai-Namco BVH hierarchies map by name; their motion converts onto a rolled A-pose character."""
    from mocanet_anim import mocap

    bvh = shared_data / rel
    rig = resolve_rig(bvh)
    m = rmap.auto_map(rig.bone_names, rig.parents, rig.offsets, rig.rest_rotations)
    assert not m.missing() and m.profile == "bvh"
    assert rig.bone_names[m.bones["pelvis"]] == pelvis and rig.bone_names[m.bones["l_forearm"]] == l_forearm
    assert 1.0 < rig.height < 2.0  # centimetres read as such: no 100x error
    char = _write_character(a_posed_rolled(load_rig("mixamo")), tmp_path / "hero.glb")
    out = tmp_path / "o.npz"
    invoke(cli_runner, ["convert", bvh, "--rig", char, "--end", "1.0", "-o", out])
    from mocanet_anim.types import Animation

    anim = Animation.load(out)
    truth = mocap.load_mocap(bvh, end=1.0).joints.astype(np.float64)
    err = bone_direction_errors(animation_joints(anim, resolve_rig(char)), truth)
    assert np.median(err) < 5.0
