"""The public API: light import, typed and documented surface, each verb on small real inputs."""

from __future__ import annotations

import inspect as pyinspect
import subprocess
import sys

import numpy as np
import pytest

import mocanet_anim as ma
from mocanet_anim import api, render
from mocanet_anim.errors import ConfigError, FormatError, InputError, MocanetError, ModelError, RigError


def test_import_stays_light():
    code = (
        "import sys, mocanet_anim as ma; heavy = [m for m in ('torch', 'pxr', 'mediapipe', 'cv2', 'scipy') "
        "if m in sys.modules]; assert not heavy, heavy; print(ma.__version__)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == ma.__version__


def test_every_public_function_is_typed_and_documented():
    for name in api.__all__:
        obj = getattr(ma, name, None) if name not in ("ArrayIn", "CanonicalMode", "FloatArray") else None
        if obj is None:
            assert name in ("ArrayIn", "CanonicalMode", "FloatArray")
            continue
        assert obj is getattr(api, name)
        doc = pyinspect.getdoc(obj) or ""
        assert "Raises:" in doc, f"{name}: no Raises section"
        hints = obj.__annotations__  # strings (postponed evaluation); mypy checks them
        params = [p for p in pyinspect.signature(obj).parameters.values() if p.kind not in (p.VAR_KEYWORD,)]
        assert "return" in hints, f"{name}: no return type"
        assert all(p.name in hints for p in params), f"{name}: untyped parameter"
    for cls in (ma.MocanetError,):
        assert all(issubclass(c, cls) for c in (ConfigError, FormatError, InputError, ModelError, RigError))


def test_mocap_fit_write_read_round_trip(tmp_path):
    motion = render.synthetic_motion("walk", 20, 30.0)
    anim = ma.fit(motion, "mixamo")
    assert anim.num_frames == 20 and anim.meta["rig"] == "mixamo"
    (bvh,) = ma.write(anim, tmp_path / "walk.bvh", units="cm")
    joints = ma.load_mocap(bvh)
    assert joints.joints.shape == (20, 15, 3) and joints.fps == 30.0
    again = ma.fit(joints, ma.load_rig("mixamo"))
    (usda,) = ma.write(again, tmp_path / "walk.usda")
    back = ma.read(usda)
    assert back.joint_names == again.joint_names and back.num_frames == 20
    np.testing.assert_allclose(back.root_translation, again.root_translation, atol=1e-5)
    info = ma.inspect(usda)
    assert info["frames"] == 20 and info["joint_count"] == again.num_bones


def test_author_through_the_api(shot, clip):
    stage, _ = shot
    info = ma.author(clip, stage, take="walk")
    assert info.take == "walk" and stage.GetPrimAtPath(info.animation_path)
    layer, info2 = ma.add_animation_layer(stage, clip, mode="reference", take="run")
    assert info2.meta["mode"] == "reference" and layer.GetPrimAtPath("/Animation")


def test_user_errors_are_the_documented_family(tmp_path):
    with pytest.raises(InputError):
        ma.read(tmp_path / "missing.bvh")
    with pytest.raises(FormatError):
        ma.read(tmp_path / "clip.xyz")
    with pytest.raises(RigError):
        ma.load_rig("no_such_rig")
    with pytest.raises(InputError):
        ma.fit(np.zeros((4, 15, 3)), "mixamo")
    with pytest.raises(ConfigError, match="unknown option.*colour"):
        ma.extract(tmp_path / "clip.mp4", colour=True)
    with pytest.raises(InputError):
        ma.extract(tmp_path / "clip.mp4")
    with pytest.raises(ModelError, match="not found"):
        ma.load_model(tmp_path / "model.safetensors")
    (tmp_path / "pickled.safetensors").write_bytes(b"\x80\x04K\x01.")
    with pytest.raises(ModelError, match="pickle"):
        ma.load_model(tmp_path / "pickled.safetensors")
    with pytest.raises(MocanetError):
        ma.canonicalize(np.zeros((10, 15, 3)), model=tmp_path / "model.safetensors")


# --------------------------------------------------------------------------------------------
# the model verbs, on an untrained model (shapes, frames and errors; accuracy is the model's tests')


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    import torch

    from mocanet_anim.model import MoCaNet, save_model

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("model") / "untrained.safetensors"
    return save_model(path, MoCaNet())


@pytest.fixture(scope="module")
def track():
    motion = render.synthetic_motion("walk", 30, 30.0)
    cam = render.fit_camera(motion.joints, 320, 320, yaw=20.0)
    gt = render.project(motion.joints, cam)
    return ma.PoseTrack2D(gt, np.ones(gt.shape[:2], dtype=np.float32), 30.0, (320, 320))


def test_load_model_and_the_canonical_forms(model_file, track):
    model = ma.load_model(model_file)
    assert not model.training
    for mode in ("view", "structure", "dual"):
        out = ma.canonicalize(track, mode, model=model)
        assert out.shape == (30, 15, 3) and out.dtype == np.float32 and np.all(np.isfinite(out))
    with pytest.raises(ConfigError, match="mode"):
        ma.canonicalize(track, "sideways", model=model)  # type: ignore[arg-type]
    with pytest.raises(InputError, match=r"\(T, 15, 2\)"):
        ma.canonicalize(np.zeros((10, 15, 3)), model=model)
    # a pose track (pixels) and its joints in model units give the same result
    from mocanet_anim.model.infer import track_to_model_space

    np.testing.assert_allclose(
        ma.canonicalize(track_to_model_space(track.keypoints)[0], "dual", model=model),
        ma.canonicalize(track, "dual", model=model),
        atol=1e-6,
    )


def test_retarget_shapes(model_file, track):
    model = ma.load_model(model_file)
    other = ma.PoseTrack2D(track.keypoints[:24] * 0.8 + 20, track.confidence[:24], 30.0, (320, 320))
    out = ma.retarget(track, other, model=model)
    assert out.shape == (30, 15, 3) and np.all(np.isfinite(out))
    same = ma.retarget(track, model=model_file, canonical_view=True)
    assert same.shape == (30, 15, 3)


def test_lift_gives_world_joints(model_file, track):
    joints = ma.lift(track, model=model_file, target="mixamo")
    assert isinstance(joints, ma.Joints3D)
    assert joints.joints.shape == (30, 15, 3) and joints.fps == 30.0
    assert np.all(np.isfinite(joints.joints))
    assert joints.meta["contacts"].shape == (30, 2)
    with pytest.raises(ConfigError, match="unknown option"):
        ma.lift(track, model=model_file, wobble=1)
