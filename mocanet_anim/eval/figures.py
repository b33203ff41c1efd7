"""PNG figures of the report: the clustering embedding and example retrieval queries (matplotlib, Agg).

The paper maps the canonicalized test sequences to 2D with t-SNE; so does the clustering figure
(scikit-learn's ``TSNE``, PCA initialisation, seeded, so the same inputs give the same map). With
fewer than :data:`TSNE_MIN_POINTS` instances t-SNE is not run and the figure falls back to a
deterministic PCA to 2D (principal axes of the centred features, each axis's sign fixed so that its
largest loading is positive); the figure's title names the method used. Files are written
atomically; the same inputs give the same bytes.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from mocanet_anim import skeleton

#: Stick-figure bones: the canonical limbs.
_BONES = skeleton.LIMBS


def pca_2d(feat: np.ndarray) -> np.ndarray:
    """``(N, D)`` -> ``(N, 2)``: projection on the two principal axes, signs fixed (deterministic)."""
    x = np.asarray(feat, dtype=np.float64)
    x = x - x.mean(axis=0, keepdims=True)
    _, _, vt = np.linalg.svd(x, full_matrices=False)
    axes = vt[:2]
    flip = np.sign(axes[np.arange(len(axes)), np.abs(axes).argmax(axis=1)])
    out = x @ (axes * flip[:, None]).T
    return out if out.shape[1] == 2 else np.pad(out, ((0, 0), (0, 2 - out.shape[1])))


#: Fewest instances t-SNE is run on (its perplexity, ``(n - 1) / 3``, must stay above 1).
TSNE_MIN_POINTS = 5


def tsne_perplexity(n: int) -> float:
    """The t-SNE perplexity for ``n`` instances: the usual 30, lowered to ``(n - 1) / 3`` for small sets."""
    return min(30.0, (n - 1) / 3.0)


def embed_2d(feat: np.ndarray, seed: int = 0) -> tuple[np.ndarray, str]:
    """``(N, D)`` -> ``(N, 2)`` embedding and its method's name: t-SNE, or PCA below :data:`TSNE_MIN_POINTS`."""
    x = np.asarray(feat, dtype=np.float64)
    n = len(x)
    if n < TSNE_MIN_POINTS:
        return pca_2d(x), f"PCA (2 principal axes; t-SNE needs at least {TSNE_MIN_POINTS} instances)"
    from sklearn.manifold import TSNE  # type: ignore[import-untyped]

    perplexity = tsne_perplexity(n)
    tsne = TSNE(n_components=2, perplexity=perplexity, init="pca", random_state=seed)
    return tsne.fit_transform(x), f"t-SNE (scikit-learn; perplexity {perplexity:.3g}, PCA initialisation, seed {seed})"


def _save(fig, path: str | os.PathLike[str]) -> Path:
    from mocanet_anim._fsutil import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100, metadata={"Software": None})
    return Path(path)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def clustering_figure(
    path: str | os.PathLike[str], feats: dict[str, np.ndarray], labels: list[str], seed: int = 0
) -> str:
    """One panel per representation, instances coloured by content label; returns the embedding's name."""
    plt = _pyplot()
    names = sorted(set(labels))
    colour = {n: plt.get_cmap("tab20")(i % 20) for i, n in enumerate(names)}
    fig, axes = plt.subplots(1, len(feats), figsize=(6 * len(feats), 5.5), squeeze=False)
    method = ""
    for ax, (rep, f) in zip(axes[0], feats.items()):
        xy, method = embed_2d(f, seed)
        for n in names:
            sel = np.array([lab == n for lab in labels])
            ax.scatter(xy[sel, 0], xy[sel, 1], s=10, color=colour[n], label=n)
        ax.set_title(rep)
        ax.set_xticks([])
        ax.set_yticks([])
    axes[0][-1].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5), markerscale=1.5)
    fig.suptitle(f"Test instances by content label, embedded by {method}")
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return method


def _stick(ax, pose2d: np.ndarray, colour: str, alpha: float = 1.0) -> None:
    p = pose2d - pose2d[skeleton.ROOT]
    for a, b in _BONES:
        ax.plot([p[a, 0], p[b, 0]], [p[a, 1], p[b, 1]], color=colour, lw=1.5, alpha=alpha)
    ax.set_aspect("equal")
    ax.set_xlim(-1.0, 1.0)
    ax.set_ylim(-1.0, 1.0)
    ax.set_xticks([])
    ax.set_yticks([])


def retrieval_figure(
    path: str | os.PathLike[str],
    x2d: np.ndarray,
    feat: np.ndarray,
    labels: list[str],
    groups: list[str],
    n_queries: int = 4,
    k: int = 3,
    seed: int = 0,
) -> None:
    """Example queries (rows): the query's 2D input, then its ``k`` nearest neighbours from other clips.

    Each panel draws three frames of the window (start, middle, end; faint to strong); a neighbour's
    title says its content label and whether it matches the query's.
    """
    plt = _pyplot()
    feat = np.asarray(feat, dtype=np.float64)
    labels_a, groups_a = np.asarray(labels), np.asarray(groups)
    rng = np.random.default_rng([seed, 29])
    queries = rng.choice(len(feat), size=min(n_queries, len(feat)), replace=False)
    fig, axes = plt.subplots(len(queries), k + 1, figsize=(2.2 * (k + 1), 2.4 * len(queries)), squeeze=False)
    t = x2d.shape[1]
    frames = (0, t // 2, t - 1)
    for row, q in zip(axes, queries):
        d = ((feat - feat[q]) ** 2).sum(axis=1)
        d[groups_a == groups_a[q]] = np.inf
        order = [i for i in np.argsort(d, kind="stable")[:k] if np.isfinite(d[i])]
        for col, i in enumerate([q] + order):
            ax = row[col]
            for f, alpha in zip(frames, (0.25, 0.55, 1.0)):
                colour = "black" if col == 0 else ("tab:green" if labels_a[i] == labels_a[q] else "tab:red")
                _stick(ax, x2d[i, f], colour, alpha)
            ax.set_title(("query: " if col == 0 else f"#{col}: ") + str(labels_a[i]), fontsize=8)
        for ax in row[len(order) + 1 :]:
            ax.axis("off")
    fig.suptitle(
        "Retrieval in dual-canonical space: query (black), neighbours from other clips\n"
        "(green: same content label, red: another)",
        fontsize=9,
    )
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
