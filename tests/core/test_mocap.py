"""Mocap BVH -> canonical joints: profiles, units, axes, facing, nose, T-pose drop, resampling, errors.

Real files come from ``../shared/data/mocap`` (through the ``shared_data`` fixture); a few small
synthetic BVH files are written by the tests.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mocanet_anim import skeleton as S
from mocanet_anim.errors import InputError, RigError
from mocanet_anim.formats.bvh import read_bvh
from mocanet_anim.mocap import detect_profile, get_profile, iter_mocap_files, load_mocap, load_mocap_bvh

CMU_WALK = "mocap/cmu/przestr_motion-capture/07/07_01.bvh"
CMU_SALSA = "mocap/cmu/aclstm/salsa/01.bvh"
BANDAI_1 = "mocap/bandai_namco/dataset-1/data/dataset-1_walk_normal_001.bvh"
BANDAI_2 = "mocap/bandai_namco/dataset-2/data/dataset-2_walk_normal_001.bvh"
BANDAI_BOW = "mocap/bandai_namco/dataset-1/data/dataset-1_bow_normal_001.bvh"
CLIPS = {CMU_WALK: "cmu_cgspeed", CMU_SALSA: "cmu_cgspeed", BANDAI_1: "bandai_namco", BANDAI_2: "bandai_namco"}


@pytest.fixture(scope="module")
def loaded(shared_data: Path) -> dict:
    return {rel: load_mocap(shared_data / rel) for rel in CLIPS}


def _facing(joints: np.ndarray) -> np.ndarray:
    """Unit facing direction cross(left, up) of ``(..., 15, 3)`` poses, left = l_hip - r_hip."""
    left = joints[..., S.L_HIP, :] - joints[..., S.R_HIP, :]
    f = np.cross(left, np.array([0.0, 1.0, 0.0]))
    f[..., 1] = 0.0
    return f / np.linalg.norm(f, axis=-1, keepdims=True)


@pytest.mark.parametrize("rel", list(CLIPS))
def test_real_clip_profile_shape_units_axes(loaded: dict, shared_data: Path, rel: str) -> None:
    clip = loaded[rel]
    assert detect_profile(read_bvh(shared_data / rel)).name == CLIPS[rel]
    x = clip.joints
    assert clip.meta["profile"] == CLIPS[rel]
    assert x.ndim == 3 and x.shape[1:] == (15, 3) and x.shape[0] > 30
    assert x.dtype == np.float32 and np.isfinite(x).all()
    assert clip.joint_names == S.JOINT_NAMES
    assert clip.meta["units"] == "cm" and clip.meta["scale_to_m"] == pytest.approx(0.01)
    # Metres: the body height (neck + spine + thigh + shin) of an adult.
    assert 1.2 < S.height(x) < 1.8
    # Standing hip height above the lowest ankle.
    hip_over_ankle = x[:, S.MID_HIP, 1] - np.minimum(x[:, S.L_ANKLE, 1], x[:, S.R_ANKLE, 1])
    assert 0.75 < hip_over_ankle.max() < 1.1
    # Y up: head above hips above ankles, in every frame of these upright clips.
    ankles = np.maximum(x[:, S.L_ANKLE, 1], x[:, S.R_ANKLE, 1])
    assert (x[:, S.NOSE, 1] > x[:, S.MID_HIP, 1]).all()
    assert (x[:, S.NECK, 1] > x[:, S.MID_HIP, 1]).all()
    assert (x[:, S.MID_HIP, 1] > ankles).all()
    # Neck and mid-hip are the midpoints, as MoCaNet recomputes them.
    np.testing.assert_allclose(x[:, S.NECK], 0.5 * (x[:, S.L_SHOULDER] + x[:, S.R_SHOULDER]), atol=1e-6)
    np.testing.assert_allclose(x[:, S.MID_HIP], 0.5 * (x[:, S.L_HIP] + x[:, S.R_HIP]), atol=1e-6)
    # Facing +Z at the start, X to the character's left, mid-hip above the origin.
    assert _facing(x[0]) @ np.array([0.0, 0.0, 1.0]) > 0.95
    assert x[0, S.L_SHOULDER, 0] > x[0, S.R_SHOULDER, 0]
    np.testing.assert_allclose(x[0, S.MID_HIP, [0, 2]], 0.0, atol=1e-6)


def _head_in_output_frame(path: Path, clip) -> np.ndarray:
    """``(T, 3)`` the head joint of the BVH, mapped like ``load_mocap`` maps the file's positions."""
    bvh = read_bvh(path)
    found, _ = get_profile(clip.meta["profile"]).match(bvh.joint_names)
    first = clip.meta["dropped_frames"]
    pos, _ = bvh.forward_kinematics(joints=[found["head"]], frames=slice(first, first + clip.num_frames))
    yaw = math.radians(clip.meta["yaw_removed_deg"])
    c, s = math.cos(-yaw), math.sin(-yaw)
    rot_y = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return pos[:, found["head"]] * bvh.scale_to_m @ rot_y.T + np.array(clip.meta["shift_m"])


