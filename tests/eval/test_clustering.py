"""K-Means and the clustering scores (scikit-learn) wired up, checked against hand-computed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mocanet_anim.eval import clustering as cl

LABELS = [0, 0, 0, 1, 1, 1]
PRED = [0, 0, 1, 1, 2, 2]


def test_identical_partitions_score_one_whatever_the_names():
    s = cl.scores(LABELS, [7, 7, 7, 3, 3, 3])
    assert s == pytest.approx({"ari": 1.0, "ami": 1.0, "homogeneity": 1.0, "completeness": 1.0, "v_measure": 1.0})


def test_hand_computed_case():
    # contingency [[2, 1, 0], [0, 1, 2]]: pair sums 2, rows 6, columns 3, of 15 pairs
    expected = 6 * 3 / 15
    assert cl.adjusted_rand_index(LABELS, PRED) == pytest.approx((2 - expected) / (0.5 * (6 + 3) - expected))
    # MI = (2/3) ln 2; H(labels) = ln 2; H(clusters) = ln 3
    mi = 2 / 3 * math.log(2)
    hom, com, v = cl.homogeneity_completeness_v(LABELS, PRED)
    assert hom == pytest.approx(2 / 3)
    assert com == pytest.approx(mi / math.log(3))
    assert v == pytest.approx(2 * hom * com / (hom + com))
    # E[MI]: each of the 6 cells has n_ij = 2 with probability C(3,2)/C(6,2) = 0.2, contributing (2/6) ln 2
    emi = 6 * 0.2 * (2 / 6) * math.log(2)
    assert cl.adjusted_mutual_info(LABELS, PRED) == pytest.approx(
        (mi - emi) / (0.5 * (math.log(2) + math.log(3)) - emi)
    )


def test_one_cluster_for_everything_is_complete_not_homogeneous():
    hom, com, v = cl.homogeneity_completeness_v(LABELS, [0] * 6)
    assert hom == pytest.approx(0.0) and com == pytest.approx(1.0) and v == pytest.approx(0.0)
    assert cl.adjusted_rand_index(LABELS, [0] * 6) == pytest.approx(0.0)


def test_string_labels_and_a_worse_than_chance_partition():
    # contingency [[1, 1], [1, 0]] (rows a, b; columns x, y): no pair shares a cell, row pairs 1,
    # column pairs 1, of 3 pairs: expected 1/3, so ARI = (0 - 1/3) / (0.5 * (1 + 1) - 1/3) = -1/2
    labels, clusters = ["a", "b", "a"], ["x", "x", "y"]
    assert cl.adjusted_rand_index(labels, clusters) == pytest.approx(-0.5)
    # H(labels) = H(clusters) = ln 3 - (2/3) ln 2; MI = ln 3 - (4/3) ln 2
    h = math.log(3) - 2 / 3 * math.log(2)
    mi = math.log(3) - 4 / 3 * math.log(2)
    assert cl.homogeneity_completeness_v(labels, clusters) == pytest.approx((mi / h, mi / h, mi / h))


def test_kmeans_separates_blobs_and_is_deterministic():
    rng = np.random.default_rng(0)
    centres = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10]], dtype=float)
    truth = np.repeat(np.arange(4), 25)
    x = centres[truth] + rng.normal(scale=0.5, size=(100, 3))
    ids = cl.kmeans(x, 4, seed=1)
    assert ids.shape == (100,) and ids.dtype == np.int64 and set(ids) == {0, 1, 2, 3}
    assert cl.adjusted_rand_index(truth, ids) == pytest.approx(1.0)
    np.testing.assert_array_equal(ids, cl.kmeans(x, 4, seed=1))
    assert len(set(cl.kmeans(x, 10, seed=0))) == 10


def test_kmeans_asks_for_no_more_clusters_than_points():
    x = np.array([[0.0, 0.0], [5.0, 0.0], [0.0, 5.0]])
    ids = cl.kmeans(x, 64, iterations=300, seed=0)  # K = 64 on three instances: one cluster each
    assert sorted(ids) == [0, 1, 2]


def test_content_label():
    assert cl.content_label("bandai_namco/dataset-1/data/dataset-1_walk-back_angry_001.bvh") == "walk-back"
    assert cl.content_label("cmu/przestr_motion-capture/06/06_01.bvh") is None


def test_precision_at_k_hand_computed():
    from mocanet_anim.eval.retrieval import precision_at_k

    # 1-D features; clips a, b share label 0 and sit together; clip c (label 1) is far away
    feat = np.array([[0.0], [0.1], [1.0], [1.1], [10.0], [10.1]])
    labels = np.array([0, 0, 0, 0, 1, 1])
    groups = np.array(["a", "a", "b", "b", "c", "c"])
    p = precision_at_k(feat, labels, groups, ks=(1, 3))
    # own clip excluded: a/b queries find the other clip (hit); c queries find b's nearest (miss)
    assert p[1] == pytest.approx(4 / 6)
    # k = 3 for a query of a: b, b, then c -> 2/3; c queries: b, b, a -> 0
    assert p[3] == pytest.approx((4 * (2 / 3) + 0 + 0) / 6)
