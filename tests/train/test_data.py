"""Training data: limb scaling, cameras, batches, splits, pose tracks, validation protocol."""

from __future__ import annotations

import warnings

import _mocap_skeletons as odd
import numpy as np
import pytest

from _helpers import mocap_clip
from mocanet_anim import skeleton
from mocanet_anim.errors import InputError
from mocanet_anim.train import data as tdata
from mocanet_anim.train import evaluate
from mocanet_anim.train.config import TrainConfig
from mocanet_anim.types import PoseTrack2D


def _clip(seed: int, T: int = 80) -> tdata.Clip:
    return mocap_clip(seed, T, knee_forward=0.0)


def test_limb_scaling_keeps_the_root_and_scales_each_limb_by_its_factor():
    rng = np.random.default_rng(0)
    scales = tdata.random_limb_scales(rng, 16, 0.5, 2.0)
    assert scales.shape == (16, 14)
    assert (scales >= 0.25 - 1e-9).all() and (scales <= 4.0 + 1e-9).all()
    for left, right in ((1, 4), (2, 5), (3, 6), (8, 11), (9, 12), (10, 13)):  # symmetric groups share a factor
        assert np.allclose(scales[:, left], scales[:, right])
    x2d = np.stack([_clip(i).joints[:64, :, :2] for i in range(16)]).astype(np.float64)
    out = skeleton.scale_limbs(x2d, scales[:, None, :])
    assert np.allclose(out[..., skeleton.ROOT, :], x2d[..., skeleton.ROOT, :])
    assert np.allclose(skeleton.limb_vectors(out), scales[:, None, :, None] * skeleton.limb_vectors(x2d))


def test_batches_are_a_pure_function_of_seed_and_step():
    cfg = TrainConfig(seq_len=64)
    src = tdata.BatchSource([_clip(0), _clip(1)], cfg, seed=5)
    a, b, c = src.batch(3, 8), src.batch(3, 8), src.batch(4, 8)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert not np.array_equal(a["x2d"], c["x2d"])
    assert a["x2d"].shape == (8, 64, 15, 2) and a["x3d"].shape == (8, 64, 15, 3)
    assert np.array_equal(a["x2d"], a["x3d"][..., :2])  # orthographic: x, y of the camera frame
    assert not np.allclose(a["x2d"], a["x2d_s"])


@pytest.mark.parametrize("speed", [(1.0, 1.0), (0.8, 1.25)])
def test_sampling_by_clip_draws_every_take_as_often(speed):
    """``sample_by = "clip"``: a short take is drawn as often as a long one (by window start, in
    proportion to its starts); ``sample_by = "window"`` is the default and draws as before."""
    import dataclasses

    short = _clip(0, T=70)  # 7 window starts
    long_ = _clip(1, T=1063)  # 1,000 window starts, 100 m away in x: its windows are told apart
    long_ = dataclasses.replace(long_, joints=long_.joints + np.array([100.0, 0.0, 0.0], dtype=long_.joints.dtype))
    for by_clip, want in ((False, 7 / 1007), (True, 0.5)):
        w = tdata.WindowSampler([short, long_], 64, by_clip=by_clip).windows(np.random.default_rng(3), 4000, speed)
        got = float(np.mean(w[:, 0, 0, 0] < 50.0))
        assert abs(got - want) < 0.03, (by_clip, got, want)
    a = tdata.BatchSource([short, long_], TrainConfig(seq_len=64), seed=5).batch(2, 8)
    b = tdata.BatchSource([short, long_], TrainConfig(seq_len=64, sample_by="window"), seed=5).batch(2, 8)
    c = tdata.BatchSource([short, long_], TrainConfig(seq_len=64, sample_by="clip"), seed=5).batch(2, 8)
    assert all(np.array_equal(a[k], b[k]) for k in a) and not np.array_equal(a["x3d"], c["x3d"])


def test_cameras_cover_the_full_circle_with_small_pitch():
    rng = np.random.default_rng(0)
    R = tdata.random_cameras(rng, 2000, pitch_deg=20.0, roll_deg=5.0)
    assert np.allclose(R @ R.transpose(0, 2, 1), np.eye(3), atol=1e-9)
    forward = R @ np.array([0.0, 0.0, 1.0])  # the body's +Z in camera coordinates
    yaw = np.degrees(np.arctan2(forward[:, 0], forward[:, 2]))
    assert yaw.min() < -170 and yaw.max() > 170
    up = R @ np.array([0.0, 1.0, 0.0])
    assert np.degrees(np.arccos(np.clip(up[:, 1], -1, 1))).max() < 21.0


def test_mirror_swaps_sides_and_flips_x():
    j = _clip(0).joints[:2]
    m = tdata.mirror(j)
    assert np.allclose(m[:, skeleton.L_WRIST, 0], -j[:, skeleton.R_WRIST, 0])
    assert np.allclose(tdata.mirror(m), j)


