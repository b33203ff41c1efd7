"""The ONNX BlazePose backend: its pieces, and agreement with mediapipe 0.10.21 on real and rendered video.

Agreement is measured frame by frame on the same decoded frames, both backends in tracking mode:
landmark distances in pixels of the frame scaled to 720 lines (its shorter side 720 px), world
landmark distances in centimetres, medians over every landmark of every frame both found a person
in. The mediapipe tests skip where mediapipe 0.10.21 does not install (Python > 3.12).
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from conftest import require_module

from mocanet_anim import render
from mocanet_anim.pose import blazepose as bp
from mocanet_anim.pose.detect import PoseDetector
from mocanet_anim.pose.video import iter_frames, probe

VIDEOS = ["tfjs_pose_squats/pose_squats.mp4", "mmhuman3d_single_person/single_person_demo.mp4"]


# ---------------------------------------------------------------------------------------------
# pieces
# ---------------------------------------------------------------------------------------------


def test_anchors_match_mediapipe_layout():
    a = bp.ssd_anchors()
    assert a.shape == (bp.NUM_ANCHORS, 2)
    # stride 8: 28x28 cells x 2 anchors, then 14x14 x 2, then 7x7 x 6 (three stride-32 layers)
    assert np.allclose(a[0], [0.5 / 28, 0.5 / 28]) and np.allclose(a[1], a[0])
    assert np.allclose(a[2], [1.5 / 28, 0.5 / 28])
    assert np.allclose(a[1568], [0.5 / 14, 0.5 / 14])
    assert np.allclose(a[1568 + 392], [0.5 / 7, 0.5 / 7]) and np.allclose(a[1568 + 392 + 5], a[1568 + 392])
    assert np.allclose(a[-1], [6.5 / 7, 6.5 / 7])


def test_weighted_nms_merges_overlaps_and_keeps_the_best_score():
    boxes = np.array([[0.1, 0.1, 0.5, 0.5], [0.12, 0.1, 0.52, 0.5], [0.6, 0.6, 0.9, 0.9]])
    kps = np.stack([np.full((4, 2), 0.3), np.full((4, 2), 0.32), np.full((4, 2), 0.75)])
    det = bp.weighted_nms(bp.Detections(boxes, kps, np.array([0.9, 0.6, 0.7])), 0.3)
    assert len(det) == 2
    assert det.scores.tolist() == [0.9, 0.7]
    assert np.allclose(det.boxes[0, 0], (0.1 * 0.9 + 0.12 * 0.6) / 1.5)
    assert np.allclose(det.keypoints[0], (0.3 * 0.9 + 0.32 * 0.6) / 1.5)
    assert np.allclose(det.boxes[1], boxes[2])


def test_decode_detections_from_anchor_offsets():
    anchors = bp.ssd_anchors()
    raw = np.zeros((bp.NUM_ANCHORS, 12))
    raw[10, :4] = [22.4, -11.2, 44.8, 67.2]  # x, y offsets and w, h in 224-pixel units
    raw[10, 4:6] = [11.2, 0.0]
    logits = np.full(bp.NUM_ANCHORS, -10.0)
    logits[10] = 2.0
    det = bp.decode_detections(raw, logits, anchors, 0.5)
    assert len(det) == 1 and math.isclose(det.scores[0], 1 / (1 + math.exp(-2.0)))
    xc, yc = anchors[10] + [0.1, -0.05]
    assert np.allclose(det.boxes[0], [xc - 0.1, yc - 0.15, xc + 0.1, yc + 0.15])
    assert np.allclose(det.keypoints[0, 0], anchors[10] + [0.05, 0.0])


def test_rect_from_alignment_points_rotation_and_size():
    # hip centre below the scale point: upright person, rotation 0, box 2 x distance, x1.25
    r = bp.rect_from_alignment_points(np.array([0.5, 0.6]), np.array([0.5, 0.4]), (1000, 500), 1.25)
    assert math.isclose(r.rotation, 0.0, abs_tol=1e-12)
    assert math.isclose(r.width * 1000, 2 * 100 * 1.25) and math.isclose(r.height * 500, 2 * 100 * 1.25)
    # scale point to the right of the centre: the person lies along +x, rotation +90 degrees
    r = bp.rect_from_alignment_points(np.array([0.5, 0.5]), np.array([0.6, 0.5]), (1000, 1000), 1.0)
    assert math.isclose(r.rotation, math.pi / 2)


def test_numpy_warp_matches_opencv():
    import cv2  # noqa: PLC0415

    rng = np.random.default_rng(1)
    img = (rng.uniform(0, 255, (90, 120, 3))).astype(np.uint8)
    img = cv2.GaussianBlur(img, (7, 7), 2.0)
    roi = (60.0, 45.0, 70.0, 70.0, 0.4)
    a = bp.warp_crop(img, roi, 64, 64, zero_border=False).astype(float)
    b = bp._numpy_warp(img, bp.crop_matrix(roi, 64, 64), 64, 64, zero_border=False).astype(float)
    assert np.abs(a - b).mean() < 0.6 and np.abs(a - b).max() <= 3


def test_refine_from_heatmap_moves_to_the_peak():
    hm = np.full((64, 64, 39), -20.0, dtype=np.float32)
    hm[30, 20, 0] = 5.0  # a sharp peak for landmark 0 at column 20, row 30
    lm = np.zeros((39, 5))
    lm[:, :2] = 0.5
    lm[0, :2] = [21.5 / 64, 29.2 / 64]
    out = bp.refine_from_heatmap(lm, hm)
    assert np.allclose(out[0, :2], [20 / 64, 30 / 64], atol=1e-6)
    assert np.allclose(out[1:, :2], 0.5)  # no confident peak: unchanged


def test_one_euro_filter_first_value_passes_then_smooths():
    f = bp.OneEuroFilter(30.0, 1.0, 0.0, 1.0)
    assert f.apply(33_333_000, 1.0, np.array([1.0]))[0] == 1.0
    y = f.apply(66_666_000, 1.0, np.array([2.0]))[0]
    alpha = 1 / (1 + (1 / (2 * math.pi)) * 30.0003)
    assert 1.0 < y < 2.0 and math.isclose(y, 1.0 + alpha, rel_tol=1e-3)


# ---------------------------------------------------------------------------------------------
# the whole backend
# ---------------------------------------------------------------------------------------------


def _walk_frames(size=(1280, 720), frames=45):
    motion = render.synthetic_motion("walk", frames, 30.0, turn=40.0)
    cam = render.fit_camera(motion.joints, size[0], size[1], yaw=15.0)
    return list(render.render_frames(motion, cam))


@pytest.fixture(scope="module")
def rendered_frames():
    return _walk_frames()


def test_onnx_backend_same_output_types(rendered_frames):
    with PoseDetector(backend="onnx") as det:
        res = [det.process(f) for f in rendered_frames[:5]]
        world = det.world
    assert all(r is not None for r in res)
    pts, vis = res[-1]
    assert pts.shape == (33, 2) and pts.dtype == np.float64 and vis.shape == (33,)
    assert np.all((vis >= 0) & (vis <= 1))
    assert world is not None and world.shape == (33, 3) and world.dtype == np.float64
    h, w = rendered_frames[0].shape[:2]
    assert np.all((pts[:, 0] > -0.1 * w) & (pts[:, 0] < 1.1 * w))


def test_onnx_backend_nobody_in_a_blank_frame():
    with PoseDetector(backend="onnx") as det:
        assert det.process(np.zeros((240, 320, 3), dtype=np.uint8)) is None
        assert det.world is None


def test_batched_landmarks_equal_single(rendered_frames):
    nets = bp.Networks()
    img = rendered_frames[10]
    tracker = bp.BlazePose(networks=nets)
    res = tracker.process(img)
    assert res is not None
    roi2 = bp.Rect(res.roi.x_center + 0.01, res.roi.y_center, res.roi.width, res.roi.height, res.roi.rotation + 0.05)
    both = bp.landmarks_in_roi(nets, img, [res.roi, roi2])
    one = bp.landmarks_in_roi(nets, img, [roi2])
    assert np.allclose(both[1][0], one[0][0], atol=1e-4) and np.allclose(both[1][1], one[0][1], atol=1e-5)


def _pose_of(nets, image):
    res = bp.BlazePose(networks=nets).process(image)
    assert res is not None
    return res


def test_the_optimised_graphs_are_cached_and_give_the_same_pose(tmp_path, monkeypatch, rendered_frames):
    """The first start optimises both networks and keeps the result in ``<cache>/ort``; later starts
    load it (no optimisation) and pose every frame to the same bits. A damaged entry is made again;
    an unwritable cache folder only means optimising at every start."""
    monkeypatch.setenv("MOCANET_CACHE", str(tmp_path / "cache"))
    first = bp.Networks()
    entries = sorted((tmp_path / "cache" / "ort").glob("*.onnx"))
    assert [p.name.split("-")[0] for p in entries] == ["pose_detection", "pose_landmark_full"]
    stamps = [p.stat().st_mtime_ns for p in entries]
    again = bp.Networks()
    assert [p.stat().st_mtime_ns for p in entries] == stamps  # loaded, not written again
    assert again.detector.get_session_options().graph_optimization_level.name == "ORT_DISABLE_ALL"
    for img in rendered_frames[:3]:
        a, b = _pose_of(first, img), _pose_of(again, img)
        assert np.array_equal(a.landmarks, b.landmarks) and np.array_equal(a.world, b.world)
    entries[1].write_bytes(b"not a model")
    remade = bp.Networks()
    assert entries[1].stat().st_size > 1_000_000  # made again
    assert np.array_equal(_pose_of(remade, rendered_frames[0]).landmarks, _pose_of(first, rendered_frames[0]).landmarks)
    monkeypatch.setenv("MOCANET_CACHE", str(tmp_path / "a_file"))
    (tmp_path / "a_file").write_text("a file where the cache folder would be")
    plain = bp.Networks()
    assert np.array_equal(_pose_of(plain, rendered_frames[0]).landmarks, _pose_of(first, rendered_frames[0]).landmarks)


def test_onnx_backend_runs_without_mediapipe(tmp_path, rendered_frames):
    """In a process where ``import mediapipe`` fails, the ONNX backend still finds the person."""
    np.save(tmp_path / "f.npy", rendered_frames[0])
    code = f"""
