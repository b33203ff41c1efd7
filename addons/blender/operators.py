"""Operators: import motion from a video, cancel it, apply it to an armature, check the CLI.

The import runs ``mocanet-anim export`` as a child process (:mod:`.runner`); Blender stays
responsive because the child is polled from a ``bpy.app.timers`` callback, :func:`tick`, which
updates the progress bar and, once the child has finished, imports the result on the main thread
(a GLB file through Blender's glTF importer, or an FBX file through its FBX importer).
In background mode (``blender -b``) timers do not fire: scripts call :func:`tick` themselves, or
run the operator with ``wait=True``.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from . import bonemap, importing, runner

ADDON = __package__
TICK_SECONDS = 0.2
KEEP_JOBS = 20  # job folders (animation file + log) kept in the extension's user folder

RIG_ITEMS = [
    ("mixamo", "Mixamo", "Mixamo 'mixamorig:' skeleton (65 bones)"),
    ("ue5_mannequin", "UE5 Mannequin", "Unreal Engine 5 Manny skeleton names, with a root bone"),
    ("smpl", "SMPL", "SMPL body model's 24 joints"),
    ("canonical", "Canonical", "The toolkit's 15-joint skeleton"),
    ("SELECTED", "Selected Armature", "Animate a built-in rig with the selected armature's naming, then bake onto it"),
]
ROOT_ITEMS = [
    ("full", "Full", "The whole root path"),
    ("in-place", "In Place", "No horizontal travel"),
    ("ground", "Ground", "Travel kept, feet on the ground every frame"),
]
FORMAT_ITEMS = [
    ("GLB", "glTF Binary (.glb)", "Write a .glb file and import it with Blender's glTF importer"),
    ("FBX", "FBX (.fbx)", "Write a .fbx file (Z up, metres) and import it with Blender's FBX importer"),
]
DIALOG = (
    "rig",
    "output_format",
    "root_motion",
    "foot_lock",
    "pose3d_auto",
    "pose3d_weight",
    "mesh",
    "target_video",
    "model_path",
)


def prefs() -> bpy.types.AddonPreferences | None:
    """The add-on's preferences (None when the add-on is not enabled under this name)."""
    addon = bpy.context.preferences.addons.get(ADDON)
    return addon.preferences if addon is not None else None


def state() -> bpy.types.PropertyGroup:
    """The window manager's status of the current or last import."""
    return bpy.context.window_manager.mocanet_motion


def user_map() -> dict[str, str]:
    """The preferences' bone map (empty if unset; raises ``ValueError`` on a malformed entry)."""
    p = prefs()
    return bonemap.parse_user_map(p.bone_map) if p is not None else {}


def work_folder() -> Path:
    """Where outputs and logs of the child go: the extension's user folder, else the temp folder."""
    try:
        return Path(bpy.utils.extension_path_user(ADDON, path="jobs", create=True))
    except (ValueError, RuntimeError, TypeError):
        p = Path(tempfile.gettempdir()) / "mocanet_anim_blender" / "jobs"
        p.mkdir(parents=True, exist_ok=True)
        return p


def prune_jobs(folder: Path, keep: int = KEEP_JOBS) -> None:
    """Delete all but the ``keep`` most recent job folders (their animation file and log)."""
    try:
        dirs = sorted((d for d in folder.iterdir() if d.is_dir()), key=lambda d: d.stat().st_mtime, reverse=True)
    except OSError:
        return
    for d in dirs[keep:]:
        shutil.rmtree(d, ignore_errors=True)


def report(level: str, message: str) -> None:
    """Show a message that may come from a timer (no operator to report through).

    It goes to the window manager's status (``last_error`` for errors), to the Info log through
    ``mocanet.show_report``, and, for errors, as a popup when a window is open.
    """
    st = state()
    if level == "ERROR":
        st.last_error = message
    st.status = message
    try:
        bpy.ops.mocanet.show_report(level=level, message=message)
    except RuntimeError:
        print(f"Motion from Video: {level}: {message}")
    wm = bpy.context.window_manager
    if level == "ERROR" and not bpy.app.background and wm.windows:

        def draw(menu, _context):
            text, _, log = message.partition(" (log: ")
            menu.layout.label(text=text)
            if log:
                menu.layout.label(text="Log: " + log.removesuffix(")"))

        wm.popup_menu(draw, title="Motion from Video failed", icon="ERROR")


@dataclass
class ImportJob:
    """One import in progress: the child process and what to do with its result."""

    cli: runner.CliJob
    video: Path
    output: Path  # .glb or .fbx: the importer follows the extension
    apply_to: str = ""  # name of the armature to bake onto ("Selected Armature")
    started: float = field(default_factory=time.monotonic)


_JOB: ImportJob | None = None


