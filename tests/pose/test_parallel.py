"""Pose in worker processes over chunks of the video, and posing only at the rate the chain needs."""

from __future__ import annotations

import numpy as np
import pytest

from mocanet_anim import render, skeleton
from mocanet_anim.pose import ExtractOptions, extract_track
from mocanet_anim.pose import extract as pose_extract


@pytest.fixture(scope="module")
def long_walk(tmp_path_factory, kit):
    """A 5 s 320x320 30 fps walk (150 frames: two chunks of 75)."""
    motion = render.synthetic_motion("walk", 150, 30.0, turn=40.0)
    cam = render.fit_camera(motion.joints, 320, 320, yaw=20.0)
    return kit.render_clip(tmp_path_factory.mktemp("par") / "walk150.mp4", motion, cam)


def _height(track) -> float:
    return float(np.median(skeleton.height(track.keypoints * np.array([1.0, -1.0]))))


def test_two_workers_give_the_sequential_track(long_walk, kit, monkeypatch):
    seq, rep1 = extract_track(long_walk.path, ExtractOptions(workers=1))
    stitched = []
    real = pose_extract._pose_parallel
    monkeypatch.setattr(pose_extract, "_pose_parallel", lambda *a, **k: stitched.append(real(*a, **k)) or stitched[-1])
    par, rep2 = extract_track(long_walk.path, ExtractOptions(workers=2))
    assert stitched and stitched[0] is not None, "the chunks were not stitched (fell back to one pass)"
    assert par.num_frames == seq.num_frames == long_walk.truth.num_frames
    assert rep2.frames_detected == rep1.frames_detected == par.num_frames
    h = _height(long_walk.truth)
    err_seq = kit.median_error(seq, long_walk.truth).max() / h
    err_par = kit.median_error(par, long_walk.truth).max() / h
    assert err_par < 0.05 and err_par <= err_seq + 0.005, (err_seq, err_par)
    # within the sequential track's own noise: the error distribution against the truth is the same
    e_seq = np.linalg.norm(seq.keypoints - long_walk.truth.keypoints, axis=-1) / h
    e_par = np.linalg.norm(par.keypoints - long_walk.truth.keypoints, axis=-1) / h
    for q in (50, 90, 99):
        assert np.percentile(e_par, q) <= 1.25 * np.percentile(e_seq, q) + 0.005, q
    # and the second chunk's first frames (where its tracker started) are no worse than the rest
    seam = slice(par.num_frames // 2 - 3, par.num_frames // 2 + 3)
    assert e_par[seam].mean() <= 1.5 * e_seq.mean() + 0.005
    assert not rep2.gaps and not rep2.jumps


@pytest.mark.parametrize("workers", [2, 3, 4])
@pytest.mark.parametrize(("s0", "e0"), [(0.0, 4.0), (0.0, 60.0), (1.5, 11.0)])
def test_every_worker_decodes_the_same_span(workers, s0, e0):
    """Chunks after the first start SETTLE s early; their shares are shorter by as much, so the
    workers finish together, the chunks still cover the range and each overlaps the one before it."""
    from mocanet_anim.pose import chunks

    rate = 30.0
    seeks, ends = chunks.chunk_layout(s0, e0, workers, rate)
    spans = [e - s for s, e in zip(seeks, ends)]
    assert max(spans) - min(spans) <= 3.0 / rate, spans
    assert seeks[0] == s0 and ends[-1] == e0
    for i in range(1, workers):
        assert seeks[i] < ends[i - 1] - chunks.SETTLE + 0.5 / rate  # the settling frames overlap the previous chunk
        assert abs(seeks[i] * rate - round(seeks[i] * rate)) < 1e-6  # on the frame grid
    even = [(e0 - s0) / workers + (chunks.SETTLE if i else 0.0) for i in range(workers)]
    assert max(spans) < max(even)  # the last worker no longer poses SETTLE s more than the first


def test_short_clips_use_one_process(long_walk, monkeypatch):
    """Fewer frames than two chunks' worth: no worker is started."""
    calls = []
    monkeypatch.setattr(pose_extract, "_pose_parallel", lambda *a, **k: calls.append(a) or None)
    track, _ = extract_track(long_walk.path, ExtractOptions(workers=2, end=2.0))
    assert track.num_frames == 60 and not calls


def test_a_prefetch_is_collected_whether_workers_is_given_or_defaulted(long_walk, monkeypatch):
    """``workers=None`` means the usable cores: a prefetch made with it is the run an extraction
    asking for that number collects, and the other way round (no second set of workers)."""
    n = pose_extract.default_workers()
    if n < 2:
        pytest.skip("one usable core: a prefetch starts no worker")
    started = []
    real = pose_extract._start_workers
    monkeypatch.setattr(pose_extract, "_start_workers", lambda *a, **k: started.append(a) or real(*a, **k))
    for made, asked in ((None, n), (n, None)):
        started.clear()
        assert pose_extract.prefetch(long_walk.path, ExtractOptions(workers=made))
        track, _ = extract_track(long_walk.path, ExtractOptions(workers=asked))
        assert len(started) == 1 and pose_extract._PENDING == {}, (made, asked, len(started))
        assert track.num_frames == long_walk.truth.num_frames


def test_default_workers_are_the_usable_cores():
    import os

    assert pose_extract.default_workers() == len(os.sched_getaffinity(0))


def test_fast_video_posed_at_the_chain_rate(tmp_path, kit):
    """A 60 fps clip posed at 30 fps: half the frames through MediaPipe, the track still at 60 fps."""
    motion = render.synthetic_motion("walk", 120, 60.0)
    cam = render.fit_camera(motion.joints, 320, 320, yaw=20.0)
    clip = kit.render_clip(tmp_path / "walk60.mp4", motion, cam, fps=60.0)
    full, rep_full = extract_track(clip.path, ExtractOptions(workers=1))
    half, rep_half = extract_track(clip.path, ExtractOptions(workers=1, pose_fps=30.0))
    assert half.fps == full.fps == 60.0 and abs(half.num_frames - full.num_frames) <= 1
    assert rep_full.frames_decoded == 120 and 58 <= rep_half.frames_decoded <= 61
    n = min(half.num_frames, full.num_frames)
    h = _height(clip.truth)
    err_full = kit.median_error(full, clip.truth).max() / h
    half_n = type(half)(half.keypoints[:n], half.confidence[:n], half.fps, half.image_size)
    truth_n = type(half)(clip.truth.keypoints[:n], clip.truth.confidence[:n], half.fps, half.image_size)
    err_half = kit.median_error(half_n, truth_n).max() / h
    assert err_half < 0.05 and err_half <= err_full + 0.01, (err_full, err_half)
