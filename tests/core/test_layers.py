"""Layering: what importing each layer loads, and that the rig and format layers (and the light CLI
commands) work without torch."""

from __future__ import annotations

import json
import pkgutil
import subprocess
import sys
import textwrap

import pytest

#: The ground layer: every module of it that exists (``import mocanet_anim`` loads only the version).
GROUND = {
    "mocanet_anim",
    "mocanet_anim._fsutil",
    "mocanet_anim._version",
    "mocanet_anim._viterbi",
    "mocanet_anim.errors",
    "mocanet_anim.skeleton",
    "mocanet_anim.timeseries",
    "mocanet_anim.types",
}
#: Exactly what ``import mocanet_anim.rigs`` loads.
RIGS_IMPORT = {
    "mocanet_anim",
    "mocanet_anim._fsutil",
    "mocanet_anim._version",
    "mocanet_anim.errors",
    "mocanet_anim.skeleton",
    "mocanet_anim.types",
    "mocanet_anim.rigs",
    "mocanet_anim.rigs.ik",
    "mocanet_anim.rigs.kinematics",
    "mocanet_anim.rigs.loading",
    "mocanet_anim.rigs.rig",
    "mocanet_anim.rigs.rotations",
}
#: Heavy or upper-layer packages that neither the ground, the rigs nor the formats load on import.
NEVER = ("torch", "mediapipe", "pxr", "cv2", "bpy", "click", "imageio", "imageio_ffmpeg")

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
    return subprocess.run(
        [sys.executable, "-c", BLOCK_TORCH + textwrap.dedent(code)], capture_output=True, text=True, timeout=300
    )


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


def _loaded_by(statement: str) -> tuple[set[str], set[str]]:
    """The ``mocanet_anim.*`` modules and the :data:`NEVER` packages loaded by ``statement`` in a fresh Python."""
    code = textwrap.dedent(
        f"""
        import json, sys
        {statement}
        mods = sorted(m for m in sys.modules if m == "mocanet_anim" or m.startswith("mocanet_anim."))
        heavy = sorted(m for m in {NEVER!r} if m in sys.modules)
        print(json.dumps([mods, heavy]))
        """
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    mods, heavy = json.loads(proc.stdout.strip().splitlines()[-1])
    return set(mods), set(heavy)


def test_importing_the_package_loads_only_its_version():
    mods, heavy = _loaded_by("import mocanet_anim")
    assert mods == {"mocanet_anim", "mocanet_anim._version"}
    assert not heavy


def test_importing_rigs_loads_exactly_the_ground_and_the_rig_core():
    mods, heavy = _loaded_by("import mocanet_anim.rigs")
    assert mods == RIGS_IMPORT, (sorted(mods - RIGS_IMPORT), sorted(RIGS_IMPORT - mods))
    assert not heavy


def test_importing_formats_loads_only_the_ground_rigs_and_formats():
    mods, heavy = _loaded_by("import mocanet_anim.formats")
    assert "mocanet_anim.formats" in mods and RIGS_IMPORT <= mods
    outside = {m for m in mods if not m.startswith(("mocanet_anim.formats", "mocanet_anim.rigs"))}
    assert outside <= GROUND, sorted(outside - GROUND)
    assert not heavy


@pytest.mark.parametrize("name", ["fit", "Animation", "InputError", "write", "__version__"])
def test_public_names_resolve_lazily(name):
    import mocanet_anim

    assert name in mocanet_anim.__all__ and name in dir(mocanet_anim)
    assert getattr(mocanet_anim, name) is not None
    with pytest.raises(AttributeError, match="no attribute"):
        mocanet_anim.not_a_name  # noqa: B018


def test_every_public_name_is_exported():
    import mocanet_anim
    from mocanet_anim import api, errors, types

    for name in mocanet_anim.__all__:
        value = getattr(mocanet_anim, name)
        if name != "__version__":
            assert value is getattr(next(m for m in (api, errors, types) if hasattr(m, name)), name), name


def test_rigs_import_without_torch():
    code = textwrap.dedent(
        """
        import sys
        sys.modules["torch"] = None  # any "import torch" now raises ImportError
        import numpy as np
        import mocanet_anim.rigs as rigs
        rig = rigs.load_rig("mixamo")
        joints = np.broadcast_to(rigs.load_rig("canonical").canonical_rest_joints(), (2, 15, 3))
        anim = rigs.solve_ik(joints, rig)
        pos, rot = rigs.forward_kinematics(anim)
        assert pos.shape == (2, 65, 3)
        assert not any(m == "torch" or m.startswith("torch.") for m in sys.modules if sys.modules[m] is not None)
        print("ok")
        """
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "ok"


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
