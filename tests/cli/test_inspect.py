"""``mocanet-anim inspect`` and the registry's read/write entry points, through the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from _helpers import invoke
from mocanet_anim import formats
from mocanet_anim.cli import LAZY_COMMANDS
from mocanet_anim.formats._math import root_path_length

INSPECT = "mocanet_anim.cli.inspect:inspect_command"


@pytest.fixture(autouse=True)
def _inspect_wired(monkeypatch):
    """The CLI loads ``inspect`` lazily from the format layer (added here if not wired yet)."""
    if "inspect" in LAZY_COMMANDS:
        assert LAZY_COMMANDS["inspect"] == INSPECT
    else:
        monkeypatch.setitem(LAZY_COMMANDS, "inspect", INSPECT)


WRITABLE = (".bvh", ".gltf", ".glb", ".usda", ".usdc", ".usdz", ".fbx")


def test_supported_extensions_are_the_documented_ones():
    assert formats.SUPPORTED_EXTENSIONS == WRITABLE


@pytest.mark.parametrize("ext", WRITABLE + (".npz",))
def test_inspect_json_summarises_the_file(tmp_path, cli_runner, anim, ext):
    out = tmp_path / f"clip{ext}"
    if ext == ".npz":
        anim.save(out)
    else:
        formats.write(anim, out)
    info = json.loads(invoke(cli_runner, ["inspect", out, "--json"]).stdout)
    assert info["joint_count"] == anim.num_bones
    assert info["joint_names"] == list(anim.joint_names)
    assert info["frames"] == anim.num_frames
    assert info["fps"] == pytest.approx(30.0)
    assert info["duration_s"] == pytest.approx(anim.num_frames / 30.0)
    step = np.linalg.norm(np.diff(anim.root_translation, axis=0), axis=-1).sum()
    assert info["root_path_length_m"] == pytest.approx(step, abs=1e-5)
    assert info["format"].split()[0] == {
        ".bvh": "BVH",
        ".gltf": "glTF",
        ".glb": "GLB",
        ".npz": "animation",
        ".fbx": "FBX",
    }.get(ext, "USD")


def test_inspect_text_output(tmp_path, cli_runner, anim):
    out = tmp_path / "clip.glb"
    formats.write(anim, out)
    text = invoke(cli_runner, ["inspect", out]).stdout
    assert "format:           GLB" in text
    assert f"joints:           {anim.num_bones}" in text
    assert "rig:Hips, rig:Spine" in text
    assert "frames:           24" in text and "fps:              30" in text
    assert "duration:         0.800 s" in text
    assert f"root path length: {root_path_length(anim):.3f} m" in text


def test_convert_an_animation_to_every_format(tmp_path, cli_runner, anim):
    src = tmp_path / "anim.npz"
    anim.save(src)
    for ext in WRITABLE:
        out = tmp_path / f"out{ext}"
        invoke(cli_runner, ["convert", src, "-o", out, "--no-mesh"])
        info = json.loads(invoke(cli_runner, ["inspect", out, "--json"]).stdout)
        assert info["frames"] == anim.num_frames and info["joint_count"] == anim.num_bones


@pytest.mark.shared
def test_convert_real_mocap_with_options(tmp_path, cli_runner, shared_data):
    from pxr import Usd, UsdGeom

    src = shared_data / "mocap" / "cmu" / "przestr_motion-capture" / "03" / "03_01.bvh"
    common = ["--rig", "mixamo", "--fps", "30", "--end", "1"]
    invoke(cli_runner, ["convert", src, *common, "-o", tmp_path / "full.glb"])
    invoke(cli_runner, ["convert", src, *common, "--root-motion", "in-place", "-o", tmp_path / "still.glb"])
    full = json.loads(invoke(cli_runner, ["inspect", tmp_path / "full.glb", "--json"]).stdout)
    still = json.loads(invoke(cli_runner, ["inspect", tmp_path / "still.glb", "--json"]).stdout)
    assert full["joint_count"] == 65 and full["joint_names"][0] == "mixamorig:Hips"
    assert full["frames"] == 31 and full["fps"] == 30.0
    assert still["root_path_length_m"] < full["root_path_length_m"]

    invoke(
        cli_runner, ["convert", src, *common, "--units", "m", "--up-axis", "Z", "--no-mesh", "-o", tmp_path / "z.usda"]
    )
    stage = Usd.Stage.Open(str(tmp_path / "z.usda"))
    assert UsdGeom.GetStageUpAxis(stage) == "Z" and UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert not stage.GetPrimAtPath("/Character/Body")
    invoke(cli_runner, ["convert", src, *common, "-o", tmp_path / "rig_units.usdc"])  # mixamo: cm by default
    assert UsdGeom.GetStageMetersPerUnit(Usd.Stage.Open(str(tmp_path / "rig_units.usdc"))) == 0.01

    invoke(cli_runner, ["convert", src, *common, "-o", tmp_path / "clip.bvh"])
    text = (tmp_path / "clip.bvh").read_text()
    assert "ROOT mixamorig:Hips" in text and "OFFSET 0.000000 100.000000 0.000000" in text  # cm by default
    info = json.loads(invoke(cli_runner, ["inspect", tmp_path / "clip.bvh", "--json"]).stdout)
    assert info["format"] == "BVH" and info["frames"] == 31
    assert info["root_path_length_m"] == pytest.approx(full["root_path_length_m"], abs=1e-4)


@pytest.mark.parametrize(("rig", "ext"), [("smpl", ".usdz"), ("ue5_mannequin", ".gltf"), ("mixamo", ".bvh")])
def test_convert_3d_joints_to_a_file_format(tmp_path, cli_runner, rig, ext):
    from mocanet_anim.rigs import load_rig
    from mocanet_anim.types import Joints3D

    rest = load_rig(rig).canonical_rest_joints()  # (15, 3) metres
    steps = np.linspace(0.0, 0.5, 12)
    joints = np.repeat(rest[None], len(steps), axis=0)
    joints[..., 2] += steps[:, None]  # walk half a metre forward (+Z)
    src = tmp_path / "joints.npz"
    Joints3D(joints, 24.0).save(src)
    out = tmp_path / f"out{ext}"
    invoke(cli_runner, ["convert", src, "--rig", rig, "-o", out])
    info = json.loads(invoke(cli_runner, ["inspect", out, "--json"]).stdout)
    assert info["joint_count"] == load_rig(rig).num_bones and info["frames"] == 12 and info["fps"] == 24.0
    assert info["root_path_length_m"] == pytest.approx(0.5, abs=1e-3)
