"""Reading rig files: :func:`load_rig` (a built-in name or a TOML path) and :func:`list_rigs`.

The TOML schema is documented in ``rigs/README.md``; built-in rigs live in ``rigs/data/*.toml``.
Errors name the file, the line and the field. After loading, everything is in the project's
world frame (right-handed, Y up, metres, the character faces +Z at rest): offsets are scaled to
metres and, for a rig authored with other up/forward axes, rotated into that frame
(:func:`_basis`).
"""

from __future__ import annotations

import difflib
import os
import re
import sys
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

__all__ = ["load_rig", "list_rigs", "DATA_DIR"]

#: Folder of the built-in rig files.
DATA_DIR = Path(__file__).resolve().parent / "data"

_UNITS = {"cm": 0.01, "m": 1.0}
_AXES = {
    "+X": (1.0, 0.0, 0.0),
    "-X": (-1.0, 0.0, 0.0),
    "+Y": (0.0, 1.0, 0.0),
    "-Y": (0.0, -1.0, 0.0),
    "+Z": (0.0, 0.0, 1.0),
    "-Z": (0.0, 0.0, -1.0),
}


def list_rigs() -> list[str]:
    """Names of the built-in rigs (the ``rigs/data/*.toml`` files), sorted."""
    return sorted(p.stem for p in DATA_DIR.glob("*.toml"))


def load_rig(name_or_path: str | os.PathLike[str]) -> Rig:
    """Load a built-in rig by name (``mixamo``) or a rig TOML file by path.

    Raises:
        RigError: unknown name (with close names and the built-ins), unreadable file or malformed
            TOML (the message names the file, the line and the field).
    """
    if isinstance(name_or_path, Rig):
        return name_or_path
    s = str(name_or_path)
    p = Path(s)
    looks_like_path = s.endswith(".toml") or os.sep in s or "/" in s
    if not looks_like_path:
        builtin = DATA_DIR / f"{s}.toml"
        if builtin.is_file():
            return _load_file(builtin)
        names = list_rigs()
        close = difflib.get_close_matches(s.lower(), names, n=3, cutoff=0.5)
        hint = f"did you mean {', '.join(close)}? " if close else ""
        raise RigError(
            f"unknown rig '{s}': {hint}built-in rigs are {', '.join(names)}; or give the path of a rig .toml file"
        )
    if not p.exists():
        raise RigError(f"rig file '{p}' not found; give a rig .toml path or a built-in name ({', '.join(list_rigs())})")
    if p.is_dir():
        raise RigError(f"rig path '{p}' is a folder; give a rig .toml file")
    return _load_file(p)


class _Locator:
    """Find the line of a field in the TOML text (tomllib reports lines only for syntax errors)."""

    _header = re.compile(r"^\s*(\[\[?)\s*([A-Za-z0-9_.\"' -]+?)\s*(\]\]?)\s*(#.*)?$")

    def __init__(self, text: str) -> None:
        self.lines = text.splitlines()
        # (section, index, start line, end line) of each table block
        self.blocks: list[tuple[str, int, int, int]] = []
        counts: dict[str, int] = {}
        current: tuple[str, int, int] = ("", 0, 1)
        for i, line in enumerate(self.lines, start=1):
            m = self._header.match(line)
            if m:
                self.blocks.append((current[0], current[1], current[2], i - 1))
                name = m.group(2).strip().strip("\"'")
                idx = counts.get(name, 0)
                counts[name] = idx + 1
                current = (name, idx, i)
        self.blocks.append((current[0], current[1], current[2], len(self.lines)))

    def line(self, section: str, index: int = 0, key: str | None = None) -> int:
        for name, idx, start, end in self.blocks:
            if name == section and idx == index:
                if key is not None:
                    pat = re.compile(rf"^\s*[\"']?{re.escape(key)}[\"']?\s*=")
                    for i in range(start, end + 1):
                        if 1 <= i <= len(self.lines) and pat.match(self.lines[i - 1]):
                            return i
                return start
            if section.startswith(name + ".") and key is None and idx == index:
                return start
        # a subtable such as [joints.nose]
        for name, _idx, start, _end in self.blocks:
            if name == f"{section}.{key}":
                return start
        if key is not None:
            pat = re.compile(rf"^\s*[\"']?{re.escape(key)}[\"']?\s*=")
            for i, ln in enumerate(self.lines, start=1):
                if pat.match(ln):
                    return i
        return 1


