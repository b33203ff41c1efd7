"""``convert`` and ``rig inspect`` on mocap skeletons no mocap profile knows, ``--map``/``--source-map``.

The skeletons are made from a real CMU walk (``tests/_mocap_skeletons.py``). Converted onto a rig,
each must pose the rig as the original file does. The IK targets are the same joints but the nose
(placed 2.7 cm apart by the mocap profile and by the mapped rig, see ``tests/core/test_mocap_map.py``),
and the fit scales the root path by the figure's size, which the nose enters: so the pose about the
mid-hip agrees within 1 mm (measured: 0 to float rounding) and the mid-hip path within 2 cm plus 2 %
of the distance walked (measured: 1.3 cm at the first frame, the root's height, growing to 2.4 cm
after 1.4 m).
"""

from __future__ import annotations

import json
from pathlib import Path

import _mocap_skeletons as odd
import numpy as np
import pytest

from _helpers import assert_clean_error, invoke, no_new_files
from mocanet_anim import skeleton as S
from mocanet_anim.rigs import animation_joints
from mocanet_anim.types import Animation, Joints3D

BODY = [j for j in range(S.NUM_JOINTS) if j not in (S.NOSE,)]
FRAMES = 120
VARIANTS = {
    "names": lambda b: odd.renamed(b),
    "unreal": lambda b: odd.renamed(b, odd.UE_NAMES),
    "extra-bones": lambda b: odd.renamed(odd.with_inserted(b, odd.EXTRA_BONES)),
    "fps40": lambda b: odd.renamed(odd.with_fps(b, 40.0)),
    "z-up": lambda b: odd.renamed(odd.turned(b, odd.Y_TO_Z)),
    "metres": lambda b: odd.renamed(odd.scaled(b, 0.01)),
}


@pytest.fixture(scope="module")
def files(shared_data: Path, tmp_path_factory) -> dict[str, Path]:
    bvh, _ = odd.cmu_walk(shared_data, frames=FRAMES)
    folder = tmp_path_factory.mktemp("odd_cli")
    return {name: odd.write(make(bvh), folder / f"{name}.bvh") for name, make in VARIANTS.items()}


@pytest.fixture(scope="module")
def reference(shared_data: Path, tmp_path_factory):
    """The original CMU walk converted (its profile drops the T-pose), the same frames."""
    from click.testing import CliRunner

    from mocanet_anim.cli import cli

    folder = tmp_path_factory.mktemp("ref")
    out = {}
    for rig in ("mixamo", "smpl"):
        path = folder / f"{rig}.npz"
        args = ["convert", str(shared_data / odd.CMU_WALK), "--rig", rig, "--end", f"{(FRAMES - 1) / 120:.6f}"]
        assert CliRunner().invoke(cli, [*args, "-o", str(path)]).exit_code == 0
        out[rig] = animation_joints(Animation.load(path), rig)
    return out


@pytest.mark.parametrize("rig", ["mixamo", "smpl"])
@pytest.mark.parametrize("variant", list(VARIANTS))
def test_an_odd_skeleton_converts_like_the_original(cli_runner, files, reference, tmp_path, variant, rig):
    out = tmp_path / "out.npz"
    res = invoke(cli_runner, ["convert", files[variant], "--rig", rig, "-o", out])
    line = res.stderr.strip().splitlines()[0]
    how = "names (ue_mannequin)" if variant == "unreal" else "topology"
    assert line.startswith(f"Mapped {variant}.bvh by {how}"), line
    assert ("(+Z up)" in line) == (variant == "z-up")
    assert "l_hip=" in line and "r_wrist=" in line
    anim = Animation.load(out)
    assert anim.fps == (40.0 if variant == "fps40" else 120.0) and anim.num_frames == FRAMES
    got, want = animation_joints(anim, rig), reference[rig]
    hip = S.MID_HIP
    d = np.linalg.norm((got - got[:, hip : hip + 1]) - (want - want[:, hip : hip + 1]), axis=-1)
    assert d[:, BODY].max() < 0.001, f"{variant} on {rig}: the pose differs by up to {d[:, BODY].max():.4f} m"
    travel = np.linalg.norm(want[:, hip] - want[0, hip], axis=-1)
    assert (np.linalg.norm(got[:, hip] - want[:, hip], axis=-1) <= 0.02 + 0.02 * travel).all()


