"""The add-on imports neither the toolkit nor torch: by its source, and by importing it with both blocked."""

from __future__ import annotations

import ast
import subprocess
import sys
import textwrap

FORBIDDEN = ("mocanet_anim", "torch")


def test_source_imports_no_core_module(addon_dir):
    files = sorted(addon_dir.rglob("*.py"))
    assert len(files) >= 5
    for path in files:
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) in (
                "import_module",
                "__import__",
            ):
                names = [a.value for a in node.args if isinstance(a, ast.Constant) and isinstance(a.value, str)]
            for n in names:
                assert n.split(".")[0] not in FORBIDDEN, f"{path.name}:{node.lineno} imports {n}"


BLOCKER = textwrap.dedent(
    """
    import importlib.abc, importlib.util, sys

    class Block(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in ("mocanet_anim", "torch"):
                raise ImportError(f"blocked: {name}")
            return None

    sys.meta_path.insert(0, Block())
    for name in list(sys.modules):
        if name.split(".")[0] in ("mocanet_anim", "torch"):
            del sys.modules[name]
    """
)


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", BLOCKER + textwrap.dedent(code)], capture_output=True, text=True, timeout=120
    )


def test_runner_imports_without_blender_or_core(addon_dir):
    proc = _run(
        f"""
        spec = importlib.util.spec_from_file_location("runner_under_test", {str(addon_dir / "runner.py")!r})
        mod = importlib.util.module_from_spec(spec); sys.modules[spec.name] = mod; spec.loader.exec_module(mod)
        assert "bpy" not in sys.modules
        print("ok", mod.export_command("x", "a.mp4", "b.glb", "mixamo")[1])
        """
    )
    assert proc.returncode == 0, proc.stderr
    assert "ok export" in proc.stdout


def test_whole_addon_registers_with_core_blocked(addon_dir, bpy_module):
    proc = _run(
        f"""
        import bpy
        spec = importlib.util.spec_from_file_location("mocanet_anim_blender_under_test", {str(addon_dir / "__init__.py")!r},
                                                      submodule_search_locations=[{str(addon_dir)!r}])
        mod = importlib.util.module_from_spec(spec); sys.modules[spec.name] = mod; spec.loader.exec_module(mod)
        mod.register()
        from mocanet_anim_blender_under_test import bonemap, retarget, operators  # every module
        assert hasattr(bpy.types, "MOCANET_OT_import_video")
        mod.unregister()
        bad = sorted(n for n in sys.modules if n.split(".")[0] in ("mocanet_anim", "torch"))
        assert not bad, bad
        print("registered and unregistered")
        """
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "registered and unregistered" in proc.stdout
