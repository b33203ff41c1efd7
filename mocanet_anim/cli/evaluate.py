"""``mocanet-anim evaluate``: regenerate the evaluation tables into a Markdown report.

The run itself (rows, suites, provenance) is :func:`mocanet_anim.eval.run.run_evaluation`.
"""

from __future__ import annotations

from pathlib import Path

import click

from mocanet_anim._fsutil import check_output_path, write_text_atomic
from mocanet_anim.cli._output import wrote
from mocanet_anim.eval.run import DEFAULT_DATA, SUITES, EvalRequest, check_request


@click.command("evaluate")
@click.option("--suite", type=click.Choice(SUITES), default="all", show_default=True, help="The suite to compute.")
@click.option(
    "--model",
    "model_path",
    type=click.Path(path_type=Path),
    default=None,
    help="A .safetensors model (the 'Ours' row) [default: the packaged default model]; "
    "'none' computes the baselines only.",
)
@click.option(
    "--data",
    type=click.Path(path_type=Path),
    default=DEFAULT_DATA,
    show_default=True,
    help="The mocap folder the split's paths are relative to.",
)
@click.option(
    "--split",
    type=click.Path(path_type=Path),
    default=None,
    help="A split file; the built-in split of the default model when omitted.",
)
@click.option(
    "--variants",
    type=click.IntRange(0, 16),
    default=2,
    show_default=True,
    help="Limb-scaled variants added to the real performers.",
)
@click.option("--max-clips", type=click.IntRange(1), default=None, help="Use at most this many test clips.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the yaws and the variants.")
@click.option(
    "--lifter",
    "lifter_path",
    type=click.Path(path_type=Path),
    default=None,
    help="The supervised lifter baseline (.safetensors); trained and saved there when missing.",
)
@click.option(
    "--lifter-steps",
    type=click.IntRange(1),
    default=1000,
    show_default=True,
    help="Training steps when the lifter is trained.",
)
@click.option(
    "--ablations",
    default=None,
    metavar="RUN,RUN,...",
    help="Training run folders of the ablations (benchmarks/train_ablations.sh), comma-separated.",
)
@click.option(
    "--figures/--no-figures",
    default=True,
    show_default=True,
    help="Write the clustering and retrieval PNGs beside the report.",
)
@click.option("-o", "--output", type=click.Path(path_type=Path), required=True, help="The Markdown report to write.")
def evaluate_command(
    suite: str,
    model_path: Path | None,
    data: Path,
    split: Path | None,
    variants: int,
    max_clips: int | None,
    seed: int,
    lifter_path: Path | None,
    lifter_steps: int,
    ablations: str | None,
    figures: bool,
    output: Path,
) -> None:
    """Compute the evaluation suites on the test split and write a Markdown report."""
    from mocanet_anim.eval.run import run_evaluation  # noqa: PLC0415

    req = EvalRequest(
        suite=suite,
        model_path=model_path,
        data=data,
        split=split,
        variants=variants,
        max_clips=max_clips,
        seed=seed,
        lifter_path=lifter_path,
        lifter_steps=lifter_steps,
        ablations=ablations,
        figures=figures,
        output=output,
    )
    check_request(req)
    check_output_path(output)
    write_text_atomic(output, run_evaluation(req, click.echo))
    wrote(output, "evaluation report")