@pytest.mark.parametrize("rel", list(CLIPS))
def test_nose_ahead_of_and_above_the_head(loaded: dict, shared_data: Path, rel: str) -> None:
    clip = loaded[rel]
    x = clip.joints.astype(np.float64)
    head = _head_in_output_frame(shared_data / rel, clip)
    nose = x[:, S.NOSE] - head
    facing = _facing(x)
    # Ahead of the head along the facing, above the head and the neck (upright clips).
    assert (np.einsum("ti,ti->t", nose, facing) > 0.04).mean() > 0.95
    assert np.median(nose[:, 1]) > 0.01
    assert (nose[:, 1] > 0.0).mean() > 0.85  # the salsa dancer looks down now and then
    assert (x[:, S.NOSE, 1] > x[:, S.NECK, 1] + 0.08).all()
    # Rigid in the head's frame: a fixed distance from the head joint, about 10 cm.
    dist = np.linalg.norm(nose, axis=-1)
    assert np.ptp(dist) < 1e-4
    assert 0.07 < dist[0] < 0.14


def test_nose_follows_the_head_in_a_bow(shared_data: Path) -> None:
    x = load_mocap(shared_data / BANDAI_BOW).joints
    rel = x[:, S.NOSE, 1] - x[:, S.NECK, 1]
    assert rel[0] > 0.1  # upright at the start
    assert rel.min() < 0.0  # bowed: the face turns down, the nose goes below the shoulders


def test_cgspeed_t_pose_frame_is_dropped(loaded: dict, shared_data: Path) -> None:
    bvh = read_bvh(shared_data / CMU_WALK)
    pos = bvh.world_positions(frames=slice(0, 1))[0]
    # The file's frame 0 is a T-pose: hands at shoulder height.
    assert abs(pos[bvh.index("rHand"), 1] - pos[bvh.index("rShldr"), 1]) < 5.0
    clip = loaded[CMU_WALK]
    settle = get_profile("cmu_cgspeed").settle_frames
    # The T-pose, and the frames that still blend out of it (15-30 m/s joint speeds in this file).
    assert 1 < clip.meta["dropped_frames"] <= 1 + settle
    assert clip.num_frames == bvh.num_frames - clip.meta["dropped_frames"]
    x = clip.joints
    # The new first frame is a walking pose: both hands well below the shoulders.
    assert x[0, S.R_WRIST, 1] < x[0, S.R_SHOULDER, 1] - 0.2
    assert x[0, S.L_WRIST, 1] < x[0, S.L_SHOULDER, 1] - 0.2
    # And the motion has settled: no joint moves faster than 10 m/s at the start.
    speed = np.linalg.norm(np.diff(x[:10], axis=0), axis=-1).max() * clip.fps
    assert speed < 10.0
    # Bandai files have no added T-pose.
    assert load_mocap(shared_data / BANDAI_2).num_frames == read_bvh(shared_data / BANDAI_2).num_frames


