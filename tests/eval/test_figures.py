"""The report's PNG figures: t-SNE embedding, PCA fallback by hand, deterministic files."""

from __future__ import annotations

import numpy as np
import pytest

from mocanet_anim.eval import figures


def test_pca_hand_computed():
    # points on a line along (1, 1, 0) plus a small spread along z, uncorrelated with it:
    # the first axis is the line, the second z
    t = np.array([-2.0, -1.0, 0.0, 1.0, 2.0])
    z = 0.1 * np.array([1.0, -2.0, 0.0, 2.0, -1.0])
    x = np.stack([t, t, z], axis=1) + 3.0
    xy = figures.pca_2d(x)
    np.testing.assert_allclose(xy[:, 0], t * np.sqrt(2), atol=1e-12)
    np.testing.assert_allclose(xy[:, 1], z, atol=1e-12)  # signs fixed: each axis's largest loading positive
    np.testing.assert_array_equal(figures.pca_2d(x), xy)


def test_embedding_is_a_seeded_tsne():
    x = np.random.default_rng(0).normal(size=(12, 5))
    xy, method = figures.embed_2d(x, seed=3)
    assert xy.shape == (12, 2) and np.isfinite(xy).all()
    assert method.startswith("t-SNE") and "perplexity 3.67" in method  # (12 - 1) / 3, below the usual 30
    again, _ = figures.embed_2d(x, seed=3)
    np.testing.assert_array_equal(again, xy)
    assert figures.tsne_perplexity(400) == 30.0


def test_too_few_instances_fall_back_to_labelled_pca():
    x = np.random.default_rng(0).normal(size=(4, 5))
    xy, method = figures.embed_2d(x)
    assert method.startswith("PCA") and "t-SNE needs at least 5" in method
    np.testing.assert_array_equal(xy, figures.pca_2d(x))


@pytest.mark.parametrize("kind", ["clustering", "retrieval"])
def test_pngs_are_written_and_deterministic(tmp_path, kind):
    rng = np.random.default_rng(1)
    labels = ["walk", "bow", "run"] * 6
    groups = [f"clip{i // 2}" for i in range(18)]
    feat = rng.normal(size=(18, 8))
    x2d = rng.normal(scale=0.2, size=(18, 16, 15, 2))
    paths = [tmp_path / f"a_{kind}.png", tmp_path / f"b_{kind}.png"]
    for p in paths:
        if kind == "clustering":
            method = figures.clustering_figure(p, {"dual-canonical": feat, "motion code": feat[:, ::-1]}, labels)
            assert method.startswith("t-SNE")
        else:
            figures.retrieval_figure(p, x2d, feat, labels, groups, n_queries=3, k=2)
    data = [p.read_bytes() for p in paths]
    assert data[0][:8] == b"\x89PNG\r\n\x1a\n" and data[0] == data[1]
    assert sorted(q.name for q in tmp_path.iterdir()) == sorted(p.name for p in paths)  # no temporary files left
