"""Map an arbitrary humanoid skeleton onto the 15 canonical joints (and build a rig for it).

Works on plain arrays (never reads files): bone names ``(B,)``, parents ``(B,)`` (-1 for the root,
parents first), rest local translations ``(B, 3)`` metres and rest local rotations ``(B, 4)``
(w, x, y, z), all in the project's world frame (Y up, the character faces +Z, X to its left; the
topology fallback also takes characters that face any other horizontal direction at rest).

Mapping has three sources, in order of precedence:

1. an explicit mapping (``{role: bone name}``, e.g. from a ``--map`` TOML file);
2. name profiles (``rigs/profiles/bone_profiles.toml``: Mixamo with any ``mixamorig\\d*[:_]`` prefix,
   UE4/UE5 mannequin, Rigify ``DEF-`` bones, SMPL/SMPL-X, CMU/Bandai-style BVH, VRM humanoid);
3. a topology fallback (:mod:`mocanet_anim.rigs.topology`): the pelvis, the legs, the arms and the
   spine chain found from the tree's structure and the rest geometry, whichever way the character
   faces at rest.

The roles and the :class:`Mapping` record live in :mod:`mocanet_anim.rigs.roles`; from the roles,
:func:`build_rig` (:mod:`mocanet_anim.rigs.build`) derives the rig's sites and IK drives. This
module also reads and writes the ``--map`` TOML files. Every name of the mapping API stays
importable from here.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path
from typing import Any

import numpy as np

from mocanet_anim.errors import RigError
from mocanet_anim.rigs.build import build_rig, rest_pose_kind
from mocanet_anim.rigs.roles import REQUIRED_ROLES, ROLES, Mapping, unresolved_message
from mocanet_anim.rigs.topology import map_by_topology, topology_facing
from mocanet_anim.rigs.tree import rest_world

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = [
    "ROLES",
    "REQUIRED_ROLES",
    "Mapping",
    "load_profiles",
    "normalize_name",
    "map_by_profiles",
    "map_by_topology",
    "topology_facing",
    "auto_map",
    "build_rig",
    "rest_pose_kind",
    "rest_world",
    "mapping_toml",
    "read_mapping_toml",
    "unresolved_message",
]

PROFILES_FILE = Path(__file__).resolve().parent / "profiles" / "bone_profiles.toml"


# --------------------------------------------------------------------------------------------
# name profiles


def normalize_name(name: str, strip: list[str] | tuple[str, ...] = ()) -> str:
    """Compare form of a bone name: prefixes in ``strip`` removed, lower case, letters and digits only."""
    s = name
    for pat in strip:
        s = re.sub(pat, "", s, count=1)
    return re.sub(r"[^0-9a-z]", "", s.lower())


def load_profiles(path: Path | None = None) -> dict[str, dict[str, Any]]:
    """The name profiles: ``{profile: {"strip": [regex...], role: [names...]}}``."""
    path = PROFILES_FILE if path is None else path
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    return dict(data.get("profiles", {}))


def map_by_profiles(names: list[str] | tuple[str, ...], profiles: dict[str, dict[str, Any]] | None = None) -> Mapping:
    """Map roles by bone name with the profile that matches the most roles.

    A name matches when its normalised form equals a profile name's (so ``mixamorig1:LeftArm``,
    ``mixamorig_LeftArm`` and ``LeftArm`` all match Mixamo's ``LeftArm``).
    """
    profiles = load_profiles() if profiles is None else profiles
    best = Mapping(profile="")
    for pname, prof in profiles.items():
        strip = list(prof.get("strip", []))
        norm: dict[str, int] = {}
        for i, n in enumerate(names):
            norm.setdefault(normalize_name(n, strip), i)
        m = Mapping(profile=pname)
        for role in ROLES:
            for cand in prof.get(role, []):
                hit = norm.get(normalize_name(cand, []))
                if hit is not None and hit not in m.bones.values():
                    m.bones[role] = hit
                    m.source[role] = pname
                    break
        if len(m.bones) > len(best.bones):
            best = m
    return best


# --------------------------------------------------------------------------------------------
# the combined mapper


def auto_map(
    names: list[str] | tuple[str, ...],
    parents: np.ndarray,
    offsets: np.ndarray,
    rest_rotations: np.ndarray,
    explicit: dict[str, str] | None = None,
    where: str = "skeleton",
) -> Mapping:
    """Map the roles: explicit entries first, then the best name profile, then topology.

    Args:
        names: ``(B,)`` bone names.
        parents: ``(B,)`` parent indices, parents first.
        offsets: ``(B, 3)`` rest local translations, metres.
        rest_rotations: ``(B, 4)`` rest local rotations (w, x, y, z).
        explicit: ``{role: bone name}`` overrides (a ``--map`` file).
        where: the file's name, for messages.

    Raises:
        RigError: an explicit entry names an unknown role or bone.
    """
    names = list(names)
    m = Mapping()
    if explicit:
        for role, bname in explicit.items():
            if role not in ROLES:
                raise RigError(f"{where}: mapping role '{role}' is unknown; roles are {', '.join(ROLES)}")
            if bname not in names:
                raise RigError(
                    f"{where}: the mapping gives '{bname}' for {role}, but the skeleton has no bone of that name"
                )
            m.bones[role] = names.index(bname)
            m.source[role] = "map"
    prof = map_by_profiles(names)
    topo = Mapping()
    if len(set(REQUIRED_ROLES) & set(prof.bones)) < len(REQUIRED_ROLES):
        topo = map_by_topology(np.asarray(parents), np.asarray(offsets), np.asarray(rest_rotations))
    use = prof if len(set(REQUIRED_ROLES) & set(prof.bones)) >= len(set(REQUIRED_ROLES) & set(topo.bones)) else topo
    m.profile = "map" if explicit and all(r in m.bones for r in REQUIRED_ROLES) else (use.profile or "none")
    taken = set(m.bones.values())
    for role in ROLES:
        if role in m.bones:
            continue
        for src in (use, prof, topo):
            b = src.bones.get(role)
            if b is not None and b not in taken:
                m.bones[role] = b
                m.source[role] = src.source.get(role, src.profile)
                taken.add(b)
                break
    return m


# --------------------------------------------------------------------------------------------
# mapping files


def mapping_toml(names: list[str] | tuple[str, ...], m: Mapping, source_file: str = "") -> str:
    """The mapping as TOML text a user can edit and pass back with ``--map``."""
    lines = [
        "# Bone mapping for mocanet-anim (--map FILE). Each role names a bone of the character.",
        f"# Character: {source_file}" if source_file else "# Character: (unknown file)",
        "# Required: " + ", ".join(REQUIRED_ROLES),
        "# Optional: neck, l_clavicle, r_clavicle. Left is the character's own left.",
        "",
        "[map]",
    ]
    for role in ROLES:
        if role in m.bones:
            lines.append(f"{role} = {_toml_str(names[m.bones[role]])}  # {m.source.get(role, '')}")
        else:
            lines.append(f'# {role} = ""  # not found')
    return "\n".join(lines) + "\n"


def _toml_str(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def read_mapping_toml(path: str | Path) -> dict[str, str]:
    """Read a ``--map`` file: ``{role: bone name}``.

    Raises:
        RigError: unreadable file, TOML syntax error, no ``[map]`` table, an unknown role or a
            value that is not a string.
    """
    p = Path(path)
    if p.exists() and not p.is_file():
        raise RigError(f"mapping file '{p}' is not a regular file (a folder, device or pipe)")
    if p.is_file() and p.stat().st_size > 1 << 20:
        raise RigError(f"mapping file '{p}' is larger than 1 MiB; a mapping file is a short TOML table")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise RigError(f"mapping file '{p}' cannot be read: {getattr(exc, 'strerror', None) or exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise RigError(f"{p}: TOML syntax error: {exc}") from None
    table = data.get("map")
    if not isinstance(table, dict):
        raise RigError(f'{p}: no [map] table; write lines such as l_upper_arm = "LeftArm" under [map]')
    out: dict[str, str] = {}
    for k, v in table.items():
        if k not in ROLES:
            raise RigError(f"{p}: unknown role '{k}' in [map]; roles are {', '.join(ROLES)}")
        if not isinstance(v, str) or not v:
            raise RigError(f"{p}: [map] {k} must be a bone name (a non-empty string), got {v!r}")
        out[k] = v
    return out
