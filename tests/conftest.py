"""Shared fixtures.

Tests that need the shared data set (real mocap and video beside the repository, in
``../shared/data``), Blender's ``bpy`` or ``node`` skip with a visible reason when these are
absent, and fail instead when ``MOCANET_REQUIRE_SHARED=1`` (as CI sets).

Components that cannot install beside numpy 2 (``bpy`` 5.0.1, the only build for CPython 3.11, and
the reference ``mediapipe`` 0.10.21 both need numpy < 2) can be run in a second environment:
``MOCANET_ELSEWHERE=bpy,mediapipe`` makes the tests needing them skip even under
``MOCANET_REQUIRE_SHARED=1``, and ``MOCANET_ELSEWHERE_LIST=FILE`` collects those tests' ids in
``FILE``, one per line, for ``pytest $(cat FILE)`` in the environment that has them (``.ci/run``).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
from hypothesis import settings

# CI runs the property tests with a fixed seed, so a run's verdict does not depend on the draw
settings.register_profile("ci", derandomize=True, deadline=None)
if os.environ.get("CI"):
    settings.load_profile("ci")

# Fixtures several test packages share, each module holding one area's (tests/ is on the pythonpath):
# a small model file and rendered clips, rendered pose-test clips, synthetic animations, mocap folders.
pytest_plugins = ["_fixtures_export", "_fixtures_pose", "_fixtures_formats", "_fixtures_train"]

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("MOCANET_SHARED_DATA", REPO.parent / "shared" / "data"))
REQUIRE = os.environ.get("MOCANET_REQUIRE_SHARED") == "1"
#: optional components another environment provides (their tests skip here, listed for that one)
ELSEWHERE = frozenset(c.strip() for c in os.environ.get("MOCANET_ELSEWHERE", "").split(",") if c.strip())
ELSEWHERE_LIST = os.environ.get("MOCANET_ELSEWHERE_LIST")
_ELSEWHERE_TAG = "[runs where numpy < 2 installs]"


def missing(reason: str, component: str | None = None) -> None:
    """Skip (or fail under MOCANET_REQUIRE_SHARED=1) because a needed resource is missing.

    ``component`` names an optional module; when it is in ``MOCANET_ELSEWHERE`` the test skips
    even under MOCANET_REQUIRE_SHARED=1 and is listed for the environment that has it.
    """
    if component is not None and component.split(".")[0] in ELSEWHERE:
        pytest.skip(f"{_ELSEWHERE_TAG} {reason}")
    if REQUIRE:
        pytest.fail(f"{reason} (MOCANET_REQUIRE_SHARED=1 turns this skip into a failure)", pytrace=False)
    pytest.skip(reason)


def require_module(name: str):
    """Import an optional component a test needs (mediapipe, ...), or skip (fail under MOCANET_REQUIRE_SHARED=1)."""
    import importlib  # noqa: PLC0415

    try:
        return importlib.import_module(name)
    except ImportError as exc:
        missing(f"{name} is not importable ({exc}); it is in the test extra: pip install -e '.[test]'", name)


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Path of ``../shared/data`` (real mocap and video)."""
    if not (SHARED_DATA / "mocap").is_dir():
        missing(f"shared data not found at {SHARED_DATA}")
    return SHARED_DATA


@pytest.fixture(scope="session")
def bpy_module():
    """Blender's Python module (the ``bpy`` wheel, CPython 3.11 only)."""
    try:
        import bpy  # noqa: PLC0415
    except ImportError as exc:
        missing(f"bpy (Blender as a Python module) is not importable: {exc}", "bpy")
    return bpy


@pytest.fixture(scope="session")
def node_exe() -> str:
    """Path of the ``node`` executable."""
    exe = shutil.which("node")
    if exe is None:
        missing("node is not on PATH")
    return exe


@pytest.fixture
def cli_runner():
    """A click CliRunner keeping stdout and stderr apart."""
    from click.testing import CliRunner

    try:
        return CliRunner(mix_stderr=False)
    except TypeError:  # click >= 8.2 always keeps them apart
        return CliRunner()


def pytest_runtest_logreport(report) -> None:
    """List the tests skipped for a component another environment provides (``MOCANET_ELSEWHERE_LIST``)."""
    if ELSEWHERE_LIST and report.skipped and _ELSEWHERE_TAG in str(report.longrepr):
        with open(ELSEWHERE_LIST, "a", encoding="utf-8") as f:
            f.write(report.nodeid + "\n")
