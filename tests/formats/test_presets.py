"""Engine presets: the files written under each preset read back to the same world motion.

A walk that turns and travels, solved by IK onto the Mixamo rig, is prepared with
:func:`apply_preset` and written with the registry. For every preset and format, the file read
back gives every original joint's world position within 0.1 mm (BVH text precision); the unreal
preset's USD declares ``upAxis = Z`` and ``metersPerUnit = 0.01`` and its BVH is in centimetres;
glTF under every preset passes the Khronos validator; and Blender imports the unreal GLB with a
``root`` bone that moves over the ground and turns about the up axis only.
"""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Usd, UsdGeom

from mocanet_anim import formats
from mocanet_anim.errors import FormatError, InputError
from mocanet_anim.formats import checks
from mocanet_anim.formats._math import world_matrices
from mocanet_anim.formats.presets import PRESET_NAMES, PRESETS, apply_preset, get_preset, preset_options
from mocanet_anim.formats.registry import SUPPORTED_EXTENSIONS
from mocanet_anim.rigs import solve_ik
from mocanet_anim.types import Joints3D

FRAMES = 40


@pytest.fixture(scope="module")
def walk():
    """A Mixamo walk that turns by 90 degrees while travelling about 1.6 m."""
    from mocanet_anim import render

    j = render.synthetic_motion("walk", FRAMES, 30.0, turn=90.0)
    heading = np.radians(90.0) * np.arange(FRAMES) / FRAMES
    step = np.stack([np.sin(heading), np.zeros(FRAMES), np.cos(heading)], -1) * (1.2 / 30.0)
    return solve_ik(Joints3D(j.joints + np.cumsum(step, axis=0)[:, None].astype(np.float32), j.fps), "mixamo")


def world_positions(anim) -> dict[str, np.ndarray]:
    pos = world_matrices(anim)[..., :3, 3]
    return {n: pos[:, i] for i, n in enumerate(anim.joint_names)}


def test_presets_are_complete_data():
    assert PRESET_NAMES == ("blender", "unity", "unreal", "godot")
    for name, p in PRESETS.items():
        assert p.name == name and p.up_axis in ("Y", "Z") and p.units in ("m", "cm")
        assert p.default_format in SUPPORTED_EXTENSIONS
        assert p.description and "\n" not in p.description
    assert (PRESETS["unreal"].up_axis, PRESETS["unreal"].units, PRESETS["unreal"].root_bone) == ("Z", "cm", "root")
    assert PRESETS["blender"].root_bone is None
    assert PRESETS["unity"].root_bone == PRESETS["godot"].root_bone == "root"


def test_unknown_preset_is_a_one_line_error_listing_the_valid_ones(walk):
    with pytest.raises(InputError) as err:
        apply_preset(walk, "maya", ".glb")
    msg = str(err.value)
    assert "\n" not in msg and "'maya'" in msg
    assert all(name in msg for name in PRESET_NAMES)
    with pytest.raises(FormatError, match="unknown output format 'abc'"):
        preset_options("unity", "abc")
    assert get_preset("Unreal") is PRESETS["unreal"]


@pytest.mark.parametrize("fmt", [".glb", ".gltf", "out.glb", "glb"])
def test_gltf_is_never_given_units_or_axes(fmt):
    for name in PRESET_NAMES:
        assert preset_options(name, fmt) == {}  # glTF is metres and +Y up by its specification


def test_options_follow_what_each_format_takes():
    assert preset_options("unreal", ".usda") == {"units": "cm", "up_axis": "Z"}
    assert preset_options("unreal", "clip.bvh") == {"units": "cm"}
    assert preset_options("blender", "usdc") == {"units": "m", "up_axis": "Z"}
    assert preset_options("unity", ".usdz") == {"units": "m", "up_axis": "Y"}
    assert preset_options("godot", ".bvh") == {"units": "m"}
    assert preset_options("unreal", "walk.npz") == {}  # the animation interchange file is always metres, Y up


