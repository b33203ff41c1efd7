"""Map an arbitrary humanoid skeleton onto the 15 canonical joints and build a :class:`Rig` for it.

Works on plain arrays (never reads files): bone names ``(B,)``, parents ``(B,)`` (-1 for the root,
parents first), rest local translations ``(B, 3)`` metres and rest local rotations ``(B, 4)``
(w, x, y, z), all in the project's world frame (Y up, the character faces +Z, X to its left; the
topology fallback also takes characters that face any other horizontal direction at rest).

Mapping has three sources, in order of precedence:

1. an explicit mapping (``{role: bone name}``, e.g. from a ``--map`` TOML file);
2. name profiles (``rigs/profiles/bone_profiles.toml``: Mixamo with any ``mixamorig\\d*[:_]`` prefix,
   UE4/UE5 mannequin, Rigify ``DEF-`` bones, SMPL/SMPL-X, CMU/Bandai-style BVH, VRM humanoid);
3. a topology fallback: the pelvis, the two legs, the two arms and the spine chain are found from
   the tree's structure and the rest geometry (the feet are the lowest leaves on each side, the
   hands the outermost leaves, the head the highest leaf), whichever way the character faces at
   rest: left and right follow from the facing, told by the toes, the knees' bend or the head.

Roles (:data:`ROLES`): ``pelvis``, ``neck`` (optional), ``head``, ``l_/r_clavicle`` (optional),
``upper_arm``, ``forearm``, ``hand``, ``thigh``, ``shin``, ``foot`` for each side. From the roles,
:func:`build_rig` derives the canonical sites (shoulders at the upper arms' heads, the neck between
them, the nose ahead of and above the head bone, hips at the thighs' heads, ...) and the IK drives
(pelvis, spine chain, neck chain, and upper arm, forearm, thigh and shin on each side). Bones
between a limb's driven bones (twist segments such as Rigify's ``upper_arm.L.001``) follow their
parent rigidly.
"""

from __future__ import annotations

import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim.errors import RigError
from mocanet_anim.rigs import rotations as rot
from mocanet_anim.rigs.rig import Drive, Rig, Site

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
    "mapping_toml",
    "read_mapping_toml",
]

PROFILES_FILE = Path(__file__).resolve().parent / "profiles" / "bone_profiles.toml"

_SIDED = ("clavicle", "upper_arm", "forearm", "hand", "thigh", "shin", "foot")
#: Every mapping role, in the order they are reported.
ROLES: tuple[str, ...] = ("pelvis", "neck", "head") + tuple(f"{s}_{r}" for r in _SIDED for s in ("l", "r"))
#: Roles without which no rig can be built.
REQUIRED_ROLES: tuple[str, ...] = tuple(r for r in ROLES if r != "neck" and not r.endswith("clavicle"))

