"""The add-on's copies of the toolkit's names match the toolkit: the progress weights name the
export's stages, the rig menu lists the built-in rigs, the root-motion menu the pipeline's modes,
and the output formats are formats the toolkit writes, with a preset that writes Blender's axes.

The add-on does not import mocanet_anim (it runs the CLI), so both sides are read here: the
add-on's modules as source (``operators.py`` needs bpy), the toolkit's names from the library.
"""

from __future__ import annotations

import ast
from pathlib import Path

from mocanet_anim.formats import extensions
from mocanet_anim.formats.presets import PRESETS
from mocanet_anim.pipeline import ROOT_MOTION_MODES, STAGES
from mocanet_anim.rigs import list_rigs

ADDON_DIR = Path(__file__).resolve().parents[2] / "addons" / "blender"


def _constant(module: str, name: str):
    """The value of the top-level assignment ``name = <literal>`` in the add-on's ``module``."""
    tree = ast.parse((ADDON_DIR / module).read_text(encoding="utf-8"))
    for node in tree.body:
        targets = (
            node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(node, ast.AnnAssign) else []
        )
        if any(isinstance(t, ast.Name) and t.id == name for t in targets) and node.value is not None:
            return ast.literal_eval(node.value)
    raise AssertionError(f"{module} has no literal {name}")


def test_progress_weights_name_the_export_stages():
    weights = _constant("runner.py", "STAGE_WEIGHTS")
    assert list(weights) == [s for s in STAGES if s != "pose"]  # pose extraction takes the rest of the bar
    assert "pose" in STAGES and 0 < sum(weights.values()) < 1


def test_the_rig_menu_lists_the_built_in_rigs():
    items = [item[0] for item in _constant("operators.py", "RIG_ITEMS")]
    assert sorted(i for i in items if i != "SELECTED") == list_rigs()


def test_the_root_motion_menu_lists_the_pipelines_modes():
    assert tuple(item[0] for item in _constant("operators.py", "ROOT_ITEMS")) == ROOT_MOTION_MODES


def test_the_bone_naming_conventions_are_built_in_rigs():
    names = {name for name, _bones in _constant("bonemap.py", "CONVENTIONS")}
    assert names and names <= set(list_rigs())


def test_the_output_formats_are_written_in_blenders_axes():
    formats = _constant("runner.py", "OUTPUT_FORMATS")
    assert [item[0] for item in _constant("operators.py", "FORMAT_ITEMS")] == list(formats) == ["GLB", "FBX"]
    assert list(_constant("importing.py", "IMPORTERS")) == list(formats)
    for ext, preset in formats.values():
        assert ext in extensions(writable=True)
        if preset:
            p = PRESETS[preset]  # the FBX importer takes the file's axes and units as they are
            assert (p.up_axis, p.units, p.root_bone) == ("Z", "m", None)
    assert formats["GLB"] == (".glb", "")  # glTF is metres and +Y up whatever the preset: today's command
    assert formats["FBX"][0] == ".fbx" and formats["FBX"][1]
