"""What a character file's skeleton maps onto (``mocanet-anim rig inspect``).

:func:`inspect_character` reads a character file (glTF, USD, BVH), maps its bones onto the canonical
joints (a mapping file first, then name profiles, then the skeleton's structure) and summarises the
result with the mapping as an editable TOML text.
"""

from __future__ import annotations

from pathlib import Path

from mocanet_anim.formats.character import read_character_skeleton
from mocanet_anim.rigs import mapping as rmap

__all__ = ["inspect_character"]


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
        rig = rmap.build_rig(
            file.stem, sk.names, sk.parents, sk.offsets, sk.rest_rotations, m, units=sk.units, where=str(file)
        )
        pos, _ = rig.rest_world()
        summary["height_m"] = round(float(pos[:, 1].max() - pos[:, 1].min()), 4)
        summary["skeleton_height_m"] = round(float(rig.height), 4)
        summary["rest_pose"] = rmap.rest_pose_kind(rig.canonical_rest_joints())
        driven = set(rig.driven_bones)
        summary["driven"] = [sk.names[b] for b in sorted(driven)]
    roles = set(m.bones.values()) | {sk.names.index(n) for n in summary["driven"]}
    summary["unmapped"] = [n for i, n in enumerate(sk.names) if i not in roles]
    return summary, rmap.mapping_toml(sk.names, m, str(file))
