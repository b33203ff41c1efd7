"""The world frame: root path, up axis, ground and facing, root-motion modes."""

from __future__ import annotations

import numpy as np
import pytest

from mocanet_anim import render, skeleton
from mocanet_anim.errors import InputError
from mocanet_anim.motion._common import ANKLES
from mocanet_anim.motion.world import (
    apply_root_motion_joints,
    camera_to_world,
    estimate_up,
    facing_yaw,
    ground_on_contacts,
    level_path,
    rig_ankle_height,
    root_trajectory,
    rot_y,
)
from mocanet_anim.rigs import list_rigs, load_rig


def _camera_frame(world: np.ndarray, cam: render.Camera) -> np.ndarray:
    pos, right, up, fwd = cam.basis()
    rel = world - pos
    return np.stack([rel @ right, rel @ up, -(rel @ fwd)], axis=-1)


def test_root_path_from_hip_track_and_body_scale():
    """A walker crossing the view and coming closer: the path is recovered from the 2D track alone."""
    T = 60
    motion = render.synthetic_motion("walk", T, 30.0).joints.astype(np.float64)
    t = np.arange(T) / 30.0
    motion += np.stack([0.6 * t, 0 * t, 0.8 * t], -1)[:, None]  # to the left and toward the camera
    cam = render.Camera(640, 480, yaw=0.0, pitch=0.0, distance=6.0, fov=55.0)
    kp = render.project(motion, cam)
    truth = _camera_frame(motion, cam)
    path = root_trajectory(kp, (640, 480), truth, 30.0, fov=55.0)
    true_path = truth[:, skeleton.ROOT] - truth[0, skeleton.ROOT]
    err = np.linalg.norm(path - true_path, axis=-1)
    assert err.max() < 0.12 * np.linalg.norm(true_path[-1]), (err.max(), true_path[-1])


@pytest.mark.parametrize("travel", [False, True])
def test_world_frame_recovered_from_a_tilted_camera(travel):
    """Known ground truth seen through a tilted, turned camera: up, facing and ground come back."""
    T = 90
    world = render.synthetic_motion("walk", T, 30.0).joints.astype(np.float64)
    if travel:  # walk a curve: the feet then span the ground plane
        a = np.linspace(0.0, np.pi, T)
        world += np.stack([1.5 * (1 - np.cos(a)), 0 * a, 1.5 * np.sin(a)], -1)[:, None]
    world[..., 0] -= world[0, skeleton.ROOT, 0]
    world[..., 2] -= world[0, skeleton.ROOT, 2]
    cam = render.Camera(320, 320, yaw=70.0, pitch=25.0, distance=5.0)
    cam_j = _camera_frame(world, cam)
    h = skeleton.height(world)
    got, info = camera_to_world(cam_j, 30.0, ankle_height=0.08 / h)
    assert info["up_source"] == ("ground plane" if travel else "body axis")
    assert abs(info["camera_tilt_deg"] - 25.0) < 3.0
    err = np.linalg.norm(got - world, axis=-1)
    assert err.mean() < 0.03 * h, err.mean()
    assert np.all(got[:, skeleton.NECK, 1] > got[:, skeleton.MID_HIP, 1])


def test_the_lifters_up_is_used_and_a_straight_path_is_levelled():
    """A given up direction (the lifter's up head) replaces the body axis; with it 3 degrees off, a
    straight 3 m walk would climb or sink by centimetres: the path is levelled, the body's tilt kept."""
    T = 90
    world = render.synthetic_motion("walk", T, 30.0).joints.astype(np.float64)
    world += np.stack([np.zeros(T), np.zeros(T), np.linspace(0.0, 3.0, T)], -1)[:, None]
    cam = render.Camera(320, 320, yaw=-40.0, pitch=10.0, distance=6.0)
    cam_j = _camera_frame(world, cam)
    pos, right, up, fwd = cam.basis()
    given = np.array([right[1], up[1], -fwd[1]]) + np.array([0.0, 0.0, 0.05])
    given /= np.linalg.norm(given)
    got, info = camera_to_world(cam_j, 30.0, up=given)
    assert info["up_source"] == "lifter"
    assert abs(info["camera_tilt_deg"] - np.degrees(np.arccos(given[1]))) < 1e-6
    low = got[:, list(ANKLES), 1].min(axis=1)
    root = got[:, skeleton.ROOT, [0, 2]]
    d = (root - root.mean(axis=0)) @ np.linalg.svd(root - root.mean(axis=0), full_matrices=False)[2][0]
    assert abs(np.polyfit(d, low, 1)[0]) < 1e-6  # the floor is flat along the path
    assert 2.5 < np.ptp(d) < 3.5


