"""What a character or mocap file's skeleton maps onto (``mocanet-anim rig inspect``).

:func:`inspect_character` reads a character file (glTF, USD, FBX) or a mocap file (BVH, an FBX
animation), maps its bones onto the canonical joints (a mapping file first, then name profiles,
then the skeleton's structure) and summarises the result with the mapping as an editable TOML text.
A BVH file is mapped as ``convert`` maps a mocap source no mocap profile fits
(:mod:`mocanet_anim.mocap_map`: its up axis found from the skeleton), and the summary says which
mocap profile, if any, ``convert`` reads it with instead.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mocanet_anim.rigs import mapping as rmap

__all__ = ["inspect_character"]


def inspect_character(file: Path, map_file: Path | None = None) -> tuple[dict, str]:
    """Summary of a character or mocap file's rig and the mapping TOML text.

    Returns:
        ``(summary, toml_text)``; the summary has ``file``, ``format``, ``bones``, ``units``,
        ``scale_above``, ``height_m`` (rest extent of the joints, floor to the highest joint),
        ``skeleton_height_m`` (:func:`mocanet_anim.skeleton.height` of the mapped joints), ``rest_pose``, ``profile``, ``mapping`` (role -> bone),
        ``sources`` (role -> where it came from), ``missing`` (required roles not found),
        ``unmapped`` (bones that play no role and are not driven) and ``driven``. A BVH file's also
        has ``up_axis``, ``mapped_on`` (``"offsets"``, the rest pose, or ``"frame 0"``) and
        ``mocap_profile`` (the mocap profile ``convert`` uses for it without a mapping file, or
        ``None``).

    Raises:
        RigError, FormatError, InputError: see :func:`mocanet_anim.formats.character.read_character`.
            An unresolvable skeleton does not raise here: ``missing`` lists what is needed.
    """
    explicit = rmap.read_mapping_toml(map_file) if map_file is not None else None
    if file.suffix.lower() == ".bvh":
        return _inspect_bvh(file, explicit)
    from mocanet_anim.formats.character import read_character_skeleton  # noqa: PLC0415

    sk = read_character_skeleton(file)
    m = rmap.auto_map(sk.names, sk.parents, sk.offsets, sk.rest_rotations, explicit=explicit, where=str(file))
    summary = _summary(file, sk.format, sk.names, sk.parents, sk.offsets, sk.rest_rotations, sk.units, m)
    summary["scale_above"] = float(sk.scale_above)
    return summary, rmap.mapping_toml(sk.names, m, str(file))


def _inspect_bvh(file: Path, explicit: dict[str, str] | None) -> tuple[dict, str]:
    from mocanet_anim.formats.bvh import read_bvh  # noqa: PLC0415
    from mocanet_anim.mocap import fitting_profile  # noqa: PLC0415
    from mocanet_anim.mocap_map import map_bvh_skeleton  # noqa: PLC0415

    bvh = read_bvh(file)
    sm = map_bvh_skeleton(bvh, explicit=explicit, build=False)
    summary = _summary(file, "BVH", sm.names, sm.parents, sm.offsets, sm.rest_rotations, bvh.units, sm.mapping)
    prof = fitting_profile(bvh) if explicit is None else None
    summary.update(up_axis=sm.up, mapped_on=sm.rest, mocap_profile=prof.name if prof is not None else None)
    return summary, rmap.mapping_toml(sm.names, sm.mapping, str(file))


def _summary(
    file: Path,
    fmt: str,
    names: tuple[str, ...],
    parents: np.ndarray,
    offsets: np.ndarray,
    rest_rotations: np.ndarray,
    units: str,
    m: rmap.Mapping,
) -> dict:
    summary: dict = {
        "file": str(file),
        "format": fmt,
        "bones": len(names),
        "units": units,
        "scale_above": 1.0,
        "profile": m.profile,
        "mapping": {r: names[b] for r, b in m.bones.items()},
        "sources": dict(m.source),
        "missing": m.missing(),
        "height_m": None,
        "skeleton_height_m": None,
        "rest_pose": None,
        "driven": [],
        "unmapped": [],
    }
    if not m.missing():
        rig = rmap.build_rig(file.stem, names, parents, offsets, rest_rotations, m, units=units, where=str(file))
        pos, _ = rig.rest_world()
        summary["height_m"] = round(float(pos[:, 1].max() - pos[:, 1].min()), 4)
        summary["skeleton_height_m"] = round(float(rig.height), 4)
        summary["rest_pose"] = rmap.rest_pose_kind(rig.canonical_rest_joints())
        driven = set(rig.driven_bones)
        summary["driven"] = [names[b] for b in sorted(driven)]
    roles = set(m.bones.values()) | {names.index(n) for n in summary["driven"]}
    summary["unmapped"] = [n for i, n in enumerate(names) if i not in roles]
    return summary
