"""The format registry: pick a writer or reader by file extension; the one place files are written.

Writers are pure functions of an :class:`~mocanet_anim.types.Animation` (metres, Y up, facing +Z)
returning bytes; :func:`write` puts them on disk through temporary files renamed into place, so a
failed write leaves nothing behind and never touches an existing file.

Options: ``units`` (``"m"`` or ``"cm"``; BVH, USD, FBX) and ``up_axis`` (``"Y"`` or ``"Z"``; USD, FBX)
default to the rig's own (``rig.units`` / ``rig.up``, e.g. ``"+Y"``) when a rig is given, else metres and Y.
glTF is always metres and +Y up.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mocanet_anim._fsutil import atomic_path, check_output_path
from mocanet_anim.errors import FormatError, InputError, MocanetError
from mocanet_anim.formats._math import root_path_length
from mocanet_anim.types import Animation

PathLike = str | os.PathLike[str]


@dataclass(frozen=True)
class FormatSpec:
    """One file format: its name, extensions, and writer / reader (``None`` when absent)."""

    name: str
    extensions: tuple[str, ...]
    writer: Callable[..., Any] | None
    reader: Callable[[Path], Animation] | None
    options: tuple[str, ...]  # which of "units", "up_axis" the format accepts


def _write_glb(anim: Animation, path: Path, **opts: Any) -> dict[Path, bytes]:
    from mocanet_anim.formats import gltf

    return {path: gltf.write_glb(anim, **opts)}


def _write_gltf(anim: Animation, path: Path, **opts: Any) -> dict[Path, bytes]:
    from mocanet_anim.formats import gltf

    bin_path = path.with_suffix(".bin")
    files = gltf.write_gltf(anim, bin_name=bin_path.name, **opts)
    return {path: files["gltf"], bin_path: files["bin"]}


def _write_usd(anim: Animation, path: Path, **opts: Any) -> dict[Path, bytes]:
    from mocanet_anim.formats import usd

    return {path: usd.write_usd(anim, path.suffix.lower().lstrip("."), **opts)}


def _write_bvh(anim: Animation, path: Path, **opts: Any) -> dict[Path, bytes]:
    from mocanet_anim.formats import bvh

    return {path: bvh.write_bvh(anim, **opts).encode("utf-8")}


def _read_gltf(path: Path) -> Animation:
    from mocanet_anim.formats import gltf

    return gltf.read_gltf(_read_bytes(path), base_dir=path.parent, where=str(path))


def _read_usd(path: Path) -> Animation:
    from mocanet_anim.formats import usd

    return usd.read_usd(path)


def _read_bvh(path: Path) -> Animation:
    from mocanet_anim.formats import bvh

    return bvh.read_bvh_animation(path)


def _write_fbx(anim: Animation, path: Path, **opts: Any) -> dict[Path, bytes]:
    from mocanet_anim.formats import fbx

    return {path: fbx.write_fbx(anim, **opts)}


def _read_fbx(path: Path) -> Animation:
    from mocanet_anim.formats import fbx_read

    return fbx_read.read_fbx(path, _read_bytes(path))


def _read_npz(path: Path) -> Animation:
    return Animation.load(path)


FORMATS: tuple[FormatSpec, ...] = (
    FormatSpec("BVH", (".bvh",), _write_bvh, _read_bvh, ("units",)),
    FormatSpec("glTF", (".gltf",), _write_gltf, _read_gltf, ()),
    FormatSpec("GLB", (".glb",), _write_glb, _read_gltf, ()),
    FormatSpec("USD", (".usda", ".usdc", ".usdz", ".usd"), _write_usd, _read_usd, ("units", "up_axis")),
    FormatSpec("FBX", (".fbx",), _write_fbx, _read_fbx, ("units", "up_axis")),
    FormatSpec("animation .npz", (".npz",), None, _read_npz, ()),
)

#: Extensions :func:`write` accepts (the extension picks the format).
SUPPORTED_EXTENSIONS: tuple[str, ...] = (".bvh", ".gltf", ".glb", ".usda", ".usdc", ".usdz", ".fbx")
#: Extensions :func:`read` and :func:`inspect` accept.
READABLE_EXTENSIONS: tuple[str, ...] = SUPPORTED_EXTENSIONS + (".usd", ".npz")


def format_for(path: PathLike, *, for_writing: bool = True) -> FormatSpec:
    """The format of ``path``, judged by its extension.

    Raises:
        FormatError: the extension is not one of the supported ones (the message lists them).
    """
    ext = Path(path).suffix.lower()
    allowed = SUPPORTED_EXTENSIONS if for_writing else READABLE_EXTENSIONS
    for spec in FORMATS:
        if ext in spec.extensions and ext in allowed:
            return spec
    what = "output" if for_writing else "input"
    shown = f"'{ext}'" if ext else "no extension"
    raise FormatError(f"{path}: unsupported {what} file type ({shown}); use one of {', '.join(allowed)}")


def _norm_units(units: Any, where: str) -> str | None:
    if units is None:
        return None
    u = str(units).strip().lower()
    aliases = {"m": "m", "metre": "m", "metres": "m", "meter": "m", "meters": "m",
               "cm": "cm", "centimetre": "cm", "centimetres": "cm", "centimeter": "cm", "centimeters": "cm"}  # fmt: skip
    if u not in aliases:
        raise FormatError(f"{where}: unknown units '{units}'; use m or cm")
    return aliases[u]


def _norm_up(up: Any, where: str) -> str | None:
    if up is None:
        return None
    u = str(up).strip().upper().lstrip("+")
    if u not in ("Y", "Z"):
        raise FormatError(f"{where}: unknown up axis '{up}'; use Y or Z")
    return u


def resolve_options(
    spec: FormatSpec, path: PathLike, rig: Any = None, units: str | None = None, up_axis: str | None = None
) -> dict[str, str | None]:
    """Units and up axis for ``spec``: explicit values, else the rig's, else metres / Y.

    Raises:
        FormatError: an explicit option the format has no choice for (e.g. ``cm`` for glTF).
    """
    where = str(path)
    units = _norm_units(units, where)
    up_axis = _norm_up(up_axis, where)
    if "units" not in spec.options and units not in (None, "m"):
        raise FormatError(f"{where}: {spec.name} is always in metres; --units {units} applies to BVH, USD and FBX only")
    if "up_axis" not in spec.options and up_axis not in (None, "Y"):
        raise FormatError(f"{where}: {spec.name} is always +Y up; --up-axis {up_axis} applies to USD and FBX only")
    opts: dict[str, str | None] = {}
    if "units" in spec.options:
        rig_units = None
        with contextlib.suppress(MocanetError):
            rig_units = _norm_units(getattr(rig, "units", None), where)
        opts["units"] = units or rig_units or "m"
    if "up_axis" in spec.options:
        rig_up = None
        with contextlib.suppress(MocanetError):
            rig_up = _norm_up(getattr(rig, "up_axis", None) or getattr(rig, "up", None), where)
        opts["up_axis"] = up_axis or rig_up or "Y"
    return opts


def _commit(files: dict[Path, bytes]) -> None:
    """Write every file to a temporary sibling, then rename them all into place."""
    with contextlib.ExitStack() as stack:
        for target, data in files.items():
            tmp = stack.enter_context(atomic_path(target, suffix=target.suffix))
            with open(tmp, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())


def write(
    anim: Animation,
    path: PathLike,
    *,
    rig: Any = None,
    units: str | None = None,
    up_axis: str | None = None,
    mesh: bool = True,
) -> list[Path]:
    """Write ``anim`` to ``path`` in the format its extension names.

    Args:
        anim: the animation (metres, Y up, facing +Z).
        path: output file; ``.bvh .gltf .glb .usda .usdc .usdz .fbx``. A ``.gltf`` also writes its
            ``.bin`` buffer beside it (same stem).
        rig: the rig the animation is on, when known; its ``units`` / ``up_axis`` are the defaults.
        units: ``"m"`` or ``"cm"`` (BVH, USD, FBX).
        up_axis: ``"Y"`` or ``"Z"`` (USD, FBX).
        mesh: include the generated capsule body (glTF, USD, FBX).

    Returns:
        The paths written (the ``.gltf`` first, then its ``.bin``).

    Raises:
        FormatError: unknown extension, an option the format has no choice for, or a failed write.
        InputError: the output folder is missing or not writable, or the path is a folder.
    """
    path = Path(path)
    spec = format_for(path)
    check_output_path(path)
    opts = resolve_options(spec, path, rig=rig, units=units, up_axis=up_axis)
    anim.validate(str(path))
    try:
        files = spec.writer(anim, path, mesh=mesh, **opts)
    except FormatError as exc:
        msg = str(exc)
        if msg.startswith(str(path)):
            raise
        raise FormatError(f"{path}: {msg}") from None
    for target in files:
        check_output_path(target)
    try:
        _commit(files)
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise FormatError(
            f"{path}: could not write the file ({reason}); nothing was written: check the folder's permissions "
            "and free space, or choose another output path"
        ) from None
    return list(files)


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: cannot be read ({exc.strerror or exc})") from None


def _check_input(path: PathLike) -> Path:
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: file not found")
    if path.is_dir():
        raise InputError(f"{path}: is a folder; give an animation file")
    return path


def read(path: PathLike) -> Animation:
    """Read the skeleton and animation of ``path`` (any supported format, or an animation ``.npz``).

    Raises:
        FormatError: unknown extension, or a file that is truncated, corrupt or of another kind.
        InputError: the file is missing or unreadable.
    """
    path = Path(path)
    spec = format_for(path, for_writing=False)
    path = _check_input(path)
    assert spec.reader is not None
    return spec.reader(path)


def inspect(path: PathLike) -> dict[str, Any]:
    """Summarise an animation file.

    Returns:
        ``{"file", "format", "joint_count", "joint_names", "frames", "fps", "duration_s",
        "root_path_length_m"}``; ``duration_s`` = frames / fps, and the root path length is the
        distance the root joint travels, in metres, summed frame to frame.
    """
    path = Path(path)
    spec = format_for(path, for_writing=False)
    anim = read(path)
    fmt = spec.name if spec.name != "USD" else f"USD ({path.suffix.lower().lstrip('.')})"
    return {
        "file": str(path),
        "format": fmt,
        "joint_count": anim.num_bones,
        "joint_names": list(anim.joint_names),
        "frames": anim.num_frames,
        "fps": float(anim.fps),
        "duration_s": float(anim.num_frames / anim.fps),
        "root_path_length_m": float(np.round(root_path_length(anim), 6)),
    }
