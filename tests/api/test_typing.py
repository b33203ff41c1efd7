"""``mypy --strict`` on the public API modules (the package root, ``api``, USD authoring, errors).

The source tree maps ``formats/`` and ``rigs/`` into the package at install time, which mypy cannot
follow, so the check runs on a tree of symbolic links laid out as the installed package. Other
modules are followed for their types but not reported on (``follow_imports = silent``); torch,
mediapipe and the other heavy libraries are not analysed (their names are ``Any``), pxr has no stubs.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
MODULES = (
    "mocanet_anim",
    "mocanet_anim.api",
    "mocanet_anim.formats.usd_author",
    "mocanet_anim.errors",
    "mocanet_anim.types",
)
CONFIG = """\
[mypy]
strict = True
follow_imports = silent
[mypy-pxr.*]
ignore_missing_imports = True
[mypy-torch.*,mediapipe.*,scipy.*]
follow_imports = skip
ignore_missing_imports = True
"""


def _package_tree(root: Path) -> Path:
    pkg = root / "mocanet_anim"
    pkg.mkdir(parents=True)
    for entry in (REPO / "mocanet_anim").iterdir():
        if entry.name != "__pycache__":
            (pkg / entry.name).symlink_to(entry)
    (pkg / "formats").symlink_to(REPO / "formats")
    (pkg / "rigs").symlink_to(REPO / "rigs")
    return root


def test_public_api_is_mypy_strict_clean(tmp_path):
    if importlib.util.find_spec("mypy") is None:
        if os.environ.get("MOCANET_REQUIRE_SHARED") == "1":
            pytest.fail("mypy is not installed (pip install mypy); MOCANET_REQUIRE_SHARED=1 requires this check")
        pytest.skip("mypy is not installed (pip install mypy)")
    root = _package_tree(tmp_path / "src")
    (tmp_path / "mypy.ini").write_text(CONFIG)
    args = [
        sys.executable,
        "-m",
        "mypy",
        "--config-file",
        str(tmp_path / "mypy.ini"),
        "--cache-dir",
        str(tmp_path / "cache"),
        "--no-error-summary",
    ]
    for m in MODULES:
        args += ["-m", m]
    env = dict(os.environ, MYPYPATH=str(root))
    done = subprocess.run(args, cwd=root, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, f"mypy --strict found problems:\n{done.stdout}\n{done.stderr}"


def test_the_package_marks_itself_typed():
    assert (REPO / "mocanet_anim" / "py.typed").is_file()