_MAP_HELP = (
    "write a mapping TOML with a [map] table of role = \"bone name\" (roles: "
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


# --------------------------------------------------------------------------------------------
# tree helpers


def _children(parents: np.ndarray) -> list[list[int]]:
    kids: list[list[int]] = [[] for _ in range(len(parents))]
    for b, p in enumerate(parents.tolist()):
        if p >= 0:
            kids[p].append(b)
    return kids


def _ancestors(parents: np.ndarray, b: int) -> list[int]:
    """``b`` and its ancestors, from ``b`` up to the root."""
    out = [b]
    while parents[out[-1]] >= 0:
        out.append(int(parents[out[-1]]))
    return out


def _lca(parents: np.ndarray, a: int, b: int) -> int:
    up = set(_ancestors(parents, a))
    for x in _ancestors(parents, b):
        if x in up:
            return x
    return 0


def _path(parents: np.ndarray, top: int, bottom: int) -> list[int] | None:
    """Bones from ``top`` (included) down to ``bottom`` (included), or None if not an ancestor."""
    chain = _ancestors(parents, bottom)
    if top not in chain:
        return None
    return list(reversed(chain[: chain.index(top) + 1]))


def rest_world(parents: np.ndarray, offsets: np.ndarray, rest_rotations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rest world positions ``(B, 3)`` and rotations ``(B, 3, 3)`` of a skeleton."""
    local = rot.quat_to_matrix(np.asarray(rest_rotations, dtype=np.float64))
    n = len(parents)
    pos = np.zeros((n, 3))
    rw = np.zeros((n, 3, 3))
    for b, p in enumerate(np.asarray(parents).tolist()):
        if p < 0:
            pos[b], rw[b] = offsets[b], local[b]
        else:
            pos[b] = pos[p] + rw[p] @ offsets[b]
            rw[b] = rw[p] @ local[b]
    return pos, rw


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
# topology


def _leaf_of(kids: list[list[int]], b: int) -> list[int]:
    out, stack = [], [b]
    while stack:
        x = stack.pop()
        if not kids[x]:
            out.append(x)
        stack.extend(kids[x])
    return out


def _split_limb(path: list[int], pos: np.ndarray) -> tuple[int, int]:
    """Pick (root joint, middle joint) on ``path`` (the last element is the limb's end bone).

    The two limb segments of a human arm or leg have similar lengths; short bones before them
    (a clavicle) are skipped and segmented bones (twist bones in the chain) merged.
    """
    end = pos[path[-1]]
    best, pair = float("inf"), (path[0], path[min(1, len(path) - 1)])
    total = float(np.linalg.norm(end - pos[path[0]])) + 1e-9
    for i in range(len(path) - 1):
        for k in range(i + 1, len(path) - 1):
            a = float(np.linalg.norm(pos[path[k]] - pos[path[i]]))
            c = float(np.linalg.norm(end - pos[path[k]]))
            score = abs(a - c) / total + 0.5 * (1.0 - (a + c) / total)
            if score < best:
                best, pair = score, (path[i], path[k])
    return pair


def _end_bone(path: list[int], pos: np.ndarray, ratio: float) -> int:
    """The last "real" bone of a path to a leaf: a leaf end joint shorter than ``ratio`` x its parent's bone is dropped."""
    if len(path) >= 3:
        leaf, par, gp = path[-1], path[-2], path[-3]
        if np.linalg.norm(pos[leaf] - pos[par]) < ratio * np.linalg.norm(pos[par] - pos[gp]):
            return par
    return path[-1]


_UP = np.array([0.0, 1.0, 0.0])


def _flat(v: np.ndarray) -> np.ndarray:
    """``v`` with its vertical (Y) component removed."""
    out = np.array(v, dtype=np.float64)
    out[..., 1] = 0.0
    return out


def _lateral_axis(pos: np.ndarray, high: list[int]) -> np.ndarray | None:
    """The horizontal direction between the two upper leaves farthest apart (the hands), sign arbitrary."""
    if len(high) < 2:
        return None
    p = _flat(pos[high])  # (H, 3)
    dist = np.linalg.norm(p[:, None] - p[None], axis=-1)  # (H, H)
    a, b = np.unravel_index(int(np.argmax(dist)), dist.shape)
    if dist[a, b] < 1e-9:
        return None
    return (p[a] - p[b]) / dist[a, b]


def _sided_topology(
    parents: np.ndarray, pos: np.ndarray, kids: list[list[int]], low: list[int], high: list[int], side: np.ndarray, span: float
) -> tuple[Mapping, dict[str, int]]:
    """Roles with ``l_`` on the ``+side`` half of the body (the caller decides which half is the left).

    Returns:
        The mapping (empty when the structure is not a body) and the foot leaves ``{"l": b, "r": b}``.
    """
    m = Mapping(profile="topology")
    s = pos @ side  # (B,) position across the body
    cx = float(np.median(s))
    y = np.round((pos[:, 1] - pos[:, 1].min()) / span, 6)  # heights compared without float noise
    lf = [b for b in low if s[b] > cx]
    rf = [b for b in low if s[b] < cx]
    if not lf or not rf or not high:
        return m, {}
    l_leaf = min(lf, key=lambda b: (y[b], -s[b]))
    r_leaf = min(rf, key=lambda b: (y[b], s[b]))
    l_hand_leaf = max(high, key=lambda b: s[b])
    r_hand_leaf = min(high, key=lambda b: s[b])
    if s[l_hand_leaf] <= cx or s[r_hand_leaf] >= cx:
        return m, {}
    pelvis = _lca(parents, l_leaf, r_leaf)
    chest = _lca(parents, l_hand_leaf, r_hand_leaf)
    if _path(parents, pelvis, chest) is None:
        return m, {}
    others = [b for b in high if b not in (l_hand_leaf, r_hand_leaf) and _path(parents, chest, b) is not None
              and _lca(parents, b, l_hand_leaf) == chest and _lca(parents, b, r_hand_leaf) == chest]  # fmt: skip
    if not others:
        return m, {}
    top_leaf = max(others, key=lambda b: pos[b, 1])
    m.bones["pelvis"] = pelvis
    head_path = _path(parents, chest, top_leaf)[1:]  # type: ignore[index]
    if head_path:
        head = head_path[-1]
        # a leaf much longer than its parent bone is an end joint (HeadTop_End): the head is its parent
        if len(head_path) >= 2:
            leaf, par = head_path[-1], head_path[-2]
            prev = pos[par] - (pos[head_path[-3]] if len(head_path) >= 3 else pos[chest])
            head = par if np.linalg.norm(pos[leaf] - pos[par]) > 1.3 * np.linalg.norm(prev) else leaf
        m.bones["head"] = head
        if head_path[0] != head:
            m.bones["neck"] = head_path[0]
    for sd, hand_leaf, foot_leaf in (("l", l_hand_leaf, l_leaf), ("r", r_hand_leaf, r_leaf)):
        arm = _path(parents, chest, hand_leaf)[1:]  # type: ignore[index]
        hand = next((b for b in arm if len(kids[b]) >= 2), None)
        if hand is None:
            hand = _end_bone(arm, pos, 0.6)
        arm = arm[: arm.index(hand) + 1]
        if len(arm) < 3:
            return Mapping(profile="topology"), {}
        up, fore = _split_limb(arm, pos)
        if arm.index(up) > 0:
            m.bones[f"{sd}_clavicle"] = arm[0]
        m.bones[f"{sd}_upper_arm"], m.bones[f"{sd}_forearm"], m.bones[f"{sd}_hand"] = up, fore, hand
        leg = _path(parents, pelvis, foot_leaf)[1:]  # type: ignore[index]
        foot = None
        for i, b in enumerate(leg[:-1]):
            d = pos[leg[i + 1]] - pos[b]
            if i >= 2 and abs(d[1]) < np.hypot(d[0], d[2]):
                foot = b
                break
        foot = leg[-1] if foot is None else foot
        leg = leg[: leg.index(foot) + 1]
        if len(leg) < 3:
            return Mapping(profile="topology"), {}
        thigh, shin = _split_limb(leg, pos)
        m.bones[f"{sd}_thigh"], m.bones[f"{sd}_shin"], m.bones[f"{sd}_foot"] = thigh, shin, foot
    return m, {"l": l_leaf, "r": r_leaf}


def _facing_cues(pos: np.ndarray, kids: list[list[int]], m: Mapping, foot_leaves: dict[str, int], span: float) -> dict[str, np.ndarray]:
    """Horizontal vectors that point the way the character faces, one per cue found in the rest pose.

    * ``toes``: from each ankle (the foot bone) to its foot's lowest leaf (the toe end): toes point forward.
    * ``knees``: each knee's offset from its hip-ankle line: knees bend forward.
    * ``head``: from the neck's base to the leaves of the head (head top, eyes, jaw, nose): the head
      sits over or ahead of the neck and its features face forward.

    A cue is left out when it is too small to tell (toes under 2 %, the others under 0.5 % of the
    figure's height).
    """
    b = m.bones
    cues: dict[str, np.ndarray] = {}
    toes = np.zeros(3)
    for sd in ("l", "r"):
        foot, leaf = b[f"{sd}_foot"], foot_leaves[sd]
        if leaf != foot:
            toes += _flat(pos[leaf] - pos[foot])
    if np.linalg.norm(toes) > 0.02 * span:
        cues["toes"] = toes
    knees = np.zeros(3)
    for sd in ("l", "r"):
        hip, knee, ankle = pos[b[f"{sd}_thigh"]], pos[b[f"{sd}_shin"]], pos[b[f"{sd}_foot"]]
        d = ankle - hip
        along = float((knee - hip) @ d) / max(float(d @ d), 1e-12)
        knees += _flat(knee - (hip + along * d))
    if np.linalg.norm(knees) > 0.005 * span:
        cues["knees"] = knees
    head = b["head"]
    base = b.get("neck", head)
    ends = _leaf_of(kids, head)
    face = np.mean([_flat(pos[e] - pos[base]) for e in ends], axis=0)
    if np.linalg.norm(face) > 0.005 * span:
        cues["head"] = face
    return cues


def _swap_sides(m: Mapping) -> Mapping:
    out = Mapping(profile=m.profile)
    for role, bone in m.bones.items():
        if role[:2] in ("l_", "r_"):
            role = ("r_" if role[0] == "l" else "l_") + role[2:]
        out.bones[role] = bone
    out.source = {r: m.source.get(r, "topology") for r in out.bones}
    return out


def topology_facing(parents: np.ndarray, offsets: np.ndarray, rest_rotations: np.ndarray) -> tuple[np.ndarray, str] | None:
    """The horizontal direction the character faces in its rest pose, and the cue that told it.

    Returns:
        ``(forward (3,) unit vector with Y = 0, cue)``, the cue being ``"toes"``, ``"knees"``,
        ``"head"`` or ``"default"`` (no cue: the side of the body's lateral axis nearer +Z), or
        ``None`` when the skeleton does not look like a body.
    """
    found = _topology(np.asarray(parents), np.asarray(offsets), np.asarray(rest_rotations))
    return None if found is None else (found[1], found[2])


def _topology(parents: np.ndarray, offsets: np.ndarray, rest_rotations: np.ndarray) -> tuple[Mapping, np.ndarray, str] | None:
    pos, _ = rest_world(parents, offsets, rest_rotations)
    kids = _children(parents)
    leaves = [b for b in range(len(parents)) if not kids[b]]
    if len(leaves) < 5:
        return None
    ymin, ymax = float(pos[:, 1].min()), float(pos[:, 1].max())
    span = max(ymax - ymin, 1e-9)
    low = [b for b in leaves if pos[b, 1] < ymin + 0.35 * span]
    high = [b for b in leaves if pos[b, 1] >= ymin + 0.35 * span]
    side = _lateral_axis(pos, high)
    if side is None:
        return None
    m, foot_leaves = _sided_topology(parents, pos, kids, low, high, side, span)
    if m.missing():
        return None
    # with `side` as the character's left, it faces side x up (X left, Y up -> Z forward)
    ahead = np.cross(side, _UP)
    cues = _facing_cues(pos, kids, m, foot_leaves, span)
    sign, cue = (1.0 if ahead[2] >= 0 else -1.0), "default"
    for name in ("toes", "knees", "head"):
        if name in cues:
            sign, cue = (1.0 if float(cues[name] @ ahead) >= 0 else -1.0), name
            break
    if sign < 0:
        m = _swap_sides(m)
    return m, sign * ahead, cue


def map_by_topology(parents: np.ndarray, offsets: np.ndarray, rest_rotations: np.ndarray) -> Mapping:
    """Find the roles from the tree and the rest geometry (names are not used); any facing.

    The character may face any horizontal direction at rest. The body's lateral axis is the
    horizontal line between the two upper leaves farthest apart (the hands); the feet are the
    lowest leaves on either side of it, the hands the outermost upper leaves, the head the highest
    remaining leaf. The pelvis is the last common ancestor of the feet; the chest that of the
    hands. Which side is the character's left follows from the way it faces (left = up x forward),
    told by the first of these cues present in the rest pose: the toes point forward (from each
    ankle to its foot's lowest leaf), the knees bend forward, the head's end joints (head top,
    eyes, nose) sit ahead of the neck. With none of them, the character is taken to face the side
    nearer +Z (the project's convention).
    """
    found = _topology(np.asarray(parents), np.asarray(offsets), np.asarray(rest_rotations))
    if found is None:
        return Mapping(profile="topology")
    m = found[0]
    for r in m.bones:
        m.source[r] = "topology"
    return m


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
                raise RigError(f"{where}: the mapping gives '{bname}' for {role}, but the skeleton has no bone of that name")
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


def unresolved_message(where: str, names: list[str] | tuple[str, ...], m: Mapping) -> str:
    """One line: what was found, what is missing, and how to write ``--map``."""
    found = ", ".join(f"{r}={names[b]}" for r, b in m.bones.items()) or "nothing"
    return (
        f"{where}: cannot map the skeleton ({len(names)} bones) onto the body: missing {', '.join(m.missing())}; "
        f"found {found}; {_MAP_HELP}"
    )


# --------------------------------------------------------------------------------------------
# building the rig


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-12)


def rest_pose_kind(joints: np.ndarray) -> str:
    """``"T-pose"``, ``"A-pose"`` or ``"other"`` from canonical rest joints ``(15, 3)``.

    T-pose: both upper arms within 20° of horizontal; A-pose: 20°–65° below horizontal; legs must
    be within 20° of vertical for either.
    """
    j = np.asarray(joints)
    kinds = []
    for s, e in ((skeleton.L_SHOULDER, skeleton.L_ELBOW), (skeleton.R_SHOULDER, skeleton.R_ELBOW)):
        d = _unit(j[e] - j[s])
        kinds.append(float(np.degrees(np.arcsin(np.clip(-d[1], -1, 1)))))  # degrees below horizontal
    legs_ok = all(
        np.degrees(np.arccos(np.clip(-_unit(j[k] - j[h])[1], -1, 1))) < 20
        for h, k in ((skeleton.L_HIP, skeleton.L_KNEE), (skeleton.R_HIP, skeleton.R_KNEE))
    )
    if legs_ok and all(abs(a) < 20 for a in kinds):
        return "T-pose"
    if legs_ok and all(20 <= a <= 65 for a in kinds):
        return "A-pose"
    return "other"


def build_rig(
    name: str,
    names: list[str] | tuple[str, ...],
    parents: np.ndarray,
    offsets: np.ndarray,
    rest_rotations: np.ndarray,
    mapping: Mapping,
    *,
    units: str = "m",
    description: str = "",
    source: str = "",
    path: Path | None = None,
    where: str = "skeleton",
) -> Rig:
    """A :class:`Rig` for a character skeleton and its role mapping.

    Args:
        name: rig name (the character file's stem).
        names, parents, offsets, rest_rotations: the skeleton (see the module docstring).
        mapping: the roles (:func:`auto_map`); every role of :data:`REQUIRED_ROLES` is needed.
        units: the units the character file was written in (``"m"`` or ``"cm"``), kept for output.
        description, source, path: carried into the rig.
        where: the file's name, for messages.

    Raises:
        RigError: required roles missing, or roles that do not form a body (an upper arm not
            below the chest, a hand not below its forearm...).
    """
    names = tuple(str(n) for n in names)
    parents = np.asarray(parents, dtype=np.int64)
    offsets = np.asarray(offsets, dtype=np.float64).reshape(-1, 3)
    rquat = rot.quat_normalize(np.asarray(rest_rotations, dtype=np.float64).reshape(-1, 4))
    if mapping.missing():
        raise RigError(unresolved_message(where, names, mapping))
    b = mapping.bones
    pos, rw = rest_world(parents, offsets, rquat)

    def chain(top: int, bottom: int, what: str) -> list[int]:
        p = _path(parents, top, bottom)
        if p is None:
            raise RigError(
                f"{where}: bone '{names[bottom]}' ({what}) is not below '{names[top]}'; fix the mapping with --map"
            )
        return p

    chest = _lca(parents, b["l_upper_arm"], b["r_upper_arm"])
    pelvis = b["pelvis"]
    spine = chain(pelvis, chest, "the chest")[1:]
    for side in ("l", "r"):
        chain(b[f"{side}_upper_arm"], b[f"{side}_forearm"], f"{side}_forearm")
        chain(b[f"{side}_forearm"], b[f"{side}_hand"], f"{side}_hand")
        chain(pelvis, b[f"{side}_thigh"], f"{side}_thigh")
        chain(b[f"{side}_thigh"], b[f"{side}_shin"], f"{side}_shin")
        chain(b[f"{side}_shin"], b[f"{side}_foot"], f"{side}_foot")
    head = b["head"]
    neck_top = b.get("neck", head)
    if _path(parents, chest, neck_top) is None:
        raise RigError(f"{where}: the head '{names[head]}' is not below the chest '{names[chest]}'; fix the mapping with --map")
    neck_chain = chain(neck_top, head, "head")
    # a neck bone that hangs from a spine bone below the chest: start the neck chain at the chest's child
    full = chain(chest, head, "head")[1:]
    if neck_top == head and full:
        neck_chain = full
    spine = [x for x in spine if x not in neck_chain]

    # canonical sites -----------------------------------------------------------------------
    jb = skeleton.JOINT_INDEX

    def head_site(bone: int) -> Site:
        return Site((bone,), np.zeros((1, 3)))

    sites: list[Site | None] = [None] * skeleton.NUM_JOINTS
    for side in ("l", "r"):
        sites[jb[f"{side}_shoulder"]] = head_site(b[f"{side}_upper_arm"])
        sites[jb[f"{side}_elbow"]] = head_site(b[f"{side}_forearm"])
        sites[jb[f"{side}_wrist"]] = head_site(b[f"{side}_hand"])
        sites[jb[f"{side}_hip"]] = head_site(b[f"{side}_thigh"])
        sites[jb[f"{side}_knee"]] = head_site(b[f"{side}_shin"])
        sites[jb[f"{side}_ankle"]] = head_site(b[f"{side}_foot"])
    sites[jb["neck"]] = Site((b["r_upper_arm"], b["l_upper_arm"]), np.zeros((2, 3)))
    sites[jb["mid_hip"]] = Site((b["r_thigh"], b["l_thigh"]), np.zeros((2, 3)))
    # facing: X to the left, Y up -> forward = left x up
    left = pos[b["l_thigh"]] - pos[b["r_thigh"]] + pos[b["l_upper_arm"]] - pos[b["r_upper_arm"]]
    left[1] = 0.0
    up = np.array([0.0, 1.0, 0.0])
    fwd = _unit(np.cross(_unit(left), up))
    shoulder_mid = 0.5 * (pos[b["l_upper_arm"]] + pos[b["r_upper_arm"]])
    hip_mid = 0.5 * (pos[b["l_thigh"]] + pos[b["r_thigh"]])
    torso = float(np.linalg.norm(shoulder_mid - hip_mid))
    if torso < 1e-6:
        raise RigError(f"{where}: the shoulders and hips of the mapping coincide; fix the mapping with --map")
    # the nose: in proportion to the torso (Mixamo-like: 7 cm up, 11 cm ahead of the head joint for a ~50 cm torso)
    nose_world = pos[head] + torso * (0.14 * up + 0.22 * fwd)
    if pos[head, 1] < shoulder_mid[1] - 0.05 * torso:
        raise RigError(f"{where}: the head '{names[head]}' is below the shoulders at rest; fix the mapping with --map")
    sites[jb["nose"]] = Site((head,), (rw[head].T @ (nose_world - pos[head]))[None, :])
    j = skeleton.JOINT_INDEX
    site_t = tuple(s for s in sites if s is not None)
    assert len(site_t) == skeleton.NUM_JOINTS

    # drives --------------------------------------------------------------------------------
    drives = [Drive((pelvis,), (j["r_hip"], j["l_hip"]), twist=(j["mid_hip"], j["neck"]))]
    if spine:
        drives.append(Drive(tuple(spine), (j["mid_hip"], j["neck"]), twist=(j["r_shoulder"], j["l_shoulder"])))
    drives.append(Drive(tuple(neck_chain), (j["neck"], j["nose"])))
    for side, sgn in (("r", "r"), ("l", "l")):
        for up_b, lo_b, a, m_, e, bend in (
            (f"{side}_upper_arm", f"{side}_forearm", f"{sgn}_shoulder", f"{sgn}_elbow", f"{sgn}_wrist", fwd),
            (f"{side}_thigh", f"{side}_shin", f"{sgn}_hip", f"{sgn}_knee", f"{sgn}_ankle", -fwd),
        ):
            plane = (j[a], j[m_], j[e])
            drives.append(Drive((b[up_b],), (j[a], j[m_]), plane=plane, bend=bend.copy()))
            drives.append(Drive((b[lo_b],), (j[m_], j[e]), plane=plane, bend=bend.copy()))
    used: dict[int, int] = {}
    for k, dr in enumerate(drives):
        for x in dr.bones:
            if x in used:
                raise RigError(f"{where}: bone '{names[x]}' plays two roles in the mapping; fix the mapping with --map")
            used[x] = k
    drives.sort(key=lambda dr: dr.bones[0])
    rig = Rig(
        name=name,
        description=description,
        source=source,
        units=units,
        scale_to_m=0.01 if units == "cm" else 1.0,
        up="+Y",
        forward="+Z",
        bone_names=names,
        parents=parents,
        offsets=offsets,
        rest_rotations=rquat,
        sites=site_t,
        drives=tuple(drives),
        path=path,
    )
    cj = rig.canonical_rest_joints()
    for dr in rig.drives:
        a0 = cj[dr.aim[1]] - cj[dr.aim[0]]
        if np.linalg.norm(a0) < 1e-6:
            raise RigError(
                f"{where}: bone '{names[dr.bones[0]]}': the rest positions of its joints coincide; fix the mapping with --map"
            )
    return rig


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
            lines.append(f"# {role} = \"\"  # not found")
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
        raise RigError(f"{p}: no [map] table; write lines such as l_upper_arm = \"LeftArm\" under [map]")
    out: dict[str, str] = {}
    for k, v in table.items():
        if k not in ROLES:
            raise RigError(f"{p}: unknown role '{k}' in [map]; roles are {', '.join(ROLES)}")
        if not isinstance(v, str) or not v:
            raise RigError(f"{p}: [map] {k} must be a bone name (a non-empty string), got {v!r}")
        out[k] = v
    return out
