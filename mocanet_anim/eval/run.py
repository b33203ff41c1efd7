"""The evaluation run behind ``mocanet-anim evaluate``: the paper's tables as a Markdown report.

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
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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
_ABLATION_COLUMN = {
    (True, True, True): "Ours (Full)",
    (False, True, True): "w/o adv",
    (True, False, True): "w/o VC",
    (True, True, False): "w/o SC",
}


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
            raise InputError(
                f"ablation run '{folder}' has no model.safetensors and config.toml; train it first (benchmarks/train_ablations.sh)"
            )
        cfg = load_config(cfg_path)
        flags = (bool(cfg.use_adv), bool(cfg.use_vc), bool(cfg.use_sc))
        column = _ABLATION_COLUMN.get(flags)
        if column is None:
            off = [n for n, f in zip(("adv", "VC", "SC"), flags) if not f]
            column = "w/o " + "+".join(off)
        meta = _metadata(model_path)
        runs.append(
            {
                "folder": folder,
                "model": load_model(model_path),
                "column": column,
                "budget": (cfg.max_steps, cfg.seed, tuple(cfg.data), cfg.split, cfg.batch_size),
                "step": meta.get("step", "?"),
                "sha256": file_sha256(model_path),
            }
        )
    if not runs:
        raise ConfigError("--ablations needs at least one run folder")
    budgets = {r["budget"] for r in runs}
    if len(budgets) > 1:
        raise ConfigError(
            "the ablation runs were trained with different budgets (max_steps, seed, data, split, batch_size); train them with one script run"
        )
    columns = [r["column"] for r in runs]
    if len(set(columns)) != len(columns):
        raise ConfigError(f"two ablation runs are the same variant ({', '.join(columns)}); give each once")
    return runs


def _lifter(
    path: Path, steps: int, data: Path, split: Path | None, echo
) -> tuple[Callable[[np.ndarray], np.ndarray], list[str]]:
    """The lifter at ``path``, trained on the split's training clips and saved there when missing."""
    from mocanet_anim._fsutil import file_sha256
    from mocanet_anim.eval import lifter as lf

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
            net, rec, _ = lf.train_lifter(
                clips,
                cfg,
                steps=steps,
                seed=LIFTER_SEED,
                log=lambda s, loss: echo(f"  lifter step {s}: MPJPE {loss:.4f} m") if s % 250 == 0 else None,
            )
        finally:
            torch.set_num_threads(threads)
        lf.save_lifter(path, net, rec)
    net, meta = lf.load_lifter(path)
    rec = json.loads(meta.get("train", "{}"))
    prov = [
        f"- lifter: `{path.name}` sha256 `{file_sha256(path)}`; trained {rec.get('steps', '?')} steps, "
        f"batch {rec.get('batch_size', '?')}, seed {rec.get('seed', '?')}, on {rec.get('train_clips', '?')} "
        f"training clips (final MPJPE {rec.get('final_loss', float('nan')):.4f} m)"
    ]
    return lf.lift_fn(net), prov


@dataclass(frozen=True)
class EvalRequest:
    """What ``mocanet-anim evaluate`` was asked for (its options)."""

    suite: str = "all"
    model_path: Path | None = None  # None: the packaged model; Path("none"): baselines only
    data: Path = DEFAULT_DATA
    split: Path | None = None
    variants: int = 2
    max_clips: int | None = None
    seed: int = 0
    lifter_path: Path | None = None
    lifter_steps: int = 1000
    ablations: str | None = None
    figures: bool = True
    output: Path = Path("RESULTS.md")

    def command(self, runs: list[dict[str, Any]]) -> list[str]:
        """The commands that reproduce this report."""
        args = ["--suite", self.suite] + ([] if self.model_path is None else ["--model", str(self.model_path)])
        args += ["--data", str(self.data)] + (["--split", str(self.split)] if self.split else [])
        args += ["--variants", str(self.variants)] + (["--max-clips", str(self.max_clips)] if self.max_clips else [])
        args += ["--seed", str(self.seed)]
        args += (
            ["--lifter", str(self.lifter_path), "--lifter-steps", str(self.lifter_steps)] if self.lifter_path else []
        )
        args += (["--ablations", self.ablations] if self.ablations else []) + ([] if self.figures else ["--no-figures"])
        commands = [f"benchmarks/train_ablations.sh {runs[0]['budget'][0]}   # the ablation runs (CPU)"] if runs else []
        return commands + ["mocanet-anim evaluate " + " ".join(shlex.quote(a) for a in args + ["-o", str(self.output)])]


