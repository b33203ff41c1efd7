"""Rig definitions: the :class:`Rig` dataclass (bones, rest pose, sites and drives).

A rig is a tree of bones with rest offsets and rest rotations, plus two mappings onto the 15
canonical joints (:mod:`mocanet_anim.skeleton`): where each canonical joint *sits* on the rig
(``[joints]``) and which bones are *driven* by analytic IK (``[[drive]]``). The schema is documented
in ``rigs/README.md``; built-in rigs live in ``rigs/data/*.toml`` and are read by
:mod:`mocanet_anim.rigs.loading` (:func:`~mocanet_anim.rigs.load_rig`).

Everything is in the project's world frame (right-handed, Y up, metres, the character faces +Z at
rest). Matrices act on column vectors; quaternions are (w, x, y, z).

The rest world pose follows the animation formula of the interchange format:
``W_b = W_parent · T(offset_b) · R(rest_rotation_b)``.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim.errors import RigError
from mocanet_anim.rigs import rotations as rot
from mocanet_anim.rigs.kinematics import world_pose
from mocanet_anim.types import Animation

__all__ = ["Rig", "Site", "Drive"]


@dataclass(frozen=True)
class Site:
    """Where a canonical joint sits on the rig: the mean of points fixed in bones' frames.

    Attributes:
        bones: indices of the bones the points ride on.
        points: ``(k, 3)`` points in each bone's local frame, metres (zero = the bone's head).
    """

    bones: tuple[int, ...]
    points: np.ndarray


@dataclass(frozen=True)
class Drive:
    """One IK target: a chain of bones that aims a canonical direction.

    Attributes:
        bones: bone indices of the chain, parent to child (one bone, or several that share the
            rotation, e.g. a spine).
        aim: ``(A, B)`` canonical joint indices; the rig's A->B direction is turned onto the
            target's A->B direction.
        twist: ``(C, D)`` canonical joints whose direction fixes the twist about the aim, or None.
        plane: ``(A, B, C)`` canonical joints whose plane normal ``(B-A) x (C-B)`` fixes the twist
            (a limb's bending plane), or None.
        bend: ``(3,)`` unit direction (world rest frame) in which the limb's end moves when the
            limb bends at rest; gives the rest plane of a straight rest limb. Set with ``plane``.
    """

    bones: tuple[int, ...]
    aim: tuple[int, int]
    twist: tuple[int, int] | None = None
    plane: tuple[int, int, int] | None = None
    bend: np.ndarray | None = None


@dataclass
class Rig:
    """A named rig: bones, rest pose and the mapping onto the canonical joints.

    Attributes:
        name: rig name, e.g. ``mixamo``.
        description: one line about the rig.
        source: where the rest proportions come from.
        units: the units the file is written in (``cm`` or ``m``).
        scale_to_m: factor from the file's units to metres (0.01 or 1).
        up: the file's up axis (``+Y`` for the built-ins).
        forward: the file's forward axis (``+Z`` for the built-ins).
        bone_names: ``(B,)`` names, parents first.
        parents: ``(B,)`` int parent indices, -1 for the root (bone 0).
        offsets: ``(B, 3)`` rest offsets from the parent (the root's: its rest position), metres,
            world frame.
        rest_rotations: ``(B, 4)`` local rest rotations (w, x, y, z), world frame.
        sites: 15 :class:`Site` in canonical joint order.
        drives: :class:`Drive` entries, ordered by their first bone.
        path: the file the rig was read from.
    """

    name: str
    description: str
    source: str
    units: str
    scale_to_m: float
    up: str
    forward: str
    bone_names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    rest_rotations: np.ndarray
    sites: tuple[Site, ...]
    drives: tuple[Drive, ...]
    path: Path | None = None
    _cache: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def num_bones(self) -> int:
        return len(self.bone_names)

    def index(self, name: str) -> int:
        """Index of the bone called ``name``; :class:`RigError` if there is none."""
        try:
            return self.bone_names.index(name)
        except ValueError:
            close = difflib.get_close_matches(name, self.bone_names, n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise RigError(f"rig '{self.name}' has no bone '{name}'{hint}") from None

    @property
    def driven_bones(self) -> tuple[int, ...]:
        """Indices of every bone that IK rotates (the others keep their rest local rotation)."""
        return tuple(b for d in self.drives for b in d.bones)

    def rest_world(self) -> tuple[np.ndarray, np.ndarray]:
        """Rest pose in the world frame.

        Returns:
            ``(positions (B, 3) metres, rotations (B, 3, 3))`` of each bone's head and frame.
        """
        if "rest_world" not in self._cache:
            self._cache["rest_world"] = world_pose(self.parents, self.offsets, self.rest_rotations)
        pos, rw = self._cache["rest_world"]
        return pos.copy(), rw.copy()

    def joints_from_pose(self, positions: np.ndarray, rotations: np.ndarray) -> np.ndarray:
        """Canonical joints of the rig in a posed state.

        Args:
            positions: ``(..., B, 3)`` world positions of the bone heads, metres.
            rotations: ``(..., B, 3, 3)`` world rotations of the bones.

        Returns:
            ``(..., 15, 3)`` the 15 canonical joints where they sit on the rig, metres.
        """
        positions = np.asarray(positions, dtype=np.float64)
        rotations = np.asarray(rotations, dtype=np.float64)
        out = np.zeros(positions.shape[:-2] + (skeleton.NUM_JOINTS, 3))
        for j, site in enumerate(self.sites):
            acc = 0.0
            for b, p in zip(site.bones, site.points):
                acc = acc + positions[..., b, :] + np.einsum("...ij,j->...i", rotations[..., b, :, :], p)
            out[..., j, :] = acc / len(site.bones)
        return out

    def canonical_rest_joints(self) -> np.ndarray:
        """The rig's rest proportions as canonical joints: ``(15, 3)`` metres, world frame."""
        pos, rw = self.rest_world()
        return self.joints_from_pose(pos, rw)

    def feet(self) -> tuple[tuple[int, ...], tuple[int, ...]]:
        """Bones of the right and the left foot: the bone at the ankle site and every bone below it."""
        if "feet" not in self._cache:
            parents = self.parents.tolist()
            out = []
            for j in (skeleton.R_ANKLE, skeleton.L_ANKLE):
                chain = [self.sites[j].bones[0]]
                for b in range(chain[0] + 1, self.num_bones):  # parents come first
                    if parents[b] in chain:
                        chain.append(b)
                out.append(tuple(chain))
            self._cache["feet"] = (out[0], out[1])
        return self._cache["feet"]

    def rest_floor(self) -> float:
        """Height of the floor the rest pose stands on, metres (``y = 0`` for the built-ins).

        A rig is modelled standing on ``y = 0``: the floor is 0 unless the lowest bone head is below
        it (a rig centred on its hips) or more than 0.15 rig heights above it (a rig modelled in the
        air); then the floor is at the lowest bone head.
        """
        pos, _ = self.rest_world()
        low = float(pos[:, 1].min())
        return 0.0 if 0.0 <= low <= 0.15 * self.height else low

    def rest_heights(self) -> np.ndarray:
        """``(B,)`` each bone head's height above :meth:`rest_floor` in the rest pose, metres."""
        pos, _ = self.rest_world()
        return pos[:, 1] - self.rest_floor()

    def rest_ankle_height(self) -> float:
        """How high the lower ankle sits above the floor when the rig stands at rest, metres."""
        rest = self.canonical_rest_joints()
        return float(min(rest[skeleton.R_ANKLE, 1], rest[skeleton.L_ANKLE, 1]) - self.rest_floor())

    @property
    def height(self) -> float:
        """:func:`mocanet_anim.skeleton.height` of :meth:`canonical_rest_joints`, metres."""
        return skeleton.height(self.canonical_rest_joints())

    def to_animation_rest(self, num_frames: int = 1, fps: float = 30.0) -> Animation:
        """An animation that holds the rest pose for ``num_frames`` frames."""
        t = int(num_frames)
        return Animation(
            joint_names=self.bone_names,
            parents=self.parents.copy(),
            rest_translations=self.offsets.copy(),
            rest_rotations=self.rest_rotations.copy(),
            rotations=np.broadcast_to(self.rest_rotations, (t, self.num_bones, 4)).copy(),
            root_translation=np.broadcast_to(self.offsets[0], (t, 3)).copy(),
            fps=float(fps),
            meta={"rig": self.name},
        )

    def with_rest_rotations(self, rest_rotations: np.ndarray, keep_world: bool = True) -> Rig:
        """A copy of the rig with other local rest rotations.

        Args:
            rest_rotations: ``(B, 4)`` new local rest rotations (w, x, y, z).
            keep_world: if True, the offsets are re-expressed so that every bone head stays at the
                same rest world position (only the bones' local axes change).
        """
        new_q = rot.quat_normalize(np.asarray(rest_rotations, dtype=np.float64).reshape(self.num_bones, 4))
        offsets = self.offsets.copy()
        drives = self.drives
        sites = self.sites
        if keep_world:
            pos, _ = self.rest_world()
            _, rw = world_pose(self.parents, offsets, new_q)  # world rotations need no offsets
            _, old_rw = self.rest_world()
            for b, p in enumerate(self.parents.tolist()):
                if p >= 0:
                    offsets[b] = rw[p].T @ (pos[b] - pos[p])
            # site points are in bone frames: re-express them too
            sites = tuple(
                Site(s.bones, np.stack([rw[b].T @ (old_rw[b] @ p) for b, p in zip(s.bones, s.points)]))
                for s in self.sites
            )
        return replace(
            self,
            parents=self.parents.copy(),
            offsets=offsets,
            rest_rotations=new_q,
            sites=sites,
            drives=drives,
            _cache={},
        )