@pytest.mark.parametrize("ext", [".glb", ".gltf", ".usda", ".bvh"])
@pytest.mark.parametrize("preset", PRESET_NAMES)
def test_written_file_reads_back_to_the_same_world_joints(tmp_path, walk, preset, ext):
    out = tmp_path / f"clip{ext}"
    anim, opts = apply_preset(walk, preset, out)
    formats.write(anim, out, **opts)
    back = formats.read(out)
    want_root = PRESETS[preset].root_bone
    if want_root:
        assert back.joint_names[0] == want_root and back.num_bones == walk.num_bones + 1
    else:
        assert back.joint_names == walk.joint_names
    got, want = world_positions(back), world_positions(walk)
    for name, p in want.items():
        np.testing.assert_allclose(got[name], p, atol=1e-4, err_msg=f"{preset} {ext} {name}")
    if want_root:
        root = back.root_translation
        assert np.abs(root[:, 1]).max() < 0.1  # on the ground, up to the hips' height change
        assert np.linalg.norm(np.diff(root[:, [0, 2]], axis=0), axis=-1).sum() > 1.0  # carries the travel


def test_keep_skeleton_adds_no_bone(walk):
    anim, opts = apply_preset(walk, "unreal", ".usdc", keep_skeleton=True)
    assert anim is walk and opts == {"units": "cm", "up_axis": "Z"}
    anim, _ = apply_preset(walk, "blender", ".glb")
    assert anim is walk


def test_a_bone_already_named_root_is_a_one_line_error(walk):
    from mocanet_anim.types import Animation

    names = ("root",) + walk.joint_names[1:]  # the hips renamed 'root': not a root on the ground
    clash = Animation(
        names,
        walk.parents,
        walk.rest_translations,
        walk.rest_rotations,
        walk.rotations,
        walk.root_translation,
        walk.fps,
    )
    with pytest.raises(InputError, match="preset 'unity' adds a root bone named 'root'") as err:
        apply_preset(clash, "unity", ".glb")
    assert "\n" not in str(err.value)


def test_unreal_usd_is_z_up_in_centimetres_and_valid(tmp_path, walk):
    out = tmp_path / "clip.usda"
    anim, opts = apply_preset(walk, "unreal", out)
    formats.write(anim, out, **opts)
    stage = Usd.Stage.Open(str(out))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == pytest.approx(0.01)
    assert checks.validate_usd(out) == []
    unity = tmp_path / "unity.usda"
    anim, opts = apply_preset(walk, "unity", unity)
    formats.write(anim, unity, **opts)
    stage = Usd.Stage.Open(str(unity))
    assert (UsdGeom.GetStageUpAxis(stage), UsdGeom.GetStageMetersPerUnit(stage)) == (UsdGeom.Tokens.y, 1.0)
    assert checks.validate_usd(unity) == []


def _bvh_offsets(text: str) -> dict[str, np.ndarray]:
    out, name = {}, None
    for line in text.splitlines():
        words = line.split()
        if words and words[0] in ("ROOT", "JOINT"):
            name = words[1]
        elif words and words[0] == "OFFSET" and name is not None:
            out[name] = np.array([float(v) for v in words[1:4]])
            name = None
    return out


def test_unreal_bvh_is_in_centimetres(tmp_path, walk):
    texts = {}
    for preset in ("unreal", "unity"):
        out = tmp_path / f"{preset}.bvh"
        anim, opts = apply_preset(walk, preset, out)
        formats.write(anim, out, **opts)
        texts[preset] = out.read_text()
    assert "ROOT root" in texts["unreal"]
    hips_rest_m = walk.rest_translations[0, 1]
    cm, m = _bvh_offsets(texts["unreal"]), _bvh_offsets(texts["unity"])
    hips = next(k for k in cm if k.endswith("Hips"))
    assert cm[hips][1] == pytest.approx(100.0 * hips_rest_m, abs=1e-3)
    assert m[hips][1] == pytest.approx(hips_rest_m, abs=1e-5)