import sys
sys.modules["mediapipe"] = None  # any import of mediapipe raises ImportError
import numpy as np
from mocanet_anim.pose.detect import PoseDetector
img = np.load({str(tmp_path / "f.npy")!r})
with PoseDetector(backend="onnx") as det:
    r = det.process(img)
assert r is not None and r[0].shape == (33, 2)
print("ok")
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr[-2000:]


def test_extract_with_either_backend(walk_clip):
    from mocanet_anim.errors import ConfigError
    from mocanet_anim.pose import ExtractOptions, extract_track

    tracks = {}
    for backend in ("onnx", "mediapipe"):
        if backend == "mediapipe":
            require_module("mediapipe")
        tracks[backend], report = extract_track(walk_clip.path, ExtractOptions(pose_backend=backend))
        assert report.frames_detected == report.frames == 40
    if len(tracks) == 2:
        d = np.linalg.norm(tracks["onnx"].keypoints - tracks["mediapipe"].keypoints, axis=-1)
        assert np.median(d) < 1.0, np.median(d)
    with pytest.raises(ConfigError, match="pose backend"):
        extract_track(walk_clip.path, ExtractOptions(pose_backend="tflite"))


def agreement(frames: list[np.ndarray]) -> dict[str, float]:
    """Both backends on the same frames: median px at 720 lines, median cm, detection agreement."""
    h, w = frames[0].shape[:2]
    s = 720.0 / min(w, h)
    px, cm, same = [], [], 0
    with PoseDetector(backend="mediapipe") as ref, PoseDetector(backend="onnx") as ours:
        for f in frames:
            a, b = ref.process(f), ours.process(f)
            same += (a is None) == (b is None)
            if a is None or b is None:
                continue
            px.append(np.linalg.norm(a[0] - b[0], axis=1) * s)
            cm.append(np.linalg.norm(ref.world - ours.world, axis=1) * 100.0)
    px_a, cm_a = np.concatenate(px), np.concatenate(cm)
    return {
        "frames": len(frames),
        "both": len(px),
        "same_detection": same / len(frames),
        "median_px": float(np.median(px_a)),
        "p95_px": float(np.percentile(px_a, 95)),
        "median_cm": float(np.median(cm_a)),
        "p95_cm": float(np.percentile(cm_a, 95)),
    }


