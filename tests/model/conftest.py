"""Fixtures of the model tests."""

from __future__ import annotations

import pytest

from _helpers import make_raw_model


@pytest.fixture(scope="module")
def raw_model():
    """A randomly initialised model (untamed: its output changes with every input frame)."""
    return make_raw_model()
