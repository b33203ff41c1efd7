"""The chain of :func:`mocanet_anim.pipeline.run_pipeline`: options, stages in order, results."""

from __future__ import annotations

import numpy as np
import pytest

from _helpers import assert_each_foot_on_the_floor, held_out_walk
from mocanet_anim import render, skeleton
from mocanet_anim.errors import InputError
from mocanet_anim.pipeline import PIPELINE_STAGES, STAGES, PipelineOptions, run_pipeline
from mocanet_anim.rigs import forward_kinematics, list_rigs, load_rig
from mocanet_anim.types import PoseTrack2D


def test_a_low_frame_rate_clip_is_run_at_the_model_rate(raw_model):
    """A 10 fps track reaches the model at 30 fps (its training rate) and comes back at 10 fps."""
    motion = render.synthetic_motion("walk", 88, 30.0)
    cam = render.fit_camera(motion.joints, 256, 256, yaw=30.0, pitch=5.0)
    kp = render.project(motion, cam).astype(np.float64)
    low = PoseTrack2D(kp[::3].astype(np.float32), np.ones((30, 15)), 10.0, (256, 256))
    res = run_pipeline(low, raw_model, load_rig("canonical"), PipelineOptions(foot_lock=False), ik=False)
    assert res.joints.shape == (30, 15, 3) and res.fps == 10.0


def _unit_bones(joints: np.ndarray) -> np.ndarray:
    v = skeleton.limb_vectors(joints)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_pipeline_uses_the_tracks_3d_landmarks_only_when_present(raw_model):
    motion = render.synthetic_motion("walk", 48, 30.0)
    cam = render.fit_camera(motion.joints, 256, 256, yaw=30.0, pitch=5.0)
    kp = render.project(motion, cam)
    truth = motion.joints - motion.joints[:, skeleton.ROOT : skeleton.ROOT + 1]
    pos, right, up, fwd = cam.basis()
    landmarks = np.stack((truth @ right, -(truth @ up), truth @ fwd), axis=-1)  # estimator axes
    rig = load_rig("canonical")
    opts = PipelineOptions(foot_lock=False, smooth=0.0)
    plain = run_pipeline(PoseTrack2D(kp, np.ones((48, 15)), 30.0, (256, 256)), raw_model, rig, opts, ik=False)
    with_lm = PoseTrack2D(kp, np.ones((48, 15)), 30.0, (256, 256), landmarks_3d=landmarks)
    fused = run_pipeline(with_lm, raw_model, rig, opts, ik=False)
    off = run_pipeline(
        with_lm, raw_model, rig, PipelineOptions(foot_lock=False, smooth=0.0, pose3d_weight=0.0), ik=False
    )
    assert plain.world["pose3d_weight"] == 0.0 and fused.world["pose3d_weight"] == 0.5  # MoCaNet's default
    assert np.allclose(off.joints, plain.joints)
    from mocanet_anim.model.lifter import load_export_lifter
    from mocanet_anim.pipeline import POSE3D_WEIGHT

    lifted = run_pipeline(with_lm, load_export_lifter(None), rig, opts, ik=False)
    half = run_pipeline(
        with_lm,
        load_export_lifter(None),
        rig,
        PipelineOptions(foot_lock=False, smooth=0.0, pose3d_weight=0.5),
        ik=False,
    )
    assert lifted.world["pose3d_weight"] == POSE3D_WEIGHT["lifter"] == 0.25 and half.world["pose3d_weight"] == 0.5
    assert not np.allclose(lifted.joints, half.joints)

    def err(res):  # camera-frame bone directions against the truth's (x right, y up, z toward)
        true_cam = landmarks * np.array([1.0, -1.0, -1.0])
        return np.degrees(
            np.arccos(np.clip(np.sum(_unit_bones(res.camera_joints) * _unit_bones(true_cam), -1), -1, 1))
        ).mean()

    assert err(fused) < err(plain)  # the untrained model is far off; the landmarks pull it toward the truth


def _walk_track(T: int = 40) -> PoseTrack2D:
    motion = render.synthetic_motion("walk", T, 30.0)
    cam = render.fit_camera(motion.joints, 256, 256, yaw=30.0, pitch=5.0)
    return PoseTrack2D(render.project(motion, cam), np.ones((T, 15)), 30.0, (256, 256))


@pytest.mark.parametrize("ik", [True, False])
def test_the_stages_are_reported_once_each_in_order(raw_model, ik):
    seen: list[str] = []
    res = run_pipeline(_walk_track(), raw_model, load_rig("mixamo"), stage=lambda name, s: seen.append(name), ik=ik)
    assert tuple(seen) == (PIPELINE_STAGES if ik else PIPELINE_STAGES[:-1])
    assert list(res.seconds) == seen and all(s >= 0 for s in res.seconds.values())
    assert (res.animation is not None) == ik
    assert STAGES[1:-1] == PIPELINE_STAGES and STAGES[0] == "pose" and STAGES[-1] == "write"


