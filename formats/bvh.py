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
        """Frames per second (1 / frame time)."""
        return 1.0 / self.frame_time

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
        self, joints: list[int] | None = None, frames: slice | np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """World positions and rotations of the joints, vectorised over frames.

        Args:
            joints: only these joints (and their ancestors) are computed; all when ``None``. Rows
                of the other joints are left NaN.
            frames: a subset of frames (slice or index array); all when ``None``.

        Returns:
            ``(positions, rotations)``: ``(F, J, 3)`` float64 world positions in file units and
            ``(F, J, 3, 3)`` world rotation matrices (columns = the joint's local axes in world).
        """
        n = self.motion.shape[0] if frames is None else self.motion[frames].shape[0]
        pos = np.full((n, self.num_joints, 3), np.nan)
        rot = np.full((n, self.num_joints, 3, 3), np.nan)
        for j in self._needed(joints):
            t = self.local_translations(j, frames)
            r = self.local_rotations(j, frames)
            p = int(self.parents[j])
            if p < 0:
                pos[:, j] = t
                rot[:, j] = r
            else:
                pos[:, j] = pos[:, p] + np.einsum("fij,fj->fi", rot[:, p], t)
                rot[:, j] = rot[:, p] @ r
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
    diameter): head to foot, or fingertip to fingertip, both close to a person's stature. Bones of
    joints whose position channels change over time (root motion) are not counted.
    """
    j = bvh.num_joints
    n = j + len(bvh.end_site_parents)
    parent = np.concatenate([bvh.parents, bvh.end_site_parents])
    length = np.concatenate(
        [np.linalg.norm(bvh.offsets, axis=1), np.linalg.norm(bvh.end_site_offsets, axis=1)]
    )
    length[:j][bvh.parents < 0] = 0.0
    if bvh.num_frames > 1:
        for k in range(j):
            if any(ch.endswith("position") for ch in bvh.channels[k]):
                vals = bvh.channel_values(k)
                if np.ptp(vals, axis=0).max() > 1e-6:
                    length[k] = 0.0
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
    return float(best)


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
        motion = None
        for i, row in enumerate(rows):
            for c, v in enumerate(row):
                try:
                    float(v)
                except ValueError:
                    raise InputError(
                        f"{where}: line {start + i + 1}: value {c + 1} is not a number ('{_short(v)}')"
                    ) from None
        raise  # pragma: no cover - numpy refused something float() accepts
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
