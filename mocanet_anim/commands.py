"""The ``rigs`` and ``convert`` commands (no torch needed).

``convert`` turns a mocap ``.bvh``, a 3D-joints ``.npz`` or an animation ``.npz`` into a 3D-joints
``.npz`` (``--rig canonical``), an animation ``.npz`` or, through the format layer, a BVH, glTF/GLB or
USD file on a named rig.
"""

from __future__ import annotations

import json
from pathlib import Path

import click
import numpy as np

from mocanet_anim._fsutil import check_output_path
from mocanet_anim.errors import FormatError, InputError
from mocanet_anim.types import Animation, Joints3D, load_any

INTERCHANGE_EXT = ".npz"


def _supported_file_extensions() -> tuple[str, ...]:
    try:
        from mocanet_anim import formats
    except ImportError:  # pragma: no cover - formats is part of every installation
        return ()
    return tuple(getattr(formats, "SUPPORTED_EXTENSIONS", ()))


def _output_extension(path: Path) -> str:
    ext = path.suffix.lower()
    supported = (INTERCHANGE_EXT,) + _supported_file_extensions()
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
    duration = (joints.num_frames - 1) / joints.fps
    n_out = int(np.floor(duration * fps + 1e-9)) + 1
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
        raise InputError(
            f"{where}: no frames between --start {start} and --end {end} (the clip lasts {t[-1]:.3f} s)"
        )
    return Joints3D(joints.joints[keep], joints.fps, meta=dict(joints.meta))


def load_source(src: Path, fps: float | None, start: float | None, end: float | None) -> Joints3D | Animation:
    """Read a conversion source: a mocap ``.bvh``, a 3D-joints or an animation ``.npz``."""
    if not src.exists():
        raise InputError(f"{src}: file not found")
    ext = src.suffix.lower()
    if ext == ".bvh":
        from mocanet_anim import api

        return api.load_mocap(src, fps=fps, start=start, end=end)
    if ext == ".fbx":  # an FBX animation: its skeleton mapped like a character's (mocap_fbx)
        from mocanet_anim.mocap_fbx import load_mocap_fbx

        data = trim_joints(load_mocap_fbx(src), start, end, str(src))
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
    raise InputError(f"{src}: unsupported source '{src.suffix or '(none)'}': give a mocap .bvh or .fbx, or a 3D-joints .npz")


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


@click.command("rigs")
@click.option("--json", "as_json", is_flag=True, help="Print the list as JSON.")
def rigs_command(as_json: bool) -> None:
    """List the built-in rigs: name, joints, units."""
    from mocanet_anim.rigs import list_rigs, load_rig

    rows = []
    for name in list_rigs():
        rig = load_rig(name)
        rows.append(
            {
                "name": rig.name,
                "joints": len(rig.bone_names),
                "units": rig.units,
                "description": getattr(rig, "description", ""),
            }
        )
    if as_json:
        click.echo(json.dumps(rows, indent=2))
        return
    width = max(len(r["name"]) for r in rows)
    click.echo(f"{'name':<{width}}  joints  units  description")
    for r in rows:
        click.echo(f"{r['name']:<{width}}  {r['joints']:>6}  {r['units']:<5}  {r['description']}")


@click.command("convert")
@click.argument("src", type=click.Path(path_type=Path))
@click.option("--rig", "rig_name", default=None, help="Target rig: a built-in name (see 'mocanet-anim rigs'), a rig TOML path, or a character file (.glb/.gltf/.usd*/.fbx/.bvh).")
@click.option("--map", "map_file", default=None, type=click.Path(path_type=Path), help="Bone mapping TOML for a character file (see 'mocanet-anim rig inspect').")
@click.option("--embed", is_flag=True,
              help="With a glTF character: write a copy of it with the new animation added; with a USD character: an animation layer to sublayer onto it.")  # fmt: skip
