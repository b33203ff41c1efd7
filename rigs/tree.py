"""The bone tree of a skeleton given as arrays: parents ``(B,)`` (-1 for the root, parents first).

Children, ancestors, chains between bones, and the rest world pose
(:func:`~mocanet_anim.rigs.kinematics.world_pose` of the rest offsets and rotations).
"""

from __future__ import annotations

import numpy as np

from mocanet_anim.rigs.kinematics import world_pose

__all__ = ["ancestors", "chain_between", "children", "common_ancestor", "rest_world"]


def children(parents: np.ndarray) -> list[list[int]]:
    """The children of each bone, ``[[child, ...] for each bone]``."""
    kids: list[list[int]] = [[] for _ in range(len(parents))]
    for b, p in enumerate(parents.tolist()):
        if p >= 0:
            kids[p].append(b)
    return kids


def ancestors(parents: np.ndarray, b: int) -> list[int]:
    """``b`` and its ancestors, from ``b`` up to the root."""
    out = [b]
    while parents[out[-1]] >= 0:
        out.append(int(parents[out[-1]]))
    return out


def common_ancestor(parents: np.ndarray, a: int, b: int) -> int:
    """The lowest common ancestor of bones ``a`` and ``b`` (the root, 0, when none is found)."""
    up = set(ancestors(parents, a))
    for x in ancestors(parents, b):
        if x in up:
            return x
    return 0


def chain_between(parents: np.ndarray, top: int, bottom: int) -> list[int] | None:
    """Bones from ``top`` (included) down to ``bottom`` (included), or None if not an ancestor."""
    chain = ancestors(parents, bottom)
    if top not in chain:
        return None
    return list(reversed(chain[: chain.index(top) + 1]))


def rest_world(parents: np.ndarray, offsets: np.ndarray, rest_rotations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rest world positions ``(B, 3)`` and rotations ``(B, 3, 3)`` of a skeleton."""
    return world_pose(parents, np.asarray(offsets, dtype=np.float64), np.asarray(rest_rotations, dtype=np.float64))
