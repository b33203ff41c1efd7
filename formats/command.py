"""The ``inspect`` command: summarise any animation file the toolkit writes or reads."""

from __future__ import annotations

import json
from pathlib import Path

import click

from mocanet_anim.formats.registry import READABLE_EXTENSIONS, inspect


def format_summary(info: dict) -> str:
    """The human-readable text ``inspect`` prints for the dict of :func:`mocanet_anim.formats.inspect`."""
    names = ", ".join(info["joint_names"])
    return "\n".join(
        [
            f"file:             {info['file']}",
            f"format:           {info['format']}",
            f"joints:           {info['joint_count']}",
            f"joint names:      {names}",
            f"frames:           {info['frames']}",
            f"fps:              {info['fps']:g}",
            f"duration:         {info['duration_s']:.3f} s",
            f"root path length: {info['root_path_length_m']:.3f} m",
        ]
    )


_HELP = (
    "Show the format, joints, frames, fps, duration and root path length of FILE.\n\n"
    "FILE is any of " + ", ".join(READABLE_EXTENSIONS) + " (.npz: an animation file). "
    "The root path length is the distance the root joint travels, in metres."
)


@click.command("inspect", help=_HELP)
@click.argument("file", type=click.Path(dir_okay=True, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print the summary as one JSON object.")
def inspect_command(file: Path, as_json: bool) -> None:
    """Print a summary of FILE (text, or JSON with ``--json``)."""
    info = inspect(file)
    if as_json:
        click.echo(json.dumps(info, indent=2))
    else:
        click.echo(format_summary(info))
