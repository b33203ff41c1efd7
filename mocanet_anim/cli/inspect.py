"""``mocanet-anim inspect``: summarise any animation file the toolkit writes or reads."""

from __future__ import annotations

import json
from pathlib import Path

import click

from mocanet_anim.cli._options import json_option
from mocanet_anim.formats.registry import READABLE_EXTENSIONS, inspect


def format_summary(info: dict) -> str:
    """The human-readable text ``inspect`` prints for the dict of :func:`mocanet_anim.formats.inspect`."""
    rows = [
        ("file", info["file"]),
        ("format", info["format"]),
        ("joints", info["joint_count"]),
        ("joint names", ", ".join(info["joint_names"])),
        ("frames", info["frames"]),
        ("fps", f"{info['fps']:g}"),
        ("duration", f"{info['duration_s']:.3f} s"),
        ("root path length", f"{info['root_path_length_m']:.3f} m"),
    ]
    return "\n".join(f"{name + ':':<18}{value}" for name, value in rows)


_HELP = (
    "Show the format, joints, frames, fps, duration and root path length of FILE.\n\n"
    "FILE is any of " + ", ".join(READABLE_EXTENSIONS) + " (.npz: an animation file). "
    "The root path length is the distance the root joint travels, in metres."
)


@click.command("inspect", help=_HELP)
@click.argument("file", type=click.Path(dir_okay=True, path_type=Path))
@json_option("Print the summary as one JSON object.")
def inspect_command(file: Path, as_json: bool) -> None:
    """Print a summary of FILE (text, or JSON with ``--json``)."""
    info = inspect(file)
    click.echo(json.dumps(info, indent=2) if as_json else format_summary(info))
