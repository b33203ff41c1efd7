"""BVH (Biovision Hierarchy) motion files: the one import for the BVH data, reader and writer.

The code lives in three modules, one per responsibility:

* :mod:`mocanet_anim.formats.bvh_data` — :class:`BvhData` (hierarchy, channels, motion), its
  forward kinematics, and the units inferred from the figure's size;
* :mod:`mocanet_anim.formats.bvh_read` — parsing a ``.bvh`` file (:func:`read_bvh`) and turning it
  into an :class:`~mocanet_anim.types.Animation` (:func:`bvh_to_animation`);
* :mod:`mocanet_anim.formats.bvh_write` — an Animation as BVH text (:func:`write_bvh`) and
  :func:`rebase_rest`, which puts a rig's rest rotations back on an animation read from BVH.

Their public names are re-exported here, so ``from mocanet_anim.formats.bvh import read_bvh`` keeps
working.
"""

from __future__ import annotations

from mocanet_anim.formats.bvh_data import CHANNEL_NAMES, UNIT_SCALE, BvhData, estimate_height, infer_units
from mocanet_anim.formats.bvh_read import PathLike, bvh_to_animation, read_bvh, read_bvh_animation
from mocanet_anim.formats.bvh_write import (
    ROTATION_ORDER,
    WRITE_UNITS,
    animation_to_bvh,
    bvh_joint_name,
    format_bvh,
    matrix_to_euler_zxy,
    rebase_rest,
    write_bvh,
)

__all__ = [
    "CHANNEL_NAMES",
    "ROTATION_ORDER",
    "UNIT_SCALE",
    "WRITE_UNITS",
    "BvhData",
    "PathLike",
    "animation_to_bvh",
    "bvh_joint_name",
    "bvh_to_animation",
    "estimate_height",
    "format_bvh",
    "infer_units",
    "matrix_to_euler_zxy",
    "read_bvh",
    "read_bvh_animation",
    "rebase_rest",
    "write_bvh",
]
