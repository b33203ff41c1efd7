"""Reading the CLI's output into Blender: the importer each format needs and its options, and the
bookkeeping that lets an import be undone (the datablocks it created, removed on failure).

The operators (:mod:`.operators`) import through :func:`import_file` and clean up with
:func:`new_ids` and :func:`remove`.
"""

from __future__ import annotations

from pathlib import Path

import bpy

#: Blender's FBX importer, set to give back exactly the animation the CLI wrote, as the GLB path does.
FBX_IMPORT_OPTIONS = {
    # the file's own axes and units (the 'blender' preset: Z up, metres): no rotation or scale on the
    # armature object, the same armature as from glTF
    "use_manual_orientation": False,
    "global_scale": 1.0,
    "bake_space_transform": False,
    "use_anim": True,
    # the first key (time 0) on frame 0, where the glTF importer puts it (the FBX importer's default is 1)
    "anim_offset": 0.0,
    # the rig's end bones (head top, finger tips) are bones of the rig, not length markers
    "ignore_leaf_bones": False,
    # each bone keeps the rest frame written in the file, so its keys are the file's rotations
    # (automatic orientation would re-aim the bones at their children and re-express every key)
    "automatic_bone_orientation": False,
    "primary_bone_axis": "Y",
    "secondary_bone_axis": "X",
    # connecting children would move their heads onto the parents' tails, i.e. off the joints
    "force_connect_children": False,
    # FBX's own pre/post rotations apply (the writer writes none; True is what the format means)
    "use_prepost_rot": True,
}

#: The ``bpy.data`` collections an import can add to (objects first, so nothing is still in use).
COLLECTIONS = ("objects", "armatures", "meshes", "materials", "actions", "images", "textures", "collections")


def new_ids(before: dict[str, set[int]]) -> dict[str, list[bpy.types.ID]]:
    """The datablocks created since ``before`` (each collection's ``session_uid`` set), per collection."""
    out = {}
    for coll in before:
        out[coll] = [i for i in getattr(bpy.data, coll) if i.session_uid not in before[coll]]
    return out


#: the importer each output format needs, and the Blender add-on that provides it.
IMPORTERS = {"GLB": ("IMPORT_SCENE_OT_gltf", "glTF 2.0 format"), "FBX": ("IMPORT_SCENE_OT_fbx", "FBX format")}


def importer_missing(fmt: str) -> str:
    """Why Blender cannot import ``fmt`` now (its importer add-on is disabled), or an empty string."""
    op, addon = IMPORTERS[fmt]
    if hasattr(bpy.types, op):
        return ""
    return (
        f"Blender's {fmt} importer is not enabled: enable '{addon}' in Preferences > Add-ons, or choose another format"
    )


def import_file(path: Path) -> None:
    """Import one animation file with Blender's importer for its extension (raises if it does not finish)."""
    try:
        if path.suffix.lower() == ".fbx":
            done = bpy.ops.import_scene.fbx(filepath=str(path), **FBX_IMPORT_OPTIONS)
        else:
            done = bpy.ops.import_scene.gltf(filepath=str(path))
    except RuntimeError as exc:  # the importer's own report, "Error: ...\n": one line of it
        raise RuntimeError(" ".join(str(exc).split()).removeprefix("Error: ")) from None
    if "FINISHED" not in done:
        raise RuntimeError(f"Blender's importer did not finish reading {path.name}")


def remove(ids: dict[str, list[bpy.types.ID]], keep: bpy.types.ID | None = None) -> None:
    """Delete the given datablocks (objects first), except ``keep``."""
    for coll in COLLECTIONS:
        for i in ids.get(coll, []):
            try:
                if keep is not None and i == keep:
                    continue
                getattr(bpy.data, coll).remove(i)
            except (ReferenceError, RuntimeError):
                pass
