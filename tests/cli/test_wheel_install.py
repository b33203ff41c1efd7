"""``pip install`` of a wheel (not the editable checkout): the package holds everything ``export`` needs."""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from _helpers import invoke
from mocanet_anim import formats

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def wheel_site(tmp_path_factory) -> tuple[Path, Path, list[str], dict]:
    """A wheel of this checkout installed by pip into a folder of its own, as ``bench_export
    --install wheel`` makes it: the wheel, the folder, and the command and environment that run it."""
    sys.path.insert(0, str(REPO / "benchmarks"))
    try:
        import bench_export  # noqa: PLC0415
    finally:
        sys.path.remove(str(REPO / "benchmarks"))
    tmp = tmp_path_factory.mktemp("wheel")
    exe, env, line = bench_export.wheel_install(tmp)
    assert "bytecode compiled" in line, line
    (wheel,) = (tmp / "wheel").glob("mocanet_anim-*.whl")
    return wheel, tmp / "site", exe, env


def test_the_wheel_holds_the_networks_rigs_and_addon(wheel_site):
    wheel = wheel_site[0]
    names = set(zipfile.ZipFile(wheel).namelist())
    for need in (
        "mocanet_anim/data/lifter_default.safetensors",
        "mocanet_anim/data/lifter_exact.safetensors",
        "mocanet_anim/data/mocanet_default.onnx",
        "mocanet_anim/data/mocanet_default.safetensors",
        "mocanet_anim/pose/models/LICENSE",
        "mocanet_anim/formats/gltf.py",
        "mocanet_anim/rigs/__init__.py",
        "mocanet_anim/_blender_addon/blender_manifest.toml",
    ):
        assert need in names, need
    assert any(n.startswith("mocanet_anim/pose/models/") and n.endswith(".onnx") for n in names)
    assert any(n.startswith("mocanet_anim/rigs/data/") and n.endswith(".toml") for n in names)
    assert not any("node_modules" in n or n.startswith(("tests/", "benchmarks/")) for n in names)


def test_the_installed_command_exports_a_video_and_a_track_as_the_checkout_does(wheel_site, tmp_path, cli_runner):
    """The wheel's own ``mocanet-anim`` (its package, not this checkout's: ``wheel_install`` checks)
    poses a video and writes a GLB, without the glTF validator a wheel does not hold; a pose
    track's GLB is byte-identical to the checkout's."""
    _, _, exe, env = wheel_site

    def run(*args: str) -> dict:
        res = subprocess.run([*exe, *args, "--json"], env=env, cwd=tmp_path, capture_output=True, text=True)
        assert res.returncode == 0, res.stderr[-2000:]
        return json.loads(res.stdout.strip().splitlines()[-1])

    video = tmp_path / "video.glb"
    done = run("export", str(REPO / "samples" / "clip.mp4"), "--rig", "mixamo", "-o", str(video))
    assert done["quality"]["checks"]["read_back"] == "ok"
    assert done["quality"]["checks"]["gltf_validator"].startswith(
        "not run (gltf-validator comes with a source checkout"
    )
    back = formats.read(video)
    assert back.num_frames == done["frames"] > 30 and back.root_translation.std(axis=0).max() > 0
    track = REPO / "samples" / "clip_truth.npz"
    mine, theirs = tmp_path / "wheel.glb", tmp_path / "checkout.glb"
    run("export", str(track), "--rig", "mixamo", "-o", str(mine))
    invoke(cli_runner, ["export", track, "--rig", "mixamo", "-o", theirs])
    assert mine.read_bytes() == theirs.read_bytes()
