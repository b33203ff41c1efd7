"""The test-clip renderer: cameras, projection, drawing, mp4 output."""

from __future__ import annotations

import numpy as np
import pytest

from mocanet_anim import render, skeleton
from mocanet_anim.errors import InputError
from mocanet_anim.pose import video


@pytest.mark.parametrize("kind", ["perspective", "orthographic"])
def test_front_view_orientation(kind):
    motion = render.synthetic_motion("stand", 2)
    cam = render.fit_camera(motion.joints, 200, 300, yaw=0.0, kind=kind)
    uv = render.project(motion, cam)[0]
    # seen from the front, the character's left (+X) is on the image's right; the head is up
    assert uv[skeleton.L_SHOULDER, 0] > uv[skeleton.R_SHOULDER, 0]
    assert uv[skeleton.NOSE, 1] < uv[skeleton.MID_HIP, 1] < uv[skeleton.L_ANKLE, 1]
    back = render.project(motion, render.fit_camera(motion.joints, 200, 300, yaw=180.0, kind=kind))[0]
    assert back[skeleton.L_SHOULDER, 0] < back[skeleton.R_SHOULDER, 0]


def test_perspective_shrinks_with_distance():
    motion = render.synthetic_motion("stand", 1)
    near = render.Camera(300, 300, distance=3.0)
    far = render.Camera(300, 300, distance=6.0)
    h_near = np.ptp(render.project(motion, near)[0, :, 1])
    h_far = np.ptp(render.project(motion, far)[0, :, 1])
    assert h_near / h_far == pytest.approx(2.0, rel=0.1)


@pytest.mark.parametrize(
    "yaw, pitch, kind", [(0, 5, "perspective"), (60, 20, "perspective"), (-120, 0, "orthographic")]
)
def test_fit_camera_keeps_the_figure_in_view(yaw, pitch, kind):
    motion = render.synthetic_motion("walk", 30, turn=90.0)
    cam = render.fit_camera(motion.joints, 256, 192, yaw=yaw, pitch=pitch, kind=kind)
    uv = render.project(motion, cam)
    assert uv[..., 0].min() > 0 and uv[..., 0].max() < 256 and uv[..., 1].min() > 0 and uv[..., 1].max() < 192
    assert np.ptp(uv[..., 1]) > 0.4 * 192  # and fills a good part of it


def test_render_frames_draw_the_figure_where_the_joints_are():
    motion = render.synthetic_motion("stand", 1)
    cam = render.fit_camera(motion.joints, 240, 240)
    frame = next(render.render_frames(motion, cam))
    bg = render.background(cam)
    assert frame.shape == (240, 240, 3) and frame.dtype == np.uint8
    uv = np.rint(render.project(motion, cam)[0]).astype(int)
    for j in (skeleton.NECK, skeleton.MID_HIP, skeleton.R_KNEE, skeleton.L_ELBOW):
        x, y = uv[j]
        assert np.abs(frame[y, x].astype(int) - bg[y, x]).sum() > 60, skeleton.JOINT_NAMES[j]
    assert np.array_equal(frame[2, 2], bg[2, 2])  # the corner is background


def test_render_video_writes_mp4_and_truth(tmp_path):
    motion = render.synthetic_motion("squat", 12, fps=24.0)
    cam = render.fit_camera(motion.joints, 161, 201, yaw=30, kind="orthographic")  # odd sizes are padded
    truth = render.render_video(motion, tmp_path / "c.mp4", cam)
    assert truth.keypoints.shape == (12, 15, 2) and truth.fps == 24.0 and truth.image_size == (161, 201)
    assert np.all(truth.confidence == 1)
    info = video.probe(tmp_path / "c.mp4")
    assert info.size == (162, 202) and info.fps == pytest.approx(24.0)
    assert sum(1 for _ in video.iter_frames(info)) == 12
    assert [p.name for p in tmp_path.iterdir()] == ["c.mp4"]


def test_synthetic_motions_are_plausible():
    for kind in ("walk", "wave", "squat", "stand"):
        m = render.synthetic_motion(kind, 20)
        assert m.joints.shape == (20, 15, 3) and np.all(np.isfinite(m.joints))
        h = skeleton.height(m.joints)
        assert 1.2 < h < 1.7, (kind, h)
        assert m.joints[..., 1].min() > 0.0  # above the floor
    with pytest.raises(ValueError):
        render.synthetic_motion("fly")
    with pytest.raises(InputError):
        render.project(np.zeros((0, 15, 3)), render.Camera())
