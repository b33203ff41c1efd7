"""BVH reader: hierarchy and motion parsing, forward kinematics, units, and bad-input errors."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from mocanet_anim.errors import InputError
from mocanet_anim.formats.bvh import BvhData, estimate_height, infer_units, read_bvh

ROT = {"X": "Xrotation", "Y": "Yrotation", "Z": "Zrotation"}


def _elementary(axis: str, deg: float) -> np.ndarray:
    """Right-handed rotation about one axis, written out by hand (independent of scipy)."""
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    if axis == "X":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "Y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _write(tmp_path: Path, text: str, name: str = "clip.bvh") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _chain_bvh(order: str, frames: list[list[float]]) -> str:
    """Root (6 channels) -> 'mid' with rotation channels in ``order`` -> 'tip' -> End Site."""
    rot = " ".join(ROT[a] for a in order)
    lines = [
        "HIERARCHY",
        "ROOT root",
        "{",
        "  OFFSET 0 0 0",
        "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation",
        "  JOINT mid",
        "  {",
        "    OFFSET 1 2 3",
        f"    CHANNELS 3 {rot}",
        "    JOINT tip",
        "    {",
        "      OFFSET 0 5 0",
        "      CHANNELS 1 Zrotation",
        "      End Site",
        "      {",
        "        OFFSET 2 0 0",
        "      }",
        "    }",
        "  }",
        "}",
        "MOTION",
        f"Frames: {len(frames)}",
        "Frame Time: 0.04",
    ]
    lines += [" ".join(f"{v:g}" for v in row) for row in frames]
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("order", ["".join(p) for p in itertools.permutations("XYZ")])
def test_every_channel_order_matches_hand_fk(tmp_path: Path, order: str) -> None:
    frames = [
        [10, 20, 30, 15, -25, 40, 30, 60, -45, 20],
        [0, 0, 0, 0, 0, 0, 0, 0, 0, 0],
        [-5, 1, 2, -170, 80, 95, -120, 10, 170, -90],
    ]
    bvh = read_bvh(_write(tmp_path, _chain_bvh(order, frames)))
    assert bvh.joint_names == ("root", "mid", "tip")
    assert bvh.parents.tolist() == [-1, 0, 1]
    assert bvh.channels[1] == tuple(ROT[a] for a in order)
    assert bvh.motion.shape == (3, 10) and bvh.motion.dtype == np.float64
    assert bvh.frame_time == pytest.approx(0.04) and bvh.fps == pytest.approx(25.0)
    pos = bvh.world_positions(end_sites=True)
    rots = bvh.world_rotations()
    assert pos.shape == (3, 4, 3) and rots.shape == (3, 3, 3, 3)
    for f, row in enumerate(frames):
        # Root: translation, then Z X Y (its channel order).
        r_root = _elementary("Z", row[3]) @ _elementary("X", row[4]) @ _elementary("Y", row[5])
        p_root = np.array(row[:3], dtype=float)
        r_mid_local = np.eye(3)
        for axis, angle in zip(order, row[6:9]):
            r_mid_local = r_mid_local @ _elementary(axis, angle)
        p_mid = p_root + r_root @ np.array([1.0, 2.0, 3.0])
        r_mid = r_root @ r_mid_local
        p_tip = p_mid + r_mid @ np.array([0.0, 5.0, 0.0])
        r_tip = r_mid @ _elementary("Z", row[9])
        p_end = p_tip + r_tip @ np.array([2.0, 0.0, 0.0])
        np.testing.assert_allclose(pos[f], np.stack([p_root, p_mid, p_tip, p_end]), atol=1e-9)
        np.testing.assert_allclose(rots[f, 1], r_mid, atol=1e-12)
        np.testing.assert_allclose(rots[f, 2], r_tip, atol=1e-12)


MIXED = """HIERARCHY
ROOT Hips
{
	OFFSET 0 90 0
	CHANNELS 3 Yposition Xposition Zposition
	JOINT Spine
	{
		OFFSET 0 10 0
		JOINT Head
		{
			OFFSET 0 40 0
			CHANNELS 6 Xrotation Zposition Xposition Yposition Zrotation Yrotation
			End Site
			{
				OFFSET 0 20 0
			}
		}
	}
	JOINT Leg
	{
		OFFSET 10 0 0
		CHANNELS 2 Yposition Xrotation
		End Site
		{
			OFFSET 0 -80 0
		}
	}
}
MOTION
Frames: 2
Frame Time: 0.0333333
0 0 0 0 0 0 0 0 0 0 0
95 1 2 90 7 1 2 0 0 -3 90
"""


def test_mixed_channel_counts_and_position_channels_on_a_child(tmp_path: Path) -> None:
    bvh = read_bvh(_write(tmp_path, MIXED))
    assert bvh.joint_names == ("Hips", "Spine", "Head", "Leg")
    assert bvh.parents.tolist() == [-1, 0, 1, 0]
    assert [len(c) for c in bvh.channels] == [3, 0, 6, 2]
    assert bvh.num_channels == 11
    assert bvh.end_site_parents.tolist() == [2, 3]
    np.testing.assert_allclose(bvh.end_site_offsets, [[0, 20, 0], [0, -80, 0]])
    pos = bvh.world_positions(end_sites=True)
    assert pos.shape == (2, 6, 3)
    # Frame 0: the position channels (all zero) replace the OFFSETs of Hips, Head and Leg's Y.
    np.testing.assert_allclose(
        pos[0], [[0, 0, 0], [0, 10, 0], [0, 10, 0], [10, 0, 0], [0, 30, 0], [10, -80, 0]], atol=1e-9
    )
    # Frame 1: Hips at (x=1, y=95, z=2) (channel order Y X Z); Head's own position (7, 1 ... ) and
    # rotations X=90, Z=0, Y=0; Leg: Y position -3 and X rotation 90.
    hips = np.array([1.0, 95.0, 2.0])
    head = hips + np.array([0, 10, 0]) + np.array([1.0, 2.0, 7.0])  # Xposition=1 Yposition=2 Zposition=7
    head_end = head + _elementary("X", 90) @ np.array([0, 20, 0])
    leg = hips + np.array([10.0, -3.0, 0.0])
    leg_end = leg + _elementary("X", 90) @ np.array([0, -80, 0])
    np.testing.assert_allclose(pos[1], [hips, hips + [0, 10, 0], head, leg, head_end, leg_end], atol=1e-9)


def test_partial_forward_kinematics_matches_full(tmp_path: Path) -> None:
    frames = [[1, 2, 3, 10, 20, 30, 40, 50, 60, 70], [4, 5, 6, -10, -20, -30, -40, -50, -60, -70]]
    bvh = read_bvh(_write(tmp_path, _chain_bvh("YXZ", frames)))
    full, _ = bvh.forward_kinematics()
    part, _ = bvh.forward_kinematics(joints=[1], frames=np.array([1]))
    np.testing.assert_allclose(part[0, :2], full[1, :2])
    assert np.isnan(part[0, 2]).all()  # not asked for


def _figure_bvh(scale: float) -> str:
    """A standing stick figure about 1.75 m tall at ``scale`` = 1 (file units = cm), one frame."""
    s = scale
    return f"""HIERARCHY
