"""The format registry: pick a writer or reader by file extension; the one place files are written.

Writers are pure functions of an :class:`~mocanet_anim.types.Animation` (metres, Y up, facing +Z)
returning bytes; :func:`write` puts them on disk through the one atomic commit
(:func:`~mocanet_anim.formats._commit.commit`: temporary files renamed into place), so a failed
write leaves nothing behind and never touches an existing file.

Every list of extensions derives from :data:`FORMATS` through :func:`extensions`: the files other
applications read (``kind="animation"``: BVH, glTF/GLB, USD) and the toolkit's own interchange
``.npz`` (``kind="interchange"``: an animation, or 3D joints), which :func:`write` and :func:`read`
handle like any other format.

Options: ``units`` (``"m"`` or ``"cm"``; BVH, USD, FBX) and ``up_axis`` (``"Y"`` or ``"Z"``; USD, FBX)
default to the rig's own (``rig.units`` / ``rig.up``, e.g. ``"+Y"``) when a rig is given, else metres and Y.
glTF is always metres and +Y up.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mocanet_anim._fsutil import check_output_path, unstaged
from mocanet_anim.errors import FormatError, InputError, MocanetError
from mocanet_anim.formats import bvh, gltf, usd
from mocanet_anim.formats._commit import commit, write_files
from mocanet_anim.formats._math import root_path_length
from mocanet_anim.formats._usd_common import USD_EXTENSIONS
from mocanet_anim.types import Animation, Joints3D

__all__ = [
    "FORMATS",
    "KINDS",
    "READABLE_EXTENSIONS",
    "SUPPORTED_EXTENSIONS",
    "FormatSpec",
    "commit",
    "extensions",
    "format_for",
    "inspect",
    "read",
    "resolve_options",
    "write",
]

PathLike = str | os.PathLike[str]

#: What a format holds: ``"animation"``, a skeleton and its motion (the files other applications
#: read: BVH, glTF, USD); ``"interchange"``, the toolkit's own ``.npz`` (an animation on a rig, or 3D
#: joints for ``--rig canonical``).
KINDS: tuple[str, ...] = ("animation", "interchange")


@dataclass(frozen=True)
class FormatSpec:
    """One file format: its name, extensions, and writer / reader (``None`` when absent).

    Attributes:
        name: shown by ``inspect`` and in messages.
        extensions: the extensions that pick the format (lower case, with the dot).
        writer: ``(data, path, **options) -> {path: bytes}`` (a ``.gltf`` also gives its ``.bin``).
        reader: ``path -> Animation``.
        options: which of ``"units"``, ``"up_axis"`` the format accepts.
        kind: one of :data:`KINDS`.
        read_only: extensions of :attr:`extensions` that are read but never written (``.usd``).
        accepts: the data types the writer takes (3D joints only for the interchange ``.npz``).
    """

    name: str
    extensions: tuple[str, ...]
    writer: Callable[..., Any] | None
    reader: Callable[[Path], Animation] | None
    options: tuple[str, ...]
    kind: str = "animation"
    read_only: tuple[str, ...] = ()
    accepts: tuple[type, ...] = (Animation,)

    @property
    def writes(self) -> tuple[str, ...]:
        """The extensions this format writes (none without a writer)."""
        return tuple(e for e in self.extensions if e not in self.read_only) if self.writer is not None else ()

    @property
    def reads(self) -> tuple[str, ...]:
        """The extensions this format reads (none without a reader)."""
        return self.extensions if self.reader is not None else ()


def _write_glb(anim: Animation, path: Path, **opts: Any) -> dict[Path, bytes]:
    return {path: gltf.write_glb(anim, **opts)}


def _write_gltf(anim: Animation, path: Path, **opts: Any) -> dict[Path, bytes]:
    bin_path = path.with_suffix(".bin")
    files = gltf.write_gltf(anim, bin_name=bin_path.name, **opts)
    return {path: files["gltf"], bin_path: files["bin"]}


def _write_usd(anim: Animation, path: Path, **opts: Any) -> dict[Path, bytes]:
    return {path: usd.write_usd(anim, path.suffix.lower().lstrip("."), **opts)}


def _write_bvh(anim: Animation, path: Path, **opts: Any) -> dict[Path, bytes]:
    return {path: bvh.write_bvh(anim, **opts).encode("utf-8")}


def _write_npz(data: Animation | Joints3D, path: Path, **_: Any) -> dict[Path, bytes]:
    # the .npz layout is the data type's own (``save``); it is serialised in a private folder and
    # reaches ``path`` through the one commit like every other format
    with tempfile.TemporaryDirectory(prefix="mocanet-npz-") as tmp, unstaged():
        return {path: data.save(Path(tmp) / "data.npz").read_bytes()}


def _read_gltf(path: Path) -> Animation:
    return gltf.read_gltf(_read_bytes(path), base_dir=path.parent, where=str(path))


def _read_usd(path: Path) -> Animation:
    return usd.read_usd(path)


def _read_bvh(path: Path) -> Animation:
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
    FormatSpec("USD", USD_EXTENSIONS, _write_usd, _read_usd, ("units", "up_axis"), read_only=(".usd",)),
    FormatSpec("FBX", (".fbx",), _write_fbx, _read_fbx, ("units", "up_axis")),
    FormatSpec(
        "animation .npz", (".npz",), _write_npz, _read_npz, (), kind="interchange", accepts=(Animation, Joints3D)
    ),
)


def extensions(*, kind: str | None = None, writable: bool = False, readable: bool = False) -> tuple[str, ...]:
    """Extensions of the registered formats, in registry order (the one list every caller derives from).

    Args:
        kind: only formats of this kind (:data:`KINDS`: ``"animation"`` = BVH, glTF/GLB, USD;
            ``"interchange"`` = the toolkit's ``.npz``); every format when ``None``.
        writable: only extensions :func:`write` accepts.
        readable: only extensions :func:`read` accepts.

    Raises:
        ValueError: an unknown ``kind``.
    """
    if kind is not None and kind not in KINDS:
        raise ValueError(f"unknown format kind {kind!r}; use one of {', '.join(KINDS)}")
    out: list[str] = []
    for spec in FORMATS:
        if kind is not None and spec.kind != kind:
            continue
        for ext in spec.extensions:
            if (writable and ext not in spec.writes) or (readable and ext not in spec.reads):
                continue
            out.append(ext)
    return tuple(out)


#: Extensions of the files other applications read that :func:`write` makes (the extension picks the format).
SUPPORTED_EXTENSIONS: tuple[str, ...] = extensions(kind="animation", writable=True)
#: Extensions :func:`read` and :func:`inspect` accept.
READABLE_EXTENSIONS: tuple[str, ...] = extensions(readable=True)


def format_for(path: PathLike, *, for_writing: bool = True) -> FormatSpec:
    """The format of ``path``, judged by its extension.

    Raises:
        FormatError: the extension is not one of the supported ones (the message lists them).
    """
    ext = Path(path).suffix.lower()
    for spec in FORMATS:
        if ext in (spec.writes if for_writing else spec.reads):
            return spec
    allowed = extensions(writable=True) if for_writing else READABLE_EXTENSIONS
    what = "output" if for_writing else "input"
    shown = f"'{ext}'" if ext else "no extension"
    raise FormatError(f"{path}: unsupported {what} file type ({shown}); use one of {', '.join(allowed)}")


def _norm_units(units: Any, where: str) -> str | None:
    if units is None:
        return None
    u = str(units).strip().lower()
    aliases = {
        "m": "m",
        "metre": "m",
        "metres": "m",
        "meter": "m",
        "meters": "m",
        "cm": "cm",
        "centimetre": "cm",
        "centimetres": "cm",
        "centimeter": "cm",
        "centimeters": "cm",
    }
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


def write(
    anim: Animation | Joints3D,
    path: PathLike,
    *,
    rig: Any = None,
    units: str | None = None,
    up_axis: str | None = None,
    mesh: bool = True,
) -> list[Path]:
    """Write ``anim`` to ``path`` in the format its extension names.

    Args:
        anim: the animation (metres, Y up, facing +Z); for a ``.npz`` also 3D joints
            (:class:`~mocanet_anim.types.Joints3D`, the ``--rig canonical`` output).
        path: output file; ``.bvh .gltf .glb .usda .usdc .usdz .fbx``, or ``.npz`` (the toolkit's
            interchange file: the data's own ``save`` layout). A ``.gltf`` also writes its
            ``.bin`` buffer beside it (same stem).
        rig: the rig the animation is on, when known; its ``units`` / ``up_axis`` are the defaults.
        units: ``"m"`` or ``"cm"`` (BVH, USD, FBX).
        up_axis: ``"Y"`` or ``"Z"`` (USD, FBX).
        mesh: include the generated capsule body (glTF, USD, FBX).

    Returns:
        The paths written (the ``.gltf`` first, then its ``.bin``).

    Raises:
        FormatError: unknown extension, an option the format has no choice for, data the format
            cannot hold (3D joints other than as ``.npz``), or a failed write.
        InputError: the output folder is missing or not writable, or the path is a folder.
    """
    path = Path(path)
    spec = format_for(path)
    check_output_path(path)
    opts = resolve_options(spec, path, rig=rig, units=units, up_axis=up_axis)
    if not isinstance(anim, spec.accepts):
        raise FormatError(
            f"{path}: a {spec.name} file cannot hold {type(anim).__name__}; it holds an animation on a rig "
            "(3D joints are written as .npz)"
        )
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
    return write_files(files, path)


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
    if not path.is_file():
        raise InputError(f"{path}: is not a regular file (a device, pipe or socket); give an animation file")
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
    # numbers out of range in a file (1e308 rotations, overflowing products) are the file's fault:
    # one FormatError, never a numpy RuntimeWarning on the user's terminal
    try:
        with np.errstate(over="raise", invalid="raise", divide="raise"):
            anim = spec.reader(path)
    except FloatingPointError as exc:
        raise FormatError(f"{path}: holds numbers out of range ({exc}); re-export the file") from None
    return anim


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
