"""``pip install`` of a wheel (not the editable checkout): the package holds everything ``export`` needs."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from _helpers import invoke
from mocanet_anim import formats

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def wheel_site(tmp_path_factory) -> tuple[Path, Path]:
    """A wheel of this checkout, and the folder pip installed it into (its console script in bin/)."""
    tmp = tmp_path_factory.mktemp("wheel")
    # built from a copy of the source files: setuptools builds in the tree it is given (build/, egg-info)
    src = tmp / "src"
    listed = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=REPO,
        capture_output=True,
        check=True,
    ).stdout.split(b"\0")
    for name in filter(None, (n.decode() for n in listed)):
        if (REPO / name).is_file():
            (src / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / name, src / name)
    pip = [sys.executable, "-m", "pip", "-q", "--disable-pip-version-check"]
    built = subprocess.run([*pip, "wheel", "--no-deps", "-w", str(tmp), str(src)], capture_output=True, text=True)
    assert built.returncode == 0, built.stderr[-3000:]
    (wheel,) = tmp.glob("mocanet_anim-*.whl")
    site = tmp / "site"
    inst = subprocess.run(
        [*pip, "install", "--no-deps", "--target", str(site), str(wheel)], capture_output=True, text=True
    )
    assert inst.returncode == 0, inst.stderr[-3000:]
    return wheel, site


def test_the_wheel_holds_the_networks_rigs_and_addon(wheel_site):
    wheel, _ = wheel_site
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
    """The wheel's own ``mocanet-anim`` (its package, not this checkout's: checked) poses a video and
    writes a GLB; a pose track's GLB is byte-identical to the checkout's."""
    _, site = wheel_site
    env = dict(os.environ, PYTHONPATH=str(site))
    exe = str(site / "bin" / "mocanet-anim")
    where = subprocess.run(
        [sys.executable, "-c", "import mocanet_anim; print(mocanet_anim.__file__)"],
        env=env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert Path(where.strip()).is_relative_to(site), where
    video = tmp_path / "video.glb"
    res = subprocess.run(
        [exe, "export", str(REPO / "samples" / "clip.mp4"), "--rig", "mixamo", "-o", str(video)],
        env=env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    back = formats.read(video)
    assert back.num_frames > 30 and back.root_translation.std(axis=0).max() > 0
    track = REPO / "samples" / "clip_truth.npz"
    mine, theirs = tmp_path / "wheel.glb", tmp_path / "checkout.glb"
    res = subprocess.run(
        [exe, "export", str(track), "--rig", "mixamo", "-o", str(mine)],
        env=env,
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert res.returncode == 0, res.stderr[-2000:]
    invoke(cli_runner, ["export", track, "--rig", "mixamo", "-o", theirs])
    assert mine.read_bytes() == theirs.read_bytes()