def test_json_summary_has_the_mapping(cli_runner, files, tmp_path):
    res = invoke(cli_runner, ["convert", files["z-up"], "--rig", "mixamo", "-o", tmp_path / "o.glb", "--json"])
    summary = json.loads(res.stdout)
    m = summary["source_mapping"]
    assert m["by"] == "topology" and m["up_axis"] == "+Z" and m["fallback"] is True
    assert set(m["joints"]) == {n for n in S.JOINT_NAMES if n not in ("neck", "mid_hip")}
    assert m["roles"]["l_thigh"] == m["joints"]["l_hip"]
    assert res.stderr.strip() == ""  # JSON mode: the mapping is in the summary


def test_a_profiled_file_prints_no_mapping(cli_runner, shared_data, tmp_path):
    res = invoke(cli_runner, ["convert", shared_data / odd.CMU_WALK, "--rig", "mixamo", "-o", tmp_path / "o.npz"])
    assert "Mapped" not in res.stderr


@pytest.mark.parametrize(
    "cut",
    [{"rButtock", "lButtock"}, {"rCollar", "lCollar", "rButtock", "lButtock"}, {"abdomen", "rButtock", "lButtock"}],
    ids=["no-legs", "single-chain", "one-bone"],
)
def test_an_unmappable_skeleton_is_one_line_exit_1_nothing_written(cli_runner, shared_data, tmp_path, cut):
    bvh, _ = odd.cmu_walk(shared_data, frames=10)
    src = odd.write(odd.renamed(odd.without(bvh, cut)), tmp_path / "cut.bvh")
    before = {p.name for p in tmp_path.iterdir()}
    res = invoke(cli_runner, ["convert", src, "--rig", "mixamo", "-o", tmp_path / "o.glb"], exit_code=1)
    assert_clean_error(res, "cut.bvh", "missing", "--map")
    no_new_files(tmp_path, before)


def test_rig_inspect_a_bvh_and_write_map_round_trip(cli_runner, files, tmp_path):
    src = files["z-up"]
    text = invoke(cli_runner, ["rig", "inspect", src]).stdout
    assert "BVH" in text and "mapping by: topology" in text and "up axis: +Z" in text
    assert "mocap profile: none fits" in text
    summary = json.loads(invoke(cli_runner, ["rig", "inspect", src, "--json"]).stdout)
    assert summary["up_axis"] == "+Z" and not summary["missing"] and summary["rest_pose"] == "T-pose"
    assert 1.3 < summary["height_m"] < 1.9
    mp = tmp_path / "map.toml"
    invoke(cli_runner, ["rig", "inspect", src, "--write-map", mp])
    assert "[map]" in mp.read_text()
    plain, mapped = tmp_path / "plain.npz", tmp_path / "mapped.npz"
    invoke(cli_runner, ["convert", src, "--rig", "canonical", "-o", plain])
    res = invoke(cli_runner, ["convert", src, "--rig", "canonical", "--map", mp, "-o", mapped])
    assert "Mapped z-up.bvh by map (+Z up)" in res.stderr
    np.testing.assert_allclose(Joints3D.load(mapped).joints, Joints3D.load(plain).joints, atol=1e-6)


def test_rig_inspect_names_the_mocap_profile_of_a_cmu_file(cli_runner, shared_data):
    summary = json.loads(invoke(cli_runner, ["rig", "inspect", shared_data / odd.CMU_WALK, "--json"]).stdout)
    assert summary["mocap_profile"] == "cmu_cgspeed" and summary["mapping"]["l_thigh"] == "lThigh"


def _swapped_map(cli_runner, src: Path, path: Path) -> Path:
    summary = json.loads(invoke(cli_runner, ["rig", "inspect", src, "--json"]).stdout)
    lines = ["[map]"]
    for role, bone in summary["mapping"].items():
        if role[:2] in ("l_", "r_"):
            role = ("r_" if role[0] == "l" else "l_") + role[2:]
        lines.append(f'{role} = "{bone}"')
    path.write_text("\n".join(lines) + "\n")
    return path


