"""Fixtures of the rig-layer tests: synthetic but realistic motion (the canonical rig under smooth random rotations)."""

from __future__ import annotations

import numpy as np
import pytest
from _characters import synthetic_joints as character_motion


def synthetic_joints(num_frames: int = 240, seed: int = 0, amplitude: float = 1.0) -> np.ndarray:
    """``(T, 15, 3)`` canonical joints in metres: every driven bone of the canonical rig swings
    smoothly about a random axis (up to about 70° times ``amplitude``), the root walks forward."""
    return character_motion(num_frames, seed, amplitude, min_freq=0.2, bob=0.05, speed=1.2)


@pytest.fixture(scope="session")
def synth():
    """The :func:`synthetic_joints` generator."""
    return synthetic_joints
