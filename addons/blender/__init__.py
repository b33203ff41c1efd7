"""Motion from Video: animate an armature from a video of a person with the mocanet-anim CLI.

The add-on never imports the toolkit: it runs ``mocanet-anim export --json`` as a child process
(:mod:`.runner`), follows its progress from a timer, imports the result (glTF or FBX) and can bake it onto
the artist's own armature (:mod:`.retarget`). Entry points: File > Import > Motion from Video, and
the 3D view sidebar's "Mocap" tab.
"""

from __future__ import annotations

import bpy

from . import operators, panel, preferences

_classes = preferences.classes + operators.classes + panel.classes


def register() -> None:
    for cls in _classes:
        bpy.utils.register_class(cls)
    bpy.types.WindowManager.mocanet_motion = bpy.props.PointerProperty(type=preferences.MocanetState)
    bpy.types.TOPBAR_MT_file_import.append(operators.menu_import)


def unregister() -> None:
    operators.stop()
    bpy.types.TOPBAR_MT_file_import.remove(operators.menu_import)
    del bpy.types.WindowManager.mocanet_motion
    for cls in reversed(_classes):
        bpy.utils.unregister_class(cls)
