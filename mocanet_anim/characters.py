"""Resolve a ``--rig`` value: a built-in rig name, a rig TOML path, or a character file.

A character file (``.glb``/``.gltf``/``.usda``/``.usdc``/``.usdz``/``.bvh``) is read with
:func:`mocanet_anim.formats.character.read_character`: its skeleton becomes the rig (its own joint
names, rest pose and bone lengths) and its bones are mapped onto the canonical joints by name
profiles or by topology, or by a ``--map`` TOML file.
"""

from __future__ import annotations

import os
from pathlib import Path

from mocanet_anim.errors import RigError
from mocanet_anim.formats.character import (
    CHARACTER_EXTENSIONS,
    embed_animation,
    embed_fbx,
    embed_usd_layer,
    read_character,
)
from mocanet_anim.rigs.loading import load_rig
from mocanet_anim.rigs.mapping import read_mapping_toml
from mocanet_anim.rigs.rig import Rig

__all__ = ["resolve_rig", "is_character_file", "check_embed", "write_embedded"]


def is_character_file(spec: str | os.PathLike[str]) -> bool:
    """True if ``spec`` names a character file by its extension."""
    return Path(str(spec)).suffix.lower() in CHARACTER_EXTENSIONS


def resolve_rig(spec: str | os.PathLike[str] | Rig, map_file: str | os.PathLike[str] | None = None) -> Rig:
    """The rig named by ``spec``.

    Args:
        spec: a built-in rig name (``mixamo``), a rig ``.toml`` path, or a character file.
        map_file: a mapping TOML (``[map]`` role = bone name) for a character file; roles it
            leaves out are found automatically.

    Raises:
        RigError: unknown name, bad rig file, a skeleton that cannot be mapped, or ``map_file``
            given with something other than a character file.
        FormatError, InputError: the character file is unreadable or not a character.
    """
    if isinstance(spec, Rig):
        return spec
    if is_character_file(spec):
        explicit = read_mapping_toml(map_file) if map_file is not None else None
        rig, _, _ = read_character(spec, explicit=explicit)
        return rig
    if map_file is not None:
        raise RigError(f"--map applies to a character file (.glb, .gltf, .usd*, .fbx, .bvh), not to rig '{spec}'")
    return load_rig(spec)


def check_embed(rig: Rig, out: str | os.PathLike[str]) -> None:
    """Check that ``--embed`` applies to ``rig`` and ``out``.

    A glTF character needs an output of the same kind (``.glb`` for ``.glb``, ``.gltf`` for
    ``.gltf``): a copy of the character with the animation added. A USD character needs a
    ``.usda``/``.usdc``/``.usd`` output: an animation layer to sublayer onto the character.

    Raises:
        RigError: the rig is not read from a glTF or USD character file, or the output's kind
            does not fit.
    """
    src = rig.path
    kind = Path(src).suffix.lower() if src is not None else ""
    ext = Path(out).suffix.lower()
    if kind in (".glb", ".gltf"):
        if ext != kind:
            raise RigError(
                f"--embed writes a copy of the character {Path(src).name}: give a {kind} output, not '{Path(out).name}'"
            )
    elif kind == ".fbx":
        if ext != ".fbx":
            raise RigError(
                f"--embed with an FBX character writes an FBX on its skeleton: give a .fbx output, not '{Path(out).name}'"
            )
    elif kind in (".usd", ".usda", ".usdc", ".usdz"):
        if ext not in (".usda", ".usdc", ".usd"):
            raise RigError(
                f"--embed with a USD character writes an animation layer: give a .usda, .usdc or .usd output, not '{Path(out).name}'"
            )
    else:
        raise RigError("--embed needs --rig with a .glb, .gltf, .fbx or USD character file")


def write_embedded(rig: Rig, anim, out: str | os.PathLike[str]) -> Path:
    """Write ``anim`` for ``--embed`` (see :func:`check_embed`): a glTF copy or a USD animation layer."""
    check_embed(rig, out)
    assert rig.path is not None
    if Path(rig.path).suffix.lower() == ".fbx":
        return embed_fbx(rig.path, anim, out)
    if Path(rig.path).suffix.lower() in (".glb", ".gltf"):
        return embed_animation(rig.path, anim, out)
    return embed_usd_layer(rig.path, anim, out)