def test_resample_120_to_30(loaded: dict, shared_data: Path) -> None:
    full = loaded[CMU_WALK]
    assert full.fps == pytest.approx(120.0, rel=1e-4)
    low = load_mocap(shared_data / CMU_WALK, fps=30)
    assert low.fps == 30.0
    assert low.num_frames == math.ceil(full.num_frames / 4)
    # The header's 0.00833333 s is read as 120 fps, so every 4th frame is kept exactly.
    np.testing.assert_allclose(low.joints, full.joints[::4], atol=1e-5)


def test_resample_interpolates_linearly(loaded: dict, shared_data: Path) -> None:
    full = loaded[BANDAI_1]
    src = full.fps
    out = load_mocap(shared_data / BANDAI_1, fps=50)
    t = np.arange(out.num_frames) / 50.0
    assert t[-1] <= (full.num_frames - 1) / src + 1e-9
    k = t * src
    lo = np.floor(k).astype(int)
    hi = np.minimum(lo + 1, full.num_frames - 1)
    w = (k - lo)[:, None, None]
    expect = full.joints[lo] * (1 - w) + full.joints[hi] * w
    np.testing.assert_allclose(out.joints, expect, atol=1e-5)


def test_start_end_trimming(loaded: dict, shared_data: Path) -> None:
    full = loaded[CMU_WALK]
    part = load_mocap(shared_data / CMU_WALK, start=0.5, end=1.0)
    fps = full.fps
    assert fps == 120.0
    first, last = 60, 120  # both included
    assert part.num_frames == last - first + 1
    np.testing.assert_allclose(part.joints, full.joints[first : last + 1], atol=1e-6)
    assert part.meta["start_s"] == pytest.approx(0.5)
    # Start only; end only; a start between frames rounds up to the next frame.
    assert load_mocap(shared_data / CMU_WALK, start=1.0).num_frames == full.num_frames - 120
    assert load_mocap(shared_data / CMU_WALK, end=0.25).num_frames == 31
    between = load_mocap(shared_data / CMU_WALK, start=0.501, end=0.51)
    np.testing.assert_allclose(between.joints, full.joints[61:62], atol=1e-6)


def test_trim_to_nothing_is_a_clear_error(shared_data: Path) -> None:
    with pytest.raises(InputError, match=r"selects no frames \(T = 0\)") as info:
        load_mocap(shared_data / BANDAI_2, start=100.0)
    assert "\n" not in str(info.value)
    with pytest.raises(InputError, match="empty time range"):
        load_mocap(shared_data / BANDAI_2, start=1.0, end=1.0)
    with pytest.raises(InputError, match="start must be"):
        load_mocap(shared_data / BANDAI_2, start=-1.0)


def test_iter_mocap_files(shared_data: Path) -> None:
    files = list(iter_mocap_files(shared_data / "mocap/cmu/aclstm"))
    assert [p.parent.name + "/" + p.name for p in files] == [
        "martial/04.bvh",
        "martial/07.bvh",
        "martial/09.bvh",
        "salsa/01.bvh",
        "salsa/02.bvh",
        "salsa/03.bvh",
        "salsa/04.bvh",
        "salsa/05.bvh",
    ]
    with pytest.raises(InputError, match="folder not found"):
        list(iter_mocap_files(shared_data / "no-such-folder"))


# ---------------------------------------------------------------------- synthetic skeletons

