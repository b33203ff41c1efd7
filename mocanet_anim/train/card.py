"""Package a trained run as the shipped model: weights, a JSON model card and its docs page.

``python -m mocanet_anim.train.card RUN_DIR`` copies ``RUN_DIR/model.safetensors`` to
``mocanet_anim/data/mocanet_default.safetensors`` and writes ``mocanet_default.json`` beside it and
``docs/model_card.md`` (generated from the JSON; do not edit by hand), and converts the weights to
``mocanet_default.onnx`` (the torch-free model ``export`` runs, :mod:`mocanet_anim.model.onnx`). Everything in the card is
read from the run folder: the config, the history of settings changed on resume, the split file,
the validation rows of ``log.csv`` and the checkpoint step.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import sys
from pathlib import Path
from typing import Any

from mocanet_anim._fsutil import file_sha256, write_text_atomic
from mocanet_anim.errors import InputError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

PACKAGE_DATA = Path(__file__).resolve().parents[1] / "data"
DOCS = Path(__file__).resolve().parents[2] / "docs" / "model_card.md"

LICENCES = {
    "cmu": (
        "CMU Graphics Lab Motion Capture Database (mocap.cs.cmu.edu), cgspeed BVH conversion",
        "free for use in research and commercial projects (CMU's terms); not to be resold as a dataset",
    ),
    "bandai_namco": (
        "Bandai Namco Research Motion Dataset (github.com/BandaiNamcoResearchInc)",
        "CC BY-NC 4.0: non-commercial use only",
    ),
}

NOTICE = (
    "These weights were trained on data that includes the Bandai Namco Research Motion Dataset "
    "(CC BY-NC 4.0), so they are for NON-COMMERCIAL use only. For commercial work, train your own "
    "model on data you may use (`mocanet-anim train --config ...`, e.g. the CMU data alone) and pass "
    "it with `--model PATH`."
)


def _val_rows(run: Path) -> list[dict[str, Any]]:
    with open(run / "log.csv", newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["kind"] == "val"]
    keep = ("mpjpe", "mse", "depth_corr", "z_err", "z_flat", "copy_mpjpe", "copy_ik_mpjpe", "loss_g", "rec")
    return [{"step": int(r["step"]), **{k: float(r[k]) for k in keep if r.get(k)}} for r in rows]


def _split_counts(run: Path) -> dict[str, dict[str, int]]:
    split = json.loads((run / "split.json").read_text())
    out: dict[str, dict[str, int]] = {}
    for part, files in split["files"].items():
        for name in files:
            corpus = name.split("/", 1)[0]
            out.setdefault(corpus, {"train": 0, "val": 0, "test": 0})[part] += 1
    return out


def _weights_step(path: Path) -> int:
    from safetensors import safe_open

    with safe_open(str(path), framework="np") as fh:
        meta = fh.metadata() or {}
    if "step" not in meta:
        raise InputError(f"'{path}' has no training step in its metadata; give a model written by 'mocanet-anim train'")
    return int(meta["step"])


def build_card(run: Path, first_command: str | None = None, weights: Path | None = None) -> dict[str, Any]:
    """The model card of the run in ``run`` as a JSON-ready dict.

    ``first_command`` is the command that started the run (default: ``configs/default.toml``);
    the ``--resume`` commands that changed settings follow from ``config_history.txt``.
    ``weights`` is the model file to ship (default: the run's newest ``model.safetensors``), e.g. a
    copy of the one at the best validation step; its step must be one the run validated.
    """
    for name in ("model.safetensors", "config.toml", "split.json", "log.csv", "checkpoints/latest.json"):
        if not (run / name).is_file():
            raise InputError(f"'{run}' is not a finished training run folder (no {name})")
    config = tomllib.loads((run / "config.toml").read_text())
    weights = weights or run / "model.safetensors"
    step = _weights_step(weights)
    history_file = run / "config_history.txt"
    history = history_file.read_text().splitlines() if history_file.is_file() else []
    vals = [r for r in _val_rows(run) if r["step"] <= step]
    if not vals or vals[-1]["step"] != step:
        raise InputError(
            f"the run has no validation at step {step}; ship the model of a validation step (every val_every steps)"
        )
    counts = _split_counts(run)
    commands = [first_command or f"mocanet-anim train --config configs/default.toml -o runs/{run.name}"]
    for h in history:
        if ": resumed with " in h:
            sets = h.split(": resumed with ", 1)[1].split(" (was ", 1)[0].split()
            commands.append(
                f"mocanet-anim train --resume runs/{run.name} --set "
                + " --set ".join(sets)
                + f"  # from {h.split(':')[0]}"
            )
    commands.append(f"mocanet-anim train --resume runs/{run.name}  # to step {step}")
    start = None
    if config.get("init_model"):  # a fine-tune: name the model it started from
        prev = PACKAGE_DATA / "mocanet_default.json"
        start = {"init_model": config["init_model"]}
        if config["init_model"] == "builtin" and prev.is_file():
            old = json.loads(prev.read_text())
            start.update(
                {
                    "sha256": old.get("sha256"),
                    "steps": old.get("steps"),
                    "total_steps": old.get("total_steps", old.get("steps")),
                }
            )
    return {
        "name": "mocanet-anim default model",
        "file": "mocanet_default.safetensors",
        "sha256": file_sha256(weights),
        "method": "MoCaNet (Zhu, Yang et al., AAAI 2022), implemented as docs/method.md describes",
        "steps": step,
        "fine_tuned_from": start,
        "total_steps": step + int((start or {}).get("total_steps") or 0),
        "seed": config.get("seed"),
        "batch_size": config.get("batch_size"),
        "seq_len": config.get("seq_len"),
        "fps": config.get("fps"),
        "config": {k: v for k, v in config.items() if k not in ("data", "pose_tracks")},
        "config_history": history,
        "commands": commands,
        "data": {
            corpus: {
                "clips": c,
                "source": LICENCES.get(corpus, (corpus, "see the data's own licence"))[0],
                "licence": LICENCES.get(corpus, (corpus, "see the data's own licence"))[1],
            }
            for corpus, c in counts.items()
        },
        "split": "by CMU subject and by Bandai Namco content x style (whole takes held out); split.json of the run",
        "licence_notice": NOTICE,
        "validation": {
            "protocol": "retarget MPJPE / MSE of docs/method.md §6 (held-out clips, limb-scaled targets, "
            "hip-aligned, divided by the target's height), 128 fixed pairs",
            "untrained": vals[0] if vals else None,
            "final": vals[-1] if vals else None,
            "best": min(vals, key=lambda r: r.get("mpjpe", float("inf"))) if vals else None,
            "curve": [{"step": r["step"], "mpjpe": r.get("mpjpe")} for r in vals],
        },
        "limitations": [
            "trained on 2 CPU cores for far fewer steps than the paper's 200,000: depth is learned only "
            "partly, so the retargeted 3D is less accurate than the 2D fit suggests",
            "one person per clip, whole body in view; "
            + (
                "trained on orthographic and pinhole-camera 2D with detector-like errors"
                if config.get("persp_prob") or config.get("noise_std")
                else "orthographic camera model"
            ),
        ],
    }


def card_markdown(card: dict[str, Any]) -> str:
    """The docs page of a model card."""
    v = card["validation"]
    lines = [
        "# Model card: the default model",
        "",
        "Generated by `python -m mocanet_anim.train.card RUN_DIR` from the training run; do not edit by hand.",
        "",
        f"**Licence of the weights: {card['licence_notice']}**",
        "",
        f"* Method: {card['method']}.",
        f"* File: `mocanet_anim/data/{card['file']}`, SHA-256 `{card['sha256']}`.",
        f"* Trained for {card['steps']:,} steps, batch {card['batch_size']}, windows of {card['seq_len']} frames "
        f"at {card['fps']:g} fps, seed {card['seed']}.",
    ]
    ft = card.get("fine_tuned_from")
    if ft:
        lines.append(
            f"* Fine-tuned from `{ft['init_model']}`"
            + (
                f" (the previous default model, SHA-256 `{ft['sha256']}`, {ft['total_steps']:,} steps)"
                if ft.get("sha256")
                else ""
            )
            + f": {card['total_steps']:,} steps in all."
        )
    lines += [
        f"* Split: {card['split']}.",
        "",
        "## Data",
        "",
        "| corpus | source | licence | train / val / test clips |",
        "|---|---|---|---|",
    ]
    for corpus, d in card["data"].items():
        c = d["clips"]
        lines.append(f"| {corpus} | {d['source']} | {d['licence']} | {c['train']} / {c['val']} / {c['test']} |")
    lines += ["", "## How it was made", "", "```bash"] + card["commands"] + ["```", ""]
    if card["config_history"]:
        lines += ["Settings changed on resume (`config_history.txt`):", ""]
        lines += [f"* {h}" for h in card["config_history"]] + [""]
    lines += [
        "## Validation",
        "",
        v["protocol"] + ". Depth: correlation of the predicted hip-relative depths with "
        "the truth, and their mean error / height next to that of a flat (depth-less) prediction.",
        "",
        "| | step | MPJPE | MSE | depth corr | depth error (flat) |",
        "|---|---|---|---|---|---|",
    ]

    def num(r: dict[str, Any], k: str, f: str = ".4f") -> str:
        return format(r[k], f) if k in r else "—"

    first = "starting model (step 0 of the fine-tune)" if card.get("fine_tuned_from") else "untrained"
    for key, label in (("untrained", first), ("best", "best validation up to it"), ("final", "**this model**")):
        r = v.get(key)
        if r:
            lines.append(
                f"| {label} | {r['step']} | {num(r, 'mpjpe')} | {num(r, 'mse')} | {num(r, 'depth_corr', '.3f')} | "
                f"{num(r, 'z_err')} ({num(r, 'z_flat')}) |"
            )
    f = v.get("final") or {}
    if f:
        lines += [
            "",
            f"Baselines on the same pairs, from ground-truth 3D the model never sees: the source's own 3D "
            f"{f.get('copy_mpjpe', float('nan')):.4f}; through an ideal IK {f.get('copy_ik_mpjpe', float('nan')):.4f} "
            "(near zero by construction).",
        ]
    lines += ["", "## Limitations", ""] + [f"* {x}" for x in card["limitations"]]
    lines += [
        "",
        "Use your own model with `--model PATH` (`export`, `evaluate`) or `mocanet_anim.load_model(PATH)`.",
        "",
    ]
    return "\n".join(lines)


def package(
    run: Path,
    data_dir: Path = PACKAGE_DATA,
    docs: Path | None = DOCS,
    first_command: str | None = None,
    weights: Path | None = None,
    onnx: bool = True,
) -> dict[str, Any]:
    """Copy the run's model into ``data_dir`` and write its card (JSON there, Markdown to ``docs``).

    With ``onnx`` the model is also converted to ONNX beside it (``mocanet_default.onnx``, what
    ``export`` runs without torch; needs the ``onnx`` package), as
    ``python -m mocanet_anim.model.onnx mocanet_anim/data/mocanet_default.safetensors`` does.
    """
    weights = weights or run / "model.safetensors"
    card = build_card(run, first_command, weights)
    tmp = data_dir / (card["file"] + ".tmp")
    shutil.copyfile(weights, tmp)
    if file_sha256(tmp) != card["sha256"]:  # the run moved on while copying: try again later
        tmp.unlink()
        raise InputError(f"'{weights}' changed while it was copied; run the command again")
    tmp.replace(data_dir / card["file"])
    if onnx:  # the torch-free copy export runs (mocanet_anim.model.onnx): mocanet_default.onnx beside it
        from mocanet_anim.model.onnx import build_onnx  # noqa: PLC0415

        build_onnx(data_dir / card["file"])
    write_text_atomic(data_dir / "mocanet_default.json", json.dumps(card, indent=1) + "\n")
    if docs is not None:
        write_text_atomic(docs, card_markdown(card))
    return card


def main() -> None:  # pragma: no cover - a maintainer's command
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="the training run folder")
    parser.add_argument("--first-command", default=None, help="the command that started the run")
    parser.add_argument(
        "--weights", type=Path, default=None, help="the model file to ship (default: RUN/model.safetensors)"
    )
    args = parser.parse_args()
    card = package(args.run, first_command=args.first_command, weights=args.weights)
    print(f"packaged step {card['steps']} of {args.run}: val MPJPE {card['validation']['final']['mpjpe']:.4f}")


if __name__ == "__main__":  # pragma: no cover
    main()
