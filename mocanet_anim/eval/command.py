"""``mocanet-anim evaluate``: regenerate the evaluation tables into a Markdown report.

Rows and where they come from:

* ``3DGT+IK`` (always): ground-truth 3D through the rig IK.
* ``VideoPose3D-style lifter + IK`` (``--lifter PATH``): the supervised lifter read from PATH, or
  trained on the split's training clips and saved there when PATH does not exist yet.
* ``Ours`` (``--model PATH``), with clustering and retrieval.
* Ablations (``--ablations RUN,RUN,...``): run folders of ``mocanet-anim train`` (their
  ``model.safetensors`` and ``config.toml``), e.g. the four of ``benchmarks/train_ablations.sh``;
  they must share one budget (steps, seed, data, split), which labels their rows.

Figures (``--figures``, on by default) are written beside the report as
``<report stem>_clustering.png`` and ``<report stem>_retrieval.png`` and linked from it.
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path
from typing import Any, Callable

import click
import numpy as np

from mocanet_anim.errors import ConfigError, InputError

SUITES = ("retarget", "clustering", "retrieval", "all")
#: Suites this version computes; the others are listed in the report as not generated.
AVAILABLE = ("retarget", "clustering", "retrieval")
#: Random yaws per (window, character) in the clustering suite.
VIEWS = 3
DEFAULT_DATA = Path("..") / "shared" / "data" / "mocap"
#: Seed of the lifter's training.
LIFTER_SEED = 123
#: Paper ablation column of each (use_adv, use_vc, use_sc).
_ABLATION_COLUMN = {(True, True, True): "Ours (Full)", (False, True, True): "w/o adv",
                    (True, False, True): "w/o VC", (True, True, False): "w/o SC"}  # fmt: skip


def _metadata(path: Path) -> dict[str, str]:
    """The safetensors metadata of a model file (read after :func:`mocanet_anim.model.load_model` accepted it)."""
    from safetensors import safe_open

    with safe_open(str(path), framework="pt") as fh:
        return dict(fh.metadata() or {})


def _ablation_runs(spec: str) -> list[dict[str, Any]]:
    """Read the ablation run folders: model, column, budget and provenance of each."""
    from mocanet_anim._fsutil import file_sha256
    from mocanet_anim.model import load_model
    from mocanet_anim.train.config import load_config

    runs: list[dict[str, Any]] = []
    for part in [p.strip() for p in spec.split(",") if p.strip()]:
        folder = Path(part)
        model_path, cfg_path = folder / "model.safetensors", folder / "config.toml"
        if not model_path.is_file() or not cfg_path.is_file():
            raise InputError(f"ablation run '{folder}' has no model.safetensors and config.toml; train it first (benchmarks/train_ablations.sh)")
        cfg = load_config(cfg_path)
        flags = (bool(cfg.use_adv), bool(cfg.use_vc), bool(cfg.use_sc))
        column = _ABLATION_COLUMN.get(flags)
        if column is None:
            off = [n for n, f in zip(("adv", "VC", "SC"), flags) if not f]
            column = "w/o " + "+".join(off)
        meta = _metadata(model_path)
        runs.append({"folder": folder, "model": load_model(model_path), "column": column,
                     "budget": (cfg.max_steps, cfg.seed, tuple(cfg.data), cfg.split, cfg.batch_size),
                     "step": meta.get("step", "?"), "sha256": file_sha256(model_path)})  # fmt: skip
    if not runs:
        raise ConfigError("--ablations needs at least one run folder")
    budgets = {r["budget"] for r in runs}
    if len(budgets) > 1:
        raise ConfigError("the ablation runs were trained with different budgets (max_steps, seed, data, split, batch_size); train them with one script run")
    columns = [r["column"] for r in runs]
    if len(set(columns)) != len(columns):
        raise ConfigError(f"two ablation runs are the same variant ({', '.join(columns)}); give each once")
    return runs


def _lifter(path: Path, steps: int, data: Path, split: Path | None, echo) -> tuple[Callable[[np.ndarray], np.ndarray], list[str]]:
    """The lifter at ``path``, trained on the split's training clips and saved there when missing."""
    from mocanet_anim.eval import lifter as lf
    from mocanet_anim._fsutil import file_sha256

    if not path.is_file():
        import torch

        from mocanet_anim._fsutil import check_output_path
        from mocanet_anim.train import data as tdata
        from mocanet_anim.train.config import TrainConfig

        check_output_path(path)
        table = tdata.read_split(tdata.BUILTIN_SPLIT if split is None else split)
        train_files = set(table["files"].get("train", []))
        cfg = TrainConfig(data=[str(data)])
        clips = [c for c in tdata.load_mocap_clips([str(data)], cfg.fps, cfg.seq_len) if c.name in train_files]
        if not clips:
            raise InputError(f"no training clip of the split found under '{data}' to train the lifter")
        echo(f"training the lifter ({steps} steps, seed {LIFTER_SEED}, 1 thread) on {len(clips)} clips -> {path}")
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            net, rec, _ = lf.train_lifter(clips, cfg, steps=steps, seed=LIFTER_SEED,
                                          log=lambda s, loss: echo(f"  lifter step {s}: MPJPE {loss:.4f} m") if s % 250 == 0 else None)  # fmt: skip
        finally:
            torch.set_num_threads(threads)
        lf.save_lifter(path, net, rec)
    net, meta = lf.load_lifter(path)
    rec = json.loads(meta.get("train", "{}"))
    prov = [f"- lifter: `{path.name}` sha256 `{file_sha256(path)}`; trained {rec.get('steps', '?')} steps, "
            f"batch {rec.get('batch_size', '?')}, seed {rec.get('seed', '?')}, on {rec.get('train_clips', '?')} "
            f"training clips (final MPJPE {rec.get('final_loss', float('nan')):.4f} m)"]  # fmt: skip
    return lf.lift_fn(net), prov