# A Mixamo-like T-pose in cm, facing +Z, X to the character's left: (name, parent, offset).
_MIXAMO = [
    ("Hips", None, (0, 100, 0)),
    ("Spine", "Hips", (0, 10, 0)),
    ("Spine1", "Spine", (0, 12, 0)),
    ("Spine2", "Spine1", (0, 12, 0)),
    ("Neck", "Spine2", (0, 14, 0)),
    ("Head", "Neck", (0, 9, 2)),
    ("LeftShoulder", "Spine2", (6, 10, 0)),
    ("LeftArm", "LeftShoulder", (12, 0, 0)),
    ("LeftForeArm", "LeftArm", (27, 0, 0)),
    ("LeftHand", "LeftForeArm", (25, 0, 0)),
    ("RightShoulder", "Spine2", (-6, 10, 0)),
    ("RightArm", "RightShoulder", (-12, 0, 0)),
    ("RightForeArm", "RightArm", (-27, 0, 0)),
    ("RightHand", "RightForeArm", (-25, 0, 0)),
    ("LeftUpLeg", "Hips", (9, -6, 0)),
    ("LeftLeg", "LeftUpLeg", (0, -44, 0)),
    ("LeftFoot", "LeftLeg", (0, -42, 0)),
    ("RightUpLeg", "Hips", (-9, -6, 0)),
    ("RightLeg", "RightUpLeg", (0, -44, 0)),
    ("RightFoot", "RightLeg", (0, -42, 0)),
]


def _synthetic_bvh(
    path: Path,
    names: dict[str, str] | None = None,
    yaw: float = 0.0,
    frames: int = 10,
    scale: float = 1.0,
    prefix: str = "",
    lead_in: bool = False,
) -> Path:
    """Write the skeleton above; the root turns by ``yaw`` degrees about Y and walks along its facing.

    With ``lead_in``, frame 0 is the T-pose and the arms swing down within 3 frames (as the
    cgspeed conversion blends out of its added T-pose), then stay down.
    """
    names = names or {}
    children: dict[str | None, list[str]] = {}
    for n, p, _ in _MIXAMO:
        children.setdefault(p, []).append(n)
    offsets = {n: o for n, _, o in _MIXAMO}
    out: list[str] = ["HIERARCHY"]

    def emit(n: str, depth: int) -> None:
        pad = "  " * depth
        kind = "ROOT" if depth == 0 else "JOINT"
        out.append(f"{pad}{kind} {prefix}{names.get(n, n)}")
        out.append(pad + "{")
        ox, oy, oz = (v * scale for v in offsets[n])
        out.append(f"{pad}  OFFSET {ox:g} {oy:g} {oz:g}")
        if depth == 0:
            out.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
        else:
            out.append(f"{pad}  CHANNELS 3 Zrotation Xrotation Yrotation")
        for c in children.get(n, []):
            emit(c, depth + 1)
        if not children.get(n):
            out.extend([pad + "  End Site", pad + "  {", pad + "    OFFSET 0 1 0", pad + "  }"])
        out.append(pad + "}")

    emit("Hips", 0)
    out.extend(["MOTION", f"Frames: {frames}", "Frame Time: 0.0333333"])
    n_rot = len(_MIXAMO) * 3
    for f in range(frames):
        step = 3.0 * f * scale
        x, z = step * math.sin(math.radians(yaw)), step * math.cos(math.radians(yaw))
        head_nod = 20.0 * f / max(frames - 1, 1)
        row = [x, 100 * scale, z, 0.0, 0.0, yaw] + [0.0] * (n_rot - 3)
        head = [n for n, _, _ in _MIXAMO].index("Head")  # joints after the root have 3 channels
        row[6 + 3 * (head - 1) + 1] = head_nod  # Xrotation of Head
        if lead_in:
            drop = (0.0, 20.0, 50.0, 70.0)[f] if f < 4 else 80.0
            for arm, sign in (("LeftArm", -1.0), ("RightArm", 1.0)):
                j = [n for n, _, _ in _MIXAMO].index(arm)
                row[6 + 3 * (j - 1)] = sign * drop  # Zrotation: the arm swings down
        out.append(" ".join(f"{v:g}" for v in row))
    path.write_text("\n".join(out) + "\n")
    return path


