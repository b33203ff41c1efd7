"""``export --rig CHARACTER``: a pose track animated on a user's character (glTF), with and without ``--embed``.

The model is a small random one (as in the export tests), so its 3D output is not a ground truth;
the check is that the character's animation follows the pipeline's own 3D joints: the same clip
exported with ``--rig canonical`` to ``.npz`` (the 3D joints) and with the character, both with
``--target-video`` so that both runs share the same body proportions, must give the same limb
directions (median under 5°), and the output keeps the character's joint names and rest pose.
"""

from __future__ import annotations

import numpy as np
import pytest
from _characters import a_posed_rolled, bone_direction_errors

from _helpers import assert_clean_error, invoke, make_test_model, no_new_files
from mocanet_anim import formats, render
from mocanet_anim.characters import resolve_rig
from mocanet_anim.rigs import animation_joints, load_rig
from mocanet_anim.types import Joints3D, PoseTrack2D

FPS = 30.0


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    """The stand-in model of :func:`_helpers.make_test_model`, saved (see tests/export)."""
    from mocanet_anim.model import save_model

    path = tmp_path_factory.mktemp("model") / "tiny.safetensors"
    save_model(path, make_test_model(), extra={"note": "test fixture: random initialisation"})
    return path


@pytest.fixture(scope="module")
def track(tmp_path_factory):
    motion = render.synthetic_motion("walk", 40, FPS)
    cam = render.fit_camera(motion.joints, 256, 256, yaw=-30.0, pitch=5.0)
    path = tmp_path_factory.mktemp("tracks") / "walk.npz"
    PoseTrack2D(render.project(motion, cam), np.ones((40, 15)), FPS, (256, 256)).save(path)
    return path


def test_export_onto_a_character_and_embed(tmp_path, cli_runner, model_file, track):
    char = a_posed_rolled(load_rig("mixamo"))
    path = tmp_path / "hero.glb"
    formats.write(char.to_animation_rest(1), path, rig=char)  # with the body mesh
    common = ["--model", model_file, "--target-video", track, "--no-foot-lock", "--root-motion", "in-place"]
    invoke(cli_runner, ["export", track, "--rig", "canonical", "-o", tmp_path / "j.npz", *common])
    truth = Joints3D.load(tmp_path / "j.npz").joints
    rig = resolve_rig(path)
    for args, out in (([], tmp_path / "plain.glb"), (["--embed"], tmp_path / "embedded.glb")):
        invoke(cli_runner, ["export", track, "--rig", path, "-o", out, *common, *args])
        back = formats.read(out)
        if args:  # the copy keeps the character's own (1-frame rest) animation first; ours is added last
            import pygltflib as g

            doc = g.GLTF2().load(str(out))
            assert len(doc.animations) == 2 and doc.animations[-1].name == "embedded"
            doc.animations = doc.animations[-1:]
            doc.save(str(tmp_path / "last.glb"))
            back = formats.read(tmp_path / "last.glb")
            assert len(doc.meshes) == 1
        assert back.joint_names == char.bone_names
        np.testing.assert_allclose(back.rest_rotations, rig.rest_rotations, atol=1e-5)
        err = bone_direction_errors(animation_joints(back, rig), truth.astype(np.float64))
        assert np.median(err) < 5.0, np.median(err, axis=0)


def test_embed_needs_a_gltf_character(tmp_path, cli_runner, model_file, track):
    char = load_rig("mixamo")
    bvh = tmp_path / "hero.bvh"
    formats.write(char.to_animation_rest(1), bvh, rig=char)
    work = tmp_path / "work"
    work.mkdir()
    res = cli_runner.invoke(
        __import__("mocanet_anim.cli", fromlist=["cli"]).cli,
        ["export", str(track), "--rig", str(bvh), "--embed", "-o", str(work / "a.glb"), "--model", str(model_file)],
    )
    assert_clean_error(res, "--embed", ".glb")
    no_new_files(work, set())
