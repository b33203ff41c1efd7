"""``mocanet-anim rig``: inspect a character or mocap file's skeleton and its mapping onto the canonical joints.

``mocanet-anim rig inspect FILE [--map MAP] [--json] [-o/--write-map mapping.toml]`` prints the bone found for
each role (and where it came from: the mapping file, a name profile, or the topology fallback),
the bones left unmapped, the rest pose kind (T-pose, A-pose, other), the height in metres and the
file's units; ``-o`` writes the mapping as a TOML to edit and pass back with ``--map`` (or
``--source-map`` for a mocap source of ``convert``). FILE may be a mocap ``.bvh`` or FBX animation:
the mapping shown is the one ``convert`` uses for a source no mocap profile fits.
"""

from __future__ import annotations

import json
from pathlib import Path

import click

from mocanet_anim._fsutil import check_output_path, write_text_atomic
from mocanet_anim.cli._options import PATH, json_option

__all__ = ["rig_group"]


def _text(s: dict) -> str:
    lines = [
        f"{s['file']}: {s['format']}, {s['bones']} bones, units {s['units']}"
        + (f" (scaled {s['scale_above']:g} above the skeleton)" if abs(s["scale_above"] - 1.0) > 1e-9 else ""),
        f"  mapping by: {s['profile']}",
    ]
    if s.get("format") == "BVH":
        prof = s.get("mocap_profile")
        lines.append(
            f"  mocap profile: {prof} (convert reads the file with it; --source-map, or --map with a built-in rig, "
            "maps it as below instead)"
            if prof
            else "  mocap profile: none fits (convert maps the bones as below)"
        )
        if s.get("up_axis", "+Y") != "+Y" or s.get("mapped_on", "offsets") != "offsets":
            lines.append(f"  up axis: {s['up_axis']}   mapped on: {s['mapped_on']}")
    if s["height_m"] is not None:
        lines.append(f"  height: {s['height_m']:.3f} m   rest pose: {s['rest_pose']}")
    for role, bone in s["mapping"].items():
        lines.append(f"  {role:<13} {bone}   [{s['sources'].get(role, '')}]")
    if s["missing"]:
        lines.append(f"  MISSING: {', '.join(s['missing'])} (write them in a --map file; -o writes one to edit)")
    un = s["unmapped"]
    lines.append(
        f"  unmapped ({len(un)}, they follow their parents): "
        + (", ".join(un[:20]) + (" ..." if len(un) > 20 else "") if un else "none")
    )
    return "\n".join(lines)


@click.group("rig")
def rig_group() -> None:
    """Inspect a character's skeleton and its bone mapping."""


@rig_group.command("inspect")
@click.argument("file", type=PATH)
@click.option(
    "--map", "map_file", default=None, type=PATH, help="A mapping TOML to apply before the automatic mapping."
)
@json_option("Print the summary as JSON.")
@click.option(
    "-o",
    "--output",
    "--write-map",
    "out",
    default=None,
    type=PATH,
    help="Write the mapping as an editable TOML (for --map / --source-map).",
)
def inspect_command(file: Path, map_file: Path | None, as_json: bool, out: Path | None) -> None:
    """Show the bone mapping, unmapped bones, rest pose kind, height and units of a character or mocap FILE."""
    from mocanet_anim.character_report import inspect_character  # noqa: PLC0415

    if out is not None:
        check_output_path(out)
    summary, text = inspect_character(file, map_file)
    if out is not None:
        write_text_atomic(out, text)
        summary["mapping_file"] = str(out)
    click.echo(json.dumps(summary) if as_json else _text(summary))
