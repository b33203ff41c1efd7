"""Topology mapping of skeletons with unknown bone names that face any horizontal direction at rest.

The built-in rigs face +Z; here they are turned about +Y (the root's rest offset and rotation), their
names are replaced by anonymous ones, and the topology fallback must still put the character's own
left limbs on the ``l_`` roles. The facing is told by the toes, by the knees' bend (rigs without
toes) or by the head's end joints.
"""

from __future__ import annotations

import numpy as np
import pytest
from _characters import bone_direction_errors, synthetic_joints

from mocanet_anim.rigs import animation_joints, load_rig, solve_ik
from mocanet_anim.rigs import mapping as rmap
from mocanet_anim.rigs import rotations as rot

Y = np.array([0.0, 1.0, 0.0])


def turned(parents, offsets, rest_rotations, degrees: float):
    """The skeleton turned by ``degrees`` about +Y (root offset and root rest rotation)."""
    q = rot.matrix_to_quat(rot.axis_angle_to_matrix(Y, np.radians(degrees)))
    offsets = np.array(offsets, dtype=np.float64)
    rest_rotations = np.array(rest_rotations, dtype=np.float64)
    offsets[0] = rot.quat_apply(q, offsets[0])
    rest_rotations[0] = rot.quat_multiply(q, rest_rotations[0])
    return np.asarray(parents), offsets, rest_rotations


def without(names, parents, offsets, rest_rotations, drop):
    """The skeleton without the bones whose name ``drop`` accepts (all leaves' ancestors kept)."""
    keep = [i for i, n in enumerate(names) if not drop(n)]
    new = {old: k for k, old in enumerate(keep)}
    par = np.array([new[parents[i]] if parents[i] >= 0 else -1 for i in keep])
    return [names[i] for i in keep], par, np.asarray(offsets)[keep], np.asarray(rest_rotations)[keep]


def facing(degrees: float) -> np.ndarray:
    return rot.quat_apply(
        rot.matrix_to_quat(rot.axis_angle_to_matrix(Y, np.radians(degrees))), np.array([0.0, 0.0, 1.0])
    )


def assert_same_roles(got: rmap.Mapping, names, want: rmap.Mapping) -> None:
    assert not got.missing(), got.missing()
    for role in rmap.REQUIRED_ROLES:
        assert got.bones[role] == want.bones[role], (
            f"{role}: {names[got.bones[role]]} instead of {names[want.bones[role]]}"
        )


@pytest.mark.parametrize("degrees", [180.0, 90.0, -90.0, 37.0])
@pytest.mark.parametrize("builtin", ["mixamo", "ue5_mannequin", "smpl"])
def test_turned_rig_maps_left_and_right_from_the_toes(builtin, degrees):
    rig = load_rig(builtin)
    by_name = rmap.map_by_profiles(rig.bone_names)
    parents, offsets, rest_q = turned(rig.parents, rig.offsets, rig.rest_rotations, degrees)
    anon = [f"bone{i:03d}" for i in range(rig.num_bones)]
    got = rmap.auto_map(anon, parents, offsets, rest_q)
    assert got.profile == "topology"
    assert_same_roles(got, rig.bone_names, by_name)
    fwd, cue = rmap.topology_facing(parents, offsets, rest_q)
    assert cue == "toes"
    np.testing.assert_allclose(fwd, facing(degrees), atol=1e-9)


@pytest.mark.parametrize("degrees", [180.0, 90.0])
def test_without_toes_the_head_tells_the_facing(degrees):
    rig = load_rig("mixamo")
    names, parents, offsets, rest_q = without(
        list(rig.bone_names), rig.parents, rig.offsets, rig.rest_rotations, lambda n: "Toe" in n
    )
    parents, offsets, rest_q = turned(parents, offsets, rest_q, degrees)
    got = rmap.map_by_topology(parents, offsets, rest_q)
    assert_same_roles(got, names, rmap.map_by_profiles(names))
    fwd, cue = rmap.topology_facing(parents, offsets, rest_q)
    assert cue == "head"
    np.testing.assert_allclose(fwd, facing(degrees), atol=1e-9)


@pytest.mark.parametrize("degrees", [180.0, 90.0])
def test_without_toes_the_knee_bend_tells_the_facing(degrees):
    """Bent knees (ahead of the hip-ankle line) win over a head end that leans backwards."""
    rig = load_rig("mixamo")
    names, parents, offsets, rest_q = without(
        list(rig.bone_names), rig.parents, rig.offsets, rig.rest_rotations, lambda n: "Toe" in n
    )
    offsets = offsets.copy()
    for side in ("Left", "Right"):
        offsets[names.index(f"mixamorig:{side}Leg")] += [0.0, 0.0, 0.06]  # knee forward (rest rotations are identity)
        offsets[names.index(f"mixamorig:{side}Foot")] += [0.0, 0.0, -0.06]  # ankle back under the hip
    offsets[names.index("mixamorig:HeadTop_End")] = [0.0, 0.18, -0.04]
    parents, offsets, rest_q = turned(parents, offsets, rest_q, degrees)
    got = rmap.map_by_topology(parents, offsets, rest_q)
    assert_same_roles(got, names, rmap.map_by_profiles(names))
    fwd, cue = rmap.topology_facing(parents, offsets, rest_q)
    assert cue == "knees"
    np.testing.assert_allclose(fwd, facing(degrees), atol=1e-9)


def test_the_nose_of_the_canonical_rig_tells_the_facing():
    rig = load_rig("canonical")
    parents, offsets, rest_q = turned(rig.parents, rig.offsets, rig.rest_rotations, 180.0)
    got = rmap.map_by_topology(parents, offsets, rest_q)
    assert_same_roles(got, rig.bone_names, rmap.map_by_profiles(rig.bone_names))
    assert rmap.topology_facing(parents, offsets, rest_q)[1] == "head"


@pytest.mark.parametrize("degrees", [180.0, 90.0])
def test_ik_on_a_turned_anonymous_character_follows_the_motion(degrees):
    """End to end: the turned character's mapped rig reproduces the input's bone directions."""
    rig = load_rig("mixamo")
    parents, offsets, rest_q = turned(rig.parents, rig.offsets, rig.rest_rotations, degrees)
    anon = [f"bone{i:03d}" for i in range(rig.num_bones)]
    m = rmap.auto_map(anon, parents, offsets, rest_q)
    char = rmap.build_rig("turned", anon, parents, offsets, rest_q, m)
    joints = synthetic_joints(40)
    err = bone_direction_errors(animation_joints(solve_ik(joints, char), char), joints)
    assert np.median(err) < 1.0
