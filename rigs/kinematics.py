"""Forward kinematics: the one implementation of the interchange format's pose formula.

``W_b = W_parent · T(translation_b) · R(rotation_b)``: a bone's head sits at its parent's head plus
its local translation turned by the parent's world rotation, and its world rotation is the
parent's times its local one. Parents precede children (``parents[b] < b``; ``-1`` for a root).
Matrices act on column vectors; quaternions are (w, x, y, z).

* :func:`world_pose`: arrays (parents, local translations, local rotations) -> world positions and
  rotations, for one pose ``(B, ...)`` or a sequence ``(T, B, ...)``, optionally for a subset of
  bones (BVH readers compute only what they need).
* :func:`forward_kinematics`: an :class:`~mocanet_anim.types.Animation` -> its world pose.
"""

from __future__ import annotations

from collections.abc import Collection, Iterable

import numpy as np

from mocanet_anim.rigs import rotations as rot
from mocanet_anim.types import Animation

__all__ = ["forward_kinematics", "world_pose"]


def world_pose(
    parents: np.ndarray | Iterable[int],
    translations: np.ndarray,
    rotations: np.ndarray,
    *,
    root_translation: np.ndarray | None = None,
    bones: Iterable[int] | None = None,
    rotations_of: Collection[int] | None = None,
    product: str = "matmul",
) -> tuple[np.ndarray, np.ndarray]:
    """World positions and rotations of a skeleton's bones.

    Args:
        parents: ``(B,)`` parent index of each bone, ``-1`` for a root; parents come first.
        translations: local translations: ``(B, 3)`` constant offsets, or ``(..., B, 3)`` per frame.
            A root's translation is its world position.
        rotations: local rotations, ``(..., B, 3, 3)`` matrices or ``(..., B, 4)`` quaternions
            (w, x, y, z); the leading shape ``...`` (e.g. ``(T,)``, or none) is the output's.
        root_translation: ``(..., 3)`` world position of the root(s), used instead of their rows of
            ``translations`` (an animation's ``root_translation``).
        bones: compute only these bones, in this order (each after its parent); the other rows
            are NaN. All bones when ``None``.
        rotations_of: of ``bones``, those whose world rotation is computed (a leaf's own rotation
            is not needed for its position); the other rows stay NaN. All when ``None``.
        product: how a parent's rotation turns a translation: ``"matmul"`` (``R @ t``) or
            ``"einsum"`` (:func:`numpy.einsum`). Both are the same product; they differ in the
            last bits of float64 rounding, and each caller keeps the one its outputs were made with.

    Returns:
        ``(positions (..., B, 3), rotations (..., B, 3, 3))`` float64.
    """
    if product not in ("matmul", "einsum"):
        raise ValueError(f"product must be 'matmul' or 'einsum', got {product!r}")
    par = np.asarray(parents).tolist()
    rotations = np.asarray(rotations)
    local = rot.quat_to_matrix(rotations) if rotations.shape[-1] == 4 else rotations
    lead = local.shape[:-3]
    nb = len(par)
    trans = np.asarray(translations)
    per_frame = trans.ndim > 2
    if bones is None:
        order = range(nb)
        pos = np.zeros(lead + (nb, 3))
        world = np.zeros(lead + (nb, 3, 3))
    else:
        order = bones
        pos = np.full(lead + (nb, 3), np.nan)
        world = np.full(lead + (nb, 3, 3), np.nan)
    for b in order:
        p = par[b]
        t = trans[..., b, :]
        if p < 0:
            pos[..., b, :] = t if root_translation is None else root_translation
        elif product == "einsum":
            pos[..., b, :] = pos[..., p, :] + np.einsum("...ij,...j->...i", world[..., p, :, :], t)
        elif per_frame:
            pos[..., b, :] = pos[..., p, :] + (world[..., p, :, :] @ t[..., None])[..., 0]
        else:
            pos[..., b, :] = pos[..., p, :] + world[..., p, :, :] @ t
        if rotations_of is None or b in rotations_of:
            world[..., b, :, :] = local[..., b, :, :] if p < 0 else world[..., p, :, :] @ local[..., b, :, :]
    return pos, world


def forward_kinematics(anim: Animation) -> tuple[np.ndarray, np.ndarray]:
    """World pose of every bone, following the interchange format's formula.

    ``W_b = W_parent · T(rest_translation_b) · R(rotations_b)``; the root uses
    ``root_translation`` instead of its rest translation.

    Args:
        anim: the animation.

    Returns:
        ``(positions (T, B, 3) metres, rotations (T, B, 3, 3))`` of each bone's head and frame.
    """
    offsets = np.asarray(anim.rest_translations, dtype=np.float64)
    return world_pose(anim.parents, offsets, anim.rotations, root_translation=anim.root_translation)
