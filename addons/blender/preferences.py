"""Add-on preferences and the window manager's import status."""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, StringProperty

from .operators import FORMAT_ITEMS, RIG_ITEMS


class MocanetPreferences(bpy.types.AddonPreferences):
    """Where the CLI is, the default rig, format and model, and the user's bone map."""

    bl_idname = __package__

    executable: StringProperty(
        name="mocanet-anim Executable",
        subtype="FILE_PATH",
        description="Path of the mocanet-anim command (empty: search PATH)",
    )
    default_rig: EnumProperty(name="Default Rig", items=RIG_ITEMS, default=0)
    default_format: EnumProperty(
        name="Default Format", items=FORMAT_ITEMS, default="GLB", description="File format of new imports"
    )
    model_path: StringProperty(
        name="Default Model", subtype="FILE_PATH", description="A .safetensors model (empty: the packaged one)"
    )
    bone_map: StringProperty(
        name="Bone Map",
        description="Extra pairs for 'Apply to Selected Armature': 'your bone = imported bone', separated by commas",
    )
    last_check: StringProperty(name="Last Check", options={"SKIP_SAVE"})

    def draw(self, context):
        layout = self.layout
        row = layout.row(align=True)
        row.prop(self, "executable")
        row.operator("mocanet.check_cli", text="Check")
        if self.last_check:
            layout.label(text=self.last_check, icon="CHECKMARK")
        layout.prop(self, "default_rig")
        layout.prop(self, "default_format")
        layout.prop(self, "model_path")
        layout.prop(self, "bone_map")


class MocanetState(bpy.types.PropertyGroup):
    """Status of the current or last import (``WindowManager.mocanet_motion``)."""

    running: BoolProperty(default=False)
    progress: FloatProperty(default=0.0, min=0.0, max=1.0, subtype="FACTOR")
    status: StringProperty(default="")
    last_error: StringProperty(default="")
    log_path: StringProperty(default="")
    last_armature: StringProperty(default="")


classes = (MocanetPreferences, MocanetState)
