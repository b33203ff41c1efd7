"""``mocanet-anim addon build``: the zip's contents and its manifest."""

from __future__ import annotations

import zipfile

import tomllib

from _helpers import assert_clean_error, invoke, no_new_files
from mocanet_anim._version import __version__


def test_zip_holds_the_package_and_its_manifest(addon_zip, addon_dir):
    with zipfile.ZipFile(addon_zip) as zf:
        names = set(zf.namelist())
        manifest = tomllib.loads(zf.read("blender_manifest.toml").decode())
    assert {
        "blender_manifest.toml",
        "__init__.py",
        "runner.py",
        "operators.py",
        "importing.py",
        "panel.py",
        "preferences.py",
    } <= names
    assert not [n for n in names if "__pycache__" in n or n.endswith(".pyc")]
    assert names == {
        p.relative_to(addon_dir).as_posix()
        for p in addon_dir.rglob("*")
        if p.is_file() and "__pycache__" not in p.parts
    }
    assert manifest["version"] == __version__
    assert manifest["schema_version"] == "1.0.0"
    assert manifest["id"] == "mocanet_anim_blender"
    assert manifest["type"] == "add-on"
    assert manifest["blender_version_min"] == "4.2.0"
    assert manifest["license"] and all(x.startswith("SPDX:") for x in manifest["license"])
    assert manifest["name"] and manifest["maintainer"]
    assert manifest["tagline"] and not manifest["tagline"].endswith(".") and len(manifest["tagline"]) <= 64
    perms = manifest["permissions"]
    assert set(perms) == {"files"} and len(perms["files"]) > 10  # a reason, no network permission


def test_build_writes_the_package_version_even_if_the_source_differs(tmp_path, cli_runner):
    out = tmp_path / "x.zip"
    result = invoke(cli_runner, ["addon", "build", "-o", out])
    assert f"{__version__}" in result.stdout
    with zipfile.ZipFile(out) as zf:
        assert tomllib.loads(zf.read("blender_manifest.toml").decode())["version"] == __version__
    from mocanet_anim import addon_package  # noqa: PLC0415

    assert 'version = "9.9.9"' in addon_package.manifest_text(addon_package.addon_source(), "9.9.9")


def test_bad_output_paths(tmp_path, cli_runner):
    before = {p.name for p in tmp_path.iterdir()}
    assert_clean_error(invoke(cli_runner, ["addon", "build", "-o", tmp_path / "x.tar"], exit_code=1), ".zip")
    assert_clean_error(
        invoke(cli_runner, ["addon", "build", "-o", tmp_path / "nope" / "x.zip"], exit_code=1), "does not exist"
    )
    no_new_files(tmp_path, before)


def _blender_ext_cli():
    """Blender's own extension command-line tool (``blender --command extension``), shipped in the bpy wheel."""
    import importlib.util  # noqa: PLC0415
    from pathlib import Path  # noqa: PLC0415

    from conftest import missing  # noqa: PLC0415 - tests/conftest.py (skip, or fail under MOCANET_REQUIRE_SHARED=1)

    spec = importlib.util.find_spec("bpy")
    found = (
        sorted(Path(spec.origin).parent.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
        if spec and spec.origin
        else []
    )
    if not found:
        missing("Blender's blender_ext.py (from the bpy wheel) not found", "bpy")
    return found[-1]


def test_blender_validates_the_zip_and_the_source(addon_zip, addon_dir):
    import subprocess  # noqa: PLC0415
    import sys  # noqa: PLC0415

    tool = _blender_ext_cli()
    for target in (addon_zip, addon_dir):
        proc = subprocess.run(
            [sys.executable, str(tool), "validate", str(target)], capture_output=True, text=True, timeout=60
        )
        assert proc.returncode == 0 and "Success" in proc.stdout, proc.stdout + proc.stderr
