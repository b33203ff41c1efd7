"""Cleaning steps on plain arrays: grid resampling, gaps, identity jumps, smoothing."""

from __future__ import annotations

import numpy as np
import pytest

from mocanet_anim import render, skeleton
from mocanet_anim.pose import clean


def _figure(frames: int = 30, shift: float = 0.0) -> np.ndarray:
    """A 2D figure (pixels) walking slowly to the right, ``(T, 15, 2)``."""
    motion = render.synthetic_motion("walk", frames, 30.0)
    cam = render.fit_camera(motion.joints, 320, 320)
    pts = render.project(motion, cam)
    return pts + np.array([shift, 0.0]) + np.linspace(0, 30, frames)[:, None, None] * np.array([1.0, 0.0])


def test_resample_identity_for_constant_frame_rate():
    pts = _figure(10)
    conf = np.ones((10, 15))
    det = np.ones(10, bool)
    p, c, d = clean.resample_to_grid(np.arange(10) / 30.0, pts, conf, det, 30.0)
    assert p.shape == (10, 15, 2) and np.array_equal(p, pts) and d.all()


def test_resample_fills_dropped_frames_by_time():
    pts = _figure(12)
    keep = np.array([0, 1, 2, 4, 5, 8, 9, 10, 11])  # frames 3, 6, 7 were never decoded
    p, c, d = clean.resample_to_grid(keep / 30.0, pts[keep], np.ones((len(keep), 15)), np.ones(len(keep), bool), 30.0)
    assert p.shape == (12, 15, 2) and d.all()
    # linear motion of the root: interpolated slots land on the true positions
    assert np.allclose(p[3, skeleton.MID_HIP], pts[3, skeleton.MID_HIP], atol=1.5)
    assert np.allclose(p[[0, 4, 11]], pts[[0, 4, 11]])


def test_fill_gaps_interpolates_and_zeroes_confidence():
    pts = _figure(20)
    det = np.ones(20, bool)
    det[5:9] = False
    det[18:] = False
    holes = pts.copy()
    holes[~det] = 0.0
    filled, conf, gaps = clean.fill_gaps(holes, np.ones((20, 15)), det)
    assert [(g.start, g.end) for g in gaps] == [(5, 8), (18, 19)]
    assert np.all(conf[5:9] == 0) and np.all(conf[18:] == 0) and np.all(conf[det] == 1)
    w = (6 - 4) / (9 - 4)
    assert np.allclose(filled[6], (1 - w) * pts[4] + w * pts[9])
    assert np.allclose(filled[19], pts[17])  # the end holds the last detected pose


def test_identity_jump_found_and_ordinary_motion_is_not():
    pts = _figure(30)
    det = np.ones(30, bool)
    assert clean.find_identity_jumps(pts, det, 30.0) == []
    other = pts.copy()
    other[15:] = (pts[15:] - pts[15, skeleton.MID_HIP]) * 0.5 + np.array([250.0, 200.0])  # smaller person elsewhere
    jumps = clean.find_identity_jumps(other, det, 30.0)
    assert [j.frame for j in jumps] == [15]
    assert jumps[0].displacement > 1.0 and jumps[0].size_ratio < 0.7


def test_identity_jump_same_place_different_size():
    pts = _figure(20)
    other = pts.copy()
    centre = pts[10:, skeleton.MID_HIP][:, None]
    other[10:] = centre + (pts[10:] - centre) * 0.4  # a child standing in front of the same spot
    jumps = clean.find_identity_jumps(other, np.ones(20, bool), 30.0)
    assert [j.frame for j in jumps] == [10]


def test_savgol_keeps_quadratics_and_reduces_noise():
    t = np.arange(40, dtype=float)
    quad = 0.05 * t**2 - 2 * t + 3
    assert np.allclose(clean.savgol(quad, 7, 2), quad)
    rng = np.random.default_rng(0)
    noisy = quad + rng.normal(0, 1.0, size=40)
    assert np.std(clean.savgol(noisy, 7, 2) - quad) < 0.75 * np.std(noisy - quad)


@pytest.mark.parametrize("fps, changed", [(30.0, True), (5.0, False)])
def test_smoothing_window_follows_fps(fps, changed):
    rng = np.random.default_rng(1)
    pts = _figure(30) + rng.normal(0, 2.0, size=(30, 15, 2))
    out = clean.savgol_smooth(pts, np.ones(30, bool), fps, window_s=0.15)
    assert (not np.allclose(out, pts)) is changed
    assert np.array_equal(clean.savgol_smooth(pts, np.ones(30, bool), fps, window_s=0.0), pts)


def _swap(pts: np.ndarray, frames, group: int) -> np.ndarray:
    out = np.array(pts, copy=True)
    for r, left in clean.SWAP_GROUPS[group]:
        out[frames, r], out[frames, left] = pts[frames, left], pts[frames, r]
    return out


@pytest.mark.parametrize("group", [0, 1])
def test_left_right_swaps_are_undone(group):
    pts = _figure(40)
    world = np.random.default_rng(0).normal(size=(40, 15, 3))
    both = np.concatenate((pts, world), axis=-1)
    bad = _swap(both, slice(12, 20), group)
    conf = np.tile(np.linspace(0.5, 1.0, 15), (40, 1))
    bad_conf = _swap(conf[..., None], slice(12, 20), group)[..., 0]
    fixed, cf, changed = clean.fix_left_right_swaps(bad, bad_conf, np.ones(40, bool), mirror_channel=4)
    assert list(np.flatnonzero(changed)) == list(range(12, 20))
    assert np.allclose(fixed[..., :4], both[..., :4]) and np.allclose(cf, conf)
    joints = [j for pair in clean.SWAP_GROUPS[group] for j in pair]
    assert np.allclose(fixed[12:20][:, joints, 4], -both[12:20][:, joints, 4])  # depth mirrored
    assert np.allclose(np.delete(fixed, joints, axis=1), np.delete(both, joints, axis=1))


def test_a_swap_to_the_end_and_undetected_frames():
    pts = _figure(40)
    det = np.ones(40, bool)
    det[5:8] = False  # zeros there, as the detector leaves them
    pts[5:8] = 0.0
    bad = _swap(_swap(pts, slice(30, 40), 0), slice(30, 40), 1)  # the whole body from frame 30 on
    fixed, _, changed = clean.fix_left_right_swaps(bad, np.ones((40, 15)), det)
    assert list(np.flatnonzero(changed)) == list(range(30, 40)) and np.allclose(fixed, pts)


@pytest.mark.parametrize("frames", [12, 45])
def test_a_real_turn_keeps_its_labels(frames):
    """A figure turning 180 degrees in 0.4 s or 1.5 s: its arms and legs cross over in 2D, continuously."""
    motion = render.synthetic_motion("walk", frames, 30.0, turn=180.0)
    cam = render.fit_camera(motion.joints, 320, 320)
    pts = render.project(motion, cam)
    fixed, _, changed = clean.fix_left_right_swaps(pts, np.ones((frames, 15)), np.ones(frames, bool))
    assert not changed.any() and np.array_equal(fixed, pts)
