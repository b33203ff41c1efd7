"""The README's Quick start runs as written on a fresh install: its ``mocanet-anim`` commands,
with the packaged default model, from a folder holding the repository's ``samples/``."""

from __future__ import annotations

import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def quick_start_commands() -> list[list[str]]:
    """The ``mocanet-anim`` lines of the README's first ``bash`` block (comments dropped)."""
    text = (REPO / "README.md").read_text(encoding="utf-8")
    block = re.search(r"^```bash\n(.*?)^```", text, re.MULTILINE | re.DOTALL)
    assert block, "README.md has no bash block"
    lines = [line.split("  #", 1)[0].strip() for line in block.group(1).splitlines()]
    return [shlex.split(line) for line in lines if line.startswith("mocanet-anim ")]


def test_the_quick_start_has_the_main_job():
    cmds = quick_start_commands()
    assert any(c[:2] == ["mocanet-anim", "export"] and "--rig" in c and "--model" not in c for c in cmds)


def test_the_quick_start_commands_succeed(tmp_path):
    shutil.copytree(REPO / "samples", tmp_path / "samples")
    exe = Path(sys.executable).with_name("mocanet-anim")
    for cmd in quick_start_commands():
        done = subprocess.run([str(exe), *cmd[1:]], cwd=tmp_path, capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, f"{shlex.join(cmd)} failed: {done.stderr.strip()[-400:]}"
        out = Path(cmd[cmd.index("-o") + 1])
        assert (tmp_path / out).is_file() and (tmp_path / out).stat().st_size > 0
        if out.suffix == ".glb":
            from mocanet_anim.formats import read

            anim = read(tmp_path / out)
            assert anim.rotations.shape[0] > 10 and "mixamorig:Hips" in anim.joint_names
