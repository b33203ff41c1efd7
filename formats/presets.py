"""Engine presets: the units, up axis and root-motion handling each target application expects.

A preset is data (:data:`PRESETS`, a dict of frozen :class:`Preset` records, kept in this module so
it ships with the package). :func:`apply_preset` turns one into what the writers need: the
animation to write (with a root bone extracted when the preset wants one) and the keyword options
for :func:`mocanet_anim.formats.registry.write`.

Options are only given where the file format has a choice: BVH takes ``units``; USD takes
``units`` and ``up_axis`` (stage ``metersPerUnit`` / ``upAxis``), and so does FBX
(``UnitScaleFactor`` / ``UpAxis``); glTF is always metres and +Y up by
its specification, so a glTF file is the same under every preset apart from the root bone (each
application's glTF importer converts to its own axes and units).

========  =======  =====  ==========================  ==============
preset    up axis  units  root bone                   default format
========  =======  =====  ==========================  ==============
blender   Z        m      none (the hips carry it)    .glb
unity     Y        m      ``root`` (root motion)      .glb
unreal    Z        cm     ``root`` (as UE5's Manny)   .glb
godot     Y        m      ``root`` (root motion)      .glb
========  =======  =====  ==========================  ==============
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from mocanet_anim.errors import FormatError, InputError
from mocanet_anim.formats.registry import extensions, format_for
from mocanet_anim.rigs.root_bone import extract_root_bone, find_ground_root
from mocanet_anim.types import Animation

__all__ = ["Preset", "PRESETS", "PRESET_NAMES", "get_preset", "apply_preset", "preset_options"]

PathLike = str | os.PathLike[str]


@dataclass(frozen=True)
class Preset:
    """How one application wants its files.

    Attributes:
        name: the preset's name (``--preset NAME``).
        description: one line for help texts.
        up_axis: ``"Y"`` or ``"Z"``, written where the format has an up axis (USD).
        units: ``"m"`` or ``"cm"``, written where the format has units (BVH, USD).
        root_bone: name of the ground-level root bone to extract for root motion, or ``None`` to
            keep the rig's own root (the hips, on Mixamo-style rigs).
        default_format: the output extension to use when none is given (e.g. ``".glb"``).
    """

    name: str
    description: str
    up_axis: str
    units: str
    root_bone: str | None
    default_format: str


#: The built-in presets, by name.
PRESETS: dict[str, Preset] = {
    "blender": Preset(
        name="blender",
        description="Blender: Z up, metres; the hips carry the motion (no extra root bone); GLB for Blender's glTF importer",
        up_axis="Z",
        units="m",
        root_bone=None,
        default_format=".glb",
    ),
    "unity": Preset(
        name="unity",
        description="Unity: Y up, metres; a 'root' bone on the ground carries travel and heading for root motion",
        up_axis="Y",
        units="m",
        root_bone="root",
        default_format=".glb",
    ),
    "unreal": Preset(
        name="unreal",
        description="Unreal Engine: Z up, centimetres; a 'root' bone on the ground carries travel and heading, as on UE5's mannequin",
        up_axis="Z",
        units="cm",
        root_bone="root",
        default_format=".glb",
    ),
    "godot": Preset(
        name="godot",
        description="Godot: Y up, metres; a 'root' bone on the ground for the AnimationTree's root motion track",
        up_axis="Y",
        units="m",
        root_bone="root",
        default_format=".glb",
    ),
}

#: Preset names in the order they are listed.
PRESET_NAMES: tuple[str, ...] = tuple(PRESETS)


def get_preset(preset: str | Preset) -> Preset:
    """The preset of that name (case-insensitive), or the :class:`Preset` itself.

    Raises:
        InputError: unknown name (the message lists the valid ones).
    """
    if isinstance(preset, Preset):
        return preset
    key = str(preset).strip().lower()
    if key not in PRESETS:
        raise InputError(f"unknown preset '{preset}'; use one of {', '.join(PRESET_NAMES)}")
    return PRESETS[key]


def _format_path(fmt: PathLike) -> Path:
    """A path whose extension names the format: an output path, an extension (``.usda``) or a name (``usda``)."""
    text = os.fspath(fmt)
    path = Path(text)
    if path.suffix:
        return path
    return Path("out." + text.strip().lstrip(".").lower())


def preset_options(preset: str | Preset, fmt: PathLike) -> dict[str, str]:
    """The writer options of ``preset`` for the format ``fmt`` (a path, an extension or a format name).

    Returns:
        ``{"units": ..., "up_axis": ...}`` restricted to what the format accepts (``{}`` for glTF
        and for an animation ``.npz``, which are always metres and +Y up).

    Raises:
        InputError: unknown preset.
        FormatError: unknown format.
    """
    p = get_preset(preset)
    path = _format_path(fmt)
    try:
        spec = format_for(path)
    except FormatError:
        if Path(os.fspath(fmt)).suffix:
            raise
        shown = ", ".join(e.lstrip(".") for e in extensions(writable=True))
        raise FormatError(f"unknown output format '{os.fspath(fmt)}'; use one of {shown}") from None
    opts: dict[str, str] = {}
    if "units" in spec.options:
        opts["units"] = p.units
    if "up_axis" in spec.options:
        opts["up_axis"] = p.up_axis
    return opts


def apply_preset(
    anim: Animation, preset: str | Preset, fmt: PathLike, *, keep_skeleton: bool = False
) -> tuple[Animation, dict[str, str]]:
    """Prepare ``anim`` for an application: the animation to write and the writer options.

    Args:
        anim: the animation (metres, Y up, facing +Z).
        preset: a name from :data:`PRESETS` or a :class:`Preset`.
        fmt: the output path, its extension (``".usda"``) or a format name (``"bvh"``).
        keep_skeleton: never add a bone (for an animation that must bind to a character file's own
            skeleton, e.g. written into a copy of that file): a root already on the ground still
            takes the root motion, other skeletons are left as they are.

    Returns:
        ``(animation, options)``: the animation with the preset's root bone extracted (see
        :func:`mocanet_anim.rigs.root_bone.extract_root_bone`; ``anim`` itself when the preset
        wants none), and the options to pass as ``registry.write(animation, path, **options)``.

    Raises:
        InputError: unknown preset, or the preset's root-bone name already taken by a bone that is
            not a root on the ground.
        FormatError: unknown format.
    """
    p = get_preset(preset)
    opts = preset_options(p, fmt)
    if p.root_bone is None:
        return anim, opts
    has_ground_root = find_ground_root(anim) is not None
    if keep_skeleton and not has_ground_root:
        return anim, opts
    if not has_ground_root and p.root_bone in anim.joint_names:
        raise InputError(
            f"preset '{p.name}' adds a root bone named '{p.root_bone}', but the skeleton already has a bone of that "
            "name that is not a root on the ground; rename that bone in the character, or use the blender preset, "
            "which adds none"
        )
    return extract_root_bone(anim, p.root_bone), opts
