"""Acceptance: accuracy on clips rendered from real motion capture, and on real videos.

Rendered clips: several views, body proportions and motions; the extracted joints must lie within
5 % of the figure's height (median over frames, for every joint) of the true ones, and the figure
must be detected in every frame. Real videos: the squat clip against the BlazePose reference
keypoints stored beside it (median distance ≤ 3 % of the image height); the basketball clip tracked
in every frame with no identity jump.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from mocanet_anim import render, skeleton
from mocanet_anim.pose import ExtractOptions, extract_track
from mocanet_anim.pose.detect import landmarks_to_canonical

# (file under mocap/, start s, view yaw, pitch, camera kind, group scales: neck shoulders arms forearms spine pelvis thighs shins)
CASES = [
    ("bandai_namco/dataset-2/data/dataset-2_walk_normal_001.bvh", 0.5, 30.0, 5.0, "perspective", None),
    (
        "bandai_namco/dataset-2/data/dataset-2_raise-up-left-hand_masculine_001.bvh",
        0.5,
        20.0,
        10.0,
        "perspective",
        None,
    ),
    ("bandai_namco/dataset-1/data/dataset-1_punch_normal_001.bvh", 0.5, -20.0, 5.0, "orthographic", None),
    (
        "cmu/przestr_motion-capture/09/09_01.bvh",
        0.2,
        0.0,
        0.0,
        "orthographic",
        (1.2, 1.1, 0.85, 0.85, 1.15, 1.1, 0.9, 0.9),
    ),
    (
        "cmu/przestr_motion-capture/07/07_01.bvh",
        1.0,
        45.0,
        10.0,
        "perspective",
        (0.9, 1.0, 1.0, 1.0, 0.9, 1.0, 1.15, 1.15),
    ),
    ("cmu/przestr_motion-capture/13/13_11.bvh", 0.5, 30.0, 5.0, "perspective", None),
]


@pytest.mark.shared
@pytest.mark.parametrize("rel, start, yaw, pitch, kind, groups", CASES, ids=[c[0].split("/")[-1][:-4] for c in CASES])
def test_rendered_mocap_accuracy(shared_data, tmp_path, kit, rel, start, yaw, pitch, kind, groups):
    from mocanet_anim.mocap import load_mocap

    motion = load_mocap(shared_data / "mocap" / rel, fps=30.0, start=start, end=start + 40 / 30.0)
    joints = motion.joints
    if groups is not None:
        joints = skeleton.scale_limbs(joints, skeleton.group_scales_to_limb_scales(np.array(groups)))
    cam = render.fit_camera(joints, 320, 320, yaw=yaw, pitch=pitch, kind=kind)
    clip = kit.render_clip(tmp_path / "clip.mp4", joints, cam, fps=30.0)
    track, report = extract_track(clip.path)
    assert report.frames_detected == report.frames == len(joints), report
    assert report.jumps == [] and report.gaps == []
    height = skeleton.height(clip.truth.keypoints)
    err = kit.median_error(track, clip.truth) / height
    assert np.all(err <= 0.05), " ".join(f"{n}={e:.3f}" for n, e in zip(skeleton.JOINT_NAMES, err))
    # MediaPipe's own 3D landmarks travel with the track, in the camera's axes (x right, y down, z away)
    _pos, right, up, fwd = cam.basis()
    rel = joints - joints[:, skeleton.MID_HIP : skeleton.MID_HIP + 1]
    true_dirs = skeleton.limb_vectors(np.stack((rel @ right, -(rel @ up), rel @ fwd), axis=-1))
    lm = track.landmarks_3d
    assert lm.shape == (len(joints), 15, 3) and np.all(np.isfinite(lm))
    assert np.abs(lm[:, skeleton.MID_HIP]).max() < 0.05  # hip-centred
    limb = skeleton.limb_vectors(lm.astype(np.float64))
    cos = np.sum(limb * true_dirs, -1) / (np.linalg.norm(limb, axis=-1) * np.linalg.norm(true_dirs, axis=-1))
    angle = np.degrees(np.arccos(np.clip(cos, -1, 1)))
    assert np.median(angle) < 20.0, np.median(angle, axis=0).round(1)  # measured 9-12.5 degrees on these clips


@pytest.mark.shared
def test_real_squats_against_blazepose_reference(shared_data):
    folder = shared_data / "video" / "tfjs_pose_squats"
    ref = np.array(json.loads((folder / "pose_squats.full.json").read_text()))  # (65, 33, 3) pixels
    ref15, _ = landmarks_to_canonical(ref[..., :2], np.ones(ref.shape[:2]))
    track, report = extract_track(folder / "pose_squats.mp4")
    assert track.image_size == (720, 1280) and track.num_frames == len(ref) == 65
    assert report.frames_detected == 65 and report.jumps == []
    dist = np.linalg.norm(track.keypoints - ref15, axis=-1) / track.image_size[1]
    assert np.median(dist) <= 0.03
    assert np.all(np.median(dist, axis=0) <= 0.03), np.median(dist, axis=0).round(4)


@pytest.mark.shared
def test_real_basketball_tracked_in_every_frame(shared_data):
    path = shared_data / "video" / "mmhuman3d_single_person" / "single_person_demo.mp4"
    track, report = extract_track(path, ExtractOptions())
    assert track.image_size == (1080, 1920) and track.fps == pytest.approx(12.0)
    assert report.frames == report.frames_detected == 40
    assert report.jumps == [] and report.gaps == [] and not report.truncated
    assert np.all(track.confidence[:, [skeleton.NECK, skeleton.MID_HIP]] > 0.5)


def _wrong_labels(points: np.ndarray, truth: np.ndarray) -> int:
    """Frames x groups whose left/right joints are nearer the truth's other side than their own."""
    from mocanet_anim.pose import clean

    n = 0
    for group in clean.SWAP_GROUPS:
        a = [r for r, _ in group] + [left for _, left in group]
        b = [left for _, left in group] + [r for r, _ in group]
        own = np.linalg.norm(points[:, a] - truth[:, a], axis=-1).mean(-1)
        other = np.linalg.norm(points[:, a] - truth[:, b], axis=-1).mean(-1)
        n += int((other < 0.5 * own).sum())
    return n


@pytest.mark.shared
def test_left_right_swaps_undone_on_a_rendered_bow(shared_data, tmp_path):
    """A held-out bow seen from the front: MediaPipe takes the bowing figure for one seen from
    behind for a stretch of frames (arms and legs swapped); extraction relabels them."""
    from mocanet_anim.mocap import load_mocap

    motion = load_mocap(
        shared_data / "mocap/bandai_namco/dataset-1/data/dataset-1_bow_childish_001.bvh", fps=30.0, end=4.0
    )
    cam = render.fit_camera(motion.joints, 384, 384, yaw=20.0, pitch=8.0)
    clip = tmp_path / "bow.mp4"
    render.render_video(motion, clip, cam, 30.0)
    truth = render.project(motion, cam)
    plain, plain_report = extract_track(clip, ExtractOptions(fix_swaps=False))
    fixed, report = extract_track(clip)
    before, after = _wrong_labels(plain.keypoints, truth), _wrong_labels(fixed.keypoints, truth)
    assert plain_report.left_right_swaps == 0 and report.left_right_swaps > 0
    print(f"frames x groups with swapped labels: {before} -> {after}; relabelled frames {report.left_right_swaps}")
    assert after <= 0.6 * before, (before, after)
