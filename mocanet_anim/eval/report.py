"""The Markdown report of the evaluation suites (``docs/RESULTS.md``), generated, never hand-edited.

Numbers are printed in the paper's units: MSE x 10^-2 and MPJPE x 10^-1 (both hip-aligned and
divided by the target's height), next to the paper's own figures (Mixamo, Table 2).
"""

from __future__ import annotations

from mocanet_anim.eval.retarget import GT_IK, LIFTER_IK, OURS, RetargetResult

#: The paper's Table 2 OVERALL row (Mixamo test characters): method -> (MSE x1e-2, MPJPE x1e-1).
PAPER_RETARGET_OVERALL: dict[str, tuple[float, float]] = {
    "3DGT+IK": (0.056, 0.316),
    "Ours": (0.891, 1.261),
    "Ours (wild)": (0.878, 1.253),
    "TransMoMo": (1.750, 1.888),
    "LCN+IK": (2.046, 1.899),
    "Pose2Mesh+IK": (2.552, 2.204),
    "VideoPose3D+IK": (5.329, 3.272),
}


#: The paper's Table 3 (ablations, Mixamo): column -> (MSE x1e-2, MPJPE x1e-1).
PAPER_ABLATION: dict[str, tuple[float, float]] = {
    "w/o adv": (1.579, 1.785),
    "w/o VC": (1.240, 1.602),
    "w/o SC": (1.599, 1.693),
    "T(3D)": (1.652, 1.776),
    "T(3D+DV)": (1.688, 1.743),
    "Ours (Full)": (0.891, 1.261),
}
#: This suite's row for each row of the paper's Table 2 that it reproduces.
PAPER_ROW_OF: dict[str, str] = {"3DGT+IK": GT_IK, "Ours": OURS, "VideoPose3D+IK": LIFTER_IK}
#: What each row of the retargeting table means.
ROW_NOTES: dict[str, str] = {
    GT_IK: "the source's ground-truth 3D fitted onto the target by the rig IK (lower bound)",
    LIFTER_IK: "supervised temporal-convolution 2D->3D lifter, then the same IK",
    OURS: "the given model, cross(x_a, x_b, x_a)",
}


def _cell(e: dict[str, float], metric: str) -> str:
    return f"{e[metric] * (1e2 if metric == 'mse' else 1e1):.3f}"


def _fmt(e: dict[str, float]) -> str:
    return f"{_cell(e, 'mse')} | {_cell(e, 'mpjpe')}"


def _table(res: RetargetResult, metric: str) -> list[str]:
    pairs = list(next(iter(res.pairs.values())))
    head = "| Method | " + " | ".join(f"{a} <-> {b}" for a, b in pairs) + " | **OVERALL** |"
    rows = [head, "|---|" + "---|" * (len(pairs) + 1)]
    for m in res.pairs:
        rows.append(
            f"| {m} | "
            + " | ".join(_cell(res.pairs[m][k], metric) for k in pairs)
            + f" | **{_cell(res.overall[m], metric)}** |"
        )
    return rows


def retarget_section(
    res: RetargetResult, provenance: list[str], characters: list[str] | None = None, notes: dict[str, str] | None = None
) -> str:
    """The retargeting section: per pair and overall for every row, then the paper's figures.

    Args:
        characters: one line per character (what it is), listed under the tables.
        notes: row name -> what the row is, for rows beyond :data:`ROW_NOTES` (ablations).
    """
    notes = {**ROW_NOTES, **(notes or {})}
    paper = [
        "| Method (paper) | paper MSE | paper MPJPE | this run: MSE | this run: MPJPE | this run's row |",
        "|---|---|---|---|---|---|",
    ]
    for m, (mse, mpjpe) in PAPER_RETARGET_OVERALL.items():
        mine = PAPER_ROW_OF.get(m)
        ours = _fmt(res.overall[mine]) if mine in res.overall else "not run | not run"
        paper.append(f"| {m} | {mse:.3f} | {mpjpe:.3f} | {ours} | {mine if mine in res.overall else '-'} |")
    lines = [
        "## Retargeting (paper Table 2 protocol)",
        "",
        "MSE x 10^-2 and MPJPE x 10^-1, hip-aligned, divided by the target's height (neck + spine + thigh + shin). "
        f"{len(res.motions)} test motions (one 64-frame window each, one random yaw per motion shared by all "
        f"characters); {len(res.characters)} characters; each pair pools both directions.",
        "",
        "Ground truth of A -> B: B's skeleton driven by A's joint rotations (each bone's rotation relative to "
        "its rest T-pose; B's own rest offsets), read back as canonical joints. The source is the motion on A "
        "the same way; the target structure is another test motion on B.",
        "",
        "MPJPE x 10^-1:",
        "",
        *_table(res, "mpjpe"),
        "",
        "MSE x 10^-2:",
        "",
        *_table(res, "mse"),
        "",
        "Rows:",
        "",
        *[f"- **{m}**: {notes.get(m, '')}" for m in res.pairs],
        "",
        *(["Characters:", "", *[f"- {c}" for c in characters], ""] if characters else []),
        "Next to the paper's OVERALL row (Mixamo, 4 test characters, 64 motions; not the same data):",
        "",
        *paper,
        "",
        *provenance,
        "",
    ]
    return "\n".join(lines)


