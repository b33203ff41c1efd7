"""The command line: --version, rigs, convert, and every bad-input case of the foundation."""

from __future__ import annotations

import re

import numpy as np
import pytest

from _helpers import assert_clean_error, invoke, no_new_files
from mocanet_anim import __version__, skeleton
from mocanet_anim.types import Animation, Joints3D

# A small skeleton with the CMU cgspeed ("DAZ-friendly") joint names, in centimetres, Y up,
# facing +Z, with the channel layout of those files.
CGSPEED = [
    ("hip", None, (0, 95, 0)),
    ("abdomen", "hip", (0, 8, 0)),
    ("chest", "abdomen", (0, 15, 0)),
    ("neck", "chest", (0, 25, 0)),
    ("head", "neck", (0, 8, 0)),
    ("rCollar", "chest", (-3, 22, 0)),
    ("rShldr", "rCollar", (-14, 0, 0)),
    ("rForeArm", "rShldr", (-28, 0, 0)),
    ("rHand", "rForeArm", (-25, 0, 0)),
    ("lCollar", "chest", (3, 22, 0)),
    ("lShldr", "lCollar", (14, 0, 0)),
    ("lForeArm", "lShldr", (28, 0, 0)),
    ("lHand", "lForeArm", (25, 0, 0)),
    ("rButtock", "hip", (-9, 0, 0)),
    ("rThigh", "rButtock", (0, -2, 0)),
    ("rShin", "rThigh", (0, -44, 0)),
    ("rFoot", "rShin", (0, -42, 0)),
    ("lButtock", "hip", (9, 0, 0)),
    ("lThigh", "lButtock", (0, -2, 0)),
    ("lShin", "lThigh", (0, -44, 0)),
    ("lFoot", "lShin", (0, -42, 0)),
]


def make_bvh(frames: int = 6, names: dict[str, str] | None = None, fps: float = 30.0) -> tuple[str, int]:
    """A BVH text of the skeleton above with a gentle motion; returns (text, channels per frame)."""
    names = names or {}
    children: dict[str | None, list[str]] = {}
    for name, parent, _ in CGSPEED:
        children.setdefault(parent, []).append(name)
    offsets = {n: o for n, _, o in CGSPEED}
    lines: list[str] = ["HIERARCHY"]

    def emit(name: str, depth: int) -> None:
        pad = "  " * depth
        kind = "ROOT" if depth == 0 else "JOINT"
        lines.append(f"{pad}{kind} {names.get(name, name)}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {' '.join(f'{v:.4f}' for v in offsets[name])}")
        if depth == 0:
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation")
        else:
            lines.append(f"{pad}  CHANNELS 3 Zrotation Xrotation Yrotation")
        kids = children.get(name, [])
        for kid in kids:
            emit(kid, depth + 1)
        if not kids:
            lines.append(f"{pad}  End Site")
            lines.append(f"{pad}  {{")
            lines.append(f"{pad}    OFFSET 0.0000 -5.0000 0.0000")
            lines.append(f"{pad}  }}")
        lines.append(f"{pad}}}")

    emit("hip", 0)
    n_channels = 6 + 3 * (len(CGSPEED) - 1)
    lines += ["MOTION", f"Frames: {frames}", f"Frame Time: {1.0 / fps:.6f}"]
    for f in range(frames):
        vals = np.zeros(n_channels)
        vals[:3] = (0.5 * f, 95 + np.sin(f / 3), 2.0 * f)
        vals[6:] = 10 * np.sin(f / 5 + np.arange(n_channels - 6))
        lines.append(" ".join(f"{v:.4f}" for v in vals))
    return "\n".join(lines) + "\n", n_channels


@pytest.fixture
def bvh_file(tmp_path):
    path = tmp_path / "walk.bvh"
    path.write_text(make_bvh(12)[0])
    return path


def test_version(cli_runner):
    result = invoke(cli_runner, ["--version"])
    assert __version__ in result.stdout


