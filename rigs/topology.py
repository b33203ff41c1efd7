"""Mapping roles from the tree's structure and the rest geometry alone (bone names are not used).

The topology fallback of :func:`mocanet_anim.rigs.mapping.auto_map`: the pelvis, the two legs, the
two arms and the spine chain are found from the tree and the rest pose (the feet are the lowest
leaves on each side, the hands the outermost leaves, the head the highest leaf), whichever way the
character faces at rest: left and right follow from the facing, told by the toes, the knees' bend
or the head. Arrays as in :mod:`mocanet_anim.rigs.mapping` (world frame, Y up, metres).
"""

from __future__ import annotations

import numpy as np

from mocanet_anim.rigs.roles import Mapping
from mocanet_anim.rigs.tree import chain_between, children, common_ancestor, rest_world

__all__ = ["map_by_topology", "topology_facing"]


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
    # a short helper bone at the limb's root (CMU's buttock above the thigh): the limb starts below it
    i, k = path.index(pair[0]), path.index(pair[1])
    if k > i + 1 and 1e-6 < float(np.linalg.norm(pos[path[i + 1]] - pos[path[i]])) < 0.06 * total:
        pair = (path[i + 1], pair[1])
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
    parents: np.ndarray,
    pos: np.ndarray,
    kids: list[list[int]],
    low: list[int],
    high: list[int],
    side: np.ndarray,
    span: float,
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
    pelvis = common_ancestor(parents, l_leaf, r_leaf)
    chest = common_ancestor(parents, l_hand_leaf, r_hand_leaf)
    if chain_between(parents, pelvis, chest) is None:
        return m, {}
    others = [
        b
        for b in high
        if b not in (l_hand_leaf, r_hand_leaf)
        and chain_between(parents, chest, b) is not None
        and common_ancestor(parents, b, l_hand_leaf) == chest
        and common_ancestor(parents, b, r_hand_leaf) == chest
    ]
    if not others:
        return m, {}
    top_leaf = max(others, key=lambda b: pos[b, 1])
    m.bones["pelvis"] = pelvis
    head_path = chain_between(parents, chest, top_leaf)[1:]  # type: ignore[index]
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
        arm = chain_between(parents, chest, hand_leaf)[1:]  # type: ignore[index]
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
        leg = chain_between(parents, pelvis, foot_leaf)[1:]  # type: ignore[index]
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


def _facing_cues(
    pos: np.ndarray, kids: list[list[int]], m: Mapping, foot_leaves: dict[str, int], span: float
) -> dict[str, np.ndarray]:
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


def topology_facing(
    parents: np.ndarray, offsets: np.ndarray, rest_rotations: np.ndarray
) -> tuple[np.ndarray, str] | None:
    """The horizontal direction the character faces in its rest pose, and the cue that told it.

    Returns:
        ``(forward (3,) unit vector with Y = 0, cue)``, the cue being ``"toes"``, ``"knees"``,
        ``"head"`` or ``"default"`` (no cue: the side of the body's lateral axis nearer +Z), or
        ``None`` when the skeleton does not look like a body.
    """
    found = _topology(np.asarray(parents), np.asarray(offsets), np.asarray(rest_rotations))
    return None if found is None else (found[1], found[2])


def _topology(
    parents: np.ndarray, offsets: np.ndarray, rest_rotations: np.ndarray
) -> tuple[Mapping, np.ndarray, str] | None:
    pos, _ = rest_world(parents, offsets, rest_rotations)
    kids = children(parents)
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
