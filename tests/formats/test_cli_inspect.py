"""``mocanet-anim inspect`` and the registry's read/write entry points, through the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _helpers import invoke

from mocanet_anim import formats
from mocanet_anim.cli import LAZY_COMMANDS
from mocanet_anim.formats._math import root_path_length

INSPECT = "mocanet_anim.formats.command:inspect_command"


@pytest.fixture(autouse=True)
def _inspect_wired(monkeypatch):
    """The CLI loads ``inspect`` lazily from the format layer (added here if not wired yet)."""
    if "inspect" in LAZY_COMMANDS:
        assert LAZY_COMMANDS["inspect"] == INSPECT
    else:
        monkeypatch.setitem(LAZY_COMMANDS, "inspect", INSPECT)

WRITABLE = (".bvh", ".gltf", ".glb", ".usda", ".usdc", ".usdz")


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
    assert info["format"].split()[0] == {".bvh": "BVH", ".gltf": "glTF", ".glb": "GLB", ".npz": "animation"}.get(ext, "USD")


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