def current_job() -> ImportJob | None:
    """The import in progress, if any."""
    return _JOB


def _progress(value: float | None) -> None:
    wm = bpy.context.window_manager
    try:
        if value is None:
            wm.progress_end()
        else:
            wm.progress_update(int(value * 100))
    except (RuntimeError, AttributeError):
        pass


def tick() -> float | None:
    """Poll the child once; the ``bpy.app.timers`` callback (returns the next delay, None to stop)."""
    global _JOB
    job = _JOB
    if job is None:
        return None
    st = job.cli.poll()
    s = state()
    s.progress = st.progress
    if not st.finished:
        s.status = st.message
        _progress(st.progress)
        return TICK_SECONDS
    _JOB = None
    s.running = False
    _progress(None)
    wm = bpy.context.window_manager
    # timers run without a window in their context; give the importer and the popup one
    ctx = bpy.context.temp_override(window=wm.windows[0]) if wm.windows else contextlib.nullcontext()
    with ctx:
        _finish(job, st)
    return None


def _finish(job: ImportJob, st: runner.JobState) -> None:
    """Report the end of a job and, on success, import its result."""
    s = state()
    if st.status == "cancelled":
        report("WARNING", f"Import from {job.video.name} cancelled (log: {st.log_path})")
        return
    if st.status == "failed":
        report("ERROR", f"mocanet-anim failed on {job.video.name}: {st.message} (log: {st.log_path})")
        return
    try:
        obj = import_result(job, st.result or {})
    except Exception as exc:  # noqa: BLE001 - shown to the user, the scene is left clean
        report("ERROR", f"Could not import {job.output.name}: {exc} (log: {st.log_path})")
        return
    s.last_armature = obj.name
    s.last_error = ""
    if not bpy.app.background:
        try:
            bpy.ops.ed.undo_push(message="Import Motion from Video")
        except RuntimeError:
            pass
    result = st.result or {}
    report(
        "INFO", f"Imported {job.video.name}: {result.get('frames')} frames at {result.get('fps')} fps on '{obj.name}'"
    )


def import_result(job: ImportJob, result: dict) -> bpy.types.Object:
    """Import the written animation (GLB or FBX); sets scene fps and frame range, names armature and action.

    On any failure every object and datablock it created is removed before the error propagates.
    """
    scene = bpy.context.scene
    path = Path(result.get("output") or job.output)
    if not path.is_file():
        raise FileNotFoundError(f"the CLI reported {path}, which does not exist")
    fps = float(result.get("fps") or 30.0)
    before = {c: {i.session_uid for i in getattr(bpy.data, c)} for c in importing.COLLECTIONS}
    fps_was = (scene.render.fps, scene.render.fps_base)
    try:
        scene.render.fps = max(1, round(fps))
        scene.render.fps_base = scene.render.fps / fps
        importing.import_file(path)
        new = importing.new_ids(before)
        arms = [o for o in new["objects"] if o.type == "ARMATURE"]
        if not arms:
            raise RuntimeError(f"{path.name} holds no armature")
        arm = arms[0]
        stem = job.video.stem
        arm.name = stem
        ad = arm.animation_data
        if ad is None or ad.action is None:
            raise RuntimeError(f"{path.name} holds no animation")
        ad.action.name = stem
        f0, f1 = ad.action.frame_range
        scene.frame_start, scene.frame_end = int(round(f0)), int(round(f1))
        scene.frame_set(scene.frame_start)
        if job.apply_to:
            target = bpy.data.objects.get(job.apply_to)
            if target is None or target.type != "ARMATURE":
                raise RuntimeError(f"the armature '{job.apply_to}' to bake onto is gone")
            from . import retarget  # noqa: PLC0415

            res = retarget.bake(arm, target, user_map=user_map(), action_name=stem)
            if res.unmapped:
                report(
                    "WARNING",
                    f"{len(res.unmapped)} bones of '{target.name}' not matched: {', '.join(res.unmapped[:12])}",
                )
            importing.remove(importing.new_ids(before), keep=res.action)  # the helper import, all of it
            res.action.name = stem
            return target
        return arm
    except BaseException:
        scene.render.fps, scene.render.fps_base = fps_was
        importing.remove(importing.new_ids(before))
        raise