@pytest.mark.parametrize("preset", PRESET_NAMES)
def test_gltf_passes_the_khronos_validator_under_every_preset(tmp_path, node_exe, walk, preset):
    out = tmp_path / "clip.glb"
    anim, opts = apply_preset(walk, preset, out)
    formats.write(anim, out, **opts)
    report = checks.validate_gltf(out, node=node_exe)
    assert report["issues"]["numErrors"] == 0, checks.gltf_messages(report, 0)
    assert report["issues"]["numWarnings"] == 0, checks.gltf_messages(report, 1)


@pytest.mark.slow
def test_blender_imports_the_unreal_glb_with_a_root_bone_on_the_ground(tmp_path, bpy_module, blender_check, walk):
    out = tmp_path / "unreal.glb"
    anim, opts = apply_preset(walk, "unreal", out)
    formats.write(anim, out, **opts)
    names, heads, _ = blender_check.round_trip(bpy_module, anim, out)  # every joint where ours is
    assert "root" in names
    root = heads[:, names.index("root")]  # (T, 3) Blender world, Z up
    assert np.abs(root[:, 2]).max() < 0.1  # on the ground plane, up to the hips' height change
    assert np.linalg.norm(np.diff(root[:, :2], axis=0), axis=-1).sum() > 1.0  # it travels over the ground
    hips_height = heads[:, names.index("mixamorig:Hips"), 2]
    assert hips_height.min() > 0.8  # the body stands on it
    # the root turns about Blender's up axis (Z) only, by the walk's heading
    bpy = bpy_module
    arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    pb = arm.pose.bones["root"]
    mats = []
    for f in (1, anim.num_frames):
        bpy.context.scene.frame_set(f)
        mats.append(np.array(arm.matrix_world)[:3, :3] @ np.array(pb.matrix)[:3, :3])
    turn = mats[1] @ mats[0].T
    np.testing.assert_allclose(turn[:, 2], [0.0, 0.0, 1.0], atol=1e-4)
    yaw = np.degrees(np.arctan2(turn[1, 0], turn[0, 0]))
    assert 70.0 < abs(yaw) < 100.0


def test_a_rig_with_its_own_ground_root_keeps_its_skeleton(tmp_path, walk):
    """UE5 mannequin: its 'root' already sits on the ground; the preset makes it carry the motion."""
    from mocanet_anim import render

    ue = solve_ik(render.synthetic_motion("walk", 12, 30.0, turn=60.0), "ue5_mannequin")
    anim, opts = apply_preset(ue, "unreal", "clip.usda", keep_skeleton=True)  # a ground root still takes the motion
    assert anim.joint_names == ue.joint_names
    yaw = 2.0 * np.arctan2(anim.rotations[:, 0, 2], anim.rotations[:, 0, 0])
    assert np.degrees(yaw[-1]) > 40.0 and np.allclose(anim.rotations[:, 0, [1, 3]], 0.0, atol=1e-12)
    got, want = world_positions(anim), world_positions(ue)
    for name in ue.joint_names[1:]:
        np.testing.assert_allclose(got[name], want[name], atol=1e-6)


NO_TORCH = r"""
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("torch", "bpy"):
            raise ImportError("blocked: " + name)
sys.meta_path.insert(0, Block())
from mocanet_anim import formats
from mocanet_anim.formats.presets import apply_preset
from mocanet_anim.rigs import load_rig
anim, opts = apply_preset(load_rig("mixamo").to_animation_rest(3), "unreal", sys.argv[1] + "/x.usda")
formats.write(anim, sys.argv[1] + "/x.usda", **opts)
assert formats.read(sys.argv[1] + "/x.usda").joint_names[0] == "root"
assert not [m for m in sys.modules if m.split(".")[0] in ("torch", "bpy")]
print("ok")
"""


def test_presets_and_root_bone_never_import_torch(tmp_path):
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-c", NO_TORCH, str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr
