"""The retargeting suite: protocol pieces on hand-made inputs, and the suite on real test clips."""

from __future__ import annotations

import math

import numpy as np
import pytest

from _helpers import stick_rest_pose
from mocanet_anim import skeleton
from mocanet_anim.eval import retarget
from mocanet_anim.train import data as tdata
from mocanet_anim.train import evaluate as tevaluate


def rest_pose() -> np.ndarray:
    """A (15, 3) upright body facing +Z, built from the limb table."""
    return stick_rest_pose()


def clip(name: str, group: str, T: int = 64, seed: int = 0) -> tdata.Clip:
    rng = np.random.default_rng(seed)
    base = rest_pose()
    wiggle = 0.02 * np.sin(np.linspace(0, 2 * math.pi, T))[:, None, None] * rng.normal(size=(1, 15, 3))
    return tdata.Clip(name, base[None] + wiggle, group)


def test_metrics_zero_for_identical_and_hand_computed():
    gt = np.tile(rest_pose(), (1, 4, 1, 1))
    h = np.array([2.0])
    assert tevaluate.retarget_errors(gt, gt, h) == {"mpjpe": 0.0, "mse": 0.0}
    # a translation of the whole body is removed by hip alignment
    assert tevaluate.retarget_errors(gt + 5.0, gt, h)["mpjpe"] == pytest.approx(0.0, abs=1e-12)
    # one joint off by 0.3 m along x: MPJPE = 0.3 / 15 / h, MSE = 0.09 / 45 / h^2
    pred = gt.copy()
    pred[..., skeleton.L_WRIST, 0] += 0.3
    e = tevaluate.retarget_errors(pred, gt, h)
    assert e["mpjpe"] == pytest.approx(0.3 / 15 / 2.0)
    assert e["mse"] == pytest.approx(0.09 / 45 / 4.0)


def test_on_character_sets_lengths_and_keeps_directions():
    j = clip("a", "g").joints
    limbs = skeleton.limb_lengths(j).mean(0) * np.linspace(0.7, 1.4, 14)
    out = retarget.on_character(j, limbs)
    np.testing.assert_allclose(skeleton.limb_lengths(out), np.broadcast_to(limbs, (64, 14)), rtol=1e-9)
    v0, v1 = skeleton.limb_vectors(j), skeleton.limb_vectors(out)
    cos = (v0 * v1).sum(-1) / np.linalg.norm(v0, axis=-1) / np.linalg.norm(v1, axis=-1)
    np.testing.assert_allclose(cos, 1.0, atol=1e-12)
    np.testing.assert_allclose(out[:, skeleton.ROOT], j[:, skeleton.ROOT])
    # the target height is neck + spine + thigh + shin of the character
    assert skeleton.height(out) == pytest.approx(limbs[[0, 7]].sum() + (limbs[[9, 12]].mean() + limbs[[10, 13]].mean()))


def test_one_yaw_per_motion_shared_by_all_characters():
    clips = [clip("a", "p1", seed=0), clip("b", "p2", seed=1), clip("c", "p2", seed=2)]
    motions = retarget.make_motions(clips, seed=3)
    assert len({m.yaw for m in motions}) == 3
    chars = retarget.make_characters(clips, n_variants=1, seed=0)
    assert [c.name for c in chars] == ["p1", "p2", "variant-1 (p1)"]
    p_ab = retarget.pair_data(motions, chars[0], chars[1])
    p_cb = retarget.pair_data(motions, chars[2], chars[1])
    # the same motion on B, in the same camera, whatever the source character
    np.testing.assert_allclose(p_ab.gt3d, p_cb.gt3d)
    for i, m in enumerate(motions):
        R = retarget.yaw_camera(m.yaw)
        np.testing.assert_allclose(p_ab.src3d[i], retarget.on_character(m.joints, chars[0].limbs) @ R.T)
        np.testing.assert_allclose(p_ab.src2d[i], p_ab.src3d[i][..., :2], atol=1e-6)
    # deterministic for a seed, different for another
    assert [m.yaw for m in retarget.make_motions(clips, seed=3)] == [m.yaw for m in motions]
    assert [m.yaw for m in retarget.make_motions(clips, seed=4)] != [m.yaw for m in motions]


def test_fallback_without_bvh_and_pairs_are_unordered():
    # hand-made clips carry no skeleton: motions are limb-scaled onto the characters, and the
    # limb-length IK of the fallback is exact there
    clips = [clip("a", "p1", seed=0), clip("b", "p2", seed=1)]
    chars = retarget.make_characters(clips, 1)
    assert all(c.body is None for c in chars)
    res = retarget.run_retarget(retarget.make_motions(clips), chars)
    assert len(res.pairs["3DGT+IK"]) == 3  # 3 characters -> 3 unordered pairs
    assert res.overall["3DGT+IK"]["mpjpe"] < 1e-9


def test_pairs_pool_both_directions_and_overall_is_the_mean_of_pairs():
    clips = [clip("a", "p1", seed=0), clip("b", "p2", seed=1)]
    motions, chars = retarget.make_motions(clips), retarget.make_characters(clips, 1)

    def copy_source(x2d):  # a "lifter" that returns the source's own 3D: error = the body difference
        return table[x2d.tobytes()]

    table = {}
    for a in chars:
        for b in chars:
            if a is not b:
                p = retarget.pair_data(motions, a, b)
                table[p.src2d.tobytes()] = p.src3d
    res = retarget.run_retarget(motions, chars, lifter=lambda x: copy_source(x))
    rows = res.pairs[retarget.LIFTER_IK]
    # the fallback IK sets each limb to the target's length: exact whatever the source body
    assert max(e["mpjpe"] for e in rows.values()) < 1e-9
    by_hand = {}
    for ia, a in enumerate(chars):
        for ib, b in enumerate(chars):
            if ia < ib:
                ab = tevaluate.retarget_errors(*_copy(motions, a, b))
                ba = tevaluate.retarget_errors(*_copy(motions, b, a))
                by_hand[(a.name, b.name)] = {k: (ab[k] + ba[k]) / 2 for k in ab}
    res2 = retarget.run_retarget(motions, chars, lifter=lambda x: np.zeros(x.shape[:-1] + (3,)))
    assert res2.pairs[retarget.LIFTER_IK].keys() == by_hand.keys()
    for key, e in by_hand.items():
        assert res2.pairs[retarget.LIFTER_IK][key] == pytest.approx(e)
    overall = res2.overall[retarget.LIFTER_IK]
    assert overall["mpjpe"] == pytest.approx(np.mean([e["mpjpe"] for e in by_hand.values()]))


def _copy(motions, a, b):
    """The zero lifter's prediction through the fallback IK, the ground truth and heights of A -> B."""
    p = retarget.pair_data(motions, a, b)
    pred = tevaluate.ik_copy(np.zeros_like(p.src3d), p.gt3d)
    return pred, p.gt3d, p.height


def test_performer_groups():
    assert retarget.performer("cmu/przestr_motion-capture/06/06_01.bvh") == "cmu-06"
    assert retarget.performer("bandai_namco/dataset-2/data/dataset-2_walk_happy_001.bvh") == "bandai-dataset-2"


def test_test_split_clips_only(shared_data):
    clips = retarget.load_test_clips(shared_data / "mocap", max_clips=3)
    test = set(tdata.read_split(tdata.BUILTIN_SPLIT)["files"]["test"])
    assert len(clips) == 3 and all(c.name in test for c in clips)
    assert all(c.joints.shape[0] >= retarget.SEQ_LEN and c.joints.shape[1:] == (15, 3) for c in clips)
