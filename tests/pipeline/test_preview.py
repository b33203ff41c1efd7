"""``export --preview``'s video: each frame shows what the plain drawing of its three panels shows."""

from __future__ import annotations

import cv2
import imageio.v3 as iio
import numpy as np
import pytest

from mocanet_anim import render, skeleton
from mocanet_anim.model.lifter import load_export_lifter
from mocanet_anim.pipeline import PipelineOptions, run_pipeline
from mocanet_anim.pose.preview import draw_skeleton, pad_even
from mocanet_anim.pose.video import iter_frames, output_size, probe
from mocanet_anim.preview import _view_points, write_preview
from mocanet_anim.rigs import load_rig
from mocanet_anim.types import PoseTrack2D

PANEL = 320


def _reference(video, track, result) -> np.ndarray:
    """The preview drawn the plain way: RGB frames area-scaled to the panel, every panel a fresh
    array with its skeleton and label, concatenated (what the writer drew before it was made faster)."""
    k = PANEL / track.image_size[1]
    pw = int(round(track.image_size[0] * k))
    info = probe(video)
    frames = [f.image for f in iter_frames(info)]
    w, h = output_size(info, max(pw, PANEL))
    pw = w if h == PANEL else pw  # a video decoded down to the panel keeps its even width
    cam = _view_points(result.camera_joints, PANEL, (0, 1))
    side = _view_points(result.joints, PANEL, (2, 1))
    ones = np.ones(skeleton.NUM_JOINTS)
    out = []
    for t in range(result.joints.shape[0]):
        img = cv2.resize(frames[t], (pw, PANEL), interpolation=cv2.INTER_AREA)
        left = draw_skeleton(img, track.keypoints[t] * k, track.confidence[t], True, f"input  frame {t}")
        mid = draw_skeleton(np.full((PANEL, PANEL, 3), 235, np.uint8), cam[t], ones, True, "3D, camera view")
        sd = draw_skeleton(np.full((PANEL, PANEL, 3), 215, np.uint8), side[t], ones, True, "3D, side view")
        out.append(pad_even(np.concatenate((left, mid, sd), axis=1)))
    return np.stack(out)


@pytest.mark.parametrize("size", [(256, 256), (800, 450)])  # scaled up after decoding / down while decoding
def test_each_preview_frame_shows_its_three_panels(tmp_path, size):
    motion = render.synthetic_motion("walk", 30, 30.0, turn=30.0)
    cam = render.fit_camera(motion.joints, size[0], size[1], yaw=25.0, pitch=5.0)
    video = tmp_path / "walk.mp4"
    render.render_video(motion, video, cam, 30.0)
    track = PoseTrack2D(render.project(motion, cam), np.ones((30, 15)), 30.0, size)
    result = run_pipeline(track, load_export_lifter(), load_rig("mixamo"), PipelineOptions(foot_lock=False))
    path = write_preview(tmp_path / "p.mp4", video, track, result)
    got = iio.imread(path).astype(np.float64)
    want = _reference(video, track, result).astype(np.float64)
    assert got.shape == want.shape, (got.shape, want.shape)
    pw = want.shape[2] - 2 * PANEL - want.shape[2] % 2
    for name, cols in (
        ("input", slice(0, pw)),
        ("camera view", slice(pw, pw + PANEL)),
        ("side", slice(pw + PANEL, None)),
    ):
        err = np.abs(got[:, :, cols] - want[:, :, cols]).mean(axis=(1, 2, 3))
        assert err.max() < 4.0, (name, err.round(2))
    # the frames are in order: each preview frame is nearest its own reference frame
    err = np.abs(got[:, None, :, :pw] - want[None, :, :, :pw]).mean(axis=(2, 3, 4))
    assert list(err.argmin(axis=1)) == list(range(30))
    # colours survive the YUV round trip (a channel swap would not): the 3D backgrounds' greys, the green bones
    assert np.abs(got[:, -40:-10, pw + 10 : pw + 40] - 235).mean() < 2.0
