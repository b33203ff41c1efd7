"""``mocanet-anim rigs``: the built-in rigs (no torch needed)."""

from __future__ import annotations

import json

import click

from mocanet_anim.cli._options import json_option
from mocanet_anim.rigs import list_rigs, load_rig


@click.command("rigs")
@json_option("Print the list as JSON.")
def rigs_command(as_json: bool) -> None:
    """List the built-in rigs: name, joints, units."""
    rows = []
    for name in list_rigs():
        rig = load_rig(name)
        rows.append(
            {
                "name": rig.name,
                "joints": len(rig.bone_names),
                "units": rig.units,
                "description": getattr(rig, "description", ""),
            }
        )
    if as_json:
        click.echo(json.dumps(rows, indent=2))
        return
    width = max(len(r["name"]) for r in rows)
    click.echo(f"{'name':<{width}}  joints  units  description")
    for r in rows:
        click.echo(f"{r['name']:<{width}}  {r['joints']:>6}  {r['units']:<5}  {r['description']}")
