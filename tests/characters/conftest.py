"""Fixtures of the character tests."""

from __future__ import annotations

import pytest

from characters.char_helpers import synthetic_joints


@pytest.fixture(scope="session")
def synth():
    """The :func:`synthetic_joints` generator."""
    return synthetic_joints
