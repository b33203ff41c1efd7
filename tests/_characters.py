"""Helpers of the rig and character tests (importable as ``_characters``): synthetic motion, limb-direction errors, characters made from the built-in rigs."""

from __future__ import annotations

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim.rigs import animation_joints, load_rig
from mocanet_anim.rigs import rotations as rot
from mocanet_anim.rigs.rig import Rig


def synthetic_joints(
    num_frames: int = 60,
    seed: int = 0,
    amplitude: float = 0.8,
    min_freq: float = 0.3,
    bob: float = 0.02,
    speed: float = 1.0,
) -> np.ndarray:
    """``(T, 15, 3)`` canonical joints, metres: every driven bone of the canonical rig swings smoothly
    about a random axis (up to about 70° times ``amplitude``, ``min_freq``-1 Hz), the root walks
    forward at ``speed`` m/s with a vertical ``bob``."""
    rng = np.random.default_rng(seed)
    rig = load_rig("canonical")
    anim = rig.to_animation_rest(num_frames)
    t = np.arange(num_frames) / 30.0
    for b in rig.driven_bones:
        axis = np.broadcast_to(rng.normal(size=3), (num_frames, 3))
        angle = (
            amplitude * rng.uniform(0.2, 1.2) * np.sin(2 * np.pi * rng.uniform(min_freq, 1.0) * t + rng.uniform(0, 6))
        )
        anim.rotations[:, b] = rot.matrix_to_quat(rot.axis_angle_to_matrix(axis, angle))
    anim.root_translation[:] += np.stack([0.3 * np.sin(t), bob * np.cos(3 * t), speed * t], axis=-1)
    return animation_joints(anim, rig)


def bone_direction_errors(pred: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Angles (degrees) between the 14 canonical limb directions of two ``(T, 15, 3)`` joint sets."""
    idx = np.array(skeleton.LIMBS)
    a = pred[:, idx[:, 1]] - pred[:, idx[:, 0]]
    b = truth[:, idx[:, 1]] - truth[:, idx[:, 0]]
    a /= np.linalg.norm(a, axis=-1, keepdims=True)
    b /= np.linalg.norm(b, axis=-1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)))


def a_posed_rolled(rig: Rig, seed: int = 1, arm_drop_deg: float = 40.0, prefix: str = "mixamorig1:") -> Rig:
    """A copy of a built-in rig in an A-pose, with random bone rolls and renamed bones.

    The arms are lowered by ``arm_drop_deg`` (rest rotations on the upper arms, so the arm bones'
    world positions change), then every bone gets a random local frame (``keep_world``: positions
    stay, only the bones' axes change), as a Blender armature with bone rolls has.
    """
    q = rig.rest_rotations.copy()
    for side, sgn in (("Left", -1.0), ("Right", 1.0)):
        b = next(i for i, n in enumerate(rig.bone_names) if n.endswith(f"{side}Arm"))
        q[b] = rot.matrix_to_quat(rot.axis_angle_to_matrix(np.array([0.0, 0.0, 1.0]), np.radians(sgn * arm_drop_deg)))
    posed = rig.with_rest_rotations(q, keep_world=False)
    rng = np.random.default_rng(seed)
    rolls = rot.quat_normalize(rng.normal(size=(rig.num_bones, 4)))
    rolled = posed.with_rest_rotations(rolls, keep_world=True)
    names = tuple(prefix + n.split(":", 1)[-1] for n in rig.bone_names)
    rolled.bone_names = names
    return rolled