@click.command("evaluate")
@click.option("--suite", default="all", show_default=True, help="retarget, clustering, retrieval or all.")
@click.option("--model", "model_path", type=click.Path(path_type=Path), default=None,
              help="A .safetensors model (the 'Ours' row) [default: the packaged default model]; "
                   "'none' computes the baselines only.")  # fmt: skip
@click.option("--data", type=click.Path(path_type=Path), default=DEFAULT_DATA, show_default=True,
              help="The mocap folder the split's paths are relative to.")
@click.option("--split", type=click.Path(path_type=Path), default=None,
              help="A split file; the built-in split of the default model when omitted.")
@click.option("--variants", type=click.IntRange(0, 16), default=2, show_default=True,
              help="Limb-scaled variants added to the real performers.")
@click.option("--max-clips", type=click.IntRange(1), default=None, help="Use at most this many test clips.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the yaws and the variants.")
@click.option("--lifter", "lifter_path", type=click.Path(path_type=Path), default=None,
              help="The supervised lifter baseline (.safetensors); trained and saved there when missing.")
@click.option("--lifter-steps", type=click.IntRange(1), default=1000, show_default=True,
              help="Training steps when the lifter is trained.")
@click.option("--ablations", default=None, metavar="RUN,RUN,...",
              help="Training run folders of the ablations (benchmarks/train_ablations.sh), comma-separated.")
@click.option("--figures/--no-figures", default=True, show_default=True,
              help="Write the clustering and retrieval PNGs beside the report.")
