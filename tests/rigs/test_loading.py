"""Rig loading: built-ins, schema validation, one-line errors naming file, line and field."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from mocanet_anim import skeleton
from mocanet_anim.errors import RigError
from mocanet_anim.rigs import DATA_DIR, list_rigs, load_rig
from mocanet_anim.rigs import rotations as rot
from mocanet_anim.types import Joints3D

BUILTINS = ("canonical", "mixamo", "smpl", "ue5_mannequin")

MIXAMO_NAMES = (
    ["Hips", "Spine", "Spine1", "Spine2", "Neck", "Head", "HeadTop_End"]
    + [
        f"{side}{part}"
        for side in ("Left", "Right")
        for part in ["Shoulder", "Arm", "ForeArm", "Hand"]
        + [f"Hand{f}{k}" for f in ("Thumb", "Index", "Middle", "Ring", "Pinky") for k in (1, 2, 3, 4)]
    ]
    + [f"{side}{part}" for side in ("Left", "Right") for part in ("UpLeg", "Leg", "Foot", "ToeBase", "Toe_End")]
)

SMPL_NAMES = (
    "pelvis",
    "left_hip",
    "right_hip",
    "spine1",
    "left_knee",
    "right_knee",
    "spine2",
    "left_ankle",
    "right_ankle",
    "spine3",
    "left_foot",
    "right_foot",
    "neck",
    "left_collar",
    "right_collar",
    "head",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hand",
    "right_hand",
)
SMPL_PARENTS = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21)


def test_list_rigs():
    assert list_rigs() == sorted(BUILTINS)


@pytest.mark.parametrize("name", BUILTINS)
def test_builtin_loads_and_is_valid(name):
    rig = load_rig(name)
    assert rig.name == name
    assert rig.source and rig.description
    b = rig.num_bones
    assert len(set(rig.bone_names)) == b
    assert rig.parents[0] == -1
    assert all(0 <= p < i for i, p in enumerate(rig.parents.tolist()) if i > 0)
    assert rig.offsets.shape == (b, 3) and rig.rest_rotations.shape == (b, 4)
    np.testing.assert_allclose(rig.rest_rotations, np.tile([1.0, 0, 0, 0], (b, 1)))  # T-pose, world-aligned
    # canonical joints in metres, Y up, facing +Z, X to the character's left
    j = rig.canonical_rest_joints()
    assert j.shape == (15, 3)
    assert 1.3 < rig.height < 1.9
    assert j[skeleton.L_SHOULDER, 0] > 0 > j[skeleton.R_SHOULDER, 0]
    assert j[skeleton.L_HIP, 0] > 0 > j[skeleton.R_HIP, 0]
    assert j[skeleton.NOSE, 2] > j[skeleton.NECK, 2] and j[skeleton.NOSE, 1] > j[skeleton.NECK, 1]
    assert j[skeleton.NECK, 1] > j[skeleton.MID_HIP, 1] > j[skeleton.L_KNEE, 1] > j[skeleton.L_ANKLE, 1] > 0
    np.testing.assert_allclose(j[skeleton.NECK], 0.5 * (j[skeleton.L_SHOULDER] + j[skeleton.R_SHOULDER]), atol=1e-12)
    np.testing.assert_allclose(j[skeleton.MID_HIP], 0.5 * (j[skeleton.L_HIP] + j[skeleton.R_HIP]), atol=1e-12)
    # every driven bone exists once; the rest animation validates as an interchange file
    driven = rig.driven_bones
    assert len(driven) == len(set(driven))
    rig.to_animation_rest(3).validate()


def test_mixamo_has_the_65_joints():
    rig = load_rig("mixamo")
    assert rig.num_bones == 65
    assert set(rig.bone_names) == {f"mixamorig:{n}" for n in MIXAMO_NAMES}
    assert rig.bone_names[0] == "mixamorig:Hips"
    assert rig.units == "cm" and rig.scale_to_m == 0.01
    p = dict(zip(rig.bone_names, rig.parents.tolist()))
    name = rig.bone_names
    assert name[p["mixamorig:Spine2"]] == "mixamorig:Spine1"
    assert name[p["mixamorig:LeftShoulder"]] == "mixamorig:Spine2"
    assert name[p["mixamorig:LeftHandIndex1"]] == "mixamorig:LeftHand"
    assert name[p["mixamorig:RightToe_End"]] == "mixamorig:RightToeBase"
    # the spine chain shares a rotation; fingers and toes are not driven
    chains = [tuple(name[b] for b in d.bones) for d in rig.drives]
    assert ("mixamorig:Spine", "mixamorig:Spine1", "mixamorig:Spine2") in chains
    assert not any("Hand" in name[b] or "Toe" in name[b] for b in rig.driven_bones)


def test_ue5_and_smpl_trees():
    ue = load_rig("ue5_mannequin")
    assert ue.bone_names[0] == "root" and ue.bone_names[1] == "pelvis"
    np.testing.assert_allclose(ue.rest_world()[0][0], 0.0)  # root on the ground
    assert {f"spine_0{k}" for k in range(1, 6)} <= set(ue.bone_names)
    chains = [tuple(ue.bone_names[b] for b in d.bones) for d in ue.drives]
    assert tuple(f"spine_0{k}" for k in range(1, 6)) in chains
    smpl = load_rig("smpl")
    assert smpl.bone_names == SMPL_NAMES
    assert tuple(smpl.parents.tolist()) == SMPL_PARENTS
    assert smpl.units == "m"


def test_canonical_rig_matches_skeleton():
    rig = load_rig("canonical")
    assert set(skeleton.JOINT_NAMES) <= set(rig.bone_names)
    assert rig.bone_names[0] == "mid_hip"
    j = rig.canonical_rest_joints()
    pos, _ = rig.rest_world()
    for k, n in enumerate(skeleton.JOINT_NAMES):
        np.testing.assert_allclose(j[k], pos[rig.index(n)])
    # kinematic parents of the canonical skeleton are ancestors in the rig
    for k, p in enumerate(skeleton.PARENTS):
        if p < 0:
            continue
        b, target = rig.index(skeleton.JOINT_NAMES[k]), rig.index(skeleton.JOINT_NAMES[p])
        while b >= 0 and b != target:
            b = int(rig.parents[b])
        assert b == target


def test_load_by_path_and_units(tmp_path):
    text = (DATA_DIR / "smpl.toml").read_text()
    cm = tmp_path / "smpl_cm.toml"

    # the same rig in centimetres
    def to_cm(m: re.Match) -> str:
        vals = [float(v) * 100 for v in m.group(1).split(",")]
        return "offset = [" + ", ".join(repr(v) for v in vals) + "]"

    cm_text = re.sub(r"^offset = \[([^\]]*)\]", to_cm, text, flags=re.M)
    cm_text = cm_text.replace('units = "m"', 'units = "cm"').replace(
        "offset = [0.0, 0.06, 0.1]", "offset = [0.0, 6.0, 10.0]"
    )
    cm.write_text(cm_text)
    a, b = load_rig("smpl"), load_rig(cm)
    assert b.path == cm
    np.testing.assert_allclose(b.offsets, a.offsets, atol=1e-12)
    np.testing.assert_allclose(b.canonical_rest_joints(), a.canonical_rest_joints(), atol=1e-12)


def test_other_axes_are_converted(tmp_path):
    # a Z-up, -Y-forward file (Blender's convention) describing the same rig
    text = (DATA_DIR / "canonical.toml").read_text()

    def swap(m: re.Match) -> str:
        x, y, z = (float(v) for v in m.group(2).split(","))
        return f"{m.group(1)} = [{x!r}, {-z!r}, {y!r}]"  # world (x, y, z) -> file (x, -z, y)

    zup = re.sub(r"^(offset|bend) = \[([^\]]*)\]", swap, text, flags=re.M)
    zup = zup.replace('up = "+Y"', 'up = "+Z"').replace('forward = "+Z"', 'forward = "-Y"')
    path = tmp_path / "zup.toml"
    path.write_text(zup)
    a, b = load_rig("canonical"), load_rig(path)
    np.testing.assert_allclose(b.canonical_rest_joints(), a.canonical_rest_joints(), atol=1e-12)


# --------------------------------------------------------------------------------------------
# errors


def test_unknown_name_suggests_close_names():
    with pytest.raises(RigError) as exc:
        load_rig("mixmo")
    msg = str(exc.value)
    assert "\n" not in msg
    assert "unknown rig 'mixmo'" in msg and "did you mean mixamo" in msg
    for n in BUILTINS:
        assert n in msg
    with pytest.raises(RigError, match="ue5_mannequin"):
        load_rig("ue5")
    with pytest.raises(RigError, match="not found"):
        load_rig("no/such/rig.toml")


def _canonical_text() -> str:
    return (DATA_DIR / "canonical.toml").read_text()


def _line_of(text: str, needle: str, after: str | None = None) -> int:
    lines = text.splitlines()
    start = 0
    if after is not None:
        start = next(i for i, ln in enumerate(lines) if after in ln)
    return next(i for i, ln in enumerate(lines) if i >= start and needle in ln) + 1


def _replace_once(text: str, old: str, new: str) -> str:
    assert text.count(old) >= 1, old
    return text.replace(old, new, 1)


CASES = {
    # id: (edit, expected line finder, fragments)
    "syntax error": (
        lambda t: _replace_once(t, 'parent = "r_hip"', 'parent = "r_hip'),
        lambda t: _line_of(t, 'parent = "r_hip'),
        ["TOML syntax error"],
    ),
    "missing field": (
        lambda t: _replace_once(
            t, 'name = "r_knee"\nparent = "r_hip"\noffset = [0.0, -0.43, 0.0]\n', 'name = "r_knee"\nparent = "r_hip"\n'
        ),
        lambda t: _line_of(t, 'name = "r_knee"') - 1,  # the bone's [[bones]] header
        ["bone 'r_knee'", "missing field 'offset'"],
    ),
    "unknown parent": (
        lambda t: _replace_once(t, 'parent = "r_hip"', 'parent = "r_hipp"'),
        lambda t: _line_of(t, 'parent = "r_hipp"'),
        ["bone 'r_knee'", "parent 'r_hipp' is not a bone defined above", "did you mean 'r_hip'"],
    ),
    "parent after child": (
        lambda t: _replace_once(t, 'name = "r_knee"\nparent = "r_hip"', 'name = "r_knee"\nparent = "r_ankle"'),
        lambda t: _line_of(t, 'parent = "r_ankle"'),
        ["bone 'r_knee'", "parent 'r_ankle' is defined after its child"],
    ),
    "bad units": (
        lambda t: _replace_once(t, 'units = "m"', 'units = "inch"'),
        lambda t: _line_of(t, 'units = "inch"'),
        ["field 'units'", "'cm' or 'm'", "'inch'"],
    ),
    "unknown bone field": (
        lambda t: _replace_once(t, "offset = [0.0, -0.42, 0.0]", "offest = [0.0, -0.42, 0.0]"),
        lambda t: _line_of(t, "offest = [0.0, -0.42, 0.0]"),
        ["bone 'r_ankle'", "unknown field 'offest'"],
    ),
    "bad offset": (
        lambda t: _replace_once(t, "offset = [0.0, -0.42, 0.0]", "offset = [0.0, -0.42]"),
        lambda t: _line_of(t, "offset = [0.0, -0.42]"),
        ["bone 'r_ankle'", "field 'offset'", "3 numbers"],
    ),
    "unknown joint bone": (
        lambda t: _replace_once(t, 'r_elbow = { bone = "r_elbow" }', 'r_elbow = { bone = "r_elbw" }'),
        lambda t: _line_of(t, 'r_elbow = { bone = "r_elbw" }'),
        ["joint 'r_elbow'", "'r_elbw' is not a bone", "did you mean 'r_elbow'"],
    ),
    "missing canonical joint": (
        lambda t: _replace_once(t, 'l_ankle = { bone = "l_ankle" }\n', ""),
        lambda t: _line_of(t, "[joints]"),
        ["[joints]", "missing canonical joint(s) l_ankle"],
    ),
    "bad aim joint": (
        lambda t: _replace_once(t, 'aim = ["r_knee", "r_ankle"]', 'aim = ["r_knee", "r_ankel"]'),
        lambda t: _line_of(t, 'aim = ["r_knee", "r_ankel"]'),
        ["drive of 'r_knee'", "field 'aim'", "'r_ankel' is not a canonical joint", "did you mean 'r_ankle'"],
    ),
    "plane without bend": (
        lambda t: _replace_once(
            t,
            'plane = ["r_hip", "r_knee", "r_ankle"]\nbend = [0.0, 0.0, -1.0]\n',
            'plane = ["r_hip", "r_knee", "r_ankle"]\n',
        ),
        lambda t: _line_of(t, 'plane = ["r_hip", "r_knee", "r_ankle"]'),
        ["drive of 'r_hip'", "'plane' needs 'bend'"],
    ),
    "twist parallel to aim": (
        lambda t: _replace_once(
            t,
            'aim = ["mid_hip", "neck"]\ntwist = ["r_shoulder", "l_shoulder"]',
            'aim = ["mid_hip", "neck"]\ntwist = ["mid_hip", "nose"]',
        ),
        lambda t: _line_of(t, 'twist = ["mid_hip", "nose"]'),
        ["drive of 'spine'", "field 'twist'", "parallel to the aim"],
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_malformed_toml_names_file_line_field(tmp_path, case):
    edit, line_of, fragments = CASES[case]
    text = edit(_canonical_text())
    path = tmp_path / "x.toml"
    path.write_text(text)
    with pytest.raises(RigError) as exc:
        load_rig(path)
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}:{line_of(text)}: "), msg
    for frag in fragments:
        assert frag in msg, (frag, msg)


def test_not_utf8_and_folder(tmp_path):
    bad = tmp_path / "bin.toml"
    bad.write_bytes(b"\xff\xfe\x00name")
    with pytest.raises(RigError, match=r"bin.toml:1: not a UTF-8"):
        load_rig(bad)
    folder = tmp_path / "dir.toml"
    folder.mkdir()
    with pytest.raises(RigError, match="folder"):
        load_rig(folder)


def _joints_file(tmp_path: Path) -> Path:
    rig = load_rig("canonical")
    j = np.broadcast_to(rig.canonical_rest_joints(), (4, 15, 3))
    return Joints3D(j, fps=30.0).save(tmp_path / "pose.npz")


def test_cli_unknown_rig_is_one_line(tmp_path, cli_runner):
    from _helpers import assert_clean_error, invoke, no_new_files

    src = _joints_file(tmp_path)
    before = {p.name for p in tmp_path.iterdir()}
    result = invoke(cli_runner, ["convert", src, "--rig", "mixmo", "-o", tmp_path / "out.npz"], exit_code=1)
    assert_clean_error(result, "unknown rig 'mixmo'", "did you mean mixamo")
    no_new_files(tmp_path, before)


def test_cli_malformed_rig_toml_is_one_line(tmp_path, cli_runner):
    from _helpers import assert_clean_error, invoke, no_new_files

    src = _joints_file(tmp_path)
    bad = tmp_path / "x.toml"
    bad.write_text(_replace_once(_canonical_text(), 'parent = "r_hip"', 'parent = "Lft"'))
    before = {p.name for p in tmp_path.iterdir()}
    result = invoke(cli_runner, ["convert", src, "--rig", bad, "-o", tmp_path / "out.npz"], exit_code=1)
    line = _line_of(bad.read_text(), 'parent = "Lft"')
    assert_clean_error(result, f"x.toml:{line}:", "bone 'r_knee'", "parent 'Lft' is not a bone defined above")
    no_new_files(tmp_path, before)


def test_non_identity_rest_rotations_keep_world_rest():
    rig = load_rig("mixamo")
    q = rot.quat_normalize(np.random.default_rng(3).normal(size=(rig.num_bones, 4)))
    other = rig.with_rest_rotations(q)
    np.testing.assert_allclose(other.rest_world()[0], rig.rest_world()[0], atol=1e-12)
    np.testing.assert_allclose(other.canonical_rest_joints(), rig.canonical_rest_joints(), atol=1e-12)
    np.testing.assert_allclose(np.abs(np.sum(other.rest_rotations * q, axis=-1)), 1.0, atol=1e-12)
