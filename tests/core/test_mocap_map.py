"""Mocap skeletons no mocap profile knows, mapped as characters are (``mocanet_anim.mocap_map``).

The odd skeletons are made from a real CMU walk (``../shared/data/mocap``) by the helpers of
``tests/_mocap_skeletons.py``: other bone names, extra spine/clavicle/twist bones, 40 fps, metres
instead of centimetres, Z up. Each must give the canonical joints the CMU profile gives on the
original file, frame for frame.

Bound: every joint but the nose agrees within 1 mm (measured: 0 to float rounding of the 6-decimal
BVH text; the joints are the same bones' heads, found by names or topology). The nose is placed
differently: the mocap profile puts it at a fraction of the body size along the head bone's axes,
the mapped rig (:func:`mocanet_anim.rigs.mapping.build_rig`) ahead of and above the head bone in
proportion to the torso; on this walk the two differ by 2.7 cm (median and max), so the bound is
4 cm.
"""

from __future__ import annotations

import math
from pathlib import Path

import _mocap_skeletons as odd
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mocanet_anim import skeleton as S
from mocanet_anim.errors import RigError
from mocanet_anim.formats.bvh import read_bvh
from mocanet_anim.mocap import load_mocap
from mocanet_anim.mocap_map import map_bvh_skeleton

BODY = [j for j in range(S.NUM_JOINTS) if j != S.NOSE]


@pytest.fixture(scope="module")
def walk(shared_data: Path, tmp_path_factory) -> tuple:
    """The CMU walk without its T-pose lead-in, its profile load, and a folder for variants."""
    bvh, dropped = odd.cmu_walk(shared_data)
    folder = tmp_path_factory.mktemp("odd")
    odd.write(bvh, folder / "cmu.bvh")
    reference = load_mocap(shared_data / odd.CMU_WALK, end=(bvh.num_frames - 1) / bvh.fps)
    assert reference.meta["profile"] == "cmu_cgspeed" and reference.meta["dropped_frames"] == dropped > 0
    return bvh, reference, folder


def _agree(got, want) -> np.ndarray:
    """Per-joint distances ``(T, 15)`` after checking the frames line up."""
    assert got.joints.shape == want.joints.shape
    d = np.linalg.norm(got.joints.astype(np.float64) - want.joints.astype(np.float64), axis=-1)
    assert d[:, BODY].max() < 1e-3, f"body joints differ by up to {d[:, BODY].max():.4f} m"
    assert np.median(d[:, S.NOSE]) < 0.04 and d[:, S.NOSE].max() < 0.05
    return d


VARIANTS = {
    "nonsense-names": (lambda b: odd.renamed(b), "topology"),
    "unreal-names": (lambda b: odd.renamed(b, odd.UE_NAMES), "ue_mannequin"),
    "extra-bones": (lambda b: odd.renamed(odd.with_inserted(b, odd.EXTRA_BONES)), "topology"),
    "metres": (lambda b: odd.renamed(odd.scaled(b, 0.01)), "topology"),
    "z-up": (lambda b: odd.renamed(odd.turned(b, odd.Y_TO_Z)), "topology"),
}


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_an_odd_skeleton_gives_the_profile_joints(walk, variant):
    bvh, reference, folder = walk
    make, profile = VARIANTS[variant]
    path = odd.write(make(bvh), folder / f"{variant}.bvh")
    got = load_mocap(path)
    assert got.meta["profile"] == profile
    assert got.meta["up_axis"] == ("+Z" if variant == "z-up" else "+Y")
    assert got.meta["units"] == ("m" if variant == "metres" else "cm")
    assert got.fps == reference.fps and got.meta["dropped_frames"] == 0
    _agree(got, reference)
    # the bone chosen for each canonical joint is recorded: the CMU bones, under their new names
    before = odd.with_inserted(bvh, odd.EXTRA_BONES) if variant == "extra-bones" else bvh
    names = dict(zip(read_bvh(path).joint_names, before.joint_names))
    bones = {j: names[b] for j, b in got.meta["joint_bones"].items()}
    assert bones == {
        "nose": "head",
        "r_shoulder": "rShldr",
        "r_elbow": "rForeArm",
        "r_wrist": "rHand",
        "l_shoulder": "lShldr",
        "l_elbow": "lForeArm",
        "l_wrist": "lHand",
        "r_hip": "rThigh",
        "r_knee": "rShin",
        "r_ankle": "rFoot",
        "l_hip": "lThigh",
        "l_knee": "lShin",
        "l_ankle": "lFoot",
    }


def test_40_fps_keeps_the_frames_and_resamples_on_time(walk):
    bvh, reference, folder = walk
    path = odd.write(odd.with_fps(odd.renamed(bvh), 40.0), folder / "fps40.bvh")
    got = load_mocap(path)
    assert got.fps == 40.0 and got.meta["source_fps"] == 40.0
    d = np.linalg.norm(got.joints - reference.joints, axis=-1)
    assert d[:, BODY].max() < 1e-3  # the same frames, declared at another rate
    half = load_mocap(path, fps=20.0)
    assert half.fps == 20.0 and half.num_frames == (got.num_frames + 1) // 2
    np.testing.assert_allclose(half.joints, got.joints[::2], atol=1e-6)