def test_map_and_source_map_override_the_topology(cli_runner, files, tmp_path):
    src = files["names"]
    swap = _swapped_map(cli_runner, src, tmp_path / "swap.toml")
    plain, by_map, by_source_map = tmp_path / "p.npz", tmp_path / "m.npz", tmp_path / "s.npz"
    invoke(cli_runner, ["convert", src, "--rig", "canonical", "-o", plain])
    invoke(cli_runner, ["convert", src, "--rig", "canonical", "--map", swap, "-o", by_map])
    invoke(cli_runner, ["convert", src, "--rig", "canonical", "--source-map", swap, "-o", by_source_map])
    p, m = Joints3D.load(plain).joints, Joints3D.load(by_map).joints
    np.testing.assert_array_equal(Joints3D.load(by_source_map).joints, m)
    # sides swapped: the facing flips with them, turned back to +Z by a half turn about Y
    flip = np.array([-1.0, 1.0, -1.0], dtype=np.float32)
    for a, b in ((S.L_SHOULDER, S.R_SHOULDER), (S.L_WRIST, S.R_WRIST), (S.L_ANKLE, S.R_ANKLE)):
        np.testing.assert_allclose(m[:, a], p[:, b] * flip, atol=1e-4)


def test_source_map_with_a_character_rig_maps_the_source(cli_runner, files, tmp_path):
    src = files["names"]
    character = files["unreal"]  # a BVH skeleton as the target character
    swap = _swapped_map(cli_runner, src, tmp_path / "swap.toml")
    plain, swapped = tmp_path / "p.npz", tmp_path / "s.npz"
    invoke(cli_runner, ["convert", src, "--rig", character, "-o", plain])
    invoke(cli_runner, ["convert", src, "--rig", character, "--source-map", swap, "-o", swapped])
    a, b = Animation.load(plain), Animation.load(swapped)
    assert a.joint_names == b.joint_names and a.joint_names[0] == "pelvis"
    assert not np.allclose(a.rotations, b.rotations, atol=1e-3)
    # --map maps the character: the source's swapped names are not its bones
    res = invoke(cli_runner, ["convert", src, "--rig", character, "--map", swap, "-o", tmp_path / "x.npz"], 1)
    assert_clean_error(res, "joint_")


def test_map_option_misuse(cli_runner, files, tmp_path):
    src = files["names"]
    swap = _swapped_map(cli_runner, src, tmp_path / "swap.toml")
    res = invoke(
        cli_runner,
        ["convert", src, "--rig", "mixamo", "--map", swap, "--source-map", swap, "-o", tmp_path / "o.npz"],
        exit_code=2,
    )
    assert "give one of them" in res.stderr
    joints = tmp_path / "j.npz"
    Joints3D(np.zeros((3, 15, 3), np.float32), 30.0).save(joints)
    res = invoke(cli_runner, ["convert", joints, "--rig", "mixamo", "--map", swap, "-o", tmp_path / "o.npz"], 2)
    assert "mocap source" in res.stderr
    # a mapping file is never an output (whatever its name)
    odd_name = tmp_path / "map.npz"
    odd_name.write_text(swap.read_text())
    res = invoke(cli_runner, ["convert", src, "--rig", "mixamo", "--source-map", odd_name, "-o", odd_name], 1)
    assert_clean_error(res, "--source-map")
    assert odd_name.read_text().startswith("[map]")


def test_an_fbx_animation_inspects_and_takes_a_source_map(cli_runner, files, tmp_path):
    fbx = tmp_path / "walk.fbx"
    invoke(cli_runner, ["convert", files["names"], "--rig", "smpl", "-o", fbx])
    summary = json.loads(invoke(cli_runner, ["rig", "inspect", fbx, "--json"]).stdout)
    assert summary["format"] == "FBX" and not summary["missing"] and summary["profile"] == "smpl"
    plain = json.loads(
        invoke(cli_runner, ["convert", fbx, "--rig", "canonical", "-o", tmp_path / "p.npz", "--json"]).stdout
    )
    assert plain["source_mapping"]["by"] == "names (smpl)" and plain["source_mapping"]["fallback"] is False
    swap = _swapped_map(cli_runner, fbx, tmp_path / "swap.toml")
    res = invoke(cli_runner, ["convert", fbx, "--rig", "canonical", "--map", swap, "-o", tmp_path / "s.npz"])
    assert res.stderr.startswith("Mapped walk.fbx by map: ")
    p, s = Joints3D.load(tmp_path / "p.npz").joints, Joints3D.load(tmp_path / "s.npz").joints
    flip = np.array([-1.0, 1.0, -1.0], dtype=np.float32)
    np.testing.assert_allclose(s[:, S.L_WRIST], p[:, S.R_WRIST] * flip, atol=1e-4)