def test_level_path_takes_off_the_slope_only_when_the_path_is_long():
    T = 60
    world = render.synthetic_motion("walk", T, 30.0).joints.astype(np.float64)
    z = np.linspace(0.0, 2.5, T)
    sloped = world + np.stack([np.zeros(T), 0.1 * z, z], -1)[:, None]  # the floor rises 10 cm per metre
    flat = level_path(sloped)
    low = flat[:, list(ANKLES), 1].min(axis=1)
    assert abs(np.polyfit(flat[:, skeleton.ROOT, 2], low, 1)[0]) < 1e-3
    assert np.allclose(flat[..., [0, 2]], sloped[..., [0, 2]])  # only heights move, whole frames at a time
    offsets = (flat - sloped)[..., 1]
    assert np.allclose(offsets, offsets[:, :1])
    short = world + np.stack([np.zeros(T), 0.01 * np.linspace(0, 1, T), np.linspace(0.0, 0.1, T)], -1)[:, None]
    assert np.array_equal(level_path(short), short)


def test_estimate_up_starts_from_a_prior():
    stand = render.synthetic_motion("stand", 20, 30.0).joints.astype(np.float64)
    prior = np.array([0.1, 0.99, 0.0])
    up, source = estimate_up(stand, prior=prior)
    assert source == "lifter" and np.allclose(up, prior / np.linalg.norm(prior))


def test_root_motion_modes(planted_clip):
    j, _ = planted_clip(noise=0.0)
    j = j + np.linspace(0, 1, len(j))[:, None, None] * np.array([0.5, 0.1, 1.0])
    inplace = apply_root_motion_joints(j, "in-place")
    assert np.allclose(inplace[:, skeleton.ROOT][:, [0, 2]], 0.0)
    assert np.allclose(inplace[:, skeleton.ROOT, 1], j[:, skeleton.ROOT, 1])
    ground = apply_root_motion_joints(j, "ground", ankle_height=0.05)
    low = ground[:, list(ANKLES), 1].min(axis=1)
    assert np.allclose(low, 0.05 * skeleton.height(j))
    assert np.allclose(ground[..., [0, 2]], j[..., [0, 2]])
    assert np.array_equal(apply_root_motion_joints(j, "full"), j)


def test_an_unknown_root_motion_mode_is_refused(planted_clip):
    j, _ = planted_clip(noise=0.0)
    with pytest.raises(InputError, match="in-place"):
        apply_root_motion_joints(j, "sideways")


@pytest.mark.parametrize("turn", [-120.0, -30.0, 0.0, 45.0, 170.0])
def test_facing_yaw_turns_the_body_to_face_plus_z(turn):
    stand = render.synthetic_motion("stand", 20, 30.0).joints.astype(np.float64)  # faces +Z
    turned = stand @ rot_y(np.radians(turn)).T
    yaw = facing_yaw(turned, 15)
    assert np.allclose(turned @ rot_y(yaw).T, stand, atol=1e-6)


def test_up_from_the_body_axis_of_a_standing_figure():
    stand = render.synthetic_motion("stand", 20, 30.0).joints.astype(np.float64)
    up, source = estimate_up(stand)
    assert source == "body axis" and up[1] > 0.99


@pytest.mark.parametrize("name", list_rigs())
def test_a_rigs_ankle_height_is_a_small_share_of_its_height(name):
    rig = load_rig(name)
    assert 0.02 <= rig_ankle_height(rig) <= 0.12
    # the ankle above the floor the rig stands on at rest (y = 0), not above its lowest bone
    assert rig_ankle_height(rig) == pytest.approx(rig.rest_ankle_height() / rig.height)


def test_the_ground_goes_under_the_median_planted_ankle():
    """A walk whose planted ankles bob by a few centimetres: the 5th percentile of the lower ankle
    (camera_to_world's ground) is below most planted frames; with the contacts the median planted
    ankle stands at the ankle height, and the motion is only shifted vertically."""
    motion = render.synthetic_motion("walk", 90, 30.0)
    j = motion.joints.astype(np.float64)
    rng = np.random.default_rng(0)
    j += np.array([0.0, 1.0, 0.0]) * rng.normal(0.0, 0.03, size=(90, 1, 1))  # the whole body bobs 3 cm
    contacts = np.zeros((90, 2), dtype=bool)
    contacts[10:40, 0] = contacts[50:80, 1] = True
    out = ground_on_contacts(j, contacts, 0.05)
    planted = out[:, list(ANKLES), 1][contacts]
    assert np.median(planted) == pytest.approx(0.05 * skeleton.height(out), abs=1e-12)
    shift = out - j
    np.testing.assert_allclose(shift[..., [0, 2]], 0.0)
    np.testing.assert_allclose(shift[..., 1], shift[0, 0, 1])  # one constant
    # no foot planted: unchanged
    np.testing.assert_allclose(ground_on_contacts(j, np.zeros((90, 2), dtype=bool), 0.05), j)
