"""Fixtures of the Blender add-on tests: the built extension installed into a throw-away Blender
user folder, a small random model, a short rendered clip, and the real ``mocanet-anim`` CLI.

``BLENDER_USER_RESOURCES`` is pointed at a temporary folder when this file is collected (before
``bpy`` is first imported), so installing the extension never touches the user's Blender setup.
"""

from __future__ import annotations

import atexit
import os
import shutil
import sys
import tempfile
from pathlib import Path

import pytest

_USER_RES = Path(tempfile.mkdtemp(prefix="mocanet-blender-user-"))
atexit.register(shutil.rmtree, _USER_RES, True)
os.environ.setdefault("BLENDER_USER_RESOURCES", str(_USER_RES))

REPO = Path(__file__).resolve().parents[2]
ADDON_DIR = REPO / "addons" / "blender"
ADDON_ID = "mocanet_anim_blender"
PACKAGE = f"bl_ext.user_default.{ADDON_ID}"
FPS = 30.0
CLIP_FRAMES = 16
SIZE = 160


def cli_executable() -> Path:
    """The ``mocanet-anim`` of the Python running the tests (the venv's console script)."""
    exe = Path(sys.executable).parent / ("mocanet-anim.exe" if os.name == "nt" else "mocanet-anim")
    if not exe.is_file():
        pytest.skip(f"the mocanet-anim console script is not installed beside {sys.executable}")
    return exe


@pytest.fixture(scope="session")
def clip(tmp_path_factory) -> Path:
    """A 16-frame 160x160 mp4 of the synthetic walk, made by the project's renderer."""
    from mocanet_anim import render  # noqa: PLC0415

    motion = render.synthetic_motion("walk", CLIP_FRAMES, FPS, turn=20.0)
    cam = render.fit_camera(motion.joints, SIZE, SIZE, yaw=20.0, pitch=10.0)
    path = tmp_path_factory.mktemp("addon-clips") / "walk_clip.mp4"
    render.render_video(motion, path, cam, FPS)
    return path


@pytest.fixture(scope="session")
def bad_video(tmp_path_factory) -> Path:
    """A file named .mp4 that is not a video."""
    path = tmp_path_factory.mktemp("addon-bad") / "broken.mp4"
    path.write_bytes(b"this is not a video\n" * 10)
    return path


@pytest.fixture(scope="session")
def addon_zip(tmp_path_factory) -> Path:
    """The extension zip, built by ``mocanet-anim addon build``."""
    from click.testing import CliRunner  # noqa: PLC0415

    from _helpers import invoke  # noqa: PLC0415

    out = tmp_path_factory.mktemp("addon-zip") / "mocanet_anim_blender.zip"
    invoke(CliRunner(), ["addon", "build", "-o", out])
    return out


@pytest.fixture(scope="session")
def _installed(bpy_module, addon_zip):
    """Install the zip through Blender's extension mechanism (once); uninstalled at the end."""
    bpy = bpy_module
    result = bpy.ops.extensions.package_install_files(
        filepath=str(addon_zip), repo="user_default", enable_on_install=True
    )
    assert result == {"FINISHED"}, result
    mod = sys.modules.get(PACKAGE)
    assert mod is not None, f"{PACKAGE} was not imported by the install"
    folder = Path(mod.__file__).parent
    yield folder
    import addon_utils  # noqa: PLC0415

    try:
        addon_utils.disable(PACKAGE, default_set=True)
    except Exception:  # noqa: BLE001 - another test may have reset Blender already
        pass
    shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture
def addon(bpy_module, _installed):
    """The enabled add-on's package module, with the CLI path set in its preferences.

    Re-enables it if another test reset Blender's preferences; clears the scene's objects after.
    """
    bpy = bpy_module
    import addon_utils  # noqa: PLC0415

    if PACKAGE not in bpy.context.preferences.addons:
        addon_utils.enable(PACKAGE, default_set=True)
    mod = sys.modules[PACKAGE]
    prefs = bpy.context.preferences.addons[PACKAGE].preferences
    prefs.executable = str(cli_executable())
    prefs.bone_map = ""
    state = bpy.context.window_manager.mocanet_motion
    state.last_error = state.status = state.last_armature = ""
    yield mod
    mod.operators.stop()
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj, do_unlink=True)
    for coll in (bpy.data.actions, bpy.data.armatures, bpy.data.meshes):
        for item in list(coll):
            coll.remove(item)


@pytest.fixture(scope="session")
def cli_exe() -> Path:
    """Path of the real ``mocanet-anim`` executable."""
    return cli_executable()


@pytest.fixture(scope="session")
def addon_dir() -> Path:
    """The add-on's source folder."""
    return ADDON_DIR


@pytest.fixture(scope="session")
def blender_helpers():
    """:func:`snapshot` and :func:`drive`, and the constants, for the Blender tests."""
    import types  # noqa: PLC0415

    return types.SimpleNamespace(snapshot=snapshot, drive=drive, PACKAGE=PACKAGE, CLIP_FRAMES=CLIP_FRAMES, FPS=FPS)


def snapshot(bpy) -> dict[str, set[str]]:
    """Names of the objects, armatures, meshes and actions in the file."""
    return {c: {i.name for i in getattr(bpy.data, c)} for c in ("objects", "armatures", "meshes", "actions")}


def drive(ops, timeout: float = 120.0) -> int:
    """Call the timer's function until it stops (background mode runs no timers); returns the calls."""
    import time  # noqa: PLC0415

    t_end = time.monotonic() + timeout
    calls = 0
    while True:
        calls += 1
        if ops.tick() is None:
            return calls
        assert time.monotonic() < t_end, "the import did not finish in time"
        time.sleep(0.05)
