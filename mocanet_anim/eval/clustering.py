"""K-Means and the clustering scores of the paper's Table 1, in numpy/scipy.

Scores compare predicted cluster ids with true labels, both ``(N,)`` integer-like arrays:
ARI (adjusted Rand index, Hubert & Arabie), AMI (adjusted mutual information with the
arithmetic-mean normaliser, Vinh et al.), homogeneity, completeness and V-measure
(Rosenberg & Hirschberg, beta = 1). Entropies use natural logarithms (the scores are ratios, so the
base does not matter).
"""

from __future__ import annotations

import numpy as np
from scipy.special import gammaln


def contingency(labels: np.ndarray, clusters: np.ndarray) -> np.ndarray:
    """``(n_labels, n_clusters)`` counts of each (label, cluster) combination."""
    _, a = np.unique(np.asarray(labels), return_inverse=True)
    _, b = np.unique(np.asarray(clusters), return_inverse=True)
    table = np.zeros((a.max() + 1, b.max() + 1), dtype=np.int64)
    np.add.at(table, (a, b), 1)
    return table


def _entropy(counts: np.ndarray) -> float:
    p = counts[counts > 0] / counts.sum()
    return float(-(p * np.log(p)).sum())


def _mutual_info(table: np.ndarray) -> float:
    n = table.sum()
    a, b = table.sum(1, keepdims=True), table.sum(0, keepdims=True)
    nz = table > 0
    return float((table[nz] / n * np.log(table[nz] * n / (a @ b)[nz])).sum())


def adjusted_rand_index(labels: np.ndarray, clusters: np.ndarray) -> float:
    """ARI: 1 for identical partitions (up to renaming), about 0 for random ones."""
    t = contingency(labels, clusters)
    comb = lambda x: (x * (x - 1) / 2.0).sum()  # noqa: E731
    sum_ij, sum_a, sum_b, pairs = comb(t), comb(t.sum(1)), comb(t.sum(0)), comb(np.array([t.sum()]))
    expected = sum_a * sum_b / pairs if pairs else 0.0
    top = 0.5 * (sum_a + sum_b) - expected
    return 1.0 if top == 0 else float((sum_ij - expected) / top)


def _expected_mutual_info(table: np.ndarray) -> float:
    """E[MI] under the hypergeometric model of random partitions with the same cluster sizes."""
    n = int(table.sum())
    a, b = table.sum(1).astype(np.int64), table.sum(0).astype(np.int64)
    emi = 0.0
    for ai in a:
        for bj in b:
            nij = np.arange(max(1, ai + bj - n), min(ai, bj) + 1)
            if nij.size == 0:
                continue
            logp = (gammaln(ai + 1) + gammaln(bj + 1) + gammaln(n - ai + 1) + gammaln(n - bj + 1) - gammaln(n + 1)
                    - gammaln(nij + 1) - gammaln(ai - nij + 1) - gammaln(bj - nij + 1) - gammaln(n - ai - bj + nij + 1))  # fmt: skip
            emi += float((nij / n * np.log(n * nij / (ai * bj)) * np.exp(logp)).sum())
    return emi


def adjusted_mutual_info(labels: np.ndarray, clusters: np.ndarray) -> float:
    """AMI with the arithmetic-mean normaliser: ``(MI - E[MI]) / (mean(H_l, H_c) - E[MI])``."""
    t = contingency(labels, clusters)
    if t.shape[0] == t.shape[1] == 1 or t.shape[0] == t.shape[1] == t.sum():
        return 1.0
    mi, emi = _mutual_info(t), _expected_mutual_info(t)
    denom = 0.5 * (_entropy(t.sum(1)) + _entropy(t.sum(0))) - emi
    return float((mi - emi) / denom) if denom > 1e-15 else 1.0


def homogeneity_completeness_v(labels: np.ndarray, clusters: np.ndarray) -> tuple[float, float, float]:
    """``(homogeneity, completeness, V-measure)``: each cluster holds one label; each label one cluster."""
    t = contingency(labels, clusters)
    h_l, h_c, mi = _entropy(t.sum(1)), _entropy(t.sum(0)), _mutual_info(t)
    hom = mi / h_l if h_l > 0 else 1.0
    com = mi / h_c if h_c > 0 else 1.0
    v = 2 * hom * com / (hom + com) if hom + com > 0 else 0.0
    return float(hom), float(com), float(v)


def scores(labels: np.ndarray, clusters: np.ndarray) -> dict[str, float]:
    """All five scores of Table 1: ``ari``, ``ami``, ``homogeneity``, ``completeness``, ``v_measure``."""
    hom, com, v = homogeneity_completeness_v(labels, clusters)
    return {"ari": adjusted_rand_index(labels, clusters), "ami": adjusted_mutual_info(labels, clusters),
            "homogeneity": hom, "completeness": com, "v_measure": v}  # fmt: skip


