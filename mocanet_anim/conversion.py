"""Conversion of motion capture or 3D joints onto a rig, written in any format (``mocanet-anim convert``).

The source is a mocap ``.bvh``/``.fbx``, a 3D-joints ``.npz`` or an animation ``.npz``; the output a
3D-joints ``.npz`` (``rig canonical``), an animation ``.npz``, or a file of the format layer chosen by
its extension. No torch is needed. A mocap skeleton no mocap profile knows is mapped as a
character's (``docs/mocap.md``); ``--map`` (with a built-in rig) or ``--source-map`` gives the
source's bones, and the summary's ``source_mapping`` says what was mapped.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mocanet_anim import formats
from mocanet_anim._fsutil import check_output_path, check_outputs_not_inputs, staged_outputs
from mocanet_anim.errors import FormatError, InputError
from mocanet_anim.rigs.mapping import read_mapping_toml
from mocanet_anim.timeseries import check_frames, grid_frames
from mocanet_anim.types import Animation, Joints3D, load_any


class OptionMisuse(InputError):
    """Options that do not go together (the command line reports it as a usage error, exit status 2)."""


def output_extension(path: Path) -> str:
    """The lower-case extension of an output path, checked against what can be written."""
    ext = path.suffix.lower()
    supported = formats.extensions(writable=True)
    if ext not in supported:
        raise FormatError(
            f"unsupported output extension '{path.suffix or '(none)'}' for '{path}': use one of {', '.join(supported)}"
        )
    return ext


def resample_joints(joints: Joints3D, fps: float) -> Joints3D:
    """Resample a 3D-joint sequence to ``fps`` by time-based linear interpolation."""
    if fps <= 0 or not np.isfinite(fps):
        raise InputError(f"--fps must be a positive number, got {fps}")
    if abs(fps - joints.fps) < 1e-9 or joints.num_frames == 1:
        return Joints3D(joints.joints, fps, meta=dict(joints.meta))
    n_out = grid_frames(joints.num_frames, joints.fps, fps)
    check_frames(n_out, fps)
    t_in = np.arange(joints.num_frames) / joints.fps
    t_out = np.arange(n_out) / fps
    flat = joints.joints.reshape(joints.num_frames, -1).astype(np.float64)
    out = np.empty((n_out, flat.shape[1]))
    for c in range(flat.shape[1]):
        out[:, c] = np.interp(t_out, t_in, flat[:, c])
    return Joints3D(out.reshape(n_out, *joints.joints.shape[1:]), fps, meta=dict(joints.meta))


def trim_joints(joints: Joints3D, start: float | None, end: float | None, where: str) -> Joints3D:
    """Keep the frames whose times (seconds from the first frame) lie in [start, end]."""
    if start is None and end is None:
        return joints
    t = np.arange(joints.num_frames) / joints.fps
    lo = -np.inf if start is None else start
    hi = np.inf if end is None else end
    if start is not None and end is not None and end <= start:
        raise InputError(f"--end ({end}) must be after --start ({start})")
    keep = (t >= lo - 1e-9) & (t <= hi + 1e-9)
    if not keep.any():
        raise InputError(f"{where}: no frames between --start {start} and --end {end} (the clip lasts {t[-1]:.3f} s)")
    return Joints3D(joints.joints[keep], joints.fps, meta=dict(joints.meta))


MOCAP_EXTENSIONS = (".bvh", ".fbx")


def load_source(
    src: Path,
    fps: float | None,
    start: float | None,
    end: float | None,
    bone_map: dict[str, str] | None = None,
) -> Joints3D | Animation:
    """Read a conversion source: a mocap ``.bvh``/``.fbx``, a 3D-joints or an animation ``.npz``.

    ``bone_map`` (``{role: bone name}``, a mapping file's table) maps a mocap source's bones
    instead of its mocap profile; the roles it leaves out are found by names, then topology.
    """
    if not src.exists():
        raise InputError(f"{src}: file not found")
    ext = src.suffix.lower()
    if bone_map is not None and ext not in MOCAP_EXTENSIONS:
        raise OptionMisuse(f"a source mapping applies to a mocap source (.bvh, .fbx), not to {src.name}")
    if ext == ".bvh":
        from mocanet_anim.mocap import load_mocap  # noqa: PLC0415

        return load_mocap(src, fps=fps, start=start, end=end, bone_map=bone_map)
    if ext == ".fbx":  # an FBX animation: its skeleton mapped like a character's (mocap_fbx)
        from mocanet_anim.mocap_fbx import load_mocap_fbx  # noqa: PLC0415

        data = trim_joints(load_mocap_fbx(src, bone_map=bone_map), start, end, str(src))
        return resample_joints(data, fps) if fps else data
    if ext == ".npz":
        data = load_any(src)
        if isinstance(data, Joints3D):
            data = trim_joints(data, start, end, str(src))
            return resample_joints(data, fps) if fps else data
        if isinstance(data, Animation):
            if fps or start is not None or end is not None:
                raise InputError(f"{src}: --fps/--start/--end apply to mocap and 3D-joint sources, not to an animation")
            return data
        raise InputError(f"{src}: is a 2D pose track; convert takes 3D joints or mocap (use 'export' for pose tracks)")
    raise InputError(
        f"{src}: unsupported source '{src.suffix or '(none)'}': give a mocap .bvh or .fbx, or a 3D-joints .npz"
    )


def apply_root_motion(anim: Animation, mode: str) -> Animation:
    """``full`` keeps the root path; ``in-place`` removes its horizontal (X, Z) part."""
    if mode == "full":
        return anim
    root = anim.root_translation.copy()
    root[:, 0] = anim.rest_translations[0, 0]
    root[:, 2] = anim.rest_translations[0, 2]
    return Animation(
        anim.joint_names,
        anim.parents,
        anim.rest_translations,
        anim.rest_rotations,
        anim.rotations,
        root,
        anim.fps,
        meta=dict(anim.meta),
    )


@dataclass(frozen=True)
class ConvertOptions:
    """What ``convert`` writes besides the motion itself (all optional)."""

    rig: str | None = None
    map_file: Path | None = None
    source_map: Path | None = None
    embed: bool = False
    fps: float | None = None
    start: float | None = None
    end: float | None = None
    root_motion: str = "full"
    units: str | None = None
    up_axis: str | None = None
    mesh: bool = True
    preset: str | None = None


def convert_file(src: Path, out: Path, opts: ConvertOptions) -> dict[str, Any]:
    """Convert ``src`` onto ``opts.rig`` and write ``out``; returns a summary.

    Everything cheap (the output path, its extension, the rig, ``--embed``) is checked before the
    source is read.

    Raises:
        MocanetError: a bad source, rig, option or output path (one-line message).
    """
    from mocanet_anim import api  # noqa: PLC0415
    from mocanet_anim.characters import check_embed, resolve_rig, write_embedded  # noqa: PLC0415

    check_output_path(out)
    ext = output_extension(out)
    rig_file = Path(opts.rig) if opts.rig is not None and Path(opts.rig).suffix else None
    check_outputs_not_inputs(
        [("-o", out)],
        [
            ("input", src),
            ("--rig file", rig_file),
            ("--map file", opts.map_file),
            ("--source-map file", opts.source_map),
        ],
    )
    character_map, source_map = _map_files(opts)
    bone_map = read_mapping_toml(source_map) if source_map is not None else None
    if bone_map is not None and src.suffix.lower() not in MOCAP_EXTENSIONS:
        flag = "--source-map" if opts.source_map is not None else "--map (with a built-in --rig)"
        raise OptionMisuse(f"{flag} maps a mocap source's bones (.bvh, .fbx), not {src.name}'s")
    rig = resolve_rig(opts.rig, character_map) if opts.rig is not None else None
    if opts.embed:
        if rig is None:
            raise OptionMisuse("--embed needs --rig with a .glb, .gltf or USD character file")
        check_embed(rig, out)
    data = load_source(src, opts.fps, opts.start, opts.end, bone_map=bone_map)
    mapped = source_mapping(src, data)
    if isinstance(data, Animation):
        if rig is not None and tuple(rig.bone_names) != tuple(data.joint_names):
            raise InputError(
                f"{src}: is an animation on another rig than '{rig.name}'; drop --rig to convert it as it is"
            )
    elif rig is None:
        raise OptionMisuse("--rig is required for a mocap or 3D-joints source (see 'mocanet-anim rigs')")
    if isinstance(data, Joints3D) and rig is not None and rig.name == "canonical" and ext == ".npz":
        formats.write(data, out)
        return {"output": str(out), "kind": "3D joints", "frames": data.num_frames, "fps": data.fps, **mapped}
    anim = data if isinstance(data, Animation) else api.fit(data, rig)
    anim = apply_root_motion(anim, opts.root_motion)
    units, up_axis = opts.units, opts.up_axis
    if opts.preset is not None:
        from mocanet_anim.formats.presets import apply_preset  # noqa: PLC0415

        anim, popts = apply_preset(anim, opts.preset, out, keep_skeleton=opts.embed)
        units = units or popts.get("units")
        up_axis = up_axis or popts.get("up_axis")
    with staged_outputs():  # the file and its .bin: one commit
        if opts.embed:
            assert rig is not None
            write_embedded(rig, anim, out)
        else:
            formats.write(anim, out, rig=rig, units=units, up_axis=up_axis, mesh=opts.mesh)
    return {
        "output": str(out),
        "kind": "animation",
        "rig": rig.name if rig is not None else None,
        "bones": anim.num_bones,
        "frames": anim.num_frames,
        "fps": anim.fps,
        **mapped,
    }


def _map_files(opts: ConvertOptions) -> tuple[Path | None, Path | None]:
    """``(character map, source map)``: what ``--map`` and ``--source-map`` apply to.

    With ``--rig`` a character file, ``--map`` maps the character and ``--source-map`` the source;
    with a built-in rig name (or a rig TOML), whose bones are known, ``--map`` maps the source.
    """
    from mocanet_anim.characters import is_character_file  # noqa: PLC0415

    if opts.rig is None:
        if opts.map_file is not None:
            raise OptionMisuse(
                "--map needs --rig: with a built-in rig it maps the source's bones, with a character file the character's"
            )
        return None, opts.source_map
    if is_character_file(opts.rig):
        return opts.map_file, opts.source_map
    if opts.map_file is not None and opts.source_map is not None:
        raise OptionMisuse(
            f"--map and --source-map both map the source with --rig {opts.rig} (a built-in rig); give one of them"
        )
    return None, opts.source_map if opts.source_map is not None else opts.map_file


def source_mapping(src: Path, data: Joints3D | Animation) -> dict[str, Any]:
    """``{"source_mapping": {...}}`` for a mocap source mapped as a character is (else ``{}``).

    The entry has ``by`` (``"topology"``, ``"map"`` or ``"names (<profile>)"``), ``profile``,
    ``up_axis``, ``joints`` (canonical joint -> bone), ``roles`` (role -> bone), ``fallback`` (no
    mocap profile was used: a BVH file mapped so, or an FBX one mapped by topology or a map) and
    ``line``: ``Mapped SRC by topology: l_hip=..., ...`` (what ``convert`` prints on stderr).
    """
    meta = data.meta if isinstance(data, Joints3D) else {}
    if "roles" not in meta:
        return {}
    by = str(meta.get("mapped_by", ""))
    up = str(meta.get("up_axis", "+Y"))
    joints = dict(meta.get("joint_bones", {}))
    line = f"Mapped {src.name} by {by}" + ("" if up == "+Y" else f" ({up} up)") + ": "
    line += ", ".join(f"{j}={b}" for j, b in joints.items())
    entry = {
        "by": by,
        "profile": meta.get("profile", ""),
        "up_axis": up,
        "joints": joints,
        "roles": dict(meta["roles"]),
        "fallback": src.suffix.lower() == ".bvh" or by in ("topology", "map"),
        "line": line,
    }
    return {"source_mapping": entry}