def check_request(req: EvalRequest) -> Path | None:
    """Check the request before any work; returns the model file to evaluate (None: baselines only)."""
    if req.suite not in SUITES:
        raise ConfigError(f"unknown suite '{req.suite}': choose one of {', '.join(SUITES)}")
    if req.suite != "all" and req.suite not in AVAILABLE:
        raise ConfigError(f"suite '{req.suite}' is not available in this version yet: use --suite retarget or all")
    model_path = req.model_path
    if model_path is None:
        from mocanet_anim.model.infer import DEFAULT_MODEL  # noqa: PLC0415

        model_path = DEFAULT_MODEL if DEFAULT_MODEL.is_file() else None
    elif str(model_path).lower() == "none":
        model_path = None
    if req.suite in ("clustering", "retrieval") and model_path is None:
        raise ConfigError(f"the {req.suite} suite needs a model: pass --model PATH")
    return model_path


def _model(model_path: Path | None, provenance: list[str]):
    from mocanet_anim._fsutil import file_sha256  # noqa: PLC0415

    if model_path is None:
        provenance.append("- model: none given (--model), so the 'Ours' row is not run")
        return None
    from mocanet_anim.model import load_model  # noqa: PLC0415

    model = load_model(model_path)
    meta = _metadata(model_path)
    trained = f"; trained {meta['step']} steps, seed {meta.get('seed', '?')}" if "step" in meta else ""
    provenance.append(f"- model (Ours): `{model_path.name}` sha256 `{file_sha256(model_path)}`{trained}")
    return model


def _retarget_sections(req: EvalRequest, model, runs, motions, characters, provenance: list[str], echo) -> list[str]:
    from mocanet_anim.eval import report, retarget  # noqa: PLC0415

    budget = ""
    if runs:
        steps, s_seed, s_data, s_split, s_batch = runs[0]["budget"]
        budget = f"{steps} steps, batch {s_batch}, seed {s_seed}, data {', '.join(s_data)}, split {s_split}"
    lift = None
    if req.lifter_path is not None:
        lift, lprov = _lifter(req.lifter_path, req.lifter_steps, req.data, req.split, echo)
        provenance += lprov
    else:
        provenance.append("- lifter: none given (--lifter), so the 'VideoPose3D-style lifter + IK' row is not run")
    label = {
        r["column"]: f"{'Full model' if r['column'] == 'Ours (Full)' else r['column']} ({runs[0]['budget'][0]} steps)"
        for r in runs
    }
    nets = {label[r["column"]]: r["model"] for r in runs}
    res = retarget.run_retarget(motions, characters, model, lifter=lift, models=nets)
    notes = {label[c]: f"ablation trained at the shared budget ({budget})" for c in label}
    described = []
    for c in characters:
        what = (
            f"performers {', '.join(c.performers)}"
            if c.performers
            else "a limb-scaled variant (rest offsets scaled per group)"
        )
        rest = f"; rest: {c.body.rest_kind}" if c.body is not None else ""
        described.append(
            f"{c.name}: {what}{rest}; height {float(np.sum(c.limbs[[0, 7]]) + c.limbs[[9, 12]].mean() + c.limbs[[10, 13]].mean()):.3f} m"
        )
    sections = [report.retarget_section(res, [], described, notes)]
    if runs:
        sections.append(report.ablation_section(res, {c: label[c] for c in label}, budget, []))
    else:
        sections.append(
            "## Ablations (paper Table 3 protocol)\n\nNot run: train the four models with one budget "
            "(`benchmarks/train_ablations.sh STEPS`) and pass their run folders with --ablations.\n"
        )
    for m, e in res.overall.items():
        echo(f"retarget {m}: MSE {e['mse'] * 1e2:.3f}e-2  MPJPE {e['mpjpe'] * 1e1:.3f}e-1")
    return sections


