"""The feet: contacts from ankle speed and height, planted feet held still, the two-bone knee re-solve."""

from __future__ import annotations

import numpy as np

from mocanet_anim import render, skeleton
from mocanet_anim.motion._common import LEGS
from mocanet_anim.motion.feet import detect_contacts, lock_feet, two_bone
from mocanet_anim.motion.quality import foot_skate_cm


def test_contacts_found_and_planted_feet_held_still(planted_clip):
    j, lift = planted_clip()
    c = detect_contacts(j, 30.0)
    assert c[:, 0].mean() > 0.9  # the right foot never moves
    assert not c[25:35, 1].any() and c[:15, 1].all() and c[45:, 1].all()
    locked = lock_feet(j, c, 30.0)
    r = locked[:, skeleton.R_ANKLE]
    assert np.abs(np.diff(r[c[:, 0]], axis=0)).max() < 1e-9  # held at one point
    assert np.abs(np.diff(j[:, skeleton.R_ANKLE], axis=0)).max() > 0.005  # it was jittering before
    # leg lengths kept by the knee re-solve
    for hip, knee, ankle in LEGS:
        for a, b in ((hip, knee), (knee, ankle)):
            before = np.linalg.norm(j[:, a] - j[:, b], axis=-1)
            after = np.linalg.norm(locked[:, a] - locked[:, b], axis=-1)
            assert np.allclose(before, after, atol=1e-6)
    # the swing is left free (it only follows the body where the pelvis was lowered to reach a target)
    sw = slice(25, 35)
    moved = locked[sw, skeleton.L_ANKLE] - j[sw, skeleton.L_ANKLE]
    hip_moved = locked[sw, skeleton.MID_HIP] - j[sw, skeleton.MID_HIP]
    assert np.abs(moved - hip_moved).max() < 1e-9 and np.abs(hip_moved).max() < 0.02
    assert foot_skate_cm(locked, c) < 1e-6 < foot_skate_cm(j, c)


def test_contacts_shorter_than_min_frames_are_dropped(planted_clip):
    j, _ = planted_clip(noise=0.0)
    j[:, skeleton.L_ANKLE, 1] += 1.0  # the left foot never low enough
    j[10:12, skeleton.L_ANKLE, 1] -= 1.0  # ... but for two frames
    c = detect_contacts(j, 30.0, min_frames=3)
    assert not c[:, 1].any() and c[:, 0].all()


def test_two_bone_reaches_a_target_in_reach_and_keeps_both_lengths():
    hip = np.array([[0.0, 1.0, 0.0]] * 3)
    knee = np.array([[0.0, 0.55, 0.05]] * 3)
    ankle = np.array([[0.0, 0.1, 0.0]] * 3)
    target = np.array([[0.1, 0.2, 0.1], [0.0, 0.4, 0.2], [0.0, -1.0, 0.0]])  # the last is out of reach
    new_knee, new_ankle = two_bone(hip, knee, ankle, target)
    l1, l2 = np.linalg.norm(knee - hip, axis=-1), np.linalg.norm(ankle - knee, axis=-1)
    assert np.allclose(np.linalg.norm(new_knee - hip, axis=-1), l1)
    assert np.allclose(np.linalg.norm(new_ankle - new_knee, axis=-1), l2, atol=1e-5)
    assert np.allclose(new_ankle[:2], target[:2])
    assert new_ankle[2, 1] > target[2, 1] and np.allclose(new_ankle[2, [0, 2]], 0.0)  # short of it, on the line
    normal = np.cross(knee - hip, target - hip)  # the knee stays in the plane of the leg and the target
    assert np.allclose(np.sum((new_knee - hip) * normal, axis=-1), 0.0, atol=1e-9)


def test_without_contacts_the_feet_are_left_alone(planted_clip):
    j, _ = planted_clip()
    assert np.array_equal(lock_feet(j, np.zeros((len(j), 2), bool), 30.0), j)


def test_with_a_floor_every_planted_ankle_stands_at_its_height(planted_clip):
    j, _ = planted_clip()
    j[40:, skeleton.L_ANKLE, 1] += 0.03  # the second step lands 3 cm higher (noise of a lifted pose)
    c = detect_contacts(j, 30.0)
    assert c[:15, 1].all() and c[45:, 1].all()
    floor = 0.08
    locked = lock_feet(j, c, 30.0, floor=floor)
    for k, (_, _, ankle) in enumerate(LEGS):
        np.testing.assert_allclose(locked[c[:, k], ankle, 1], floor, atol=1e-9)  # none above, none below
        # held still horizontally where the contact's own mean put it
        assert np.abs(np.diff(locked[c[:, k], ankle][:, [0, 2]], axis=0)).max() < 0.3
    free = lock_feet(j, c, 30.0)
    assert np.abs(free[45:, skeleton.L_ANKLE, 1] - floor).min() > 0.01  # without it, the step stays lifted
    np.testing.assert_allclose(free[c[:, 1], skeleton.L_ANKLE][:, [0, 2]], locked[c[:, 1], skeleton.L_ANKLE][:, [0, 2]])


def test_a_contact_begins_under_speed_and_lasts_until_release():
    """With ``release``, a contact starts only once the ankle is slower than ``speed`` and lasts while
    it stays slower than ``release``: the wobble of an estimated planted foot no longer cuts it."""
    T, fps = 60, 30.0
    j = np.repeat(render.synthetic_motion("walk", 1, fps).joints[:1].astype(np.float64), T, axis=0)
    j[:, skeleton.L_ANKLE, 1] += 0.5  # the left foot stays up
    speed = np.full(T, 0.8)  # the body glides: fast, then 0.35 (between the two), 0.1, 0.35, fast
    speed[10:20], speed[20:35], speed[35:45] = 0.35, 0.1, 0.35
    j[..., 0] += np.concatenate(([0.0], np.cumsum(speed[1:] * skeleton.height(j) / fps)))[:, None]
    plain = detect_contacts(j, fps, speed=0.3)
    held = detect_contacts(j, fps, speed=0.3, release=0.45)
    on = np.flatnonzero(plain[:, 0])
    assert 19 <= on[0] <= 21 and 33 <= on[-1] <= 35  # only while under 0.3
    on = np.flatnonzero(held[:, 0])
    assert on[0] == np.flatnonzero(plain[:, 0])[0]  # it begins as before, not at 0.35 ...
    assert 43 <= on[-1] <= 45 and held[on[0] : on[-1] + 1, 0].all()  # ... and ends once past 0.45
    assert not held[:, 1].any()
    assert np.array_equal(detect_contacts(j, fps, speed=0.3, release=0.3), plain)  # no higher: one threshold
