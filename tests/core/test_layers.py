"""Layering: the rig and format layers (and the light CLI commands) work without torch."""

from __future__ import annotations

import pkgutil
import subprocess
import sys
import textwrap

BLOCK_TORCH = textwrap.dedent(
    """
    import importlib.abc, sys
    class _NoTorch(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name == "torch" or name.startswith("torch."):
                raise ImportError("torch is blocked in this test")
            return None
    sys.meta_path.insert(0, _NoTorch())
    """
)


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", BLOCK_TORCH + textwrap.dedent(code)], capture_output=True, text=True, timeout=300)


def test_rigs_and_formats_import_without_torch():
    import mocanet_anim.formats
    import mocanet_anim.rigs

    modules = ["mocanet_anim.rigs", "mocanet_anim.formats"]
    for pkg in (mocanet_anim.rigs, mocanet_anim.formats):
        modules += [m.name for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + ".") if ".tests" not in m.name]
    proc = _run(
        f"""
        import importlib
        for name in {modules!r}:
            importlib.import_module(name)
        assert "torch" not in sys.modules
        print("ok", len({modules!r}))
        """
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("ok")


def test_light_commands_run_without_torch(tmp_path):
    proc = _run(
        """
        from mocanet_anim.cli import main
        try:
            main(["rigs"])
        except SystemExit as exc:
            assert exc.code in (0, None), exc.code
        assert "torch" not in sys.modules
        """
    )
    assert proc.returncode == 0, proc.stderr
    assert "mixamo" in proc.stdout
