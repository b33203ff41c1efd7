"""``mocanet-anim rig``: inspect a character file's skeleton and its mapping onto the canonical joints.

``mocanet-anim rig inspect FILE [--map MAP] [--json] [-o mapping.toml]`` prints the bone found for
each role (and where it came from: the mapping file, a name profile, or the topology fallback),
the bones left unmapped, the rest pose kind (T-pose, A-pose, other), the height in metres and the
file's units; ``-o`` writes the mapping as a TOML to edit and pass back with ``--map``.
"""

from __future__ import annotations

import json
from pathlib import Path

import click

__all__ = ["rig_group", "inspect_character"]


def inspect_character(file: Path, map_file: Path | None = None) -> tuple[dict, str]:
    """Summary of a character file's rig and the mapping TOML text.

    Returns:
        ``(summary, toml_text)``; the summary has ``file``, ``format``, ``bones``, ``units``,
        ``scale_above``, ``height_m`` (rest extent of the joints, floor to the highest joint),
        ``skeleton_height_m`` (:func:`mocanet_anim.skeleton.height` of the mapped joints), ``rest_pose``, ``profile``, ``mapping`` (role -> bone),
        ``sources`` (role -> where it came from), ``missing`` (required roles not found),
        ``unmapped`` (bones that play no role and are not driven) and ``driven``.

    Raises:
        RigError, FormatError, InputError: see :func:`mocanet_anim.formats.character.read_character`.
            An unresolvable skeleton does not raise here: ``missing`` lists what is needed.
    """
    from mocanet_anim.formats.character import read_character_skeleton
    from mocanet_anim.rigs import mapping as rmap

    sk = read_character_skeleton(file)
    explicit = rmap.read_mapping_toml(map_file) if map_file is not None else None
    m = rmap.auto_map(sk.names, sk.parents, sk.offsets, sk.rest_rotations, explicit=explicit, where=str(file))
    summary: dict = {
        "file": str(file),
        "format": sk.format,
        "bones": len(sk.names),
        "units": sk.units,
        "scale_above": float(sk.scale_above),
        "profile": m.profile,
        "mapping": {r: sk.names[b] for r, b in m.bones.items()},
        "sources": dict(m.source),
        "missing": m.missing(),
        "height_m": None,
        "skeleton_height_m": None,
        "rest_pose": None,
        "driven": [],
        "unmapped": [],
    }
    if not m.missing():
        rig = rmap.build_rig(file.stem, sk.names, sk.parents, sk.offsets, sk.rest_rotations, m, units=sk.units, where=str(file))
        pos, _ = rig.rest_world()
        summary["height_m"] = round(float(pos[:, 1].max() - pos[:, 1].min()), 4)
        summary["skeleton_height_m"] = round(float(rig.height), 4)
        summary["rest_pose"] = rmap.rest_pose_kind(rig.canonical_rest_joints())
        driven = set(rig.driven_bones)
        summary["driven"] = [sk.names[b] for b in sorted(driven)]
    roles = set(m.bones.values()) | {sk.names.index(n) for n in summary["driven"]}
    summary["unmapped"] = [n for i, n in enumerate(sk.names) if i not in roles]
    return summary, rmap.mapping_toml(sk.names, m, str(file))


def _text(s: dict) -> str:
    lines = [
        f"{s['file']}: {s['format']}, {s['bones']} bones, units {s['units']}"
        + (f" (scaled {s['scale_above']:g} above the skeleton)" if abs(s["scale_above"] - 1.0) > 1e-9 else ""),
        f"  mapping by: {s['profile']}",
    ]
    if s["height_m"] is not None:
        lines.append(f"  height: {s['height_m']:.3f} m   rest pose: {s['rest_pose']}")
    for role, bone in s["mapping"].items():
        lines.append(f"  {role:<13} {bone}   [{s['sources'].get(role, '')}]")
    if s["missing"]:
        lines.append(f"  MISSING: {', '.join(s['missing'])} (write them in a --map file; -o writes one to edit)")
    un = s["unmapped"]
    lines.append(f"  unmapped ({len(un)}, they follow their parents): " + (", ".join(un[:20]) + (" ..." if len(un) > 20 else "") if un else "none"))
    return "\n".join(lines)


@click.group("rig")
def rig_group() -> None:
    """Inspect a character's skeleton and its bone mapping."""


@rig_group.command("inspect")
@click.argument("file", type=click.Path(path_type=Path))
@click.option("--map", "map_file", default=None, type=click.Path(path_type=Path), help="A mapping TOML to apply before the automatic mapping.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
@click.option("-o", "--output", "out", default=None, type=click.Path(path_type=Path), help="Write the mapping as an editable TOML (for --map).")
def inspect_command(file: Path, map_file: Path | None, as_json: bool, out: Path | None) -> None:
    """Show the bone mapping, unmapped bones, rest pose kind, height and units of a character FILE."""
    from mocanet_anim._fsutil import check_output_path, write_text_atomic

    if out is not None:
        check_output_path(out)
    summary, text = inspect_character(file, map_file)
    if out is not None:
        write_text_atomic(out, text)
        summary["mapping_file"] = str(out)
    click.echo(json.dumps(summary) if as_json else _text(summary))
