"""``mocanet-anim convert``: mocap (.bvh/.fbx, any skeleton) or 3D joints (.npz) onto a rig, in any format."""

from __future__ import annotations

from pathlib import Path

import click

from mocanet_anim.cli._options import FPS, PATH, check_span, file_options, json_option, rig_options, span_options
from mocanet_anim.cli._output import echo_json, wrote
from mocanet_anim.conversion import ConvertOptions, OptionMisuse, convert_file


@click.command("convert")
@click.argument("src", type=PATH)
@rig_options(required=False)
@click.option(
    "--source-map",
    "source_map",
    default=None,
    type=PATH,
    help="Bone mapping TOML for a mocap source (.bvh/.fbx), from 'mocanet-anim rig inspect SRC -o'; "
    "with a built-in --rig, --map does the same.",
)
@click.option("-o", "--output", "out", required=True, type=PATH, help="Output file (.npz or a file format).")
@click.option("--fps", type=FPS, default=None, help="Resample to this frame rate.")
@span_options("the source")
@click.option(
    "--root-motion",
    type=click.Choice(["full", "in-place"]),
    default="full",
    show_default=True,
    help="Keep the root's path, or remove its horizontal part.",
)
@click.option(
    "--units", type=click.Choice(["m", "cm"]), default=None, help="Units of BVH/USD output (default: the rig's)."
)
@click.option("--up-axis", type=click.Choice(["Y", "Z"]), default=None, help="Up axis of USD output (default Y).")
@file_options(" (--units/--up-axis still win)")
@json_option("Print a JSON summary on stdout.")
def convert_command(
    src: Path, out: Path, as_json: bool, rig_name: str | None, map_file: Path | None, no_mesh: bool, **options
) -> None:
    """Convert mocap (.bvh/.fbx) or 3D joints (.npz) to an animation on a named rig.

    A mocap skeleton no mocap profile knows is mapped by its bone names or its shape (the mapping
    is printed on stderr); --map (with a built-in --rig) or --source-map sets the bones.

    With --rig canonical and an .npz output, writes 3D joints; otherwise runs IK and writes an
    animation .npz, or a .bvh/.gltf/.glb/.usda/.usdc/.usdz file chosen by the extension of -o.
    """
    check_span(options["start"], options["end"])
    try:
        summary = convert_file(src, out, ConvertOptions(rig=rig_name, map_file=map_file, mesh=not no_mesh, **options))
    except OptionMisuse as exc:
        raise click.UsageError(str(exc)) from None
    if as_json:
        echo_json(summary)
        return
    if summary.get("source_mapping", {}).get("fallback"):
        click.echo(summary["source_mapping"]["line"], err=True)
    wrote(out, f"{summary['kind']}, {summary['frames']} frames at {summary['fps']:g} fps")