@click.option("-o", "--output", type=click.Path(path_type=Path), required=True, help="The Markdown report to write.")
def evaluate_command(suite: str, model_path: Path | None, data: Path, split: Path | None, variants: int,
                     max_clips: int | None, seed: int, lifter_path: Path | None, lifter_steps: int,
                     ablations: str | None, figures: bool, output: Path) -> None:  # fmt: skip
    """Compute the evaluation suites on the test split and write a Markdown report."""
    from mocanet_anim._fsutil import check_output_path, file_sha256, write_text_atomic
    from mocanet_anim.eval import report, retarget

    if suite not in SUITES:
        raise ConfigError(f"unknown suite '{suite}': choose one of {', '.join(SUITES)}")
    if suite != "all" and suite not in AVAILABLE:
        raise ConfigError(f"suite '{suite}' is not available in this version yet: use --suite retarget or all")
    model_arg = [] if model_path is None else ["--model", str(model_path)]  # as given, for the report's command
    if model_path is None:
        from mocanet_anim.pipeline import DEFAULT_MODEL

        model_path = DEFAULT_MODEL if DEFAULT_MODEL.is_file() else None
    elif str(model_path).lower() == "none":
        model_path = None
    if suite in ("clustering", "retrieval") and model_path is None:
        raise ConfigError(f"the {suite} suite needs a model: pass --model PATH")
    check_output_path(output)
    model = None
    provenance = [f"- evaluation seed (yaws, variants, K-Means): {seed}; data: `{data}`; split: `{split or 'built-in'}`; "
                  f"variants: {variants}; clips: {max_clips or 'all test clips'}"]  # fmt: skip
    if model_path is not None:
        from mocanet_anim.model import load_model

        model = load_model(model_path)
        meta = _metadata(model_path)
        trained = f"; trained {meta['step']} steps, seed {meta.get('seed', '?')}" if "step" in meta else ""
        provenance.append(f"- model (Ours): `{model_path.name}` sha256 `{file_sha256(model_path)}`{trained}")
    else:
        provenance.append("- model: none given (--model), so the 'Ours' row is not run")
    runs = _ablation_runs(ablations) if ablations else []
    budget = ""
    if runs:
        steps, s_seed, s_data, s_split, s_batch = runs[0]["budget"]
        budget = f"{steps} steps, batch {s_batch}, seed {s_seed}, data {', '.join(s_data)}, split {s_split}"
        for r in runs:
            provenance.append(f"- ablation {r['column']}: `{r['folder']}/model.safetensors` (step {r['step']}) sha256 `{r['sha256']}`")
    clips = retarget.load_test_clips(data, split, max_clips=max_clips)
    motions = retarget.make_motions(clips, seed=seed)
    characters = retarget.make_characters(clips, variants, seed)
    sections = []
    if suite in ("retarget", "all"):
        lift = None
        if lifter_path is not None:
            lift, lprov = _lifter(lifter_path, lifter_steps, data, split, click.echo)
            provenance += lprov
        else:
            provenance.append("- lifter: none given (--lifter), so the 'VideoPose3D-style lifter + IK' row is not run")
        label = {r["column"]: f"{'Full model' if r['column'] == 'Ours (Full)' else r['column']} ({runs[0]['budget'][0]} steps)"
                 for r in runs}  # fmt: skip
        nets = {label[r["column"]]: r["model"] for r in runs}
        res = retarget.run_retarget(motions, characters, model, lifter=lift, models=nets)
        notes = {label[c]: f"ablation trained at the shared budget ({budget})" for c in label}
        described = []
        for c in characters:
            what = f"performers {', '.join(c.performers)}" if c.performers else "a limb-scaled variant (rest offsets scaled per group)"
            rest = f"; rest: {c.body.rest_kind}" if c.body is not None else ""
            described.append(f"{c.name}: {what}{rest}; height {float(np.sum(c.limbs[[0, 7]]) + c.limbs[[9, 12]].mean() + c.limbs[[10, 13]].mean()):.3f} m")
        sections.append(report.retarget_section(res, [], described, notes))
        if runs:
            sections.append(report.ablation_section(res, {c: label[c] for c in label}, budget, []))
        else:
            sections.append("## Ablations (paper Table 3 protocol)\n\nNot run: train the four models with one budget "
                            "(`benchmarks/train_ablations.sh STEPS`) and pass their run folders with --ablations.\n")
        for m, e in res.overall.items():
            click.echo(f"retarget {m}: MSE {e['mse'] * 1e2:.3f}e-2  MPJPE {e['mpjpe'] * 1e1:.3f}e-1")
    need_instances = model is not None and suite in ("clustering", "retrieval", "all")
    if need_instances:
        from mocanet_anim.eval import clustering

        x2d, labels, groups = clustering.make_instances(motions, characters, VIEWS, seed, with_groups=True)
        feats = clustering.embed(model, x2d)
    if suite in ("clustering", "all") and model is not None:
        k = min(64, len(set(labels)))
        scores = {name: clustering.scores(np.array(labels), clustering.kmeans(f, k, 300, seed)) for name, f in feats.items()}
        fig, method = None, ""
        if figures:
            from mocanet_anim.eval import figures as figs

            fig = f"{output.stem}_clustering.png"
            method = figs.clustering_figure(output.parent / fig, feats, labels, seed)
        sections.append(report.clustering_section(scores, len(x2d), len(set(labels)), VIEWS, [], fig, method))
        for name, s in scores.items():
            click.echo(f"clustering {name}: ARI {s['ari']:.3f}  AMI {s['ami']:.3f}  V {s['v_measure']:.3f}")
    if suite in ("retrieval", "all") and model is not None:
        from mocanet_anim.eval import retrieval

        prec = {name: retrieval.precision_at_k(f, np.array(labels), np.array(groups)) for name, f in feats.items()}
        fig = None
        if figures:
            from mocanet_anim.eval import figures as figs

            fig = f"{output.stem}_retrieval.png"
            figs.retrieval_figure(output.parent / fig, x2d, feats["dual-canonical"], labels, groups, seed=seed)
        sections.append(report.retrieval_section(prec, len(x2d), [], fig))
        for name, p in prec.items():
            click.echo(f"retrieval {name}: P@1 {p[1]:.3f}  P@5 {p[5]:.3f}")
    if suite == "all" and model is None:
        sections.append("## Clustering and retrieval\n\nNot run: they need a model (--model).\n")
    args = ["--suite", suite] + model_arg + ["--data", str(data)]
    args += (["--split", str(split)] if split else []) + ["--variants", str(variants)]
    args += (["--max-clips", str(max_clips)] if max_clips else []) + ["--seed", str(seed)]
    args += (["--lifter", str(lifter_path), "--lifter-steps", str(lifter_steps)] if lifter_path else [])
    args += (["--ablations", ablations] if ablations else []) + ([] if figures else ["--no-figures"]) + ["-o", str(output)]
    commands = []
    if runs:
        commands.append(f"benchmarks/train_ablations.sh {runs[0]['budget'][0]}   # the ablation runs (CPU)")
    commands.append("mocanet-anim evaluate " + " ".join(shlex.quote(a) for a in args))
    write_text_atomic(output, report.document(sections, commands, provenance))
    click.echo(f"wrote {output}")
