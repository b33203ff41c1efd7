"""mocanet-anim: turn an ordinary video of a person into a 3D animation on a named rig.

The public API (one function per stage, see :mod:`mocanet_anim.api` and ``docs/api.md``)::

    import mocanet_anim as ma

    anim = ma.fit(ma.load_mocap("walk.bvh"), "mixamo")
    ma.write(anim, "walk.usda")

The names are exported lazily (PEP 562): ``import mocanet_anim.formats`` or
``import mocanet_anim.rigs`` loads the ground layer (errors, data types, skeleton) and nothing
above it; the API module is imported on the first use of one of its functions. This package is
importable without torch, mediapipe or pxr: each is imported only by the functions that need it.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from mocanet_anim._version import __version__ as __version__

if TYPE_CHECKING:  # the names as type checkers see them ("X as X": explicitly re-exported)
    from mocanet_anim.api import add_animation_layer as add_animation_layer
    from mocanet_anim.api import animate as animate
    from mocanet_anim.api import author as author
    from mocanet_anim.api import canonicalize as canonicalize
    from mocanet_anim.api import extract as extract
    from mocanet_anim.api import fit as fit
    from mocanet_anim.api import inspect as inspect
    from mocanet_anim.api import lift as lift
    from mocanet_anim.api import load_lifter as load_lifter
    from mocanet_anim.api import load_mocap as load_mocap
    from mocanet_anim.api import load_model as load_model
    from mocanet_anim.api import load_rig as load_rig
    from mocanet_anim.api import read as read
    from mocanet_anim.api import retarget as retarget
    from mocanet_anim.api import write as write
    from mocanet_anim.errors import ConfigError as ConfigError
    from mocanet_anim.errors import FormatError as FormatError
    from mocanet_anim.errors import InputError as InputError
    from mocanet_anim.errors import MocanetError as MocanetError
    from mocanet_anim.errors import ModelError as ModelError
    from mocanet_anim.errors import RigError as RigError
    from mocanet_anim.types import Animation as Animation
    from mocanet_anim.types import Joints3D as Joints3D
    from mocanet_anim.types import PoseTrack2D as PoseTrack2D

#: The module that defines each lazily exported name.
_EXPORTS: dict[str, str] = {
    **dict.fromkeys(
        (
            "add_animation_layer",
            "animate",
            "author",
            "canonicalize",
            "extract",
            "fit",
            "inspect",
            "lift",
            "load_lifter",
            "load_mocap",
            "load_model",
            "load_rig",
            "read",
            "retarget",
            "write",
        ),
        "mocanet_anim.api",
    ),
    **dict.fromkeys(
        ("ConfigError", "FormatError", "InputError", "MocanetError", "ModelError", "RigError"), "mocanet_anim.errors"
    ),
    **dict.fromkeys(("Animation", "Joints3D", "PoseTrack2D"), "mocanet_anim.types"),
}

__all__ = sorted([*_EXPORTS, "__version__"])


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'mocanet_anim' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # cache: later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
