"""A simple body mesh generated from a skeleton: one capsule per bone, rigidly skinned.

The mesh lies in the rest (bind) pose, in the animation's world frame (metres, Y up). Each bone
segment (parent joint → child joint) gets a closed, capsule-like tube bound with weight 1 to the
parent joint, so any viewer shows a character that follows the skeleton.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mocanet_anim.formats._math import character_height, world_matrices
from mocanet_anim.types import Animation

#: Points around each ring of a capsule.
SIDES = 8
#: (fraction along the segment, fraction of the radius) of each ring, tip to tip.
_PROFILE = ((0.0, 0.0), (0.04, 0.7), (0.15, 1.0), (0.85, 1.0), (0.96, 0.7), (1.0, 0.0))


@dataclass
class BodyMesh:
    """A triangle mesh bound rigidly to joints.

    Attributes:
        positions: ``(V, 3)`` float32 rest-pose positions, metres.
        normals: ``(V, 3)`` float32 unit normals.
        indices: ``(F * 3,)`` uint32 triangle corners, counter-clockwise seen from outside.
        joints: ``(V,)`` int index of the joint each vertex follows.
    """

    positions: np.ndarray
    normals: np.ndarray
    indices: np.ndarray
    joints: np.ndarray

    @property
    def num_vertices(self) -> int:
        return int(len(self.positions))


def _ring_topology(n_caps: int) -> np.ndarray:
    """Triangle indices ``(n_caps * F * 3,)`` for ``n_caps`` capsules laid out one after another."""
    rings = len(_PROFILE) - 2  # the two tips are single points
    per = 2 + rings * SIDES
    tri = []
    first, last = 0, per - 1

    def ring(r: int, s: int) -> int:
        return 1 + r * SIDES + (s % SIDES)

    for s in range(SIDES):
        tri.append((first, ring(0, s + 1), ring(0, s)))
        tri.append((last, ring(rings - 1, s), ring(rings - 1, s + 1)))
        for r in range(rings - 1):
            a, b = ring(r, s), ring(r, s + 1)
            c, d = ring(r + 1, s), ring(r + 1, s + 1)
            tri.append((a, b, d))
            tri.append((a, d, c))
    tri = np.asarray(tri, dtype=np.int64)  # (F, 3)
    offsets = (np.arange(n_caps) * per)[:, None, None]
    return (tri[None] + offsets).reshape(-1)


def body_mesh(anim: Animation) -> BodyMesh | None:
    """Build the capsule body of ``anim``'s rest pose.

    Returns:
        The mesh, or ``None`` when the skeleton has no bone of non-zero length.
    """
    rest = world_matrices(anim, rest=True)[:, :3, 3]  # (B, 3)
    height = character_height(anim)
    segs = []
    parents = anim.parents.tolist()
    for b, p in enumerate(parents):
        if p < 0 or np.linalg.norm(rest[b] - rest[p]) <= 1e-4 * height:
            continue
        if parents[p] < 0 and rest[p][1] < 0.1 * height:
            continue  # a ground-level root bone carries the root motion; it is not part of the body
        segs.append((p, b))
    if not segs:
        return None
    par = np.array([s[0] for s in segs])
    a = rest[par]
    d = rest[[s[1] for s in segs]] - a  # (S, 3)
    length = np.linalg.norm(d, axis=-1)
    axis = d / length[:, None]
    radius = np.clip(0.15 * length, 0.004 * height, 0.035 * height)
    helper = np.where(np.abs(axis[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    v = np.cross(axis, u)

    ang = 2 * np.pi * np.arange(SIDES) / SIDES
    circle = np.cos(ang)[None, :, None] * u[:, None] + np.sin(ang)[None, :, None] * v[:, None]  # (S, SIDES, 3)
    pts = [a]
    nrm = [-axis]
    for frac, rad in _PROFILE[1:-1]:
        centre = a + frac * d
        pts.append(centre[:, None] + (rad * radius)[:, None, None] * circle)
        # smooth normals: radial on the straight part, tilted toward the tip near the ends
        tilt = 0.0 if rad == 1.0 else (-0.7 if frac < 0.5 else 0.7)
        n = circle + tilt * axis[:, None]
        nrm.append(n / np.linalg.norm(n, axis=-1, keepdims=True))
    pts.append(a + d)
    nrm.append(axis)
    per_cap = [x if x.ndim == 3 else x[:, None] for x in pts]
    per_nrm = [x if x.ndim == 3 else x[:, None] for x in nrm]
    positions = np.concatenate(per_cap, axis=1).reshape(-1, 3)  # (S * per, 3)
    normals = np.concatenate(per_nrm, axis=1).reshape(-1, 3)
    per = positions.shape[0] // len(segs)
    joints = np.repeat(par, per)
    return BodyMesh(
        positions=positions.astype(np.float32),
        normals=(normals / np.linalg.norm(normals, axis=-1, keepdims=True)).astype(np.float32),
        indices=_ring_topology(len(segs)).astype(np.uint32),
        joints=joints.astype(np.int64),
    )
