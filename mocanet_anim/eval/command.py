"""``mocanet-anim evaluate``: regenerate the evaluation tables into a Markdown report."""

from __future__ import annotations

import shlex
from pathlib import Path

import click
import numpy as np

from mocanet_anim.errors import ConfigError

SUITES = ("retarget", "clustering", "retrieval", "all")
#: Suites this version computes; the others are listed in the report as not generated.
AVAILABLE = ("retarget", "clustering", "retrieval")
#: Random yaws per (window, character) in the clustering suite.
VIEWS = 3
DEFAULT_DATA = Path("..") / "shared" / "data" / "mocap"


@click.command("evaluate")
@click.option("--suite", default="all", show_default=True, help="retarget, clustering, retrieval or all.")
@click.option("--model", "model_path", type=click.Path(path_type=Path), default=None,
              help="A .safetensors model (the 'Ours' row); without it only the baselines are computed.")
@click.option("--data", type=click.Path(path_type=Path), default=DEFAULT_DATA, show_default=True,
              help="The mocap folder the split's paths are relative to.")
@click.option("--split", type=click.Path(path_type=Path), default=None,
              help="A split file; the built-in split of the default model when omitted.")
@click.option("--variants", type=click.IntRange(0, 16), default=2, show_default=True,
              help="Limb-scaled variants added to the real performers.")
@click.option("--max-clips", type=click.IntRange(1), default=None, help="Use at most this many test clips.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the yaws and the variants.")
@click.option("-o", "--output", type=click.Path(path_type=Path), required=True, help="The Markdown report to write.")
def evaluate_command(suite: str, model_path: Path | None, data: Path, split: Path | None, variants: int,
                     max_clips: int | None, seed: int, output: Path) -> None:  # fmt: skip
    """Compute the evaluation suites on the test split and write a Markdown report."""
    from mocanet_anim._fsutil import check_output_path, write_text_atomic
    from mocanet_anim.eval import report, retarget

    if suite not in SUITES:
        raise ConfigError(f"unknown suite '{suite}': choose one of {', '.join(SUITES)}")
    if suite != "all" and suite not in AVAILABLE:
        raise ConfigError(f"suite '{suite}' is not available in this version yet: use --suite retarget or all")
    if suite in ("clustering", "retrieval") and model_path is None:
        raise ConfigError(f"the {suite} suite needs a model: pass --model PATH")
    check_output_path(output)
    model = None
    provenance = [f"- seed: {seed}; data: `{data}`; split: `{split or 'built-in'}`; variants: {variants}"]
    if model_path is not None:
        from mocanet_anim.model import load_model

        model = load_model(model_path)
        provenance.append(f"- model: `{model_path.name}` sha256 `{retarget.file_sha256(model_path)}`")
    else:
        provenance.append("- model: none given (--model), so the 'Ours' row is not run")
    clips = retarget.load_test_clips(data, split, max_clips=max_clips)
    motions = retarget.make_motions(clips, seed=seed)
    characters = retarget.make_characters(clips, variants, seed)
    sections = []
    if suite in ("retarget", "all"):
        res = retarget.run_retarget(motions, characters, model)
        sections.append(report.retarget_section(res, provenance))
        for m, e in res.overall.items():
            click.echo(f"retarget {m}: MSE {e['mse'] * 1e2:.3f}e-2  MPJPE {e['mpjpe'] * 1e1:.3f}e-1")
    if suite in ("clustering", "all") and model is not None:
        from mocanet_anim.eval import clustering

        x2d, labels = clustering.make_instances(motions, characters, VIEWS, seed)
        scores = clustering.run_clustering(model, motions, characters, VIEWS, seed)
        sections.append(report.clustering_section(scores, len(x2d), len(set(labels)), VIEWS, provenance))
        for name, s in scores.items():
            click.echo(f"clustering {name}: ARI {s['ari']:.3f}  AMI {s['ami']:.3f}  V {s['v_measure']:.3f}")
    if suite in ("retrieval", "all") and model is not None:
        from mocanet_anim.eval import clustering, retrieval

        x2d, labels, groups = clustering.make_instances(motions, characters, VIEWS, seed, with_groups=True)
        prec = {name: retrieval.precision_at_k(f, np.array(labels), np.array(groups))
                for name, f in clustering.embed(model, x2d).items()}  # fmt: skip
        sections.append(report.retrieval_section(prec, len(x2d), provenance))
        for name, p in prec.items():
            click.echo(f"retrieval {name}: P@1 {p[1]:.3f}  P@5 {p[5]:.3f}")
    if suite == "all" and model is None:
        sections.append("## Clustering and retrieval\n\nNot run: they need a model (--model).\n")
    args = ["--suite", suite] + (["--model", str(model_path)] if model_path else []) + ["--data", str(data)]
    args += (["--split", str(split)] if split else []) + ["--variants", str(variants)]
    args += (["--max-clips", str(max_clips)] if max_clips else []) + ["--seed", str(seed), "-o", str(output)]
    command = "mocanet-anim evaluate " + " ".join(shlex.quote(a) for a in args)
    write_text_atomic(output, report.document(sections, command))
    click.echo(f"wrote {output}")
