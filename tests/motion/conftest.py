"""Fixtures of the motion-stage tests: synthetic clips with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from mocanet_anim import render, skeleton


def _planted_clip(noise: float = 0.005, seed: int = 0) -> tuple[np.ndarray, slice]:
    """Standing still with 5 mm jitter; the left foot lifts and steps forward in frames 20-39."""
    T = 60
    j = render.synthetic_motion("stand", T, 30.0).joints.astype(np.float64)
    lift = slice(20, 40)
    ph = np.sin(np.linspace(0, np.pi, 20))
    j[lift, skeleton.L_ANKLE, 1] += 0.15 * ph
    j[lift, skeleton.L_ANKLE, 2] += 0.25 * np.linspace(0, 1, 20)
    j[40:, skeleton.L_ANKLE, 2] += 0.25
    j[lift, skeleton.L_KNEE] = 0.5 * (j[lift, skeleton.L_HIP] + j[lift, skeleton.L_ANKLE]) + np.array([0, 0, 0.1])
    j[40:, skeleton.L_KNEE, 2] += 0.125
    rng = np.random.default_rng(seed)
    return j + rng.normal(0, noise, j.shape), lift


@pytest.fixture
def planted_clip():
    """:func:`_planted_clip`: ``planted_clip(noise=0.005, seed=0) -> (joints (60, 15, 3), swing frames)``."""
    return _planted_clip