class MOCANET_OT_import_video(bpy.types.Operator, ImportHelper):
    """Animate an armature from a video of a person (runs mocanet-anim in the background)"""

    bl_idname = "mocanet.import_video"
    bl_label = "Import Motion from Video"
    bl_options = {"REGISTER"}  # the import itself happens later, from the timer, with its own undo step

    filter_glob: StringProperty(default="*.mp4;*.mov;*.m4v;*.avi;*.mkv;*.webm;*.mpg;*.mpeg;*.wmv", options={"HIDDEN"})
    rig: EnumProperty(name="Rig", items=RIG_ITEMS, default=0, description="Skeleton to animate")
    target_video: StringProperty(
        name="Target Video",
        subtype="FILE_PATH",
        description="Take body proportions from the person in this video (optional)",
    )
    root_motion: EnumProperty(name="Root Motion", items=ROOT_ITEMS, default="full")
    foot_lock: BoolProperty(name="Foot Locking", default=True, description="Hold planted feet still")
    output_format: EnumProperty(
        name="Format", items=FORMAT_ITEMS, default="GLB", description="File the CLI writes and Blender imports"
    )
    mesh: BoolProperty(name="Body Mesh", default=True, description="Import a body mesh skinned to the armature")
    pose3d_auto: BoolProperty(
        name="Default MediaPipe 3D",
        default=True,
        description="Blend MediaPipe's own 3D with the weight chosen for the network (0.25 with the lifter, "
        "0.5 with MoCaNet); off: the weight below",
    )
    pose3d_weight: FloatProperty(
        name="MediaPipe 3D",
        default=0.25,
        min=0.0,
        max=1.0,
        description="Weight of MediaPipe's own 3D landmarks in each bone's direction (0: the model alone)",
    )
    model_path: StringProperty(
        name="Model",
        subtype="FILE_PATH",
        description="A .safetensors model (empty: the preferences' model, else the packaged one)",
    )
    wait: BoolProperty(
        name="Wait", default=False, options={"HIDDEN", "SKIP_SAVE"}, description="Block until done (scripts)"
    )

    def invoke(self, context, event):
        p = prefs()
        if p is not None and p.default_rig:
            self.rig = p.default_rig
        if p is not None and p.default_format:
            self.output_format = p.default_format
        return ImportHelper.invoke(self, context, event)

    def execute(self, context):
        global _JOB
        if _JOB is not None:
            self.report({"ERROR"}, "An import from video is already running: cancel it first")
            return {"CANCELLED"}
        video = Path(bpy.path.abspath(self.filepath))
        if not video.is_file():
            self.report({"ERROR"}, f"Video not found: {video}")
            return {"CANCELLED"}
        p = prefs()
        missing = importing.importer_missing(self.output_format)
        if missing:
            report("ERROR", missing)
            self.report({"ERROR"}, missing)
            return {"CANCELLED"}
        rig, apply_to = self.rig, ""
        if rig == "SELECTED":
            arm = context.active_object
            if arm is None or arm.type != "ARMATURE":
                self.report({"ERROR"}, "Rig 'Selected Armature': select an armature first")
                return {"CANCELLED"}
            rig = bonemap.detect_convention(b.name for b in arm.data.bones) or "mixamo"
            apply_to = arm.name
        try:
            exe = runner.find_executable(p.executable if p is not None else "")
        except runner.CliNotFound as exc:
            report("ERROR", str(exc))
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        jobs = work_folder()
        prune_jobs(jobs)
        folder = jobs / f"{video.stem}-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}"
        folder.mkdir(parents=True, exist_ok=True)
        out, preset = runner.output_path(folder, video.stem, self.output_format)
        model = (
            bpy.path.abspath(self.model_path)
            if self.model_path
            else (bpy.path.abspath(p.model_path) if p is not None and p.model_path else "")
        )
        target = bpy.path.abspath(self.target_video) if self.target_video else ""
        args = runner.export_command(
            exe,
            video,
            out,
            rig,
            model=model,
            target_video=target,
            root_motion=self.root_motion,
            foot_lock=self.foot_lock,
            mesh=self.mesh and not apply_to,
            pose3d_weight=None if self.pose3d_auto else self.pose3d_weight,
            preset=preset,
        )
        cli = runner.CliJob(args, folder / "mocanet-anim.log")
        try:
            cli.start()
        except OSError as exc:
            msg = f"Could not start {exe}: {exc} (log: {cli.log_path})"
            report("ERROR", msg)
            self.report({"ERROR"}, msg)
            return {"CANCELLED"}
        _JOB = ImportJob(cli, video, out, apply_to)
        s = state()
        s.running, s.progress, s.status, s.last_error, s.log_path = (
            True,
            0.0,
            "Starting mocanet-anim",
            "",
            str(cli.log_path),
        )
        try:
            context.window_manager.progress_begin(0, 100)
        except (RuntimeError, AttributeError):
            pass
        if self.wait:
            while tick() is not None:
                time.sleep(0.05)
            if state().last_error:
                self.report({"ERROR"}, state().last_error)
                return {"CANCELLED"}
            return {"FINISHED"}
        if not bpy.app.timers.is_registered(tick):
            bpy.app.timers.register(tick, first_interval=TICK_SECONDS)
        if not bpy.app.background and context.window is not None:
            # a pass-through modal handler only to catch Esc; the timer does the polling
            self._job = _JOB
            context.window_manager.modal_handler_add(self)
            self.report(
                {"INFO"}, f"mocanet-anim started on {video.name} (Esc or Cancel in the sidebar's Mocap tab stops it)"
            )
            return {"RUNNING_MODAL"}
        self.report({"INFO"}, f"mocanet-anim started on {video.name} (Cancel in the sidebar's Mocap tab)")
        return {"FINISHED"}

    def modal(self, context, event):
        if _JOB is None or _JOB is not self._job:
            return {"FINISHED"}
        if event.type == "ESC" and event.value == "PRESS":
            _JOB.cli.cancel()
            tick()
            return {"CANCELLED"}
        return {"PASS_THROUGH"}

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        for name in DIALOG:
            row = layout.row()
            row.enabled = name != "pose3d_weight" or not self.pose3d_auto
            row.prop(self, name)