def _embedding_sections(req: EvalRequest, model, motions, characters, echo) -> list[str]:
    from mocanet_anim.eval import clustering, report  # noqa: PLC0415

    x2d, labels, groups = clustering.make_instances(motions, characters, VIEWS, req.seed, with_groups=True)
    feats = clustering.embed(model, x2d)
    sections = []
    output, seed = req.output, req.seed
    if req.suite in ("clustering", "all"):
        k = min(64, len(set(labels)))
        scores = {
            name: clustering.scores(np.array(labels), clustering.kmeans(f, k, 300, seed)) for name, f in feats.items()
        }
        fig, method = None, ""
        if req.figures:
            from mocanet_anim.eval import figures as figs  # noqa: PLC0415

            fig = f"{output.stem}_clustering.png"
            method = figs.clustering_figure(output.parent / fig, feats, labels, seed)
        sections.append(report.clustering_section(scores, len(x2d), len(set(labels)), VIEWS, [], fig, method))
        for name, s in scores.items():
            echo(f"clustering {name}: ARI {s['ari']:.3f}  AMI {s['ami']:.3f}  V {s['v_measure']:.3f}")
    if req.suite in ("retrieval", "all"):
        from mocanet_anim.eval import retrieval  # noqa: PLC0415

        prec = {name: retrieval.precision_at_k(f, np.array(labels), np.array(groups)) for name, f in feats.items()}
        fig = None
        if req.figures:
            from mocanet_anim.eval import figures as figs  # noqa: PLC0415

            fig = f"{output.stem}_retrieval.png"
            figs.retrieval_figure(output.parent / fig, x2d, feats["dual-canonical"], labels, groups, seed=seed)
        sections.append(report.retrieval_section(prec, len(x2d), [], fig))
        for name, p in prec.items():
            echo(f"retrieval {name}: P@1 {p[1]:.3f}  P@5 {p[5]:.3f}")
    return sections


def run_evaluation(req: EvalRequest, echo: Callable[[str], None] = print) -> str:
    """Compute the requested suites on the test split; returns the Markdown report (``echo`` gets the figures)."""
    from mocanet_anim.eval import report, retarget  # noqa: PLC0415

    model_path = check_request(req)
    provenance = [
        f"- evaluation seed (yaws, variants, K-Means): {req.seed}; data: `{req.data}`; split: `{req.split or 'built-in'}`; "
        f"variants: {req.variants}; clips: {req.max_clips or 'all test clips'}"
    ]
    model = _model(model_path, provenance)
    runs = _ablation_runs(req.ablations) if req.ablations else []
    for r in runs:
        provenance.append(
            f"- ablation {r['column']}: `{r['folder']}/model.safetensors` (step {r['step']}) sha256 `{r['sha256']}`"
        )
    clips = retarget.load_test_clips(req.data, req.split, max_clips=req.max_clips)
    motions = retarget.make_motions(clips, seed=req.seed)
    characters = retarget.make_characters(clips, req.variants, req.seed)
    sections = []
    if req.suite in ("retarget", "all"):
        sections += _retarget_sections(req, model, runs, motions, characters, provenance, echo)
    if model is not None and req.suite in ("clustering", "retrieval", "all"):
        sections += _embedding_sections(req, model, motions, characters, echo)
    if req.suite == "all" and model is None:
        sections.append("## Clustering and retrieval\n\nNot run: they need a model (--model).\n")
    return report.document(sections, req.command(runs), provenance)
