"""Motion retrieval: nearest neighbours in a representation, precision@k of the content label.

A library of ``N`` instances (each test window on every character from several yaws, see
:func:`mocanet_anim.eval.clustering.make_instances`) is searched by Euclidean distance. For a
query, instances of its own clip are excluded (whatever their view and body), so a hit is another
clip of the same content.
"""

from __future__ import annotations

import numpy as np


def precision_at_k(
    feat: np.ndarray, labels: np.ndarray, groups: np.ndarray, ks: tuple[int, ...] = (1, 5)
) -> dict[int, float]:
    """Mean share of the ``k`` nearest neighbours that carry the query's label.

    Args:
        feat: ``(N, D)`` features.
        labels: ``(N,)`` content labels.
        groups: ``(N,)`` clip ids; neighbours of the query's own clip are never returned.

    Returns:
        ``{k: precision}``; queries with fewer than ``k`` candidates use the candidates they have.
    """
    feat = np.asarray(feat, dtype=np.float64)
    labels, groups = np.asarray(labels), np.asarray(groups)
    sq = (feat**2).sum(1)
    dist = sq[:, None] - 2 * feat @ feat.T + sq[None]
    dist[groups[:, None] == groups[None]] = np.inf
    order = np.argsort(dist, axis=1, kind="stable")
    out = {}
    for k in ks:
        hits = []
        for i in range(len(feat)):
            cand = [j for j in order[i, :k] if np.isfinite(dist[i, j])]
            if cand:
                hits.append(np.mean(labels[cand] == labels[i]))
        out[k] = float(np.mean(hits)) if hits else float("nan")
    return out
