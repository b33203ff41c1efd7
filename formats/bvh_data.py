"""BVH (Biovision Hierarchy) motion data: :class:`BvhData`, its forward kinematics and units.

A BVH file has a HIERARCHY part (a tree of joints, each with an ``OFFSET`` from its parent and a
list of ``CHANNELS``; leaves may end in an ``End Site``) and a MOTION part (``Frames:``,
``Frame Time:`` and one line of channel values per frame). :mod:`.bvh_read` parses the text into
a :class:`BvhData`, :mod:`.bvh_write` writes one; this module holds the data and what it means.

Conventions:

* Joints are kept in file order, which puts parents before children; ``parents[0] == -1``.
* Offsets and positions are in the file's own units (BVH does not state them).
  :func:`~mocanet_anim.formats.bvh_read.read_bvh` infers the units from the figure's size
  (:func:`estimate_height`, :func:`infer_units`) and records them in :attr:`BvhData.units` together
  with :attr:`BvhData.scale_to_m`; a caller can override both with ``units=``.
* Rotation channels are Euler angles in degrees, applied in the order the joint lists them as
  *intrinsic* rotations: ``Zrotation Xrotation Yrotation`` means ``R = Rz @ Rx @ Ry`` (matrices act
  on column vectors).
* A joint's position channels (``Xposition`` ...) replace the matching components of its OFFSET.
* The local transform of a joint is ``T(offset or position) @ R(rotation channels)``, so
  ``world_j = world_parent @ local_j``.

The motion array is ``(F, C)`` float64, F frames by C channels (the sum over joints of their channel
counts, in file order). Forward kinematics is vectorised over frames: ``(F, J, 3)`` positions and
``(F, J, 3, 3)`` world rotations.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mocanet_anim.errors import InputError
from mocanet_anim.rigs.kinematics import world_pose

#: The channel names BVH allows.
CHANNEL_NAMES: tuple[str, ...] = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
_AXIS = {"X": 0, "Y": 1, "Z": 2}

#: Units :func:`read_bvh` can infer or be told, and their size in metres.
UNIT_SCALE: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}

#: Inferred units from the figure's estimated standing height (in file units): (unit, low, high).
_UNIT_RANGES: tuple[tuple[str, float, float], ...] = (
    ("m", 0.8, 2.6),
    ("in", 35.0, 95.0),
    ("cm", 95.0, 260.0),
    ("mm", 800.0, 2600.0),
)


@dataclass
class BvhData:
    """The content of a BVH file.

    Attributes:
        joint_names: ``(J,)`` joint names in file order (parents before children).
        parents: ``(J,)`` int parent index, -1 for the root.
        offsets: ``(J, 3)`` float64 OFFSET of each joint from its parent, file units.
        channels: per joint, its channel names in file order (e.g. ``("Zrotation", "Xrotation",
            "Yrotation")``); may be empty.
        end_site_parents: ``(E,)`` int index of the joint each End Site hangs from.
        end_site_offsets: ``(E, 3)`` float64 OFFSET of each End Site, file units.
        motion: ``(F, C)`` float64 channel values, one row per frame.
        frame_time: seconds per frame.
        units: the unit of lengths in the file (``"cm"``, ``"in"``, ``"m"``, ``"mm"``), inferred
            from the figure's size unless given.
        scale_to_m: multiply file lengths by this to get metres.
        source: the path the data was read from (for messages).
    """

    joint_names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    end_site_parents: np.ndarray
    end_site_offsets: np.ndarray
    motion: np.ndarray
    frame_time: float
    units: str = "cm"
    scale_to_m: float = 0.01
    source: str = "<bvh>"
    _channel_start: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.joint_names = tuple(self.joint_names)
        self.parents = np.asarray(self.parents, dtype=np.int64)
        self.offsets = np.asarray(self.offsets, dtype=np.float64).reshape(-1, 3)
        self.channels = tuple(tuple(c) for c in self.channels)
        self.end_site_parents = np.asarray(self.end_site_parents, dtype=np.int64).reshape(-1)
        self.end_site_offsets = np.asarray(self.end_site_offsets, dtype=np.float64).reshape(-1, 3)
        self.motion = np.asarray(self.motion, dtype=np.float64).reshape(-1, self.num_channels)
        counts = np.array([len(c) for c in self.channels], dtype=np.int64)
        self._channel_start = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)

    # ---------------------------------------------------------------- sizes

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    @property
    def num_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def num_channels(self) -> int:
        return int(sum(len(c) for c in self.channels))

    @property
    def fps(self) -> float:
        """Frames per second: 1 / frame time, snapped to a whole number within 0.01 %.

        Headers round the frame time (``0.00833333`` for 120 fps, ``0.0333333`` for 30 fps); the
        snap keeps frame grids exact when resampling and trimming.
        """
        rate = 1.0 / self.frame_time
        whole = round(rate)
        return float(whole) if whole > 0 and abs(rate - whole) <= 1e-4 * whole else rate

    def index(self, name: str) -> int:
        """Index of the joint called ``name`` (``KeyError`` if absent)."""
        return self.joint_names.index(name)

    def channel_values(self, joint: int) -> np.ndarray:
        """``(F, n)`` values of joint ``joint``'s channels, in its channel order."""
        s = int(self._channel_start[joint])
        return self.motion[:, s : s + len(self.channels[joint])]

    # ---------------------------------------------------------------- local transforms

    def local_translations(self, joint: int, frames: slice | np.ndarray | None = None) -> np.ndarray:
        """``(F, 3)`` local translation of a joint: its OFFSET with position channels substituted."""
        motion = self.motion if frames is None else self.motion[frames]
        out = np.broadcast_to(self.offsets[joint], (motion.shape[0], 3)).copy()
        s = int(self._channel_start[joint])
        for k, ch in enumerate(self.channels[joint]):
            if ch.endswith("position"):
                out[:, _AXIS[ch[0]]] = motion[:, s + k]
        return out

    def local_rotations(self, joint: int, frames: slice | np.ndarray | None = None) -> np.ndarray:
        """``(F, 3, 3)`` local rotation matrix of a joint from its rotation channels (identity if none)."""
        motion = self.motion if frames is None else self.motion[frames]
        n = motion.shape[0]
        s = int(self._channel_start[joint])
        axes = "".join(ch[0] for ch in self.channels[joint] if ch.endswith("rotation"))
        cols = [s + k for k, ch in enumerate(self.channels[joint]) if ch.endswith("rotation")]
        if not axes:
            return np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
        angles = motion[:, cols]
        if n == 0:
            return np.zeros((0, 3, 3))
        from scipy.spatial.transform import Rotation  # noqa: PLC0415 - scipy.spatial takes 0.25 s to import

        if len(axes) <= 3 and all(a != b for a, b in zip(axes, axes[1:])):
            # Uppercase = intrinsic rotations: R = R_axes[0] @ R_axes[1] @ R_axes[2].
            return Rotation.from_euler(axes.upper(), angles, degrees=True).as_matrix()
        out = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
        for k, a in enumerate(axes):  # unusual channel lists (repeated axes, more than three)
            out = out @ Rotation.from_euler(a.upper(), angles[:, k], degrees=True).as_matrix()
        return out

    # ---------------------------------------------------------------- forward kinematics

    def _needed(self, joints: list[int] | None) -> list[int]:
        if joints is None:
            return list(range(self.num_joints))
        keep: set[int] = set()
        for j in joints:
            while j >= 0 and j not in keep:
                keep.add(j)
                j = int(self.parents[j])
        return sorted(keep)

    def forward_kinematics(
        self,
        joints: list[int] | None = None,
        frames: slice | np.ndarray | None = None,
        rotations_of: list[int] | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """World positions and rotations of the joints, vectorised over frames.

        Args:
            joints: only the positions of these joints (and their ancestors) are computed; all when
                ``None``. Rows of the other joints are left NaN.
            frames: a subset of frames (slice or index array); all when ``None``.
            rotations_of: with ``joints`` given, the joints whose world rotation is wanted besides
                the ancestors (a leaf's own rotation is not needed for its position).

        Returns:
            ``(positions, rotations)``: ``(F, J, 3)`` float64 world positions in file units and
            ``(F, J, 3, 3)`` world rotation matrices (columns = the joint's local axes in world).
        """
        n = self.motion.shape[0] if frames is None else self.motion[frames].shape[0]
        needed = self._needed(joints)
        with_rot = None if joints is None else {int(self.parents[j]) for j in needed} | set(rotations_of or ())
        local_t = np.full((n, self.num_joints, 3), np.nan)
        local_r = np.full((n, self.num_joints, 3, 3), np.nan)
        for j in needed:
            local_t[:, j] = self.local_translations(j, frames)
            if with_rot is None or j in with_rot:
                local_r[:, j] = self.local_rotations(j, frames)
        return world_pose(self.parents, local_t, local_r, bones=needed, rotations_of=with_rot, product="einsum")

    def world_positions(self, end_sites: bool = False, frames: slice | np.ndarray | None = None) -> np.ndarray:
        """World positions in file units.

        Args:
            end_sites: also return the End Sites, appended after the joints (in file order).
            frames: a subset of frames; all when ``None``.

        Returns:
            ``(F, J, 3)`` float64, or ``(F, J + E, 3)`` with ``end_sites=True``.
        """
        pos, rot = self.forward_kinematics(frames=frames)
        if not end_sites or len(self.end_site_parents) == 0:
            return pos
        par = self.end_site_parents
        ends = pos[:, par] + np.einsum("feij,ej->fei", rot[:, par], self.end_site_offsets)
        return np.concatenate([pos, ends], axis=1)

    def world_rotations(self, frames: slice | np.ndarray | None = None) -> np.ndarray:
        """``(F, J, 3, 3)`` world rotation matrices of every joint."""
        return self.forward_kinematics(frames=frames)[1]

    def with_units(self, units: str) -> BvhData:
        """Set the file's units (``"cm"``, ``"in"``, ``"m"``, ``"mm"``) instead of the inferred ones."""
        if units not in UNIT_SCALE:
            raise InputError(f"unknown units '{units}'; use one of {', '.join(UNIT_SCALE)}")
        self.units = units
        self.scale_to_m = UNIT_SCALE[units]
        return self


# -------------------------------------------------------------------------------------------- units


def estimate_height(bvh: BvhData) -> float:
    """Estimated standing height of the figure in file units, from the skeleton alone.

    The measure is the longest path between two joints or End Sites along the bones (the tree's
    diameter, typically hand to foot), divided by 1.4, its ratio to stature on human skeletons
    (1.43 on the CMU cgspeed figure). Bones of joints whose position channels move over time (root
    motion) are not counted; constant position channels count as the bone.
    """
    j = bvh.num_joints
    n = j + len(bvh.end_site_parents)
    parent = np.concatenate([bvh.parents, bvh.end_site_parents])
    local = bvh.offsets.copy()
    moving = np.zeros(j, dtype=bool)
    for k in range(j):
        cols = [i for i, ch in enumerate(bvh.channels[k]) if ch.endswith("position")]
        if cols and bvh.num_frames:
            vals = bvh.channel_values(k)[:, cols]
            mean = vals.mean(axis=0)
            for c, ch_i in enumerate(cols):
                local[k, _AXIS[bvh.channels[k][ch_i][0]]] = mean[c]
            moving[k] = bool(np.any(np.ptp(vals, axis=0) > 1e-3 * (1.0 + np.abs(mean))))
    length = np.concatenate([np.linalg.norm(local, axis=1), np.linalg.norm(bvh.end_site_offsets, axis=1)])
    length[:j][(bvh.parents < 0) | moving] = 0.0
    # Tree diameter: for each node, the two deepest paths into distinct children.
    depth = np.zeros(n)
    best = 0.0
    order = list(range(n - 1, -1, -1))  # children (joints after parents, end sites last) first
    top2 = np.zeros((n, 2))
    for k in order:
        best = max(best, top2[k, 0] + top2[k, 1])
        depth[k] = top2[k, 0]
        p = int(parent[k])
        if p >= 0:
            d = depth[k] + length[k]
            if d > top2[p, 0]:
                top2[p, 1] = top2[p, 0]
                top2[p, 0] = d
            elif d > top2[p, 1]:
                top2[p, 1] = d
    return float(best) / 1.4


def infer_units(height: float) -> str:
    """Units whose typical human stature range holds ``height`` (file units); ``"cm"`` when none does."""
    for unit, lo, hi in _UNIT_RANGES:
        if lo <= height <= hi:
            return unit
    # Outside every range: take the unit whose range centre is closest on a log scale.
    logs = {u: abs(np.log(height / np.sqrt(lo * hi))) for u, lo, hi in _UNIT_RANGES} if height > 0 else {"cm": 0}
    return min(logs, key=logs.get)