class MOCANET_OT_cancel(bpy.types.Operator):
    """Stop the running import from video"""

    bl_idname = "mocanet.cancel"
    bl_label = "Cancel Import"

    @classmethod
    def poll(cls, context):
        return _JOB is not None

    def execute(self, context):
        job = _JOB
        if job is not None:
            job.cli.cancel()
            tick()
        return {"FINISHED"}


class MOCANET_OT_apply_to_armature(bpy.types.Operator):
    """Bake the imported motion onto the selected armature, matching bones by name"""

    bl_idname = "mocanet.apply_to_armature"
    bl_label = "Apply to Selected Armature"
    bl_options = {"REGISTER", "UNDO"}

    source: StringProperty(
        name="Source",
        description="Armature carrying the motion (empty: the other selected armature, else the last import)",
    )

    def execute(self, context):
        target = context.active_object
        if target is None or target.type != "ARMATURE":
            self.report({"ERROR"}, "Select the armature to receive the motion (make it active)")
            return {"CANCELLED"}
        name = self.source
        if not name:
            others = [o for o in context.selected_objects if o.type == "ARMATURE" and o != target]
            name = others[0].name if others else state().last_armature
        source = bpy.data.objects.get(name) if name else None
        if source is None or source.type != "ARMATURE" or source == target:
            self.report({"ERROR"}, "No motion to apply: import one from a video first, or select its armature too")
            return {"CANCELLED"}
        try:
            from . import retarget  # noqa: PLC0415

            res = retarget.bake(source, target, user_map=user_map(), action_name=f"{source.name}_{target.name}")
        except ValueError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        if res.unmapped:
            self.report(
                {"WARNING"},
                f"{len(res.mapping)} bones baked; {len(res.unmapped)} not matched: {', '.join(res.unmapped[:12])}",
            )
        else:
            self.report(
                {"INFO"}, f"{len(res.mapping)} bones baked onto '{target.name}', frames {res.frames[0]}-{res.frames[1]}"
            )
        return {"FINISHED"}


class MOCANET_OT_check_cli(bpy.types.Operator):
    """Run 'mocanet-anim --version' with the configured executable"""

    bl_idname = "mocanet.check_cli"
    bl_label = "Check"

    def execute(self, context):
        p = prefs()
        try:
            exe = runner.find_executable(p.executable if p is not None else "")
            version = runner.version_of(exe)
        except (runner.CliNotFound, OSError, RuntimeError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        if p is not None:
            p.last_check = f"{version} ({exe})"
        self.report({"INFO"}, f"Found {version} at {exe}")
        return {"FINISHED"}


class MOCANET_OT_show_report(bpy.types.Operator):
    """Put a message in Blender's reports (used from the import timer)"""

    bl_idname = "mocanet.show_report"
    bl_label = "Motion from Video Report"
    bl_options = {"INTERNAL"}

    level: EnumProperty(items=[(k, k, "") for k in ("INFO", "WARNING", "ERROR")], default="INFO")
    message: StringProperty()

    def execute(self, context):
        self.report({self.level}, self.message)
        return {"FINISHED"}


def menu_import(self, context):
    self.layout.operator(MOCANET_OT_import_video.bl_idname, text="Motion from Video (.mp4, .mov, ...)")


classes = (
    MOCANET_OT_import_video,
    MOCANET_OT_cancel,
    MOCANET_OT_apply_to_armature,
    MOCANET_OT_check_cli,
    MOCANET_OT_show_report,
)


def stop() -> None:
    """Kill a running child and stop the timer (on unregister)."""
    global _JOB
    if _JOB is not None:
        _JOB.cli.cancel()
        _JOB = None
    if bpy.app.timers.is_registered(tick):
        bpy.app.timers.unregister(tick)
