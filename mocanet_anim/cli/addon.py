"""``mocanet-anim addon build``: the Blender extension zip ("Motion from Video").

Install it in Blender with Edit > Preferences > Get Extensions > Install from Disk (Blender 4.2 or
newer); the zip is built by :func:`mocanet_anim.addon_package.build_zip`.
"""

from __future__ import annotations

from pathlib import Path

import click

from mocanet_anim._fsutil import check_output_path, staged_outputs
from mocanet_anim._version import __version__
from mocanet_anim.addon_package import build_zip
from mocanet_anim.cli._options import PATH
from mocanet_anim.cli._output import wrote
from mocanet_anim.errors import InputError


@click.group("addon")
def addon_group() -> None:
    """The Blender add-on "Motion from Video"."""


@addon_group.command("build")
@click.option(
    "-o",
    "--output",
    "out",
    type=PATH,
    default=Path("mocanet_anim_blender.zip"),
    show_default=True,
    help="The extension zip to write.",
)
def build_command(out: Path) -> None:
    """Build the installable Blender extension zip (Blender 4.2+: Install from Disk)."""
    if out.suffix.lower() != ".zip":
        raise InputError(f"-o {out}: the extension is a .zip file; give a name ending in .zip")
    check_output_path(out)
    with staged_outputs():  # one commit, like every command's files
        names = build_zip(out)
    wrote(out, f"Blender extension 'Motion from Video' {__version__} ({len(names)} files).")