@pytest.mark.parametrize(
    "bad, fragment",
    [
        ({"pose3d_weight": 1.5}, "pose3d-weight"),
        ({"root_motion": "sideways"}, "root-motion"),
        ({"window": 20}, "multiple of 8"),
        ({"window": 36}, "multiple of 8"),
        ({"overlap": 64}, "overlap"),
        ({"smooth": -0.1}, "smooth"),
    ],
)
def test_bad_options_are_refused(bad, fragment):
    with pytest.raises(InputError, match=fragment):
        PipelineOptions(**bad)


def test_ground_and_in_place_root_motion(raw_model):
    rig = load_rig("canonical")
    track = _walk_track()
    ground = run_pipeline(track, raw_model, rig, PipelineOptions(root_motion="ground"), ik=False)
    inplace = run_pipeline(track, raw_model, rig, PipelineOptions(root_motion="in-place"), ik=False)
    assert np.allclose(inplace.joints[:, skeleton.ROOT][:, [0, 2]], 0.0)
    assert np.all(np.isfinite(ground.joints)) and ground.contacts.shape == (40, 2)


@pytest.mark.parametrize("rig_name", list_rigs())
def test_the_sample_clip_stands_on_the_floor_on_every_rig(sample_track, shipped_model, rig_name, tmp_path):
    """``export samples/clip.mp4`` with the shipped model and ``--root-motion full``: the planted feet,
    read back from the written file, stand on the floor (none above it, none under it)."""
    from mocanet_anim import formats

    rig = load_rig(rig_name)
    res = run_pipeline(sample_track, shipped_model, rig)
    assert res.contacts.any(axis=0).all()
    path = tmp_path / "anim.npz" if rig_name != "smpl" else tmp_path / "anim.glb"
    formats.write(res.animation, path, rig=rig)
    anim = formats.read(path)
    assert_each_foot_on_the_floor(anim, rig, f"sample clip on {rig_name}")
    # the pipeline's own contacts: the planted ankles at the rig's rest ankle height
    pos, world = forward_kinematics(anim)
    y = rig.joints_from_pose(pos, world)
    for k, ankle in enumerate((skeleton.R_ANKLE, skeleton.L_ANKLE)):
        h = y[res.contacts[:, k], ankle, 1]
        assert abs(np.median(h) - rig.rest_ankle_height()) < 0.01, (rig_name, k)


@pytest.mark.parametrize("yaw", [-40.0, 70.0])
def test_planted_feet_of_held_out_motion_stand_still_on_the_floor(shared_data, yaw):
    """Exact 2D of a held-out walk (the test split, never trained on) through the default lift and
    chain onto mixamo: where the motion capture has a foot planted, the rig's ankle stands at its
    planted height and hardly moves over the ground.

    Measured (yaw -40 / 70): 0.5 / 0.2 cm from the planted height (medians), ground speed 4.0 / 3.9
    cm/s (0.6 / 0.2 cm and 4.8 / 3.9 cm/s before the exact-2D lifter's up head, mirror average and
    levelled path; with the up head but without the levelling, 7.3 cm and 35 cm/s at yaw -40: the
    straight path climbed; 0.8 / 0.4 cm and 2.8 / 3.8 cm/s before contacts had a release speed). Before each bone got one length for the clip (``steady_limbs``) and the ground went under
    the planted feet, the lifter's bone lengths changed from frame to frame, most contacts were
    missed, and the feet stood 13.4 / 2.0 cm off the floor and slid at 32 / 6.1 cm/s."""
    from mocanet_anim.model.lifter import load_export_lifter
    from mocanet_anim.motion.feet import detect_contacts
    from mocanet_anim.motion.world import facing_yaw, rot_y
    from mocanet_anim.rigs import animation_joints, solve_ik
    from mocanet_anim.types import Joints3D

    truth = held_out_walk(shared_data)
    cam = render.fit_camera(truth.joints, 384, 384, yaw=yaw, pitch=10.0)
    px = render.project(truth, cam)
    track = PoseTrack2D(px.astype(np.float32), np.ones(px.shape[:2], np.float32), 30.0, (384, 384))
    rig = load_rig("mixamo")
    got = animation_joints(run_pipeline(track, load_export_lifter(None), rig).animation, rig)
    j = truth.joints.astype(np.float64)
    planted = detect_contacts(
        animation_joints(solve_ik(Joints3D(j @ rot_y(facing_yaw(j, 15)).T, 30.0), rig), rig), 30.0
    )
    assert planted.sum() > 60  # the walk plants its feet
    ankles = got[:, [skeleton.R_ANKLE, skeleton.L_ANKLE]]
    height = np.abs(ankles[..., 1] - rig.rest_ankle_height())[planted]
    speed = np.linalg.norm(np.diff(ankles[..., [0, 2]], axis=0), axis=-1)[planted[1:] & planted[:-1]] * 30.0
    assert np.median(height) <= 0.015, f"planted feet {100 * np.median(height):.1f} cm from the floor"
    assert np.median(speed) <= 0.06, f"planted feet slide at {100 * np.median(speed):.1f} cm/s"