def test_z_up_loads_upright_facing_plus_z(walk):
    bvh, _, folder = walk
    x = load_mocap(odd.write(odd.renamed(odd.turned(bvh, odd.Y_TO_Z)), folder / "zup.bvh")).joints
    assert (x[:, S.NECK, 1] > x[:, S.MID_HIP, 1] + 0.3).all()  # upright in Y
    assert (x[:, S.MID_HIP, 1] > np.maximum(x[:, S.L_ANKLE, 1], x[:, S.R_ANKLE, 1])).all()
    left = x[0, S.L_HIP] - x[0, S.R_HIP]
    facing = np.cross(left, [0.0, 1.0, 0.0])
    assert facing[2] / np.linalg.norm(facing) > 0.95
    assert x[-1, S.MID_HIP, 2] > x[0, S.MID_HIP, 2] + 0.5  # walks forward


def test_trimming_and_resampling_work_as_for_profiled_files(walk, shared_data):
    bvh, reference, folder = walk
    path = odd.write(odd.renamed(bvh), folder / "named.bvh")
    trimmed = load_mocap(path, start=0.5, end=1.0, fps=30.0)
    want = load_mocap(shared_data / odd.CMU_WALK, start=0.5, end=1.0, fps=30.0)
    assert trimmed.num_frames == want.num_frames == 16
    d = np.linalg.norm(trimmed.joints - want.joints, axis=-1)
    assert d[:, BODY].max() < 1e-3


def test_a_mapping_table_overrides_the_topology(walk):
    bvh, reference, folder = walk
    data = odd.renamed(bvh)
    path = odd.write(data, folder / "swap.bvh")
    plain = load_mocap(path)
    swapped = {}
    for role, bone in plain.meta["roles"].items():
        if role[:2] in ("l_", "r_"):
            role = ("r_" if role[0] == "l" else "l_") + role[2:]
        swapped[role] = bone
    got = load_mocap(path, bone_map=swapped)
    assert got.meta["profile"] == "map" and got.meta["roles"] == swapped
    # the sides swap; the facing flips with them, turned back to +Z by a half turn about Y
    flip = np.array([-1.0, 1.0, -1.0])
    for a, b in ((S.L_SHOULDER, S.R_SHOULDER), (S.L_WRIST, S.R_WRIST), (S.L_KNEE, S.R_KNEE), (S.L_ANKLE, S.R_ANKLE)):
        np.testing.assert_allclose(got.joints[:, a], plain.joints[:, b] * flip, atol=1e-4)
    assert abs(abs(got.meta["yaw_removed_deg"] - plain.meta["yaw_removed_deg"]) - 180.0) < 1e-3


@pytest.mark.parametrize(
    "cut, missing",
    [
        ({"rButtock", "lButtock"}, "l_thigh"),  # no legs
        ({"rCollar", "lCollar", "rButtock", "lButtock"}, "l_upper_arm"),  # a single chain
        ({"abdomen", "rButtock", "lButtock"}, "head"),  # one bone
    ],
    ids=["no-legs", "single-chain", "one-bone"],
)
def test_an_unmappable_skeleton_is_one_line_naming_what_is_missing(walk, cut, missing):
    bvh, _, folder = walk
    path = odd.write(odd.renamed(odd.without(bvh, cut)), folder / "cut.bvh")
    with pytest.raises(RigError) as err:
        load_mocap(path)
    msg = str(err.value)
    assert "\n" not in msg and str(path) in msg and missing in msg and "--map" in msg


def test_mapping_without_a_rig_reports_what_was_found(walk):
    bvh, _, _ = walk
    sm = map_bvh_skeleton(odd.without(bvh, {"rButtock", "lButtock"}), build=False)
    assert sm.rig is None and "l_foot" in sm.mapping.missing()
    assert sm.roles()["head"] == "head"


def test_the_up_axis_comes_from_the_motion_when_the_rest_pose_lies_on_another_axis(walk):
    # the rest pose turned to Z up, the motion's root turned back: the rest lies, the motion stands on +Y
    bvh, reference, folder = walk
    data = odd.turned(bvh, odd.Y_TO_Z)
    root_axes = "".join(c[0] for c in data.channels[0] if c.endswith("rotation"))
    cols = [k for k, c in enumerate(data.channels[0]) if c.endswith("rotation")]
    r0 = odd.Y_TO_Z.T @ data.local_rotations(0)
    data.motion[:, cols] = Rotation.from_matrix(r0).as_euler(root_axes.upper(), degrees=True)
    pcols = [k for k, c in enumerate(data.channels[0]) if c.endswith("position")]
    data.motion[:, pcols] = bvh.motion[:, pcols]
    got = load_mocap(odd.write(odd.renamed(data), folder / "lying-rest.bvh"))
    assert got.meta["up_axis"] == "+Y"
    d = np.linalg.norm(got.joints - reference.joints, axis=-1)
    assert d[:, BODY].max() < 1e-3
    assert math.isfinite(float(got.meta["yaw_removed_deg"]))
