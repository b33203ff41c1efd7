"""Bone mapping (:mod:`mocanet_anim.rigs.mapping`): name profiles, the combined mapper, unresolved skeletons."""

from __future__ import annotations

import numpy as np
import pytest

from mocanet_anim.errors import RigError
from mocanet_anim.rigs import load_rig
from mocanet_anim.rigs import mapping as rmap
from mocanet_anim.rigs.mapping import Mapping

MAJOR = set(rmap.REQUIRED_ROLES)


@pytest.mark.parametrize("prefix", ["mixamorig:", "mixamorig1:", "mixamorig12_", ""])
def test_mixamo_prefixes_map_by_name(prefix):
    rig = load_rig("mixamo")
    names = [prefix + n.split(":", 1)[1] for n in rig.bone_names]
    m = rmap.auto_map(names, rig.parents, rig.offsets, rig.rest_rotations)
    assert m.profile == "mixamo" and not m.missing()
    assert names[m.bones["l_upper_arm"]].endswith("LeftArm") and names[m.bones["r_shin"]].endswith("RightLeg")


@pytest.mark.parametrize("builtin", ["mixamo", "ue5_mannequin", "smpl"])
def test_topology_finds_the_same_bones_as_the_names(builtin):
    rig = load_rig(builtin)
    by_name = rmap.map_by_profiles(rig.bone_names)
    anon = [f"bone{i:03d}" for i in range(rig.num_bones)]
    by_topo = rmap.auto_map(anon, rig.parents, rig.offsets, rig.rest_rotations)
    assert by_topo.profile == "topology" and not by_topo.missing()
    for role in MAJOR:
        assert by_topo.bones[role] == by_name.bones[role], role


def test_profiles_cover_the_conventions():
    profiles = rmap.load_profiles()
    assert {"mixamo", "ue_mannequin", "rigify", "smpl", "bvh", "vrm"} <= set(profiles)
    rigify = [
        "DEF-spine",
        "DEF-spine.001",
        "DEF-spine.003",
        "DEF-spine.004",
        "DEF-spine.006",
        "DEF-thigh.L",
        "DEF-shin.L",
        "DEF-foot.L",
        "DEF-upper_arm.R",
        "DEF-forearm.R",
        "DEF-hand.R",
    ]
    m = rmap.map_by_profiles(rigify)
    assert m.profile == "rigify"
    assert rigify[m.bones["head"]] == "DEF-spine.006" and rigify[m.bones["l_shin"]] == "DEF-shin.L"
    vrm = ["hips", "spine", "chest", "neck", "head", "leftUpperArm", "leftLowerArm", "leftHand", "rightUpperLeg"]
    mv = rmap.map_by_profiles(vrm)
    assert vrm[mv.bones["l_forearm"]] == "leftLowerArm" and vrm[mv.bones["pelvis"]] == "hips"
    unreal = [
        "pelvis",
        "spine_01",
        "neck_01",
        "head",
        "upperarm_l",
        "lowerarm_l",
        "hand_l",
        "thigh_r",
        "calf_r",
        "foot_r",
    ]
    mu = rmap.map_by_profiles(unreal)
    assert mu.profile == "ue_mannequin" and unreal[mu.bones["r_shin"]] == "calf_r"
    smplx = ["pelvis", "left_hip", "left_knee", "left_ankle", "spine1", "neck", "head", "right_shoulder", "right_elbow"]
    ms = rmap.map_by_profiles(smplx)
    assert ms.profile == "smpl" and smplx[ms.bones["r_upper_arm"]] == "right_shoulder"


def test_unresolvable_skeleton_says_what_is_missing(tmp_path):
    """A three-bone chain: nothing like a body; the message lists found and missing roles and --map."""
    names = ("Hips", "LeftUpLeg", "LeftLeg")
    parents = np.array([-1, 0, 1])
    offsets = np.array([[0, 1.0, 0], [0.1, 0, 0], [0, -0.4, 0]])
    m = rmap.auto_map(names, parents, offsets, np.tile([1.0, 0, 0, 0], (3, 1)))
    assert isinstance(m, Mapping) and "r_thigh" in m.missing()
    with pytest.raises(RigError) as exc:
        rmap.build_rig("x", names, parents, offsets, np.tile([1.0, 0, 0, 0], (3, 1)), m)
    msg = str(exc.value)
    assert "\n" not in msg and "missing" in msg and "pelvis=Hips" in msg and "--map" in msg and "rig inspect" in msg
