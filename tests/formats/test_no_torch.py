"""The format layer works with torch (and bpy) unimportable, as inside Blender's own Python."""

from __future__ import annotations

import subprocess
import sys

SCRIPT = r"""
import sys
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("torch", "bpy"):
            raise ImportError("blocked: " + name)
sys.meta_path.insert(0, Block())
import numpy as np
from mocanet_anim import formats
import importlib, pkgutil
for m in pkgutil.iter_modules(formats.__path__, "mocanet_anim.formats."):
    importlib.import_module(m.name)
from mocanet_anim.types import Animation
a = Animation(["a", "b"], [-1, 0], [[0, 1, 0], [0, 0.5, 0]], [[1, 0, 0, 0]] * 2,
              np.tile([1.0, 0, 0, 0], (3, 2, 1)), np.zeros((3, 3)), 30.0)
for ext in formats.SUPPORTED_EXTENSIONS:
    formats.write(a, sys.argv[1] + "/x" + ext)
    assert formats.read(sys.argv[1] + "/x" + ext).num_frames == 3
assert not [m for m in sys.modules if m.split(".")[0] in ("torch", "bpy")]
print("ok")
"""


def test_formats_never_import_torch(tmp_path):
    proc = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr
