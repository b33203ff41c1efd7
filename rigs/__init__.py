"""Rig definitions and analytic IK (numpy and scipy only; never imports torch).

* :func:`load_rig` / :func:`list_rigs` and the :class:`Rig` dataclass (``rigs/README.md`` gives the
  TOML schema; built-ins: ``canonical``, ``mixamo``, ``smpl``, ``ue5_mannequin``).
* :func:`solve_ik`: canonical 3D joints ``(T, 15, 3)`` -> :class:`~mocanet_anim.types.Animation`.
* :func:`forward_kinematics`: an animation -> world positions ``(T, B, 3)`` and rotations ``(T, B, 3, 3)``;
  :func:`world_pose` the same from arrays (parents, local translations, local rotations): the one
  forward kinematics (:mod:`mocanet_anim.rigs.kinematics`).
* :mod:`mocanet_anim.rigs.rotations`: quaternion / matrix / 6D / Euler conversions.
"""

from mocanet_anim.rigs import rotations
from mocanet_anim.rigs.ik import animation_joints, solve
from mocanet_anim.rigs.kinematics import forward_kinematics, world_pose
from mocanet_anim.rigs.loading import DATA_DIR, list_rigs, load_rig
from mocanet_anim.rigs.rig import Drive, Rig, Site

solve_ik = solve

__all__ = [
    "DATA_DIR",
    "Drive",
    "Rig",
    "Site",
    "animation_joints",
    "forward_kinematics",
    "list_rigs",
    "load_rig",
    "rotations",
    "solve",
    "solve_ik",
    "world_pose",
]