@pytest.mark.parametrize("prefix", ["mixamorig:", "mixamorig1_", ""])
def test_mixamo_names_and_facing_normalised(tmp_path: Path, prefix: str) -> None:
    path = _synthetic_bvh(tmp_path / "mixamo.bvh", yaw=90.0, prefix=prefix)
    clip = load_mocap(path)
    assert clip.meta["profile"] == "mixamo"
    x = clip.joints.astype(np.float64)
    assert clip.meta["yaw_removed_deg"] == pytest.approx(90.0, abs=1e-6)
    np.testing.assert_allclose(_facing(x[0]), [0, 0, 1], atol=1e-6)
    # X to the character's left; it walks forward along +Z.
    assert x[0, S.L_SHOULDER, 0] > x[0, S.R_SHOULDER, 0] + 0.3
    assert x[-1, S.MID_HIP, 2] > x[0, S.MID_HIP, 2] + 0.2
    np.testing.assert_allclose(x[:, S.MID_HIP, 0], 0.0, atol=1e-6)
    # The shoulder is the upper arm's head (LeftArm), not the clavicle (LeftShoulder).
    np.testing.assert_allclose(x[0, S.L_SHOULDER], [0.18, 1.44, 0.0], atol=1e-6)
    np.testing.assert_allclose(x[0, S.L_ANKLE], [0.09, 0.08, 0.0], atol=1e-6)
    # The nose tilts down with the head nod (Xrotation of Head, +20 deg at the end).
    assert x[-1, S.NOSE, 1] < x[0, S.NOSE, 1] - 0.01


def test_units_metres_give_the_same_joints(tmp_path: Path) -> None:
    cm = load_mocap(_synthetic_bvh(tmp_path / "cm.bvh"))
    m = load_mocap(_synthetic_bvh(tmp_path / "m.bvh", scale=0.01))
    assert cm.meta["units"] == "cm" and m.meta["units"] == "m"
    np.testing.assert_allclose(m.joints, cm.joints, atol=1e-5)
    forced = load_mocap(_synthetic_bvh(tmp_path / "cm2.bvh"), units="m")
    np.testing.assert_allclose(forced.joints[0, S.MID_HIP, 1], 100.0 * cm.joints[0, S.MID_HIP, 1], rtol=1e-5)


def test_unknown_names_are_mapped_like_a_character(tmp_path: Path) -> None:
    made_up = {n: f"bone{i:02d}" for i, (n, _, _) in enumerate(_MIXAMO)}
    made_up["Head"] = "Head"  # one name every profile knows
    path = _synthetic_bvh(tmp_path / "alien.bvh", names=made_up, yaw=90.0)
    want = load_mocap(_synthetic_bvh(tmp_path / "mixamo.bvh", yaw=90.0))
    got = load_mocap(path)
    assert got.meta["profile"] == "topology" and want.meta["profile"] == "mixamo"
    assert got.meta["joint_bones"]["l_shoulder"] == made_up["LeftArm"]
    assert got.meta["joint_bones"]["r_ankle"] == made_up["RightFoot"]
    body = [j for j in range(S.NUM_JOINTS) if j != S.NOSE]
    np.testing.assert_allclose(got.joints[:, body], want.joints[:, body], atol=1e-5)


def test_unmappable_skeleton_names_what_is_missing(tmp_path: Path) -> None:
    path = tmp_path / "stick.bvh"
    path.write_text(
        "HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Zposition\n JOINT b\n {\n"
        "  OFFSET 0 10 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  End Site\n  {\n   OFFSET 0 10 0\n  }\n }\n}\n"
        "MOTION\nFrames: 2\nFrame Time: 0.0333333\n0 0 0 0 0 0\n0 0 0 0 0 0\n"
    )
    with pytest.raises(RigError) as info:
        load_mocap(path)
    msg = str(info.value)
    assert "\n" not in msg and str(path) in msg and "missing pelvis, head" in msg and "--map" in msg


