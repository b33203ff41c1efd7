"""``mocanet-anim retarget`` and ``mocanet-anim canonicalize``: 3D-joints files, previews, bad input."""

from __future__ import annotations

import imageio.v2 as iio
import numpy as np
import pytest

from _helpers import assert_clean_error, invoke, no_new_files
from mocanet_anim import api, skeleton
from mocanet_anim.types import Joints3D, PoseTrack2D


def _upright(j: np.ndarray) -> bool:
    return bool(np.all(np.isfinite(j)) and np.all(j[:, skeleton.NECK, 1] > j[:, skeleton.MID_HIP, 1]))


def test_retarget_writes_the_source_motion_on_the_target_body(tmp_path, cli_runner, model_file, walk_track, walk_video):
    out, preview = tmp_path / "moved.npz", tmp_path / "moved.mp4"
    res = invoke(
        cli_runner,
        ["retarget", walk_track, "--target", walk_video[0], "-o", out, "--model", model_file, "--preview", preview],
    )
    assert "Wrote" in res.stdout
    j = Joints3D.load(out)
    src = PoseTrack2D.load(walk_track)
    assert j.joints.shape == (src.num_frames, 15, 3) and j.fps == src.fps and _upright(j.joints)
    # the same numbers as the API, put in the world frame
    cam = api.retarget(src, api.extract(walk_video[0]), model=model_file)
    assert np.allclose(skeleton.limb_lengths(j.joints), skeleton.limb_lengths(cam), atol=1e-4)
    assert len(iio.mimread(preview)) == src.num_frames


@pytest.mark.parametrize("flag", ["--view", "--structure", "--both"])
def test_canonicalize_each_form(tmp_path, cli_runner, model_file, walk_track, flag):
    out = tmp_path / "c.npz"
    invoke(cli_runner, ["canonicalize", walk_track, flag, "-o", out, "--model", model_file])
    j = Joints3D.load(out)
    assert j.joints.shape[1:] == (15, 3) and _upright(j.joints)
    mode = {"--view": "view", "--structure": "structure", "--both": "dual"}[flag]
    cam = api.canonicalize(PoseTrack2D.load(walk_track), mode, model=model_file)
    assert np.allclose(skeleton.limb_lengths(j.joints), skeleton.limb_lengths(cam), atol=1e-4)


def test_bad_input(tmp_path, cli_runner, model_file, walk_track):
    before = {p.name for p in tmp_path.iterdir()}
    usage = invoke(
        cli_runner, ["canonicalize", walk_track, "-o", tmp_path / "c.npz", "--model", model_file], exit_code=2
    )
    assert "--view, --structure or --both" in usage.stderr, "a missing mode is a usage error"
    cases = [
        (["canonicalize", walk_track, "--view", "-o", tmp_path / "c.glb", "--model", model_file], "ending in .npz"),
        (
            ["canonicalize", tmp_path / "missing.mp4", "--view", "-o", tmp_path / "c.npz", "--model", model_file],
            "not found",
        ),
        (
            [
                "retarget",
                walk_track,
                "--target",
                tmp_path / "nobody.mp4",
                "-o",
                tmp_path / "r.npz",
                "--model",
                model_file,
            ],
            "not found",
        ),
        (
            [
                "retarget",
                walk_track,
                "--target",
                walk_track,
                "-o",
                tmp_path / "r.npz",
                "--model",
                tmp_path / "none.safetensors",
            ],
            "not found",
        ),
        (
            [
                "retarget",
                walk_track,
                "--target",
                walk_track,
                "-o",
                tmp_path / "r.npz",
                "--model",
                model_file,
                "--preview",
                tmp_path / "p.gif",
            ],
            "ending in .mp4",
        ),
        (["retarget", walk_track, "--target", walk_track, "-o", walk_track, "--model", model_file], "is the input"),
    ]
    for args, fragment in cases:
        assert_clean_error(invoke(cli_runner, args, exit_code=1), fragment)
    no_new_files(tmp_path, before)
