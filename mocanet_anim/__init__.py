"""mocanet-anim: turn an ordinary video of a person into a 3D animation on a named rig.

The public API (one function per stage, see :mod:`mocanet_anim.api` and ``docs/api.md``)::

    import mocanet_anim as ma

    anim = ma.fit(ma.load_mocap("walk.bvh"), "mixamo")
    ma.write(anim, "walk.usda")

This package is importable without torch, mediapipe or pxr: each is imported only by the
functions that need it (importing ``mocanet_anim`` loads numpy and the data types).
"""

from mocanet_anim._version import __version__
from mocanet_anim.api import (
    add_animation_layer,
    animate,
    author,
    canonicalize,
    extract,
    fit,
    inspect,
    lift,
    load_mocap,
    load_model,
    load_rig,
    read,
    retarget,
    write,
)
from mocanet_anim.errors import ConfigError, FormatError, InputError, MocanetError, ModelError, RigError
from mocanet_anim.types import Animation, Joints3D, PoseTrack2D

__all__ = [
    "Animation",
    "ConfigError",
    "FormatError",
    "InputError",
    "Joints3D",
    "MocanetError",
    "ModelError",
    "PoseTrack2D",
    "RigError",
    "__version__",
    "add_animation_layer",
    "animate",
    "author",
    "canonicalize",
    "extract",
    "fit",
    "inspect",
    "lift",
    "load_mocap",
    "load_model",
    "load_rig",
    "read",
    "retarget",
    "write",
]