def ablation_section(res: RetargetResult, rows: dict[str, str], budget: str, provenance: list[str]) -> str:
    """The ablation table (paper Table 3): this run's overall errors per ablation next to the paper's.

    Args:
        rows: paper column (``w/o adv``, ``w/o VC``, ``w/o SC``, ``Ours (Full)``) -> this run's row name.
        budget: the shared training budget, in words.
    """
    cols = [c for c in PAPER_ABLATION if c in rows]
    head = "| | " + " | ".join(cols) + " |"
    rule = "|---|" + "---|" * len(cols)
    lines = [
        "## Ablations (paper Table 3 protocol)",
        "",
        f"Each model trained with the same budget: {budget}. Overall retargeting errors on the pairs above; "
        "the shipped model is reported separately (the Ours row) when it was trained longer.",
        "",
        head,
        rule,
        "| this run: MSE x 10^-2 | " + " | ".join(_cell(res.overall[rows[c]], "mse") for c in cols) + " |",
        "| this run: MPJPE x 10^-1 | " + " | ".join(_cell(res.overall[rows[c]], "mpjpe") for c in cols) + " |",
        "| paper: MSE x 10^-2 | " + " | ".join(f"{PAPER_ABLATION[c][0]:.3f}" for c in cols) + " |",
        "| paper: MPJPE x 10^-1 | " + " | ".join(f"{PAPER_ABLATION[c][1]:.3f}" for c in cols) + " |",
        "",
        *provenance,
        "",
    ]
    return "\n".join(lines)


def document(sections: list[str], commands: list[str] | str, provenance: list[str] | None = None) -> str:
    """The whole report: the generated-file notice, the commands and provenance, then the sections."""
    commands = [commands] if isinstance(commands, str) else commands
    head = [
        "# Results",
        "",
        "Generated by `mocanet-anim evaluate`; do not edit by hand. Regenerate with:",
        "",
        *[f"    {c}" for c in commands],
        "",
        *(provenance or []),
        *([""] if provenance else []),
    ]
    return "\n".join(head + sections).rstrip() + "\n"


#: The paper's Table 1 (Mixamo test set): representation -> (ARI, AMI, homogeneity, completeness, V-measure).
PAPER_CLUSTERING: dict[str, tuple[float, ...]] = {
    "TransMoMo (motion code)": (0.241, 0.620, 0.657, 0.756, 0.703),
    "Canonical (ours)": (0.347, 0.707, 0.750, 0.808, 0.778),
}
_SCORES = ("ari", "ami", "homogeneity", "completeness", "v_measure")


def clustering_section(
    res: dict[str, dict[str, float]],
    n_instances: int,
    n_labels: int,
    views: int,
    provenance: list[str],
    figure: str | None = None,
    embedding: str = "",
) -> str:
    """The clustering section: this run's scores and the paper's Table 1."""
    head = ["| Representation | ARI | AMI | Homogeneity | Completeness | V-Measure |", "|---|---|---|---|---|---|"]
    ours = [f"| {name} | " + " | ".join(f"{s[k]:.3f}" for k in _SCORES) + " |" for name, s in res.items()]
    paper = [f"| {name} | " + " | ".join(f"{v:.3f}" for v in vals) + " |" for name, vals in PAPER_CLUSTERING.items()]
    return "\n".join(
        [
            "## Motion clustering (paper Table 1 protocol)",
            "",
            f"K-Means (K = min(64, {n_labels} labels), 300 iterations, best of 10 k-means++ seedings, scikit-learn) on {n_instances} "
            f"instances: each Bandai Namco test window on every character from {views} random yaws, scored "
            "against the content labels. Dual-canonical = G(E_m(x), s_cano) flattened; motion code = E_m(x) flattened.",
            "",
            *head,
            *ours,
            "",
            "The paper's Table 1 (Mixamo test set; not the same data):",
            "",
            *head,
            *paper,
            "",
            *([f"![Clustering embedding]({figure})", "", f"Embedding: {embedding}.", ""] if figure else []),
            *provenance,
            "",
        ]
    )


def retrieval_section(
    res: dict[str, dict[int, float]], n_instances: int, provenance: list[str], figure: str | None = None
) -> str:
    """The retrieval section: precision@1 and @5 of the content label per representation."""
    rows = [f"| {name} | {p[1]:.3f} | {p[5]:.3f} |" for name, p in res.items()]
    return "\n".join(
        [
            "## Motion retrieval",
            "",
            f"Library of {n_instances} 64-frame instances (the clustering instances). Euclidean nearest "
            "neighbours, the query's own clip excluded in every view and body; precision of the content label.",
            "",
            "| Representation | precision@1 | precision@5 |",
            "|---|---|---|",
            *rows,
            "",
            *([f"![Example queries]({figure})", ""] if figure else []),
            *provenance,
            "",
        ]
    )