def test_rigs_lists_the_builtins(cli_runner):
    result = invoke(cli_runner, ["rigs"])
    out = result.stdout
    for name in ("mixamo", "ue5_mannequin", "smpl", "canonical"):
        assert name in out
    import json

    rows = {r["name"]: r for r in json.loads(invoke(cli_runner, ["rigs", "--json"]).stdout)}
    assert rows["mixamo"]["joints"] == 65 and rows["mixamo"]["units"] == "cm"
    assert rows["smpl"]["joints"] == 24 and rows["canonical"]["joints"] == 17  # 15 joints + two zero-length helpers


def test_convert_bvh_to_rig_animation_and_canonical_joints(cli_runner, bvh_file, tmp_path):
    out = tmp_path / "anim.npz"
    invoke(cli_runner, ["convert", bvh_file, "--rig", "mixamo", "-o", out])
    anim = Animation.load(out)
    assert anim.num_bones == 65 and anim.joint_names[0] == "mixamorig:Hips"
    assert anim.num_frames >= 10  # the cgspeed T-pose frame 0 may be dropped
    joints_out = tmp_path / "joints.npz"
    invoke(cli_runner, ["convert", bvh_file, "--rig", "canonical", "-o", joints_out])
    joints = Joints3D.load(joints_out)
    assert joints.joints.shape[1:] == (15, 3) and joints.joint_names == skeleton.JOINT_NAMES
    # cm -> m: a figure of about 1.7 m
    assert 1.0 < skeleton.height(joints.joints) < 2.0


def test_convert_joints_npz_with_fps_and_trim(cli_runner, tmp_path):
    rng = np.random.default_rng(0)
    src = tmp_path / "j.npz"
    Joints3D(rng.normal(scale=0.01, size=(61, 15, 3)) + _rest(), 60.0).save(src)
    out = tmp_path / "j30.npz"
    invoke(cli_runner, ["convert", src, "--rig", "canonical", "-o", out, "--fps", "30", "--start", "0.5"])
    got = Joints3D.load(out)
    assert got.fps == 30.0 and got.num_frames == 16


def _rest() -> np.ndarray:
    from mocanet_anim.rigs import load_rig

    return load_rig("canonical").canonical_rest_joints()


def test_existing_output_is_replaced_atomically(cli_runner, bvh_file, tmp_path):
    out = tmp_path / "anim.npz"
    out.write_bytes(b"old content")
    before = {p.name for p in tmp_path.iterdir()}
    invoke(cli_runner, ["convert", bvh_file, "--rig", "smpl", "-o", out])
    assert Animation.load(out).num_bones == 24
    no_new_files(tmp_path, before)
    # a failing conversion leaves the existing file as it was
    snapshot = out.read_bytes()
    bad = tmp_path / "bad.bvh"
    bad.write_text(make_bvh(4)[0].rsplit("\n", 2)[0] + "\n")  # drop the last motion line
    before = {p.name for p in tmp_path.iterdir()}
    assert_clean_error(invoke(cli_runner, ["convert", bad, "--rig", "smpl", "-o", out], exit_code=1))
    assert out.read_bytes() == snapshot
    no_new_files(tmp_path, before)


# ------------------------------------------------------------------------------------------
# bad input: one-line message, exit code != 0, no traceback, no output file


def _fails(cli_runner, tmp_path, args, *fragments, exit_code=1):
    out = tmp_path / "out" / "result.npz"
    out.parent.mkdir(exist_ok=True)
    result = invoke(cli_runner, [*args, "-o", out], exit_code=exit_code)
    assert_clean_error(result, *fragments)
    assert list(out.parent.iterdir()) == [], "an output file was left behind"
    return result


def test_missing_file(cli_runner, tmp_path):
    _fails(cli_runner, tmp_path, ["convert", tmp_path / "nope.bvh", "--rig", "mixamo"], "nope.bvh", "not found")


def test_truncated_bvh_motion_line_too_short(cli_runner, tmp_path):
    text, n = make_bvh(5)
    lines = text.splitlines()
    lines[-2] = " ".join(lines[-2].split()[:-3])
    path = tmp_path / "short.bvh"
    path.write_text("\n".join(lines) + "\n")
    _fails(cli_runner, tmp_path, ["convert", path, "--rig", "mixamo"], "short.bvh", f"expected {n}")