ROOT hips
{{
  OFFSET 0 {95 * s:g} 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT chest {{ OFFSET 0 {50 * s:g} 0 CHANNELS 3 Zrotation Xrotation Yrotation
    JOINT head {{ OFFSET 0 {20 * s:g} 0 CHANNELS 3 Zrotation Xrotation Yrotation
      End Site {{ OFFSET 0 {10 * s:g} 0 }} }}
    JOINT arm_l {{ OFFSET {20 * s:g} 0 0 CHANNELS 3 Zrotation Xrotation Yrotation
      End Site {{ OFFSET {55 * s:g} 0 0 }} }}
    JOINT arm_r {{ OFFSET {-20 * s:g} 0 0 CHANNELS 3 Zrotation Xrotation Yrotation
      End Site {{ OFFSET {-55 * s:g} 0 0 }} }}
  }}
  JOINT leg_l {{ OFFSET {10 * s:g} 0 0 CHANNELS 3 Zrotation Xrotation Yrotation
    End Site {{ OFFSET 0 {-90 * s:g} 0 }} }}
  JOINT leg_r {{ OFFSET {-10 * s:g} 0 0 CHANNELS 3 Zrotation Xrotation Yrotation
    End Site {{ OFFSET 0 {-90 * s:g} 0 }} }}
}}
MOTION
Frames: 1
Frame Time: 0.01
0 {95 * s:g} 0 {" ".join(["0"] * 21)}
"""


@pytest.mark.parametrize(("scale", "units", "to_m"), [(1.0, "cm", 0.01), (0.01, "m", 1.0), (1 / 2.54, "in", 0.0254)])
def test_units_are_inferred_from_the_figure_size(tmp_path: Path, scale: float, units: str, to_m: float) -> None:
    bvh = read_bvh(_write(tmp_path, _figure_bvh(scale)))
    assert bvh.units == units
    assert bvh.scale_to_m == pytest.approx(to_m)
    # Longest path along the bones: hand to foot, 55 + 20 + 50 + 10 + 90 = 225 (the root OFFSET
    # does not count).
    assert estimate_height(bvh) * bvh.scale_to_m == pytest.approx(2.25 / 1.4, rel=1e-6)


def test_units_can_be_overridden(tmp_path: Path) -> None:
    path = _write(tmp_path, _figure_bvh(1.0))
    assert read_bvh(path, units="mm").scale_to_m == pytest.approx(0.001)
    assert read_bvh(path).with_units("in").scale_to_m == pytest.approx(0.0254)
    with pytest.raises(InputError, match="unknown units 'furlong'"):
        read_bvh(path, units="furlong")


def test_infer_units_ranges() -> None:
    assert infer_units(170.0) == "cm"
    assert infer_units(66.0) == "in"
    assert infer_units(1.7) == "m"
    assert infer_units(1700.0) == "mm"


def test_bandai_file_six_channels_per_joint(shared_data: Path) -> None:
    path = shared_data / "mocap/bandai_namco/dataset-2/data/dataset-2_walk_normal_001.bvh"
    bvh = read_bvh(path)
    assert bvh.num_joints == 22 and bvh.num_channels == 132
    assert all(len(c) == 6 for c in bvh.channels)
    assert bvh.units == "cm" and bvh.fps == pytest.approx(30.0, rel=1e-4)
    pos = bvh.world_positions(frames=slice(0, 5))
    assert pos.shape == (5, 22, 3) and np.isfinite(pos).all()
    head, foot = bvh.index("Head"), bvh.index("Foot_L")
    assert 120 < pos[0, head, 1] < 160  # upright, in cm
    assert pos[0, foot, 1] < 20
    rots = bvh.world_rotations(frames=slice(0, 5))
    eye = np.einsum("fjki,fjkl->fjil", rots, rots)
    np.testing.assert_allclose(eye, np.broadcast_to(np.eye(3), eye.shape), atol=1e-9)


# ----------------------------------------------------------------------------------- bad input

GOOD = _chain_bvh("ZXY", [[0] * 10, [1] * 10, [2] * 10])  # motion lines are 24, 25, 26


def _one_line_error(path: Path, *fragments: str) -> str:
    with pytest.raises(InputError) as info:
        read_bvh(path)
    msg = str(info.value)
    assert "\n" not in msg, msg
    assert str(path) in msg, msg
    for frag in fragments:
        assert frag in msg, msg
    return msg


def test_good_file_reads(tmp_path: Path) -> None:
    assert isinstance(read_bvh(_write(tmp_path, GOOD)), BvhData)


def test_missing_file(tmp_path: Path) -> None:
    _one_line_error(tmp_path / "nope.bvh", "file not found")


def test_folder_instead_of_file(tmp_path: Path) -> None:
    _one_line_error(tmp_path, "is a folder")


def test_empty_file(tmp_path: Path) -> None:
    _one_line_error(_write(tmp_path, "\n  \n"), "empty")


def test_garbage_file(tmp_path: Path) -> None:
    _one_line_error(_write(tmp_path, '\n{"not": "a bvh"}\n'), "line 2", "not a BVH file")


def test_binary_file(tmp_path: Path) -> None:
    path = tmp_path / "clip.bvh"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00")
    _one_line_error(path, "not a BVH file")


def test_motion_line_too_short(tmp_path: Path) -> None:
    lines = GOOD.splitlines()
    lines[24] = " ".join(lines[24].split()[:-1])  # line 25
    _one_line_error(_write(tmp_path, "\n".join(lines) + "\n"), "line 25: 9 values, expected 10")


def test_motion_line_too_long(tmp_path: Path) -> None:
    lines = GOOD.splitlines()
    lines[25] += " 3"  # line 26
    _one_line_error(_write(tmp_path, "\n".join(lines) + "\n"), "line 26: 11 values, expected 10")


def test_frame_count_mismatch_truncated(tmp_path: Path) -> None:
    text = "\n".join(GOOD.splitlines()[:-1]) + "\n"  # last frame cut off
    _one_line_error(_write(tmp_path, text), "Frames: 3", "2 motion lines", "line 22")


def test_frame_count_mismatch_extra_lines(tmp_path: Path) -> None:
    _one_line_error(_write(tmp_path, GOOD + " ".join(["4"] * 10) + "\n"), "Frames: 3", "4 motion lines")


def test_file_cut_inside_a_motion_line(tmp_path: Path) -> None:
    text = GOOD.rstrip("\n")[:-4]  # the last line loses its last values, no final newline
    _one_line_error(_write(tmp_path, text), "line 26:", "expected 10")


def test_bad_number_in_motion(tmp_path: Path) -> None:
    lines = GOOD.splitlines()
    row = lines[24].split()
    row[3] = "1.2.3"
    lines[24] = " ".join(row)
    _one_line_error(_write(tmp_path, "\n".join(lines) + "\n"), "line 25: value 4 is not a number ('1.2.3')")


def test_nan_in_motion(tmp_path: Path) -> None:
    lines = GOOD.splitlines()
    lines[23] = lines[23].replace("0", "nan", 1)
    _one_line_error(_write(tmp_path, "\n".join(lines) + "\n"), "line 24: value 1 is not finite")


def test_bad_number_in_offset(tmp_path: Path) -> None:
    _one_line_error(_write(tmp_path, GOOD.replace("OFFSET 1 2 3", "OFFSET 1 two 3")), "line 8", "OFFSET y", "'two'")


def test_unknown_channel(tmp_path: Path) -> None:
    text = GOOD.replace("CHANNELS 1 Zrotation", "CHANNELS 1 Wrotation")
    _one_line_error(_write(tmp_path, text), "line 13", "unknown channel 'Wrotation'", "'tip'")


def test_missing_closing_brace(tmp_path: Path) -> None:
    lines = GOOD.splitlines()
    del lines[18]  # the '  }' closing 'mid' (line 19)
    _one_line_error(_write(tmp_path, "\n".join(lines) + "\n"), "line 19", "never closed")


def test_extra_closing_brace(tmp_path: Path) -> None:
    lines = GOOD.splitlines()
    lines.insert(20, "}")  # after the root's closing brace, before MOTION
    _one_line_error(_write(tmp_path, "\n".join(lines) + "\n"), "line 21", "unbalanced braces")


def test_no_motion_section(tmp_path: Path) -> None:
    text = "\n".join(GOOD.splitlines()[:20]) + "\n"
    _one_line_error(_write(tmp_path, text), "no MOTION section")


def test_bad_frames_header(tmp_path: Path) -> None:
    _one_line_error(_write(tmp_path, GOOD.replace("Frames: 3", "Frames: three")), "line 22", "whole number")


def test_bad_frame_time(tmp_path: Path) -> None:
    _one_line_error(_write(tmp_path, GOOD.replace("Frame Time: 0.04", "Frame Time: 0")), "line 23", "positive")


def test_duplicate_joint_name(tmp_path: Path) -> None:
    _one_line_error(_write(tmp_path, GOOD.replace("JOINT tip", "JOINT mid")), "line 10", "appears twice")


def test_zero_frames_is_readable(tmp_path: Path) -> None:
    text = "\n".join(GOOD.splitlines()[:23]).replace("Frames: 3", "Frames: 0") + "\n"
    bvh = read_bvh(_write(tmp_path, text))
    assert bvh.num_frames == 0 and bvh.motion.shape == (0, 10)
    assert bvh.world_positions().shape == (0, 3, 3)