def test_explicit_profile_that_does_not_fit(tmp_path: Path) -> None:
    path = _synthetic_bvh(tmp_path / "mixamo.bvh")
    with pytest.raises(InputError, match="does not fit mocap profile 'cmu_cgspeed'.*r_shoulder"):
        load_mocap(path, profile="cmu_cgspeed")
    with pytest.raises(InputError, match="unknown mocap profile 'nope'; known profiles: cmu_cgspeed"):
        load_mocap(path, profile="nope")


def test_t_zero_after_dropping_the_t_pose(tmp_path: Path) -> None:
    cgspeed = {
        "Hips": "hip",
        "Spine": "abdomen",
        "Spine1": "chest",
        "Spine2": "chest2",
        "Neck": "neck",
        "Head": "head",
        "LeftShoulder": "lCollar",
        "LeftArm": "lShldr",
        "LeftForeArm": "lForeArm",
        "LeftHand": "lHand",
        "RightShoulder": "rCollar",
        "RightArm": "rShldr",
        "RightForeArm": "rForeArm",
        "RightHand": "rHand",
        "LeftUpLeg": "lThigh",
        "LeftLeg": "lShin",
        "LeftFoot": "lFoot",
        "RightUpLeg": "rThigh",
        "RightLeg": "rShin",
        "RightFoot": "rFoot",
    }
    # A slow synthetic motion has no blend after the T-pose: only frame 0 is dropped.
    ok = load_mocap(_synthetic_bvh(tmp_path / "ok.bvh", names=cgspeed, frames=12))
    assert ok.meta["profile"] == "cmu_cgspeed" and ok.num_frames == 11 and ok.meta["dropped_frames"] == 1
    assert load_mocap(_synthetic_bvh(tmp_path / "two.bvh", names=cgspeed, frames=2)).num_frames == 1
    path = _synthetic_bvh(tmp_path / "tpose_only.bvh", names=cgspeed, frames=1)
    with pytest.raises(InputError, match=r"T = 0") as info:
        load_mocap(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)


def test_frames_blending_out_of_the_t_pose_are_dropped(tmp_path: Path) -> None:
    names = {
        "Hips": "hip",
        "Spine": "abdomen",
        "Spine1": "chest",
        "Neck": "neck",
        "Head": "head",
        "LeftArm": "lShldr",
        "LeftForeArm": "lForeArm",
        "LeftHand": "lHand",
        "RightArm": "rShldr",
        "RightForeArm": "rForeArm",
        "RightHand": "rHand",
        "LeftUpLeg": "lThigh",
        "LeftLeg": "lShin",
        "LeftFoot": "lFoot",
        "RightUpLeg": "rThigh",
        "RightLeg": "rShin",
        "RightFoot": "rFoot",
    }
    clip = load_mocap(_synthetic_bvh(tmp_path / "lead_in.bvh", names=names, frames=30, lead_in=True))
    # Frame 0 (T-pose) and frames 1-3 (the arms still swinging down at > 2 m/s) are dropped.
    assert clip.meta["dropped_frames"] == 4 and clip.num_frames == 26
    x = clip.joints
    assert x[0, S.L_WRIST, 1] < x[0, S.L_SHOULDER, 1] - 0.4  # arms down from the first frame
    # Bandai-style profiles (no added T-pose) keep every frame.
    plain = load_mocap(_synthetic_bvh(tmp_path / "plain.bvh", frames=30, lead_in=True))
    assert plain.meta["dropped_frames"] == 0 and plain.num_frames == 30


def test_load_mocap_bvh_accepts_parsed_data(tmp_path: Path) -> None:
    bvh = read_bvh(_synthetic_bvh(tmp_path / "a.bvh"))
    clip = load_mocap_bvh(bvh, fps=15)
    assert clip.fps == 15.0 and clip.num_frames == 5
