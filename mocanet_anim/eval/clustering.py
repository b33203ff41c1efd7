"""K-Means and the clustering scores of the paper's Table 1 (scikit-learn).

Scores compare predicted cluster ids with true labels, both ``(N,)`` integer-like or string arrays:
ARI (adjusted Rand index, Hubert & Arabie), AMI (adjusted mutual information with the
arithmetic-mean normaliser, Vinh et al.), homogeneity, completeness and V-measure
(Rosenberg & Hirschberg, beta = 1). They are scikit-learn's ``adjusted_rand_score``,
``adjusted_mutual_info_score`` and ``homogeneity_completeness_v_measure``; K-Means is
``sklearn.cluster.KMeans`` (k-means++ seeding, Lloyd iterations, best of 10 seedings).
"""

from __future__ import annotations

import numpy as np
from sklearn import metrics  # type: ignore[import-untyped]
from sklearn.cluster import KMeans  # type: ignore[import-untyped]

#: Independent k-means++ seedings of :func:`kmeans`; the run with the lowest inertia is kept.
N_INIT = 10


def adjusted_rand_index(labels: np.ndarray, clusters: np.ndarray) -> float:
    """ARI: 1 for identical partitions (up to renaming), about 0 for random ones."""
    return float(metrics.adjusted_rand_score(labels, clusters))


def adjusted_mutual_info(labels: np.ndarray, clusters: np.ndarray) -> float:
    """AMI with the arithmetic-mean normaliser: ``(MI - E[MI]) / (mean(H_l, H_c) - E[MI])``."""
    return float(metrics.adjusted_mutual_info_score(labels, clusters, average_method="arithmetic"))


def homogeneity_completeness_v(labels: np.ndarray, clusters: np.ndarray) -> tuple[float, float, float]:
    """``(homogeneity, completeness, V-measure)``: each cluster holds one label; each label one cluster."""
    hom, com, v = metrics.homogeneity_completeness_v_measure(labels, clusters, beta=1.0)
    return float(hom), float(com), float(v)


def scores(labels: np.ndarray, clusters: np.ndarray) -> dict[str, float]:
    """All five scores of Table 1: ``ari``, ``ami``, ``homogeneity``, ``completeness``, ``v_measure``."""
    hom, com, v = homogeneity_completeness_v(labels, clusters)
    return {
        "ari": adjusted_rand_index(labels, clusters),
        "ami": adjusted_mutual_info(labels, clusters),
        "homogeneity": hom,
        "completeness": com,
        "v_measure": v,
    }


def kmeans(x: np.ndarray, k: int, iterations: int = 300, seed: int = 0) -> np.ndarray:
    """K-Means of ``(N, D)`` features -> ``(N,)`` cluster ids in ``[0, min(k, N))``; deterministic for a seed.

    ``sklearn.cluster.KMeans`` with k-means++ seeding, at most ``iterations`` Lloyd updates per
    seeding and the best (lowest inertia) of :data:`N_INIT` seedings drawn from ``seed``.
    """
    x = np.asarray(x, dtype=np.float64)
    km = KMeans(n_clusters=min(k, len(x)), max_iter=iterations, n_init=N_INIT, random_state=seed)
    return km.fit_predict(x).astype(np.int64)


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


def make_instances(motions, characters, views: int = 3, seed: int = 0, with_groups: bool = False):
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


def run_clustering(
    model, motions, characters, views: int = 3, seed: int = 0, iterations: int = 300
) -> dict[str, dict[str, float]]:
    """Scores of K-Means (K = min(64, number of labels)) on each representation."""
    x2d, labels = make_instances(motions, characters, views, seed)
    k = min(64, len(set(labels)))
    return {
        name: scores(np.array(labels), kmeans(feat, k, iterations, seed)) for name, feat in embed(model, x2d).items()
    }