def test_split_keeps_whole_groups_and_round_trips(tmp_path):
    frames = {f"cmu/przestr_motion-capture/{s:02d}/{s:02d}_{c:02d}.bvh": 300 for s in range(1, 11) for c in range(3)}
    frames.update(
        {f"bandai_namco/dataset-1/data/dataset-1_walk_{st}_00{t}.bvh": 100 for st in "abcdefghij" for t in (1, 2)}
    )
    split = tdata.make_split(frames, 0.1, 0.1)
    assert split == tdata.make_split(dict(reversed(list(frames.items()))), 0.1, 0.1)  # order-independent
    where = {rel: name for name, files in split["files"].items() for rel in files}
    for rel in frames:
        assert split["groups"][tdata.split_group(rel)] == where[rel]
    for name in ("test", "val"):
        assert any(f.startswith("cmu/") for f in split["files"][name])
        assert any(f.startswith("bandai") for f in split["files"][name])
    assert tdata.split_group("bandai_namco/dataset-1/data/dataset-1_walk_a_002.bvh") == "bandai-dataset-1-walk-a"
    assert tdata.split_group("cmu/aclstm/salsa/01.bvh") == "cmu-60"
    # one performer per folder directly under the data folder: whole folders are held out
    flat = tdata.make_split({f"person{p}/clip{c}.npz": 100 for p in range(10) for c in range(2)}, 0.1, 0.1)
    assert len(flat["files"]["test"]) == 2 and len(flat["files"]["val"]) == 2
    tdata.write_split(tmp_path / "split.json", split)
    assert tdata.read_split(tmp_path / "split.json") == split
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(InputError, match="not a mocanet-anim split"):
        tdata.read_split(tmp_path / "bad.json")


def test_pose_tracks_become_metre_sized_y_up_sequences(tmp_path):
    j = _clip(3, T=90).joints
    px = np.stack((400 + 200 * j[..., 0], 900 - 200 * j[..., 1]), axis=-1).astype(np.float32)  # pixels, y down
    track = PoseTrack2D(
        keypoints=px, confidence=np.ones(px.shape[:2], np.float32), fps=60.0, image_size=np.array([800, 1000])
    )
    track.save(tmp_path / "t.npz")
    (tmp_path / "broken.npz").write_bytes(b"not a zip")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        clips = tdata.load_track_clips([str(tmp_path)], fps=30.0, min_frames=32)
    assert any("broken.npz" in str(w.message) for w in caught)
    (clip,) = clips
    assert clip.joints.shape == (45, 15, 2)  # 90 frames at 60 fps -> 45 at 30 fps
    assert skeleton.height(clip.joints) == pytest.approx(tdata.REFERENCE_HEIGHT, rel=1e-4)
    assert clip.joints[0, skeleton.NOSE, 1] > clip.joints[0, skeleton.L_ANKLE, 1]  # y up
    src = tdata.BatchSource(clips, TrainConfig(seq_len=32), seed=0)
    b = src.batch(0, 4)
    assert b["x2d"].shape == (4, 32, 15, 2) and b["x3d"].shape[0] == 0


def test_validation_pairs_and_baselines():
    cfg = TrainConfig()
    pairs = evaluate.make_pairs([_clip(0, 100), _clip(1, 100)], cfg, 6)
    assert pairs.src2d.shape == (6, 64, 15, 2) and pairs.gt3d.shape == (6, 64, 15, 3)
    perfect = evaluate.retarget_errors(pairs.gt3d, pairs.gt3d, pairs.height)
    assert perfect == {"mpjpe": 0.0, "mse": 0.0}
    base = evaluate.baseline_errors(pairs)
    assert base["copy_mpjpe"] > 0.01  # other proportions
    assert base["copy_ik_mpjpe"] < base["copy_mpjpe"]  # the IK copy fixes the proportions (exact for rigid limbs)
    shifted = pairs.gt3d + np.array([1.0, 2.0, 3.0])  # hip alignment removes a translation
    assert evaluate.retarget_errors(shifted, pairs.gt3d, pairs.height)["mpjpe"] < 1e-9


def test_a_folder_with_odd_skeletons_loads_and_unmappable_files_are_skipped(
    tmp_path, bvh_writer, odd_names, unmappable_bvh
):
    from mocanet_anim.formats.bvh import read_bvh  # noqa: PLC0415
    from mocanet_anim.mocap import load_mocap  # noqa: PLC0415

    bvh_writer(tmp_path / "plain.bvh", 60, seed=1)
    bvh_writer(tmp_path / "odd.bvh", 60, seed=1, names=odd_names)
    zup = odd.turned(read_bvh(tmp_path / "odd.bvh"), odd.Y_TO_Z)
    odd.write(zup, tmp_path / "zup.bvh")
    unmappable_bvh(tmp_path / "stick.bvh")
    with pytest.warns(UserWarning, match=r"skipped .*stick\.bvh \(unmappable\)"):
        clips = tdata.load_mocap_clips([str(tmp_path)], 30.0, 8)
    by_name = {c.name: c.joints for c in clips}
    assert sorted(by_name) == ["odd.bvh", "plain.bvh", "zup.bvh"]
    assert load_mocap(tmp_path / "plain.bvh").meta["profile"] == "mixamo"
    assert load_mocap(tmp_path / "zup.bvh").meta["up_axis"] == "+Z"
    body = [j for j in range(skeleton.NUM_JOINTS) if j != skeleton.NOSE]
    for name in ("odd.bvh", "zup.bvh"):  # the same motion as the named file, whatever the names and up axis
        np.testing.assert_allclose(by_name[name][:, body], by_name["plain.bvh"][:, body], atol=1e-4)
