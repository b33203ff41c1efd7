"""BVH (Biovision Hierarchy) motion files: reader and forward kinematics.

A BVH file has a HIERARCHY part (a tree of joints, each with an ``OFFSET`` from its parent and a
list of ``CHANNELS``; leaves may end in an ``End Site``) and a MOTION part (``Frames:``,
``Frame Time:`` and one line of channel values per frame).

Conventions of this module:

* Joints are kept in file order, which puts parents before children; ``parents[0] == -1``.
* Offsets and positions are in the file's own units (BVH does not state them). :func:`read_bvh`
  infers the units from the figure's size and records them in :attr:`BvhData.units` together with
  :attr:`BvhData.scale_to_m`; a caller can override both with ``units=``.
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

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from mocanet_anim.errors import InputError

PathLike = str | os.PathLike[str]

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
        pos = np.full((n, self.num_joints, 3), np.nan)
        rot = np.full((n, self.num_joints, 3, 3), np.nan)
        needed = self._needed(joints)
        if joints is None:
            with_rot = set(needed)
        else:
            with_rot = {int(self.parents[j]) for j in needed} | set(rotations_of or ())
        for j in needed:
            t = self.local_translations(j, frames)
            p = int(self.parents[j])
            pos[:, j] = t if p < 0 else pos[:, p] + np.einsum("fij,fj->fi", rot[:, p], t)
            if j in with_rot:
                r = self.local_rotations(j, frames)
                rot[:, j] = r if p < 0 else rot[:, p] @ r
        return pos, rot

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

    def with_units(self, units: str) -> "BvhData":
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


# -------------------------------------------------------------------------------------------- parser


class _Tokens:
    """Whitespace tokens of the HIERARCHY part, each with its 1-based line number."""

    def __init__(self, lines: list[str], where: str) -> None:
        self.items: list[tuple[str, int]] = []
        for i, line in enumerate(lines, start=1):
            for tok in line.split():
                self.items.append((tok, i))
        self.pos = 0
        self.where = where
        self.last_line = len(lines)

    def peek(self) -> str | None:
        return self.items[self.pos][0] if self.pos < len(self.items) else None

    def line(self) -> int:
        if self.pos < len(self.items):
            return self.items[self.pos][1]
        return self.items[-1][1] if self.items else self.last_line

    def next(self, what: str) -> tuple[str, int]:
        if self.pos >= len(self.items):
            raise InputError(f"{self.where}: line {self.line()}: the file ends early, expected {what}")
        tok = self.items[self.pos]
        self.pos += 1
        return tok

    def expect(self, word: str) -> int:
        tok, line = self.next(f"'{word}'")
        if tok != word:
            raise InputError(f"{self.where}: line {line}: expected '{word}', found '{_short(tok)}'")
        return line

    def number(self, what: str) -> float:
        tok, line = self.next(what)
        try:
            value = float(tok)
        except ValueError:
            raise InputError(f"{self.where}: line {line}: {what} must be a number, found '{_short(tok)}'") from None
        if not np.isfinite(value):
            raise InputError(f"{self.where}: line {line}: {what} is not finite ('{_short(tok)}')")
        return value


def _short(tok: str, n: int = 30) -> str:
    tok = tok.encode("ascii", "backslashreplace").decode("ascii")
    return tok if len(tok) <= n else tok[: n - 3] + "..."


def _parse_hierarchy(tok: _Tokens) -> tuple[list, list, list, list, list, list]:
    where = tok.where
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    end_parents: list[int] = []
    end_offsets: list[list[float]] = []

    def offset() -> list[float]:
        tok.expect("OFFSET")
        return [tok.number("OFFSET x"), tok.number("OFFSET y"), tok.number("OFFSET z")]

    def joint(parent: int) -> None:
        name, line = tok.next("a joint name")
        if name in ("{", "}"):
            raise InputError(f"{where}: line {line}: expected a joint name, found '{name}'")
        if name in names:
            raise InputError(f"{where}: line {line}: joint '{_short(name)}' appears twice")
        open_line = tok.expect("{")
        me = len(names)
        names.append(name)
        parents.append(parent)
        offsets.append(offset())
        chans: tuple[str, ...] = ()
        if tok.peek() == "CHANNELS":
            tok.next("CHANNELS")
            count_tok, cl = tok.next("a channel count")
            if not count_tok.isdigit():
                raise InputError(f"{where}: line {cl}: CHANNELS needs a count, found '{_short(count_tok)}'")
            got = []
            for _ in range(int(count_tok)):
                ch, chl = tok.next(f"{count_tok} channel names")
                if ch not in CHANNEL_NAMES:
                    raise InputError(
                        f"{where}: line {chl}: unknown channel '{_short(ch)}' of joint '{name}' "
                        f"(expected {int(count_tok)} of {', '.join(CHANNEL_NAMES)})"
                    )
                got.append(ch)
            chans = tuple(got)
        channels.append(chans)
        while True:
            word = tok.peek()
            if word is None:
                raise InputError(
                    f"{where}: line {tok.line()}: the file ends inside joint '{name}' "
                    f"(the '{{' of line {open_line} is never closed)"
                )
            if word == "}":
                tok.next("}")
                return
            if word == "JOINT":
                tok.next("JOINT")
                joint(me)
            elif word == "End":
                tok.next("End")
                tok.expect("Site")
                tok.expect("{")
                end_parents.append(me)
                end_offsets.append(offset())
                tok.expect("}")
            else:
                w, wl = tok.next("JOINT, End Site or '}'")
                raise InputError(
                    f"{where}: line {wl}: expected JOINT, End Site or '}}' in joint '{name}', found '{_short(w)}'"
                )

    tok.expect("HIERARCHY")
    while tok.peek() == "ROOT":
        tok.next("ROOT")
        joint(-1)
    if not names:
        w, wl = tok.next("ROOT")
        raise InputError(f"{where}: line {wl}: expected ROOT, found '{_short(w)}'")
    if tok.peek() is not None:
        w, wl = tok.next("MOTION")
        raise InputError(f"{where}: line {wl}: unexpected '{_short(w)}' after the hierarchy (unbalanced braces?)")
    return names, parents, offsets, channels, end_parents, end_offsets


_FRAMES_RE = re.compile(r"^\s*Frames\s*:\s*(\S+)\s*$")
_FRAME_TIME_RE = re.compile(r"^\s*Frame\s+Time\s*:\s*(\S+)\s*$")


def _parse_motion(lines: list[str], first: int, n_channels: int, where: str) -> tuple[np.ndarray, float]:
    """Parse the MOTION block; ``lines[first]`` is the line after ``MOTION`` (0-based)."""

    def header(k: int, regex: re.Pattern, what: str) -> str:
        while k < len(lines) and not lines[k].strip():
            k += 1
        if k >= len(lines):
            raise InputError(f"{where}: line {k}: the file ends before the '{what}' line")
        m = regex.match(lines[k])
        if not m:
            raise InputError(f"{where}: line {k + 1}: expected '{what} ...', found '{_short(lines[k].strip(), 40)}'")
        return m.group(1), k

    frames_tok, k = header(first, _FRAMES_RE, "Frames:")
    if not frames_tok.isdigit():
        raise InputError(f"{where}: line {k + 1}: 'Frames:' must be a whole number, found '{_short(frames_tok)}'")
    n_frames = int(frames_tok)
    time_tok, k = header(k + 1, _FRAME_TIME_RE, "Frame Time:")
    try:
        frame_time = float(time_tok)
    except ValueError:
        frame_time = float("nan")
    if not np.isfinite(frame_time) or frame_time <= 0:
        raise InputError(f"{where}: line {k + 1}: 'Frame Time:' must be a positive number, found '{_short(time_tok)}'")
    start = k + 1  # 0-based index of the first motion line
    body = lines[start:]
    while body and not body[-1].strip():
        body.pop()
    if n_channels == 0:
        if any(ln.strip() for ln in body):
            raise InputError(f"{where}: line {start + 1}: motion values given but the hierarchy has no channels")
        return np.zeros((n_frames, 0)), frame_time

    # Fast path: every line has the right count and every value parses.
    rows = [ln.split() for ln in body]
    counts = np.fromiter(map(len, rows), dtype=np.int64, count=len(rows))
    bad = np.flatnonzero(counts != n_channels)
    if bad.size:
        i = int(bad[0])
        if counts[i] == 0:
            raise InputError(
                f"{where}: line {start + i + 1}: empty line inside the motion data, expected {n_channels} values"
            )
        raise InputError(f"{where}: line {start + i + 1}: {counts[i]} values, expected {n_channels}")
    if len(rows) != n_frames:
        raise InputError(
            f"{where}: 'Frames: {n_frames}' (line {start - 1}) but the file has {len(rows)} motion lines "
            f"(lines {start + 1}-{start + len(rows)}); the file is truncated or its header is wrong"
        )
    try:
        motion = np.array(rows, dtype=np.float64).reshape(n_frames, n_channels)
    except ValueError:
        # Slow path, only for a bad file: find the first value that is not a number.
        for i, row in enumerate(rows):
            for c, v in enumerate(row):
                try:
                    float(v)
                except ValueError:
                    raise InputError(
                        f"{where}: line {start + i + 1}: value {c + 1} is not a number ('{_short(v)}')"
                    ) from None
        raise  # pragma: no cover - numpy refused a value that float() accepts
    if not np.all(np.isfinite(motion)):
        i, c = (int(x) for x in np.argwhere(~np.isfinite(motion))[0])
        raise InputError(f"{where}: line {start + i + 1}: value {c + 1} is not finite ('{rows[i][c]}')")
    return motion, frame_time


def read_bvh(path: PathLike, units: str | None = None) -> BvhData:
    """Read a BVH file.

    Args:
        path: the ``.bvh`` file.
        units: the unit of lengths in the file (``"cm"``, ``"in"``, ``"m"``, ``"mm"``); inferred
            from the figure's size when ``None`` (see :func:`estimate_height`).

    Returns:
        The parsed :class:`BvhData`.

    Raises:
        InputError: the file is missing, unreadable or malformed; the one-line message names the file
            and the line.
    """
    path = Path(path)
    where = str(path)
    if units is not None and units not in UNIT_SCALE:
        raise InputError(f"unknown units '{units}'; use one of {', '.join(UNIT_SCALE)}")
    if not path.exists():
        raise InputError(f"{where}: file not found")
    if path.is_dir():
        raise InputError(f"{where}: is a folder, expected a .bvh file")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise InputError(f"{where}: cannot be read ({exc.strerror or exc})") from None
    if b"\x00" in raw[:4096]:
        raise InputError(f"{where}: not a BVH file (binary data); expected a text file starting with HIERARCHY")
    text = raw.decode("utf-8", errors="replace")
    if not text.strip():
        raise InputError(f"{where}: the file is empty; expected a BVH file starting with HIERARCHY")
    lines = text.splitlines()
    first = next(i for i, ln in enumerate(lines) if ln.strip())
    if lines[first].split()[0] != "HIERARCHY":
        raise InputError(
            f"{where}: line {first + 1}: not a BVH file (expected HIERARCHY, found "
            f"'{_short(lines[first].strip(), 40)}')"
        )
    motion_at = next((i for i, ln in enumerate(lines) if ln.strip() == "MOTION"), None)
    head = lines if motion_at is None else lines[:motion_at]
    names, parents, offsets, channels, end_parents, end_offsets = _parse_hierarchy(_Tokens(head, where))
    if motion_at is None:
        raise InputError(f"{where}: line {len(lines)}: no MOTION section after the hierarchy (truncated file?)")
    n_channels = sum(len(c) for c in channels)
    motion, frame_time = _parse_motion(lines, motion_at + 1, n_channels, where)
    bvh = BvhData(
        joint_names=tuple(names),
        parents=np.array(parents, dtype=np.int64),
        offsets=np.array(offsets, dtype=np.float64).reshape(-1, 3),
        channels=tuple(channels),
        end_site_parents=np.array(end_parents, dtype=np.int64),
        end_site_offsets=np.array(end_offsets, dtype=np.float64).reshape(-1, 3),
        motion=motion,
        frame_time=frame_time,
        source=where,
    )
    return bvh.with_units(units if units is not None else infer_units(estimate_height(bvh)))


# -------------------------------------------------------------------------------------------- writer
#
# Writing an Animation (metres, Y up, facing +Z, local rotations relative to the rig's rest frames)
# as BVH. BVH has no rest rotations: in its rest pose (all angles zero) every joint frame is
# parallel to the world axes. With G_b the rest world rotation of joint b and L_b(t) its local
# rotation, the BVH rotation of b relative to its parent's world-aligned frame is
#     R'_b(t) = G_parent(b) · L_b(t) · G_bᵀ      (G_parent = I for the root),
# and its OFFSET is the rest translation expressed in that frame, G_parent(b) · t_b. World
# positions are unchanged. Angles are Euler degrees in the one order ``ROTATION_ORDER`` (intrinsic:
# ``Zrotation Xrotation Yrotation`` means R = Rz · Rx · Ry), unwrapped over time.

#: The rotation channel order written for every joint (the classic BVH order).
ROTATION_ORDER = "ZXY"
#: Factor from metres to each unit the writer accepts.
WRITE_UNITS: dict[str, float] = {"m": 1.0, "cm": 100.0}


def matrix_to_euler_zxy(r: np.ndarray) -> np.ndarray:
    """Intrinsic Z, X, Y angles in degrees ``(..., 3)`` with ``R = Rz(a) · Rx(b) · Ry(c)``.

    Args:
        r: rotation matrices ``(..., 3, 3)``.

    Returns:
        ``(..., 3)`` = (a, b, c), b in [-90, 90]; at gimbal lock (|b| = 90) c is 0.
    """
    sb = np.clip(r[..., 2, 1], -1.0, 1.0)
    b = np.arcsin(sb)
    lock = np.abs(sb) > 1.0 - 1e-12
    a = np.where(lock, np.arctan2(r[..., 1, 0], r[..., 0, 0]), np.arctan2(-r[..., 0, 1], r[..., 1, 1]))
    c = np.where(lock, 0.0, np.arctan2(-r[..., 2, 0], r[..., 2, 2]))
    return np.degrees(np.stack([a, b, c], axis=-1))


def bvh_joint_name(name: str) -> str:
    """A joint name BVH tokenisers accept: whitespace replaced by ``_`` (``mixamorig:`` kept)."""
    return re.sub(r"\s+", "_", name.strip()) or "joint"


def _rest_world_rotations(anim) -> np.ndarray:
    """``(B, 3, 3)`` rest world rotations of an Animation."""
    from mocanet_anim.formats._math import world_matrices

    return world_matrices(anim, rest=True)[:, :3, :3]


def animation_to_bvh(anim, units: str = "cm") -> BvhData:
    """Express an :class:`~mocanet_anim.types.Animation` as BVH data (world-aligned rest frames).

    Args:
        anim: the animation (metres, Y up, facing +Z).
        units: ``"cm"`` or ``"m"`` for the file's lengths.

    Returns:
        A :class:`BvhData` whose root has 6 channels (``Xposition Yposition Zposition`` then the
        rotation order) and every other joint 3; joints without children get an End Site.
    """
    from mocanet_anim.errors import FormatError
    from mocanet_anim.formats._math import animated_joints, quat_to_matrix

    if units not in WRITE_UNITS:
        raise FormatError(f"BVH: unknown units '{units}'; use m or cm")
    anim.validate()
    k = WRITE_UNITS[units]
    parents = anim.parents
    num_frames, num_bones = anim.num_frames, anim.num_bones
    g = _rest_world_rotations(anim)  # (B, 3, 3)
    g_par = np.where((parents < 0)[:, None, None], np.eye(3), g[np.maximum(parents, 0)])  # (B, 3, 3)
    offsets = k * np.einsum("bij,bj->bi", g_par, anim.rest_translations)
    # a joint that keeps its rest rotation has R' = G_b · G_bᵀ = I: zero angles, nothing to compute
    moving = animated_joints(anim)
    local = quat_to_matrix(anim.rotations[:, moving])  # (T, M, 3, 3)
    bvh_rot = g_par[moving][None] @ local @ np.swapaxes(g[moving], -1, -2)[None]  # (T, M, 3, 3)
    angles = np.zeros((num_frames, num_bones, 3))
    angles[:, moving] = np.unwrap(matrix_to_euler_zxy(bvh_rot), period=360.0, axis=0)  # degrees
    rot_channels = tuple(f"{a}rotation" for a in ROTATION_ORDER)
    channels = [("Xposition", "Yposition", "Zposition") + rot_channels] + [rot_channels] * (num_bones - 1)
    motion = np.concatenate([k * anim.root_translation, angles.reshape(num_frames, -1)], axis=1)
    # a BVH file lists joints depth first: put them in that order (channels follow the hierarchy)
    order = _depth_first(parents)
    new_index = np.empty(num_bones, dtype=np.int64)
    new_index[order] = np.arange(num_bones)
    new_parents = np.array([-1 if parents[b] < 0 else new_index[parents[b]] for b in order], dtype=np.int64)
    cols = np.concatenate([[0, 1, 2], (3 + 3 * np.asarray(order)[:, None] + np.arange(3)).reshape(-1)])
    offsets = offsets[order]
    motion = motion[:, cols]
    has_child = np.zeros(num_bones, dtype=bool)
    has_child[new_parents[new_parents >= 0]] = True
    leaves = np.flatnonzero(~has_child)
    ends = []
    for b in leaves:
        d = offsets[b]
        n = np.linalg.norm(d)
        # continue the incoming bone by a quarter of its length (straight up when it has none)
        ends.append(0.25 * d if n > 1e-9 * k else np.array([0.0, 0.05 * k, 0.0]))
    return BvhData(
        joint_names=tuple(bvh_joint_name(anim.joint_names[b]) for b in order),
        parents=new_parents,
        offsets=offsets,
        channels=tuple(channels),
        end_site_parents=leaves.astype(np.int64),
        end_site_offsets=np.array(ends, dtype=np.float64).reshape(-1, 3),
        motion=motion,
        frame_time=1.0 / float(anim.fps),
        units=units,
        scale_to_m=1.0 / k,
    )


def _depth_first(parents: np.ndarray) -> list[int]:
    """Joint indices in depth-first order from the root, children in index order."""
    children: list[list[int]] = [[] for _ in range(len(parents))]
    for j, p in enumerate(parents.tolist()):
        if p >= 0:
            children[p].append(j)
    order, stack = [], [0]
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(children[j]))
    return order


def _fmt(values: np.ndarray) -> str:
    return " ".join(f"{v:.6f}" for v in values)


def format_bvh(data: BvhData) -> str:
    """The text of a BVH file for ``data`` (tabs for indentation, ``\\n`` line ends, 6 decimals)."""
    children: list[list[int]] = [[] for _ in range(data.num_joints)]
    for j, p in enumerate(data.parents.tolist()):
        if p >= 0:
            children[p].append(j)
    ends: dict[int, list[np.ndarray]] = {}
    for p, off in zip(data.end_site_parents.tolist(), data.end_site_offsets):
        ends.setdefault(p, []).append(off)
    out = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        pad = "\t" * depth
        kind = "ROOT" if data.parents[j] < 0 else "JOINT"
        out.append(f"{pad}{kind} {data.joint_names[j]}")
        out.append(f"{pad}{{")
        out.append(f"{pad}\tOFFSET {_fmt(data.offsets[j])}")
        out.append(f"{pad}\tCHANNELS {len(data.channels[j])} {' '.join(data.channels[j])}")
        for c in children[j]:
            emit(c, depth + 1)
        for off in ends.get(j, []):
            out.append(f"{pad}\tEnd Site")
            out.append(f"{pad}\t{{")
            out.append(f"{pad}\t\tOFFSET {_fmt(off)}")
            out.append(f"{pad}\t}}")
        out.append(f"{pad}}}")

    emit(0, 0)
    out.append("MOTION")
    out.append(f"Frames: {data.num_frames}")
    out.append(f"Frame Time: {data.frame_time:.8f}")
    out.extend(_motion_lines(data.motion))
    return "\n".join(out) + "\n"


def _motion_lines(motion: np.ndarray) -> list[str]:
    """One text line per frame, 6 decimals.

    Columns that never change (joints keeping their rest pose) are written into a per-line
    template once; each line is then one ``%`` formatting of the moving values.
    """
    motion = np.round(motion, 6) + 0.0  # + 0.0 turns -0.0 into 0.0
    if motion.shape[0] == 0:
        return []
    still = np.all(motion == motion[:1], axis=0)
    template = " ".join(f"{motion[0, c]:.6f}" if still[c] else "%.6f" for c in range(motion.shape[1]))
    moving = motion[:, ~still]
    if moving.shape[1] == 0:
        return [template] * motion.shape[0]
    return [template % tuple(row) for row in moving.tolist()]


def write_bvh(anim, *, units: str = "cm", **_: object) -> str:
    """Serialise an :class:`~mocanet_anim.types.Animation` as BVH text.

    Args:
        anim: the animation (metres, Y up, facing +Z).
        units: ``"cm"`` or ``"m"`` (the writer's edge is the only place lengths are scaled).

    Returns:
        The file's text: the rig's hierarchy and OFFSETs, root with 6 channels and the others with 3,
        ``Zrotation Xrotation Yrotation`` throughout, ``Frame Time`` = 1 / fps.
    """
    return format_bvh(animation_to_bvh(anim, units=units))


def bvh_to_animation(data: BvhData):
    """Turn parsed BVH data into an :class:`~mocanet_anim.types.Animation` in metres.

    The rest pose is BVH's: every rest rotation is the identity (joint frames parallel to the
    world) and the rest translations are the OFFSETs. The root translation is the root's position
    channels (its OFFSET where it has none). Position channels of other joints are not kept (an
    Animation moves only its root). End Sites are not joints and are dropped.
    """
    from mocanet_anim.formats._math import matrix_to_quat, quat_continuous
    from mocanet_anim.types import Animation

    s = data.scale_to_m
    num_frames = data.num_frames
    if num_frames == 0:
        raise InputError(f"{data.source}: the BVH file has no frames")
    rots = np.stack([data.local_rotations(j) for j in range(data.num_joints)], axis=1)  # (T, J, 3, 3)
    quats = quat_continuous(matrix_to_quat(rots))
    identity = np.tile([1.0, 0.0, 0.0, 0.0], (data.num_joints, 1))
    anim = Animation(
        joint_names=data.joint_names,
        parents=data.parents,
        rest_translations=s * data.offsets,
        rest_rotations=identity,
        rotations=quats,
        root_translation=s * data.local_translations(0),
        fps=data.fps,
        meta={"format": "BVH", "units": data.units},
    )
    return anim.validate(data.source)


def read_bvh_animation(path: PathLike, units: str | None = None):
    """Read a BVH file as an :class:`~mocanet_anim.types.Animation` (see :func:`bvh_to_animation`).

    Args:
        path: the ``.bvh`` file.
        units: the file's units; inferred from the figure's size when ``None``.
    """
    return bvh_to_animation(read_bvh(path, units=units))


def rebase_rest(anim, like):
    """Re-express ``anim`` (e.g. read from BVH, any rest rotations) on the rest rotations of ``like``.

    World poses are unchanged; local rotations and rest translations are rewritten so that the
    rest rotations are ``like.rest_rotations``. Joints are matched by name (BVH names have their
    spaces replaced) and put in ``like``'s order.

    Raises:
        InputError: the two skeletons have different joints or parents.
    """
    from mocanet_anim.formats._math import matrix_to_quat, quat_continuous, quat_to_matrix
    from mocanet_anim.types import Animation

    if anim.num_bones != like.num_bones:
        raise InputError("rebase_rest: the two animations have different skeletons (joint counts differ)")
    names = list(anim.joint_names)
    try:
        perm = [names.index(n) if n in names else names.index(bvh_joint_name(n)) for n in like.joint_names]
    except ValueError:
        raise InputError("rebase_rest: the two animations have different joint names") from None
    inverse = np.empty(len(perm), dtype=np.int64)
    inverse[perm] = np.arange(len(perm))
    remapped = np.array([-1 if anim.parents[b] < 0 else inverse[anim.parents[b]] for b in perm])
    if not np.array_equal(remapped, like.parents):
        raise InputError("rebase_rest: the two animations have different skeletons (parents differ)")
    anim = Animation(
        like.joint_names,
        like.parents,
        anim.rest_translations[perm],
        anim.rest_rotations[perm],
        anim.rotations[:, perm],
        anim.root_translation,
        anim.fps,
        meta=dict(anim.meta),
    )
    parents = like.parents
    g_old = _rest_world_rotations(anim)
    g_new = _rest_world_rotations(like)
    par = np.maximum(parents, 0)
    is_root = (parents < 0)[:, None, None]
    # world-aligned -> new rest: L_new = Gn_pᵀ · Go_p · L_old · Go_bᵀ · Gn_b
    a = np.where(is_root, np.eye(3), np.swapaxes(g_new[par], -1, -2) @ g_old[par])  # (B, 3, 3)
    b = np.swapaxes(g_old, -1, -2) @ g_new
    local = a[None] @ quat_to_matrix(anim.rotations) @ b[None]
    rest_t = np.einsum("bij,bj->bi", a, anim.rest_translations)
    out = Animation(
        joint_names=like.joint_names,
        parents=parents,
        rest_translations=rest_t,
        rest_rotations=like.rest_rotations,
        rotations=quat_continuous(matrix_to_quat(local)),
        root_translation=anim.root_translation,
        fps=anim.fps,
        meta=dict(anim.meta),
    )
    return out.validate()