class _Parser:
    def __init__(self, path: Path, text: str, data: dict[str, Any]) -> None:
        self.path = path
        self.loc = _Locator(text)
        self.data = data

    def fail(self, line: int, msg: str) -> RigError:
        return RigError(f"{self.path}:{line}: {msg}")

    # typed field readers -------------------------------------------------------------
    def vec(self, value: Any, n: int, line: int, what: str) -> np.ndarray:
        ok = (
            isinstance(value, list)
            and len(value) == n
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
        )
        if not ok:
            raise self.fail(line, f"{what} must be a list of {n} numbers, got {value!r}")
        arr = np.array(value, dtype=np.float64)
        if not np.all(np.isfinite(arr)):
            raise self.fail(line, f"{what} must be finite numbers, got {value!r}")
        return arr

    def string(self, table: dict[str, Any], key: str, line: int, what: str, required: bool = True) -> str | None:
        if key not in table:
            if required:
                raise self.fail(line, f"{what}: missing field '{key}'")
            return None
        v = table[key]
        if not isinstance(v, str):
            raise self.fail(line, f"{what}: field '{key}' must be a string, got {v!r}")
        return v

    def joint(self, name: Any, line: int, what: str) -> int:
        if not isinstance(name, str) or name not in skeleton.JOINT_INDEX:
            close = difflib.get_close_matches(str(name), skeleton.JOINT_NAMES, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise self.fail(
                line,
                f"{what}: '{name}' is not a canonical joint{hint}; use one of {', '.join(skeleton.JOINT_NAMES)}",
            )
        return skeleton.JOINT_INDEX[name]

    # the whole file -------------------------------------------------------------------
    def parse(self) -> Rig:
        d = self.data
        known = {"name", "description", "source", "units", "up", "forward", "bones", "joints", "drive"}
        extra = sorted(set(d) - known)
        if extra:
            raise self.fail(
                self.loc.line("", 0, extra[0]),
                f"unknown top-level field '{extra[0]}' (expected {', '.join(sorted(known))})",
            )
        name = self.string(d, "name", 1, "rig")
        assert name is not None
        description = self.string(d, "description", self.loc.line("", 0, "description"), "rig", required=False) or ""
        source = self.string(d, "source", self.loc.line("", 0, "source"), "rig", required=False) or ""
        units_line = self.loc.line("", 0, "units")
        units = self.string(d, "units", units_line, "rig")
        if units not in _UNITS:
            raise self.fail(units_line, f"field 'units' must be 'cm' or 'm', got {units!r}")
        scale = _UNITS[units]
        up = self.string(d, "up", self.loc.line("", 0, "up"), "rig", required=False) or "+Y"
        forward = self.string(d, "forward", self.loc.line("", 0, "forward"), "rig", required=False) or "+Z"
        for key, val in (("up", up), ("forward", forward)):
            if val not in _AXES:
                raise self.fail(
                    self.loc.line("", 0, key),
                    f"field '{key}' must be one of {', '.join(_AXES)}, got {val!r}",
                )
        basis = _basis(up, forward)
        if basis is None:
            raise self.fail(
                self.loc.line("", 0, "forward"),
                f"fields 'up' ({up}) and 'forward' ({forward}) must be perpendicular axes",
            )

        names, parents, offsets, rquats = self.parse_bones(scale, basis)
        sites = self.parse_joints(names, parents, scale, basis, rquats, offsets)
        drives = self.parse_drives(names, parents, basis)
        rig = Rig(
            name=name,
            description=description,
            source=source,
            units=units,
            scale_to_m=scale,
            up=up,
            forward=forward,
            bone_names=tuple(names),
            parents=np.array(parents, dtype=np.int64),
            offsets=np.array(offsets, dtype=np.float64).reshape(-1, 3),
            rest_rotations=np.array(rquats, dtype=np.float64).reshape(-1, 4),
            sites=sites,
            drives=drives,
            path=self.path,
        )
        self.check_geometry(rig)
        return rig

    def parse_bones(self, scale: float, basis: np.ndarray):
        bones = self.data.get("bones")
        if not isinstance(bones, list) or not bones or not all(isinstance(b, dict) for b in bones):
            raise self.fail(
                self.loc.line("bones", 0), "missing or empty '[[bones]]' list: define at least the root bone"
            )
        names: list[str] = []
        parents: list[int] = []
        offsets: list[np.ndarray] = []
        quats: list[np.ndarray] = []
        for i, b in enumerate(bones):
            head = self.loc.line("bones", i)
            bname = self.string(b, "name", head, f"bone #{i + 1}")
            assert bname is not None
            what = f"bone '{bname}'"
            extra = sorted(set(b) - {"name", "parent", "offset", "rotation"})
            if extra:
                raise self.fail(
                    self.loc.line("bones", i, extra[0]),
                    f"{what}: unknown field '{extra[0]}' (a bone has name, parent, offset, rotation)",
                )
            if bname in names:
                raise self.fail(self.loc.line("bones", i, "name"), f"{what}: duplicate bone name")
            parent = b.get("parent", "")
            pline = self.loc.line("bones", i, "parent")
            if not isinstance(parent, str):
                raise self.fail(pline, f"{what}: field 'parent' must be a bone name (string), got {parent!r}")
            if i == 0:
                if parent:
                    raise self.fail(
                        pline,
                        f"{what}: the first bone is the root and must have no parent (got '{parent}')",
                    )
                pidx = -1
            else:
                if not parent:
                    raise self.fail(
                        head if "parent" not in b else pline,
                        f"{what}: missing field 'parent' (only the first bone is the root)",
                    )
                if parent not in names:
                    later = any(isinstance(o, dict) and o.get("name") == parent for o in bones[i + 1 :])
                    if later:
                        raise self.fail(
                            pline,
                            f"{what}: parent '{parent}' is defined after its child; list parents before children",
                        )
                    close = difflib.get_close_matches(parent, names, n=1)
                    hint = f" (did you mean '{close[0]}'?)" if close else ""
                    raise self.fail(pline, f"{what}: parent '{parent}' is not a bone defined above{hint}")
                pidx = names.index(parent)
            if "offset" not in b:
                raise self.fail(head, f"{what}: missing field 'offset' (rest offset from the parent)")
            off = self.vec(b["offset"], 3, self.loc.line("bones", i, "offset"), f"{what}: field 'offset'")
            q = np.array([1.0, 0.0, 0.0, 0.0])
            if "rotation" in b:
                rline = self.loc.line("bones", i, "rotation")
                q = self.vec(b["rotation"], 4, rline, f"{what}: field 'rotation' (w, x, y, z)")
                n = np.linalg.norm(q)
                if n < 1e-9:
                    raise self.fail(rline, f"{what}: field 'rotation' is a zero quaternion")
                q = q / n
            # into the world frame (Y up, +Z forward): v_world = basis @ v_file
            m = rot.quat_to_matrix(q)
            q = rot.matrix_to_quat(basis @ m @ basis.T)
            names.append(bname)
            parents.append(pidx)
            offsets.append(basis @ off * scale)
            quats.append(q)
        return names, parents, offsets, quats

    def parse_joints(self, names, parents, scale, basis, quats, offsets) -> tuple[Site, ...]:
        joints = self.data.get("joints")
        jline = self.loc.line("joints", 0)
        if not isinstance(joints, dict):
            raise self.fail(
                jline, "missing '[joints]' table: say where each of the 15 canonical joints sits on the rig"
            )
        unknown = [k for k in joints if k not in skeleton.JOINT_INDEX]
        if unknown:
            self.joint(unknown[0], self.loc.line("joints", 0, unknown[0]), "[joints]")
        missing = [j for j in skeleton.JOINT_NAMES if j not in joints]
        if missing:
            raise self.fail(jline, f"[joints]: missing canonical joint(s) {', '.join(missing)}")
        sites = []
        for jname in skeleton.JOINT_NAMES:
            spec = joints[jname]
            line = self.loc.line("joints", 0, jname)
            what = f"joint '{jname}'"
            if not isinstance(spec, dict):
                raise self.fail(
                    line,
                    f'{what}: must be a table such as {{ bone = "Name" }} or {{ between = ["A", "B"] }}',
                )
            has_bone, has_between = "bone" in spec, "between" in spec
            if has_bone == has_between:
                raise self.fail(line, f"{what}: give exactly one of 'bone' or 'between'")
            extra = set(spec) - {"bone", "between", "offset"}
            if extra:
                raise self.fail(line, f"{what}: unknown field(s) {', '.join(sorted(extra))}")
            if has_bone:
                bname = spec["bone"]
                b = self.bone_ref(bname, names, line, f"{what}: field 'bone'")
                p = np.zeros(3)
                if "offset" in spec:
                    # offset in the bone's rest frame, file units -> metres, world-axis conjugated
                    p = basis @ self.vec(spec["offset"], 3, line, f"{what}: field 'offset'") * scale
                sites.append(Site((b,), p[None, :]))
            else:
                if "offset" in spec:
                    raise self.fail(line, f"{what}: 'offset' is only allowed with 'bone'")
                between = spec["between"]
                if not isinstance(between, list) or len(between) != 2:
                    raise self.fail(line, f"{what}: field 'between' must be a list of two bone names, got {between!r}")
                idx = tuple(self.bone_ref(n, names, line, f"{what}: field 'between'") for n in between)
                sites.append(Site(idx, np.zeros((2, 3))))
        return tuple(sites)

    def bone_ref(self, bname: Any, names: list[str], line: int, what: str) -> int:
        if not isinstance(bname, str) or bname not in names:
            close = difflib.get_close_matches(str(bname), names, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise self.fail(line, f"{what}: '{bname}' is not a bone of this rig{hint}")
        return names.index(bname)

    def parse_drives(self, names, parents, basis) -> tuple[Drive, ...]:
        drives = self.data.get("drive")
        if not isinstance(drives, list) or not drives or not all(isinstance(d, dict) for d in drives):
            raise self.fail(self.loc.line("drive", 0), "missing '[[drive]]' entries: say which bones IK drives")
        used: dict[int, int] = {}
        out = []
        for i, d in enumerate(drives):
            head = self.loc.line("drive", i)
            what = f"drive #{i + 1}"
            extra = set(d) - {"bones", "aim", "twist", "plane", "bend"}
            if extra:
                k = sorted(extra)[0]
                raise self.fail(self.loc.line("drive", i, k), f"{what}: unknown field '{k}'")
            bline = self.loc.line("drive", i, "bones")
            bones = d.get("bones")
            if not isinstance(bones, list) or not bones:
                raise self.fail(
                    bline if "bones" in d else head,
                    f"{what}: field 'bones' must be a non-empty list of bone names",
                )
            idx = tuple(self.bone_ref(n, names, bline, f"{what}: field 'bones'") for n in bones)
            what = f"drive of '{names[idx[0]]}'"
            for a, b in zip(idx, idx[1:]):
                if parents[b] != a:
                    raise self.fail(
                        bline,
                        f"{what}: field 'bones' must be a parent-to-child chain; '{names[b]}' is not a child of '{names[a]}'",
                    )
            for b in idx:
                if b in used:
                    raise self.fail(bline, f"{what}: bone '{names[b]}' is already driven by drive #{used[b] + 1}")
                used[b] = i
            aline = self.loc.line("drive", i, "aim")
            aim = d.get("aim")
            if not isinstance(aim, list) or len(aim) != 2:
                raise self.fail(
                    aline if "aim" in d else head,
                    f"{what}: field 'aim' must be two canonical joints [from, to], got {aim!r}",
                )
            aim_t = (
                self.joint(aim[0], aline, f"{what}: field 'aim'"),
                self.joint(aim[1], aline, f"{what}: field 'aim'"),
            )
            if aim_t[0] == aim_t[1]:
                raise self.fail(aline, f"{what}: field 'aim' needs two different joints")
            twist = plane = bend = None
            if "twist" in d and "plane" in d:
                raise self.fail(self.loc.line("drive", i, "plane"), f"{what}: give 'twist' or 'plane', not both")
            if "twist" in d:
                tline = self.loc.line("drive", i, "twist")
                tw = d["twist"]
                if not isinstance(tw, list) or len(tw) != 2:
                    raise self.fail(tline, f"{what}: field 'twist' must be two canonical joints [from, to], got {tw!r}")
                twist = (
                    self.joint(tw[0], tline, f"{what}: field 'twist'"),
                    self.joint(tw[1], tline, f"{what}: field 'twist'"),
                )
            if "plane" in d:
                pline = self.loc.line("drive", i, "plane")
                pl = d["plane"]
                if not isinstance(pl, list) or len(pl) != 3:
                    raise self.fail(
                        pline,
                        f"{what}: field 'plane' must be three canonical joints [root, middle, end], got {pl!r}",
                    )
                plane = tuple(self.joint(j, pline, f"{what}: field 'plane'") for j in pl)  # type: ignore[assignment]
                if "bend" not in d:
                    raise self.fail(
                        pline,
                        f"{what}: 'plane' needs 'bend', the rest direction in which the limb's end moves when it bends",
                    )
                bend = rot.normalize(
                    basis @ self.vec(d["bend"], 3, self.loc.line("drive", i, "bend"), f"{what}: field 'bend'")
                )
                if np.linalg.norm(bend) < 0.5:
                    raise self.fail(self.loc.line("drive", i, "bend"), f"{what}: field 'bend' is a zero vector")
            elif "bend" in d:
                raise self.fail(self.loc.line("drive", i, "bend"), f"{what}: 'bend' is only used with 'plane'")
            out.append(Drive(idx, aim_t, twist, plane, bend))  # type: ignore[arg-type]
        out.sort(key=lambda dr: dr.bones[0])
        return tuple(out)

    def check_geometry(self, rig: Rig) -> None:
        j = rig.canonical_rest_joints()
        drives = self.data["drive"]
        order = sorted(range(len(drives)), key=lambda i: rig.bone_names.index(drives[i]["bones"][0]))
        for k, dr in enumerate(rig.drives):
            i = order[k]
            line = self.loc.line("drive", i, "aim")
            what = f"drive of '{rig.bone_names[dr.bones[0]]}'"
            a0 = j[dr.aim[1]] - j[dr.aim[0]]
            if np.linalg.norm(a0) < 1e-6:
                raise self.fail(
                    line,
                    f"{what}: the rest positions of the 'aim' joints coincide; the aim has no direction",
                )
            if dr.twist is not None:
                r0 = j[dr.twist[1]] - j[dr.twist[0]]
            elif dr.plane is not None:
                r0 = np.cross(j[dr.plane[1]] - j[dr.plane[0]], dr.bend)  # the rest plane normal, as IK uses it
            else:
                continue
            s = np.linalg.norm(np.cross(rot.normalize(a0), rot.normalize(r0)))
            if s < 0.2:
                key = "twist" if dr.twist is not None else "bend"
                raise self.fail(
                    self.loc.line("drive", i, key),
                    f"{what}: field '{key}' is (nearly) parallel to the aim at rest; it cannot fix the twist",
                )


def _basis(up: str, forward: str) -> np.ndarray | None:
    """Matrix taking vectors written in the file's axes to the world frame (Y up, +Z forward)."""
    u = np.array(_AXES[up])
    f = np.array(_AXES[forward])
    if abs(float(u @ f)) > 0.5:
        return None
    left = np.cross(u, f)  # world X (character's left) = Y x Z
    # file vector v: world = [left, up, forward]^T-expressed; rows map file axes to world axes
    return np.stack([left, u, f], axis=0)


#: The largest rig TOML file read, in bytes.
MAX_RIG_FILE_BYTES = 16 << 20


def _load_file(path: Path) -> Rig:
    if path.exists() and not path.is_file():
        raise RigError(f"rig file '{path}' is not a regular file (a folder, device or pipe)")
    if path.is_file() and path.stat().st_size > MAX_RIG_FILE_BYTES:
        raise RigError(
            f"rig file '{path}' is larger than {MAX_RIG_FILE_BYTES >> 20} MiB; a rig file is short TOML text"
        )
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise RigError(f"rig file '{path}' cannot be read: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise RigError(f"{path}:1: not a UTF-8 text file; a rig file is TOML text") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        m = re.search(r"\(at line (\d+), column (\d+)\)", msg)
        line = int(m.group(1)) if m else 1
        short = re.sub(r"\s*\(at line \d+, column \d+\)", "", msg).strip().rstrip(".")
        col = f", column {m.group(2)}" if m else ""
        raise RigError(f"{path}:{line}: TOML syntax error{col}: {short}") from None
    return _Parser(path, text, data).parse()