@click.option("-o", "--output", "out", required=True, type=click.Path(path_type=Path), help="Output file (.npz or a file format).")
@click.option("--fps", type=float, default=None, help="Resample to this frame rate.")
@click.option("--start", type=float, default=None, help="First second to keep.")
@click.option("--end", type=float, default=None, help="Last second to keep.")
@click.option(
    "--root-motion",
    type=click.Choice(["full", "in-place"]),
    default="full",
    show_default=True,
    help="Keep the root's path, or remove its horizontal part.",
)
@click.option("--units", type=click.Choice(["m", "cm"]), default=None, help="Units of BVH/USD output (default: the rig's).")
@click.option("--up-axis", type=click.Choice(["Y", "Z"]), default=None, help="Up axis of USD output (default Y).")
@click.option("--no-mesh", is_flag=True, help="glTF/USD: write the skeleton and animation only, without a body mesh.")
@click.option("--preset", type=click.Choice(["blender", "unity", "unreal", "godot"]), default=None,
              help="Engine conventions: units and up axis where the format has them, and a ground-level 'root' bone "
                   "carrying the root motion for unity, unreal and godot (--units/--up-axis still win).")  # fmt: skip
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary on stdout.")
def convert_command(
    src: Path,
    rig_name: str | None,
    map_file: Path | None,
    embed: bool,
    out: Path,
    fps: float | None,
    start: float | None,
    end: float | None,
    root_motion: str,
    units: str | None,
    up_axis: str | None,
    no_mesh: bool,
    preset: str | None,
    as_json: bool,
) -> None:
    """Convert mocap (.bvh, .fbx) or 3D joints (.npz) to an animation on a named rig.

    With --rig canonical and an .npz output, writes 3D joints; otherwise runs IK and writes an
    animation .npz, or a .bvh/.gltf/.glb/.usda/.usdc/.usdz/.fbx file chosen by the extension of -o.
    """
    from mocanet_anim.characters import check_embed, resolve_rig
    from mocanet_anim import api

    # check everything cheap before any heavy work
    check_output_path(out)
    ext = _output_extension(out)
    if map_file is not None and rig_name is None:
        raise click.UsageError("--map needs --rig with a character file")
    rig = resolve_rig(rig_name, map_file) if rig_name is not None else None
    if embed:
        if rig is None:
            raise click.UsageError("--embed needs --rig with a .glb, .gltf or USD character file")
        check_embed(rig, out)
    if fps is not None and (fps <= 0 or not np.isfinite(fps)):
        raise InputError(f"--fps must be a positive number, got {fps}")

    data = load_source(src, fps, start, end)
    if isinstance(data, Animation):
        if rig is not None and tuple(rig.bone_names) != tuple(data.joint_names):
            raise InputError(f"{src}: is an animation on another rig than '{rig.name}'; drop --rig to convert it as it is")
        anim: Animation | None = data
        joints = None
    else:
        if rig is None:
            raise click.UsageError("--rig is required for a mocap or 3D-joints source (see 'mocanet-anim rigs')")
        joints = data
        anim = None

    if joints is not None and rig is not None and rig.name == "canonical" and ext == INTERCHANGE_EXT:
        joints.save(out)
        summary = {"output": str(out), "kind": "3D joints", "frames": joints.num_frames, "fps": joints.fps}
    else:
        if anim is None:
            assert joints is not None and rig is not None
            anim = api.fit(joints, rig)
        anim = apply_root_motion(anim, root_motion)
        if preset is not None:
            from mocanet_anim.formats.presets import apply_preset

            anim, popts = apply_preset(anim, preset, out, keep_skeleton=embed)
            units = units or popts.get("units")
            up_axis = up_axis or popts.get("up_axis")
        if ext == INTERCHANGE_EXT:
            anim.save(out)
        elif embed:
            from mocanet_anim.characters import write_embedded

            assert rig is not None
            write_embedded(rig, anim, out)
        else:
            api.write(anim, out, rig=rig, units=units, up_axis=up_axis, mesh=not no_mesh)
        summary = {
            "output": str(out),
            "kind": "animation",
            "rig": rig.name if rig is not None else None,
            "bones": anim.num_bones,
            "frames": anim.num_frames,
            "fps": anim.fps,
        }
    if as_json:
        click.echo(json.dumps(summary))
    else:
        click.echo(f"wrote {out} ({summary['frames']} frames at {summary['fps']:g} fps)", err=True)
