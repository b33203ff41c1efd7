"""Acceptance on real mocap: CMU and Bandai clips on the mixamo, ue5_mannequin and smpl rigs.

For every format: the official checker passes (Khronos glTF validator: 0 errors, 0 warnings,
0 infos; every registered ``pxr.UsdValidation`` validator: 0 errors), our own reader gives back the
local rotations within 1e-5 and the root translation within 1e-5 m (for BVH, which has no rest
rotations, after :func:`~mocanet_anim.formats.bvh.rebase_rest` puts the rig's back), writing twice gives
byte-identical files, and Blender's importer (default options) reproduces every joint's world
position on every frame within 0.5 % of the character's height, head above hips, facing -Y.
Clips are cut to 1.5 s at 30 fps to stay fast.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from mocanet_anim import formats
from mocanet_anim.formats import checks

pytestmark = pytest.mark.shared

CLIPS = {
    "cmu": "cmu/przestr_motion-capture/03/03_01.bvh",
    "bandai": "bandai_namco/dataset-1/data/dataset-1_bow_active_001.bvh",
}
RIGS = ("mixamo", "ue5_mannequin", "smpl")
#: (head, hips, left thigh, right thigh) per rig, for the orientation checks.
LANDMARKS = {
    "mixamo": ("mixamorig:Head", "mixamorig:Hips", "mixamorig:LeftUpLeg", "mixamorig:RightUpLeg"),
    "ue5_mannequin": ("head", "pelvis", "thigh_l", "thigh_r"),
    "smpl": ("head", "pelvis", "left_hip", "right_hip"),
}
EXTS = (".bvh", ".gltf", ".glb", ".usda", ".usdc", ".usdz")


@pytest.fixture(scope="module")
def animations(shared_data: Path):
    """{(clip, rig): (Animation, Rig)} solved from the real clips (1.5 s at 30 fps)."""
    from mocanet_anim.mocap import load_mocap
    from mocanet_anim.rigs import load_rig, solve_ik

    out = {}
    for clip, rel in CLIPS.items():
        joints = load_mocap(shared_data / "mocap" / rel, fps=30.0, start=0.0, end=1.5)
        for rig_name in RIGS:
            rig = load_rig(rig_name)
            out[clip, rig_name] = (solve_ik(joints, rig), rig)
    return out


@pytest.fixture(scope="module")
def written(animations, tmp_path_factory):
    """Every (clip, rig) written in every format with the rig's defaults: {(clip, rig, ext): path}."""
    folder = tmp_path_factory.mktemp("acceptance")
    out = {}
    for (clip, rig_name), (anim, rig) in animations.items():
        for ext in EXTS:
            path = folder / f"{clip}_{rig_name}{ext}"
            formats.write(anim, path, rig=rig)
            out[clip, rig_name, ext] = path
    return out


CASES = [(c, r) for c in CLIPS for r in RIGS]


@pytest.mark.parametrize(("clip", "rig_name"), CASES)
def test_gltf_validator_is_clean(written, node_exe, clip, rig_name):
    for ext in (".gltf", ".glb"):
        report = checks.validate_gltf(written[clip, rig_name, ext], node=node_exe)
        assert report["issues"]["numErrors"] == 0, checks.gltf_messages(report, 0)
        assert report["issues"]["numWarnings"] == 0, checks.gltf_messages(report, 1)
        assert report["issues"]["numInfos"] == 0, checks.gltf_messages(report, 2)  # none to justify


@pytest.mark.parametrize(("clip", "rig_name"), CASES)
def test_usd_validators_are_clean(written, clip, rig_name):
    for ext in (".usda", ".usdc", ".usdz"):
        assert checks.validate_usd(written[clip, rig_name, ext]) == []


@pytest.mark.parametrize(("clip", "rig_name"), CASES)
def test_our_readers_give_the_animation_back(animations, written, same_animation, clip, rig_name):
    anim, _ = animations[clip, rig_name]
    for ext in EXTS:
        back = formats.read(written[clip, rig_name, ext])
        if ext == ".bvh":
            from mocanet_anim.formats.bvh import rebase_rest

            back = rebase_rest(back, anim)
        same_animation(back, anim, rot_tol=1e-5, pos_tol=1e-5)


@pytest.mark.parametrize(("clip", "rig_name"), CASES)
def test_writing_twice_gives_identical_bytes(animations, written, tmp_path, clip, rig_name):
    anim, rig = animations[clip, rig_name]
    for ext in EXTS:
        again = tmp_path / written[clip, rig_name, ext].name
        formats.write(anim, again, rig=rig)
        assert again.read_bytes() == written[clip, rig_name, ext].read_bytes(), ext
        if ext == ".gltf":
            assert (
                again.with_suffix(".bin").read_bytes() == written[clip, rig_name, ext].with_suffix(".bin").read_bytes()
            )


@pytest.mark.slow
@pytest.mark.parametrize(("clip", "rig_name"), CASES)
def test_blender_imports_match(animations, written, bpy_module, blender_check, clip, rig_name):
    anim, rig = animations[clip, rig_name]
    done = 0
    for ext in EXTS:  # every format, every rig, both clips
        scale = 0.01 if ext == ".bvh" and rig.units == "cm" else None
        names, got, rest = blender_check.round_trip(bpy_module, anim, written[clip, rig_name, ext], bvh_scale=scale)
        head, hips, left, right = LANDMARKS[rig_name]
        blender_check.facing_and_up(anim, rest, names, head, hips, left, right)
        # and on the first animated frame the head is above the hips too
        idx = {anim.joint_names[i]: k for k, i in enumerate(blender_check.our_index(anim, names))}
        assert got[0, idx[head], 2] > got[0, idx[hips], 2]
        done += 1
    assert done == len(EXTS)
