"""Mapping roles: which bone of a character plays each body part, and the :class:`Mapping` record.

Roles (:data:`ROLES`): ``pelvis``, ``neck`` (optional), ``head``, ``l_/r_clavicle`` (optional),
``upper_arm``, ``forearm``, ``hand``, ``thigh``, ``shin``, ``foot`` for each side (left is the
character's own left). :mod:`mocanet_anim.rigs.mapping` finds them; :mod:`mocanet_anim.rigs.build`
builds a rig from them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["REQUIRED_ROLES", "ROLES", "Mapping", "unresolved_message"]

_SIDED = ("clavicle", "upper_arm", "forearm", "hand", "thigh", "shin", "foot")
#: Every mapping role, in the order they are reported.
ROLES: tuple[str, ...] = ("pelvis", "neck", "head") + tuple(f"{s}_{r}" for r in _SIDED for s in ("l", "r"))
#: Roles without which no rig can be built.
REQUIRED_ROLES: tuple[str, ...] = tuple(r for r in ROLES if r != "neck" and not r.endswith("clavicle"))

_MAP_HELP = (
    'write a mapping TOML with a [map] table of role = "bone name" (roles: '
    + ", ".join(REQUIRED_ROLES)
    + "; 'mocanet-anim rig inspect FILE -o map.toml' writes one to edit) and pass it with --map"
)


@dataclass
class Mapping:
    """Which bone plays each role.

    Attributes:
        bones: ``{role: bone index}`` for the roles found.
        source: ``{role: "map" | profile name | "topology"}``, where each role came from.
        profile: the name profile that matched best, or ``"topology"``/``"map"``.
    """

    bones: dict[str, int] = field(default_factory=dict)
    source: dict[str, str] = field(default_factory=dict)
    profile: str = ""

    def missing(self) -> list[str]:
        """Required roles not found."""
        return [r for r in REQUIRED_ROLES if r not in self.bones]


def unresolved_message(where: str, names: list[str] | tuple[str, ...], m: Mapping) -> str:
    """One line: what was found, what is missing, and how to write ``--map``."""
    found = ", ".join(f"{r}={names[b]}" for r, b in m.bones.items()) or "nothing"
    return (
        f"{where}: cannot map the skeleton ({len(names)} bones) onto the body: missing {', '.join(m.missing())}; "
        f"found {found}; {_MAP_HELP}"
    )
