"""Fixtures of the rig-layer tests: synthetic but realistic motion (the canonical rig under smooth random rotations)."""

from __future__ import annotations

import numpy as np
import pytest

from mocanet_anim.rigs import animation_joints, load_rig
from mocanet_anim.rigs import rotations as rot


def synthetic_joints(num_frames: int = 240, seed: int = 0, amplitude: float = 1.0) -> np.ndarray:
    """``(T, 15, 3)`` canonical joints in metres: every driven bone of the canonical rig swings
    smoothly about a random axis (up to about 70° times ``amplitude``), the root walks forward."""
    rng = np.random.default_rng(seed)
    rig = load_rig("canonical")
    anim = rig.to_animation_rest(num_frames)
    t = np.arange(num_frames) / 30.0
    for b in rig.driven_bones:
        axis = np.broadcast_to(rng.normal(size=3), (num_frames, 3))
        angle = amplitude * rng.uniform(0.2, 1.2) * np.sin(2 * np.pi * rng.uniform(0.2, 1.0) * t + rng.uniform(0, 6))
        anim.rotations[:, b] = rot.matrix_to_quat(rot.axis_angle_to_matrix(axis, angle))
    anim.root_translation[:] += np.stack([0.3 * np.sin(t), 0.05 * np.cos(3 * t), 1.2 * t], axis=-1)
    return animation_joints(anim, rig)


@pytest.fixture(scope="session")
def synth():
    """The :func:`synthetic_joints` generator."""
    return synthetic_joints
