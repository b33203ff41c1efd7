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

import numpy as np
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
    mod = enable_addon(bpy)
    yield mod
    mod.operators.stop()
    clear_scene(bpy)


def enable_addon(bpy):
    """Enable the installed add-on if needed, point it at the real CLI, reset its status; its module."""
    import addon_utils  # noqa: PLC0415

    if PACKAGE not in bpy.context.preferences.addons:
        addon_utils.enable(PACKAGE, default_set=True)
    prefs = bpy.context.preferences.addons[PACKAGE].preferences
    prefs.executable = str(cli_executable())
    prefs.bone_map = ""
    state = bpy.context.window_manager.mocanet_motion
    state.last_error = state.status = state.last_armature = ""
    return sys.modules[PACKAGE]


def clear_scene(bpy) -> None:
    """Remove every object, action, armature and mesh."""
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

    return types.SimpleNamespace(
        snapshot=snapshot,
        drive=drive,
        enable=enable_addon,
        clear=clear_scene,
        artist_armature=artist_armature,
        fcurves=fcurves,
        PACKAGE=PACKAGE,
        CLIP_FRAMES=CLIP_FRAMES,
        FPS=FPS,
    )


#: every kind of datablock an import can create (the add-on removes all of them on failure).
SNAPSHOT = ("objects", "armatures", "meshes", "materials", "actions", "images", "textures", "collections")


def snapshot(bpy) -> dict[str, set[str]]:
    """Names of the objects, armatures, meshes, materials, actions, images, textures and collections."""
    return {c: {i.name for i in getattr(bpy.data, c)} for c in SNAPSHOT}


def artist_armature(bpy, source, prefix="mixamorig1:"):
    """An artist's armature: the source's bone heads, renamed with ``prefix``, other tails and rolls."""
    import math  # noqa: PLC0415
    import random  # noqa: PLC0415

    from mathutils import Vector  # noqa: PLC0415

    rng = random.Random(7)
    heads = {b.name: source.matrix_world @ b.head_local for b in source.data.bones}
    data = bpy.data.armatures.new("ArtistRig")
    obj = bpy.data.objects.new("Artist", data)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    made = {}
    for b in source.data.bones:  # parents first
        eb = data.edit_bones.new(prefix + b.name.split(":", 1)[-1])
        eb.head = heads[b.name]
        kids = [c for c in b.children]
        direction = (heads[kids[0].name] - heads[b.name]) if kids else Vector((0.0, 0.0, 0.05))
        if direction.length < 1e-4:
            direction = Vector((0.0, 0.05, 0.0))
        tilt = Vector((rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3))) * direction.length
        eb.tail = eb.head + direction + tilt  # not quite along the source's bone
        eb.roll = rng.uniform(-math.pi, math.pi)  # non-trivial rolls
        if b.parent is not None:
            eb.parent = made[b.parent.name]
        made[b.name] = eb
    extra = data.edit_bones.new("Prop")  # a bone the motion does not know
    extra.head, extra.tail = (0.3, 0.0, 1.0), (0.3, 0.0, 1.2)
    extra.parent = made[source.data.bones[0].name]
    bpy.ops.object.mode_set(mode="OBJECT")
    return obj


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


def fcurves(obj):
    """The F-curves of the object's action slot."""
    from bpy_extras import anim_utils  # noqa: PLC0415

    ad = obj.animation_data
    return list(anim_utils.action_get_channelbag_for_slot(ad.action, ad.action_slot).fcurves)


def _record(bpy, arm) -> dict:
    """What one import gave: names, frames, the object's matrix, rest heads and every frame's heads."""
    scene = bpy.context.scene
    names = [b.name for b in arm.data.bones]
    fcs = fcurves(arm)
    f0, f1 = scene.frame_start, scene.frame_end
    frames = {}
    for f in range(f0, f1 + 1):
        scene.frame_set(f)
        frames[f] = np.array([tuple(arm.matrix_world @ arm.pose.bones[n].head) for n in names])
    return {
        "name": arm.name,
        "action": arm.animation_data.action.name,
        "action_range": tuple(arm.animation_data.action.frame_range),
        "scene_range": (f0, f1),
        "fps": scene.render.fps / scene.render.fps_base,
        "keyed_frames": sorted({round(k.co[0]) for fc in fcs for k in fc.keyframe_points}),
        "keys_per_curve": {len(fc.keyframe_points) for fc in fcs},
        "matrix_world": np.array(arm.matrix_world),
        "bones": names,
        "rest": np.array([tuple(arm.matrix_world @ b.head_local) for b in arm.data.bones]),
        "frames": frames,
    }


@pytest.fixture(scope="session")
def real_imports(bpy_module, _installed, clip, model_file):
    """Import ``clip`` on the Mixamo rig once as GLB and once as FBX (the real CLI, the timer path).

    Returns, per format, what :func:`_record` saw plus the timer calls, the final status and
    progress, the CLI's log and the file it wrote. The scene is at 24 fps before each import.
    """
    bpy = bpy_module
    ops = enable_addon(bpy).operators
    out = {}
    for fmt in ("GLB", "FBX"):
        clear_scene(bpy)
        bpy.context.scene.render.fps, bpy.context.scene.render.fps_base = 24, 1.0
        result = bpy.ops.mocanet.import_video(
            filepath=str(clip), model_path=str(model_file), rig="mixamo", output_format=fmt
        )
        assert result == {"FINISHED"}
        assert bpy.app.timers.is_registered(ops.tick)
        assert ops.current_job() is not None and bpy.context.window_manager.mocanet_motion.running
        calls = drive(ops)
        assert ops.current_job() is None and not bpy.context.window_manager.mocanet_motion.running
        st = bpy.context.window_manager.mocanet_motion
        assert st.last_error == "", st.last_error
        arm = bpy.data.objects[st.last_armature]
        log = Path(st.log_path)
        out[fmt] = _record(bpy, arm) | {
            "calls": calls,
            "status": st.status,
            "progress": st.progress,
            "log": log.read_text(),
            "file": log.parent / f"{clip.stem}.{fmt.lower()}",
        }
    clear_scene(bpy)
    return out