def test_truncated_bvh_motion_line_too_long(cli_runner, tmp_path):
    text, n = make_bvh(5)
    lines = text.splitlines()
    lines[-1] += " 1.0 2.0"
    path = tmp_path / "long.bvh"
    path.write_text("\n".join(lines) + "\n")
    _fails(cli_runner, tmp_path, ["convert", path, "--rig", "mixamo"], "long.bvh", f"expected {n}")


def test_truncated_bvh_frame_count_mismatch(cli_runner, tmp_path):
    text, _ = make_bvh(5)
    path = tmp_path / "frames.bvh"
    path.write_text(text.replace("Frames: 5", "Frames: 9"))
    _fails(cli_runner, tmp_path, ["convert", path, "--rig", "mixamo"], "frames.bvh", "9")


def test_bvh_cut_in_the_hierarchy(cli_runner, tmp_path):
    text, _ = make_bvh(5)
    path = tmp_path / "cut.bvh"
    path.write_text(text[: len(text) // 3])
    _fails(cli_runner, tmp_path, ["convert", path, "--rig", "mixamo"], "cut.bvh")


def test_bvh_of_an_unknown_skeleton_is_mapped_and_says_how(cli_runner, tmp_path):
    rename = {"rShldr": "RightUpperArmThing", "lShin": "LeftLowerLegThing"}
    path = tmp_path / "alien.bvh"
    path.write_text(make_bvh(5, names=rename)[0])
    res = invoke(cli_runner, ["convert", path, "--rig", "mixamo", "-o", tmp_path / "o.npz"])
    line = res.stderr.strip().splitlines()[0]
    assert line.startswith("Mapped alien.bvh by ") and "r_shoulder=RightUpperArmThing" in line
    assert "l_knee=LeftLowerLegThing" in line


@pytest.mark.parametrize(
    "arrays, fragment",
    [
        (dict(fps=np.float64(30)), "'joints'"),
        (
            dict(
                joints=np.zeros((4, 14, 3), np.float32), fps=np.float64(30), joint_names=np.array(skeleton.JOINT_NAMES)
            ),
            "shape",
        ),
        (
            dict(
                joints=np.full((4, 15, 3), np.nan, np.float32),
                fps=np.float64(30),
                joint_names=np.array(skeleton.JOINT_NAMES),
            ),
            "non-finite",
        ),
        (
            dict(
                joints=np.full((4, 15, 3), np.inf, np.float32),
                fps=np.float64(30),
                joint_names=np.array(skeleton.JOINT_NAMES),
            ),
            "non-finite",
        ),
        (
            dict(
                joints=np.array([{"a": 1}], dtype=object),
                fps=np.float64(30),
                joint_names=np.array(skeleton.JOINT_NAMES),
            ),
            "pickled",
        ),
        (
            dict(
                joints=np.zeros((0, 15, 3), np.float32), fps=np.float64(30), joint_names=np.array(skeleton.JOINT_NAMES)
            ),
            "no frames",
        ),
    ],
    ids=["missing-keys", "wrong-shape", "nan", "inf", "pickled", "T=0"],
)
def test_bad_joint_npz(cli_runner, tmp_path, arrays, fragment):
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    _fails(cli_runner, tmp_path, ["convert", path, "--rig", "mixamo"], "bad.npz", fragment)


def test_single_frame_converts(cli_runner, tmp_path):
    src = tmp_path / "one.npz"
    Joints3D(_rest()[None], 30.0).save(src)
    out = tmp_path / "one_anim.npz"
    invoke(cli_runner, ["convert", src, "--rig", "mixamo", "-o", out])
    assert Animation.load(out).num_frames == 1


def test_unknown_rig_suggests_close_names(cli_runner, bvh_file, tmp_path):
    _fails(cli_runner, tmp_path, ["convert", bvh_file, "--rig", "mixamoo"], "mixamoo", "mixamo")


def test_malformed_rig_toml_names_file_line_and_field(cli_runner, bvh_file, tmp_path):
    from importlib import resources

    text = (resources.files("mocanet_anim.rigs") / "data" / "canonical.toml").read_text()
    lines = text.splitlines()
    # break the first 'parent = ...' line that names a bone
    for i, line in enumerate(lines):
        if line.strip().startswith("parent") and "=" in line and '""' not in line:
            lines[i] = 'parent = "no_such_bone"'
            break
    else:  # pragma: no cover
        pytest.fail("no parent field found in canonical.toml")
    bad = tmp_path / "broken_rig.toml"
    bad.write_text("\n".join(lines) + "\n")
    result = _fails(cli_runner, tmp_path, ["convert", bvh_file, "--rig", bad], "broken_rig.toml", "parent")
    assert f":{i + 1}" in result.stderr, "the line of the bad field is named"
    syntax = tmp_path / "syntax_rig.toml"
    syntax.write_text(text.replace("=", "", 1))
    result = _fails(cli_runner, tmp_path, ["convert", bvh_file, "--rig", syntax], "syntax_rig.toml")
    assert re.search(r"syntax_rig\.toml:\d+", result.stderr), "the line of the syntax error is named"


def test_output_folder_missing(cli_runner, bvh_file, tmp_path):
    out = tmp_path / "no" / "such" / "dir" / "a.npz"
    result = invoke(cli_runner, ["convert", bvh_file, "--rig", "mixamo", "-o", out], exit_code=1)
    assert_clean_error(result, "does not exist")
    assert not out.parent.exists()


def test_unknown_output_extension_lists_supported(cli_runner, bvh_file, tmp_path):
    result = invoke(cli_runner, ["convert", bvh_file, "--rig", "mixamo", "-o", tmp_path / "a.xyz"], exit_code=1)
    assert_clean_error(result, ".xyz", ".npz")


def test_pose_track_is_not_a_convert_source(cli_runner, tmp_path):
    from mocanet_anim.types import PoseTrack2D

    src = tmp_path / "track.npz"
    PoseTrack2D(np.zeros((3, 15, 2)), np.ones((3, 15)), 30, (64, 64)).save(src)
    _fails(cli_runner, tmp_path, ["convert", src, "--rig", "mixamo"], "pose track")


def test_internal_errors_are_one_line_without_traceback(cli_runner, tmp_path, monkeypatch):
    import mocanet_anim.conversion as commands

    def boom(*args, **kwargs):
        raise RuntimeError("simulated failure\nsecond line")

    monkeypatch.setattr(commands, "load_source", boom)
    src = tmp_path / "x.npz"
    result = invoke(cli_runner, ["convert", src, "--rig", "mixamo", "-o", tmp_path / "o.npz"], exit_code=123)
    assert_clean_error(result, "internal error", "simulated failure")


def test_a_converted_cmu_walk_stands_on_the_floor(shared_data, cli_runner, tmp_path):
    """``convert`` of a real walk onto the UE5 Mannequin (longer legs for its height than the walker):
    read back from the GLB, the planted feet are on the floor, neither floating nor sinking; in place,
    at the same heights."""
    from _helpers import assert_on_the_floor, planted_foot_clearance  # noqa: PLC0415
    from mocanet_anim.formats import read  # noqa: PLC0415
    from mocanet_anim.rigs import load_rig  # noqa: PLC0415

    bvh = shared_data / "mocap/cmu/przestr_motion-capture/07/07_01.bvh"
    anims = {}
    for mode in ("full", "in-place"):
        out = tmp_path / f"walk_{mode}.glb"
        invoke(cli_runner, ["convert", bvh, "--rig", "ue5_mannequin", "--end", "10", "--root-motion", mode, "-o", out])
        anims[mode] = read(out)
    assert_on_the_floor(planted_foot_clearance(anims["full"], load_rig("ue5_mannequin")), "convert of the walk")
    assert np.ptp(anims["full"].root_translation[:, 2]) > 1.0 > np.ptp(anims["in-place"].root_translation[:, 2])
    np.testing.assert_allclose(anims["in-place"].root_translation[:, 1], anims["full"].root_translation[:, 1])
