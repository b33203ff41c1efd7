"""The 3D view sidebar panel (tab "Mocap")."""

from __future__ import annotations

import bpy


class MOCANET_PT_motion_from_video(bpy.types.Panel):
    """Import motion from a video, follow its progress, apply it to an armature."""

    bl_idname = "MOCANET_PT_motion_from_video"
    bl_label = "Motion from Video"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Mocap"

    def draw(self, context):
        layout = self.layout
        st = context.window_manager.mocanet_motion
        if st.running:
            layout.progress(factor=st.progress, text=st.status or "Running")
            layout.operator("mocanet.cancel", icon="CANCEL")
        else:
            layout.operator("mocanet.import_video", icon="FILE_MOVIE")
        layout.operator("mocanet.apply_to_armature", icon="ARMATURE_DATA")
        if st.last_error:
            box = layout.box()
            box.label(text="Last import failed:", icon="ERROR")
            for chunk in st.last_error.split(" (log: "):
                box.label(text=chunk.rstrip(")"))
        elif st.status and not st.running:
            layout.label(text=st.status)


classes = (MOCANET_PT_motion_from_video,)