def _check(stats: dict[str, float], label: str) -> None:
    print(f"\n{label}: " + ", ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in stats.items()))
    assert stats["same_detection"] >= 0.95, stats
    assert stats["both"] >= 0.9 * stats["frames"], stats
    assert stats["median_px"] <= 2.0, stats
    assert stats["median_cm"] <= 2.0, stats


@pytest.mark.shared
def test_same_roi_same_landmarks_as_mediapipe(shared_data):
    """Given the ROI mediapipe used, the ONNX networks + decoding give mediapipe's landmarks.

    MediaPipe's own graph is run with its internal ``pose_rect`` stream observed; that rectangle
    goes through our crop, networks and post-processing. This isolates the networks and the
    per-frame decoding (crop, sigmoid, heatmap refinement, projection) from the tracking loop,
    where tiny differences feed back.
    """
    require_module("mediapipe")
    from mediapipe.python.solution_base import SolutionBase
    from mediapipe.python.solutions import pose as mp_pose

    info = probe(shared_data / "video" / VIDEOS[0])
    frames = [f.image for f in iter_frames(info)][:30]
    h, w = frames[0].shape[:2]
    graph = SolutionBase(
        binary_graph_path=mp_pose._BINARYPB_FILE_PATH,
        side_inputs={
            "model_complexity": 1,
            "smooth_landmarks": False,
            "enable_segmentation": False,
            "smooth_segmentation": False,
            "use_prev_landmarks": True,
        },
        outputs=["pose_landmarks", "pose_world_landmarks", "pose_rect"],
    )
    nets = bp.Networks()
    px, cm = [], []
    try:
        for img in frames:
            r = graph.process({"image": img})
            if r.pose_landmarks is None:
                continue
            roi = bp.Rect(
                r.pose_rect.x_center, r.pose_rect.y_center, r.pose_rect.width, r.pose_rect.height, r.pose_rect.rotation
            )
            lm, world, _ = bp.landmarks_in_roi(nets, img, [roi])[0]
            ref = np.array([(p.x, p.y) for p in r.pose_landmarks.landmark])
            ref_w = np.array([(p.x, p.y, p.z) for p in r.pose_world_landmarks.landmark])
            px.append(np.linalg.norm((lm[:33, :2] - ref) * [w, h], axis=1))
            cm.append(np.linalg.norm(world - ref_w, axis=1) * 100)
    finally:
        graph.close()
    px_a, cm_a = np.concatenate(px), np.concatenate(cm)
    print(
        f"\nsame ROI: median {np.median(px_a):.4f} px, p99 {np.percentile(px_a, 99):.4f} px; world median {np.median(cm_a):.4f} cm"
    )
    assert len(px) >= 25
    assert np.median(px_a) < 0.05 and np.percentile(px_a, 99) < 1.0
    assert np.median(cm_a) < 0.05


@pytest.mark.shared
@pytest.mark.parametrize("rel", VIDEOS, ids=[v.split("/")[0] for v in VIDEOS])
def test_agrees_with_mediapipe_on_real_video(shared_data, rel):
    require_module("mediapipe")
    info = probe(shared_data / "video" / rel)
    frames = [f.image for f in iter_frames(info, max_side=1920)]
    _check(agreement(frames), rel)


def test_agrees_with_mediapipe_on_rendered_clip(rendered_frames):
    require_module("mediapipe")
    _check(agreement(rendered_frames), "rendered walk 1280x720")


@pytest.mark.shared
def test_landmark_smoothing_agrees_with_mediapipe(shared_data):
    """``smooth_landmarks=True`` (off in this project): MediaPipe's output filters, same result."""
    mp = require_module("mediapipe")
    frames = [f.image for f in iter_frames(probe(shared_data / "video" / VIDEOS[0]))]
    h, w = frames[0].shape[:2]
    pose = mp.solutions.pose.Pose(static_image_mode=False, model_complexity=1, smooth_landmarks=True)
    ours = bp.BlazePose(smooth_landmarks=True)
    px, cm, vis = [], [], []
    try:
        for f in frames:
            r, o = pose.process(f), ours.process(f)
            if r.pose_landmarks is None or o is None:
                continue
            a = np.array([(p.x, p.y, p.visibility) for p in r.pose_landmarks.landmark])
            aw = np.array([(p.x, p.y, p.z) for p in r.pose_world_landmarks.landmark])
            px.append(np.linalg.norm((a[:, :2] - o.landmarks[:, :2]) * [w, h], axis=1) * 720.0 / min(w, h))
            cm.append(np.linalg.norm(aw - o.world, axis=1) * 100.0)
            vis.append(np.abs(a[:, 2] - o.landmarks[:, 3]))
    finally:
        pose.close()
    print(f"\nsmoothed: median {np.median(px):.3f} px, {np.median(cm):.3f} cm, visibility {np.median(vis):.4f}")
    assert len(px) >= 60 and np.median(px) <= 2.0 and np.median(cm) <= 2.0 and np.median(vis) < 0.01