def kmeans(x: np.ndarray, k: int, iterations: int = 300, seed: int = 0) -> np.ndarray:
    """Lloyd's K-Means with k-means++ seeding; ``(N, D)`` -> ``(N,)`` cluster ids (deterministic for a seed).

    Runs ``iterations`` updates or until the assignment stops changing; an empty cluster is
    re-seeded at the point furthest from its centre.
    """
    x = np.asarray(x, dtype=np.float64)
    n = x.shape[0]
    k = min(k, n)
    rng = np.random.default_rng(seed)
    centres = [x[rng.integers(n)]]
    d2 = ((x - centres[0]) ** 2).sum(1)
    for _ in range(1, k):
        p = d2 / d2.sum() if d2.sum() > 0 else np.full(n, 1.0 / n)
        centres.append(x[rng.choice(n, p=p)])
        d2 = np.minimum(d2, ((x - centres[-1]) ** 2).sum(1))
    c = np.stack(centres)
    assign = np.full(n, -1)
    for _ in range(iterations):
        dist = (x**2).sum(1)[:, None] - 2 * x @ c.T + (c**2).sum(1)[None]
        new = dist.argmin(1)
        if np.array_equal(new, assign):
            break
        assign = new
        for j in range(k):
            members = x[assign == j]
            if len(members):
                c[j] = members.mean(0)
            else:
                far = dist[np.arange(n), assign].argmax()
                c[j] = x[far]
    return assign


# ------------------------------------------------------------------------------------ the suite

#: Representations compared by the suite (paper Table 1): the dual-canonical skeleton sequence
#: ``G(E_m(x), s_cano)`` and the raw motion code ``E_m(x)``, both flattened per instance.
REPRESENTATIONS = ("dual-canonical", "motion code")


def content_label(rel: str) -> str | None:
    """The Bandai Namco content of a file (``dataset-1_walk_happy_001.bvh`` -> ``walk``), else ``None``."""
    from pathlib import Path

    stem = Path(rel).stem
    if stem.startswith("dataset-") and stem.count("_") >= 3:
        return stem.split("_")[1]
    return None


def make_instances(motions, characters, views: int = 3, seed: int = 0,
                   with_groups: bool = False):  # fmt: skip
    """Every motion on every character from ``views`` random yaws: 2D ``(N, T, 15, 2)`` and labels.

    With ``with_groups`` a third item lists each instance's clip name.

    Args:
        motions: :class:`mocanet_anim.eval.retarget.Motion` windows of labelled (Bandai Namco) clips.
        characters: :class:`mocanet_anim.eval.retarget.Character` bodies; each motion is put on each
            of them as in the retargeting suite (:func:`mocanet_anim.eval.retarget.place`).
    """
    from mocanet_anim.eval import retarget

    rng = np.random.default_rng([seed, 17])
    xs, labels, groups = [], [], []
    for m in motions:
        label = content_label(m.name)
        if label is None:
            continue
        for c in characters:
            body = retarget.place(m, c)
            for yaw in rng.uniform(0.0, 2.0 * np.pi, size=views):
                xs.append((body @ retarget.yaw_camera(float(yaw)).T)[..., :2])
                labels.append(label)
                groups.append(m.name)
    if not xs:
        from mocanet_anim.errors import InputError

        raise InputError("the clustering suite needs Bandai Namco clips (content labels) in the test split")
    if with_groups:
        return np.stack(xs).astype(np.float32), labels, groups
    return np.stack(xs).astype(np.float32), labels


def embed(model, x2d: np.ndarray, batch: int = 256) -> dict[str, np.ndarray]:
    """The two representations of ``(N, T, 15, 2)`` inputs, each ``(N, D)`` float64."""
    import torch

    out: dict[str, list[np.ndarray]] = {r: [] for r in REPRESENTATIONS}
    model.eval()
    with torch.no_grad():
        for i in range(0, len(x2d), batch):
            x = model.joints_to_input(torch.from_numpy(x2d[i : i + batch]))
            out["dual-canonical"].append(model.dual_canonical(x).flatten(1).numpy())
            out["motion code"].append(model.encode_motion(x).flatten(1).numpy())
    return {k: np.concatenate(v).astype(np.float64) for k, v in out.items()}


def run_clustering(model, motions, characters, views: int = 3, seed: int = 0,
                   iterations: int = 300) -> dict[str, dict[str, float]]:  # fmt: skip
    """Scores of K-Means (K = min(64, number of labels)) on each representation."""
    x2d, labels = make_instances(motions, characters, views, seed)
    k = min(64, len(set(labels)))
    return {name: scores(np.array(labels), kmeans(feat, k, iterations, seed)) for name, feat in embed(model, x2d).items()}
