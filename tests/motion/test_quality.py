"""Quality measures: rotation steps and jumps, the 2D track's own limb turns, foot skate, the report."""

from __future__ import annotations

import numpy as np

from mocanet_anim import render, skeleton
from mocanet_anim.motion.quality import (
    foot_skate_cm,
    limb_turn_2d,
    max_rotation_step,
    quality_report,
    rotation_jumps,
    rotation_steps,
)
from mocanet_anim.pipeline import PipelineResult
from mocanet_anim.rigs import load_rig, solve_ik
from mocanet_anim.types import Animation, Joints3D, PoseTrack2D


def _turning(T: int, jump_at: int | None = None, degrees: float = 90.0) -> Animation:
    """Two bones; bone 1 turns 1 degree a frame about Y (and ``degrees`` more at ``jump_at``)."""
    ang = np.radians(np.arange(T, dtype=np.float64))
    if jump_at is not None:
        ang[jump_at:] += np.radians(degrees)
    rot = np.zeros((T, 2, 4))
    rot[:, 0, 0] = 1.0
    rot[:, 1, 0], rot[:, 1, 2] = np.cos(ang / 2), np.sin(ang / 2)
    return Animation(
        ["root", "arm"],
        np.array([-1, 0]),
        np.zeros((2, 3)),
        np.tile([1.0, 0, 0, 0], (2, 1)),
        rot,
        np.zeros((T, 3)),
        30.0,
    )


def test_rotation_steps_and_the_largest_one():
    anim = _turning(10, jump_at=6)
    steps = rotation_steps(anim)
    assert steps.shape == (9, 2) and np.allclose(steps[:, 0], 0.0)
    assert np.allclose(np.delete(steps[:, 1], 5), 1.0) and np.isclose(steps[5, 1], 91.0)
    deg, frame, bone = max_rotation_step(anim)
    assert np.isclose(deg, 91.0) and frame == 6 and bone == "arm"
    assert max_rotation_step(_turning(1)) == (0.0, 0, "root")


def test_a_rotation_jump_counts_only_where_the_2d_track_is_still():
    keypoints = np.repeat(render.project(render.synthetic_motion("stand", 1), render.Camera(320, 240)), 10, axis=0)
    assert limb_turn_2d(keypoints).shape == (9,) and limb_turn_2d(keypoints).max() < 1e-3  # degrees
    assert rotation_jumps(_turning(10, jump_at=6), keypoints) == [6]
    assert rotation_jumps(_turning(10), keypoints) == []
    assert rotation_jumps(_turning(1), keypoints[:1]) == []


def test_foot_skate_is_the_planted_ankles_horizontal_motion_in_cm():
    j = np.zeros((5, 15, 3))
    j[:, skeleton.R_ANKLE, 0] = 0.01 * np.arange(5)  # 1 cm a frame
    j[:, skeleton.L_ANKLE, 1] = 0.1 * np.arange(5)  # vertical motion is not skate
    contacts = np.ones((5, 2), bool)
    assert np.isclose(foot_skate_cm(j, contacts), 0.5)  # mean of 1 cm (right) and 0 (left) per frame
    assert foot_skate_cm(j, np.zeros((5, 2), bool)) == 0.0


def test_the_report_of_a_clip_on_a_rig():
    motion = render.synthetic_motion("walk", 30, 30.0)
    cam = render.fit_camera(motion.joints, 256, 256)
    track = PoseTrack2D(render.project(motion, cam), np.ones((30, 15)), 30.0, (256, 256))
    rig = load_rig("mixamo")
    anim = solve_ik(Joints3D(motion.joints, 30.0), rig)
    res = PipelineResult(
        joints=motion.joints.astype(np.float64),
        camera_joints=motion.joints,
        animation=anim,
        contacts=np.zeros((30, 2), bool),
        world={"up_source": "body axis"},
        fps=30.0,
        seconds={"model": 0.5},
    )
    rep = quality_report(res, rig, track)
    assert rep["frames"] == 30 and rep["detection_coverage"] == 1.0 and rep["upright"] and rep["nan_free"]
    assert rep["contact_frames"] == [0, 0] and rep["foot_skate_cm"] == 0.0
    assert rep["bone_length_drift"]["max"] < 1e-3  # the synthetic body keeps its lengths
    assert rep["max_rotation_step_deg"]["degrees"] > 0 and rep["stage_seconds"] == {"model": 0.5}
    joints_only = quality_report(
        PipelineResult(res.joints, res.camera_joints, None, res.contacts, {}, 30.0), rig, track
    )
    assert "max_rotation_step_deg" not in joints_only and joints_only["frames"] == 30
