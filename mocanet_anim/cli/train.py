"""``mocanet-anim train``: train or resume a MoCaNet model (:func:`mocanet_anim.train.loop.train`)."""

from __future__ import annotations

from pathlib import Path

import click

from mocanet_anim.errors import ConfigError, InputError


def _run(config_path: Path | None, sets: list[str], resume_dir: Path | None, output: Path | None):
    """The config and run folder of a new run (``--config``) or of one to resume (``--resume``)."""
    from mocanet_anim.train.config import load_config  # noqa: PLC0415

    if resume_dir is None:
        if config_path is None:
            raise click.UsageError("give a training config with --config configs/NAME.toml (or --resume RUN_DIR)")
        run_dir = output if output is not None else Path("runs") / config_path.stem
        if run_dir.exists() and any(run_dir.iterdir()):
            raise InputError(
                f"run folder '{run_dir}' already exists and is not empty; continue it with --resume {run_dir} or choose another -o"
            )
        return load_config(config_path, sets), run_dir
    if output is not None and output.resolve() != resume_dir.resolve():
        raise click.UsageError("give either --resume DIR or -o DIR, not two different folders")
    saved = resume_dir / "config.toml"
    if not saved.is_file():
        raise InputError(f"'{resume_dir}' is not a training run folder (no config.toml); check --resume")
    cfg = load_config(saved, sets)
    if config_path is not None:
        given = load_config(config_path, sets)
        if given.model != cfg.model:
            raise ConfigError(
                f"{config_path}: its [model] differs from the run's; a run resumes with its own architecture"
            )
        cfg = given
    return cfg, resume_dir


@click.command("train")
@click.option(
    "-c",
    "--config",
    "config_path",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Training config (TOML), e.g. configs/default.toml.",
)
@click.option(
    "--set",
    "overrides",
    multiple=True,
    metavar="KEY=VALUE",
    help="Override a config key (TOML value syntax); repeatable, e.g. --set max_steps=1000.",
)
@click.option(
    "--resume",
    "resume_dir",
    type=click.Path(file_okay=False, path_type=Path),
    help="Continue the run in this folder from its last checkpoint (uses its saved config).",
)
@click.option(
    "-o",
    "--output",
    "output",
    type=click.Path(file_okay=False, path_type=Path),
    help="Run folder for a new run [default: runs/<config name>].",
)
@click.option("--no-adv", is_flag=True, help="Ablation: no adversarial loss (use_adv = false).")
@click.option("--no-vc", is_flag=True, help="Ablation: no view canonicalization (use_vc = false).")
@click.option("--no-sc", is_flag=True, help="Ablation: no structure canonicalization (use_sc = false).")
def train_command(
    config_path: Path | None,
    overrides: tuple[str, ...],
    resume_dir: Path | None,
    output: Path | None,
    no_adv: bool,
    no_vc: bool,
    no_sc: bool,
) -> None:
    """Train MoCaNet on mocap BVH folders and/or pose tracks, or resume a run.

    Writes config.toml, split.json, log.csv, loss_curve.png, model.safetensors and checkpoints/
    into the run folder.
    """
    from mocanet_anim.train.loop import train  # noqa: PLC0415

    sets = list(overrides) + ["use_adv=false"] * no_adv + ["use_vc=false"] * no_vc + ["use_sc=false"] * no_sc
    cfg, run_dir = _run(config_path, sets, resume_dir, output)
    summary = train(cfg, run_dir, resume=resume_dir is not None)
    val = summary.get("val") or {}
    msg = f"trained to step {summary['step']} in {summary['run_dir']} ({summary['steps_per_s']:.2f} steps/s)"
    if "mpjpe" in val:
        msg += f"; validation retarget MPJPE {val['mpjpe']:.4f}"
    click.echo(msg)
