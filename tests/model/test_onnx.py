"""The ONNX model (onnxruntime, no torch) gives the torch model's outputs, and export runs without torch."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from mocanet_anim import render
from mocanet_anim.model import infer
from mocanet_anim.model import onnx as monnx

TOL = 1e-4


@pytest.fixture(scope="module")
def source2d() -> np.ndarray:
    """A 150-frame turning walk in model 2D (several overlapping windows)."""
    motion = render.synthetic_motion("walk", 150, 30.0, turn=60.0)
    cam = render.fit_camera(motion.joints, 512, 512, yaw=25.0, pitch=8.0)
    return infer.track_to_model_space(render.project(motion, cam))[0]


@pytest.fixture(scope="module")
def default_models():
    """The packaged model through torch and through its shipped ``.onnx``."""
    if not infer.DEFAULT_MODEL.is_file():
        pytest.skip("no packaged model")
    shipped = monnx.onnx_path_for(infer.DEFAULT_MODEL)
    assert shipped.is_file(), f"{shipped} is not shipped: run python -m mocanet_anim.model.onnx {infer.DEFAULT_MODEL}"
    om = infer.load_export_model(None, backend="onnx")
    assert isinstance(om, monnx.OnnxModel) and om.path == shipped, "the shipped .onnx is stale or unreadable"
    return infer.load_export_model(None, backend="torch"), om


def _check_all(torch_model, onnx_model, src: np.ndarray) -> float:
    worst = 0.0
    tgt = src[::-1].copy()
    s_t = infer.structure_code(torch_model, tgt)
    s_o = infer.structure_code(onnx_model, tgt)
    worst = max(worst, float(np.abs(s_t.numpy() - s_o).max()))
    a = infer.retarget_windows(torch_model, src, s_t)
    b = infer.retarget_windows(onnx_model, src, s_o)
    worst = max(worst, float(np.abs(a - b).max()))
    for kw in ({}, {"canonical_view": True}, {"canonical_structure": True}):
        a = infer.retarget(torch_model, src[:70], tgt[:50], **kw)
        b = infer.retarget(onnx_model, src[:70], tgt[:50], **kw)
        worst = max(worst, float(np.abs(a - b).max()))
    for mode in ("view", "structure", "dual"):
        a = infer.canonical_form(torch_model, src[:90], mode)
        b = infer.canonical_form(onnx_model, src[:90], mode)
        worst = max(worst, float(np.abs(a - b).max()))
    return worst


def test_shipped_onnx_equals_torch(default_models, source2d):
    torch_model, onnx_model = default_models
    assert onnx_model.fps == torch_model.fps
    np.testing.assert_array_equal(onnx_model.s_cano, torch_model.s_cano.numpy())
    worst = _check_all(torch_model, onnx_model, source2d)
    assert worst < TOL, f"max |onnx - torch| = {worst:.2e}"


def test_pipeline_onnx_equals_torch(default_models, walk_track):
    """The whole chain (model, world, feet, IK) gives the same animation within float noise."""
    from mocanet_anim import api
    from mocanet_anim.types import PoseTrack2D

    track = PoseTrack2D.load(walk_track)
    torch_model, onnx_model = default_models
    a = api.animate(track, "mixamo", torch_model)
    b = api.animate(track, "mixamo", onnx_model)
    assert np.abs(a.camera_joints - b.camera_joints).max() < TOL
    assert np.abs(a.animation.rotations - b.animation.rotations).max() < 1e-3


def test_user_model_converted_once_and_cached(tmp_path, model_file, source2d, monkeypatch):
    """A user's .safetensors is converted beside it on first use, reused after, rebuilt when it changes."""
    monkeypatch.setenv("MOCANET_CACHE", str(tmp_path / "cache"))
    path = tmp_path / "run" / "model.safetensors"
    path.parent.mkdir()
    shutil.copyfile(model_file, path)
    om = infer.load_export_model(path)
    assert isinstance(om, monnx.OnnxModel) and om.path == path.with_suffix(".onnx")
    stamp = om.path.stat().st_mtime_ns
    assert infer.load_export_model(path).path.stat().st_mtime_ns == stamp  # reused, not rebuilt
    worst = _check_all(infer.load_export_model(path, backend="torch"), om, source2d)
    assert worst < TOL, f"max |onnx - torch| = {worst:.2e}"
    # a retrained file: the stale .onnx (another SHA-256) is rebuilt
    from _helpers import make_test_model
    from mocanet_anim.model import save_model

    save_model(path, make_test_model(seed=5))
    again = infer.load_export_model(path)
    assert again.meta["source_sha256"] != om.meta["source_sha256"]


def test_read_only_folder_uses_the_cache(tmp_path, model_file, monkeypatch):
    monkeypatch.setenv("MOCANET_CACHE", str(tmp_path / "cache"))
    ro = tmp_path / "ro"
    ro.mkdir()
    path = ro / "model.safetensors"
    shutil.copyfile(model_file, path)
    ro.chmod(0o555)
    try:
        if os.access(ro, os.W_OK):
            pytest.skip("running as a user who can write anywhere")
        om = infer.load_export_model(path)
        assert isinstance(om, monnx.OnnxModel) and om.path.parent == tmp_path / "cache" / "onnx"
    finally:
        ro.chmod(0o755)


BLOCK = r"""
import runpy, sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] == "torch":
            raise ImportError("blocked: " + name)
sys.meta_path.insert(0, Block())
sys.argv = ["mocanet-anim", *sys.argv[1:]]
try:
    runpy.run_module("mocanet_anim.cli", run_name="__main__")
finally:
    assert "torch" not in sys.modules
"""


@pytest.mark.parametrize("command", ["export", "canonicalize", "retarget"])
def test_commands_never_import_torch(tmp_path, walk_track, command):
    """``python -X importtime -m mocanet_anim.cli export TRACK.npz ...`` loads no torch (a blocker makes
    sure), and a GLB export no scipy.spatial."""
    if not infer.DEFAULT_MODEL.is_file():
        pytest.skip("no packaged model")
    args = {
        "export": ["export", str(walk_track), "--rig", "mixamo", "-o", str(tmp_path / "x.glb")],
        "canonicalize": ["canonicalize", str(walk_track), "--view", "-o", str(tmp_path / "x.npz")],
        "retarget": ["retarget", str(walk_track), "--target", str(walk_track), "-o", str(tmp_path / "x.npz")],
    }[command]
    proc = subprocess.run(
        [sys.executable, "-X", "importtime", "-c", BLOCK, *args], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    loaded = [line.rsplit("|", 1)[-1].strip() for line in proc.stderr.splitlines() if line.startswith("import time:")]
    assert loaded and not [m for m in loaded if m.split(".")[0] == "torch"]
    # export lifts with the numpy lifter; the MoCaNet commands run on onnxruntime
    assert ("mocanet_anim.model.lifter" if command == "export" else "onnxruntime") in loaded
    if command == "export":  # a GLB export needs no scipy.spatial (0.25 s of imports; BVH and FBX load it)
        assert "scipy.spatial" not in loaded
    assert any(tmp_path.iterdir())


def test_metadata_props_round_trip(tmp_path):
    """The hand-written protobuf metadata entries are what onnxruntime reads back."""
    shipped = monnx.onnx_path_for(infer.DEFAULT_MODEL)
    if not shipped.is_file():
        pytest.skip("no shipped .onnx")
    om = monnx.OnnxModel(shipped)
    assert om.meta["format"] == monnx.ONNX_FORMAT and len(om.meta["source_sha256"]) == 64
    assert om.s_cano.shape == (256,)
