"""BVH reader: the text of a ``.bvh`` file -> :class:`~mocanet_anim.formats.bvh_data.BvhData` or an Animation.

The parser checks the HIERARCHY and MOTION parts token by token; a malformed file raises one
:class:`~mocanet_anim.errors.InputError` naming the file and the line. The units are inferred from
the figure's size unless given (see :mod:`mocanet_anim.formats.bvh_data`).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from mocanet_anim.errors import InputError
from mocanet_anim.formats._math import matrix_to_quat, quat_continuous
from mocanet_anim.formats.bvh_data import CHANNEL_NAMES, UNIT_SCALE, BvhData, estimate_height, infer_units
from mocanet_anim.types import Animation

PathLike = str | os.PathLike[str]

#: Bounds of what a BVH file may hold (each refused with the line at fault): OFFSETs and motion
#: values (any unit, degrees included) within +-MAX_VALUE, joints nested at most MAX_DEPTH levels,
#: at most MAX_JOINTS joints, at most MAX_FPS frames a second.
MAX_VALUE = 1e6
MAX_DEPTH = 256
MAX_JOINTS = 10_000
MAX_FPS = 1000.0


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
        if abs(value) > MAX_VALUE:
            raise InputError(
                f"{self.where}: line {line}: {what} is {_short(tok)}, beyond the supported +-{MAX_VALUE:g}"
            )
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
        """One ROOT/JOINT block and everything inside it, with an explicit stack (no recursion)."""
        stack: list[tuple[int, str, int]] = []  # (index, name, line of its '{') of the open joints

        def open_joint(parent: int) -> None:
            name, line = tok.next("a joint name")
            if name in ("{", "}"):
                raise InputError(f"{where}: line {line}: expected a joint name, found '{name}'")
            if name in seen:
                raise InputError(f"{where}: line {line}: joint '{_short(name)}' appears twice")
            if len(stack) >= MAX_DEPTH:
                raise InputError(
                    f"{where}: line {line}: joint '{_short(name)}' is nested more than {MAX_DEPTH} levels deep"
                )
            if len(names) >= MAX_JOINTS:
                raise InputError(f"{where}: line {line}: more than {MAX_JOINTS} joints")
            open_line = tok.expect("{")
            me = len(names)
            names.append(name)
            seen.add(name)
            parents.append(parent)
            offsets.append(offset())
            chans: tuple[str, ...] = ()
            if tok.peek() == "CHANNELS":
                tok.next("CHANNELS")
                count_tok, cl = tok.next("a channel count")
                if not count_tok.isdigit() or int(count_tok) > len(CHANNEL_NAMES):
                    raise InputError(
                        f"{where}: line {cl}: CHANNELS needs a count of 0 to {len(CHANNEL_NAMES)}, "
                        f"found '{_short(count_tok)}'"
                    )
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
            stack.append((me, name, open_line))

        open_joint(parent)
        while stack:
            me, name, open_line = stack[-1]
            word = tok.peek()
            if word is None:
                raise InputError(
                    f"{where}: line {tok.line()}: the file ends inside joint '{name}' "
                    f"(the '{{' of line {open_line} is never closed)"
                )
            if word == "}":
                tok.next("}")
                stack.pop()
            elif word == "JOINT":
                tok.next("JOINT")
                open_joint(me)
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

    seen: set[str] = set()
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
    if frame_time < (1.0 - 1e-6) / MAX_FPS:
        raise InputError(f"{where}: line {k + 1}: 'Frame Time: {_short(time_tok)}' is over {MAX_FPS:g} frames a second")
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
        raise InputError(f"{where}: line {start + i + 1}: value {c + 1} is not finite ('{_short(rows[i][c])}')")
    if np.any(np.abs(motion) > MAX_VALUE):
        i, c = (int(x) for x in np.argwhere(np.abs(motion) > MAX_VALUE)[0])
        raise InputError(
            f"{where}: line {start + i + 1}: value {c + 1} is {_short(rows[i][c])}, beyond the supported +-{MAX_VALUE:g}"
        )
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


def bvh_to_animation(data: BvhData) -> Animation:
    """Turn parsed BVH data into an :class:`~mocanet_anim.types.Animation` in metres.

    The rest pose is BVH's: every rest rotation is the identity (joint frames parallel to the
    world) and the rest translations are the OFFSETs. The root translation is the root's position
    channels (its OFFSET where it has none). Position channels of other joints are not kept (an
    Animation moves only its root). End Sites are not joints and are dropped.
    """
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


def read_bvh_animation(path: PathLike, units: str | None = None) -> Animation:
    """Read a BVH file as an :class:`~mocanet_anim.types.Animation` (see :func:`bvh_to_animation`).

    Args:
        path: the ``.bvh`` file.
        units: the file's units; inferred from the figure's size when ``None``.
    """
    return bvh_to_animation(read_bvh(path, units=units))
