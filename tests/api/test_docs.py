"""The examples of ``docs/api.md`` run, in order, in one fresh folder (every ```` ```python ```` block;
blocks marked ```` ```python skip ```` need a trained model and are only compiled)."""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
DOC = REPO / "docs" / "api.md"
FENCE = re.compile(r"^```([^\n]*)\n(.*?)^```\s*$", re.MULTILINE | re.DOTALL)


def blocks(path: Path) -> list[tuple[str, str, int]]:
    """``(info string, code, line number)`` of each fenced block."""
    text = path.read_text(encoding="utf-8")
    return [(m.group(1).strip(), m.group(2), text.count("\n", 0, m.start()) + 1) for m in FENCE.finditer(text)]


def test_the_page_has_examples():
    kinds = [info for info, _, _ in blocks(DOC)]
    assert kinds.count("python") >= 5
    assert set(kinds) <= {"python", "python skip"}


def test_api_md_examples_run(tmp_path, monkeypatch, capsys):
    shutil.copyfile(REPO / "samples" / "clip.mp4", tmp_path / "clip.mp4")  # the video examples' input
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {"__name__": "__docs__"}
    for info, code, line in blocks(DOC):
        compiled = compile(code, f"{DOC.name}:{line}", "exec")
        if info != "python":
            continue
        try:
            exec(compiled, namespace)  # noqa: S102 - the documentation's own examples
        except Exception as exc:  # pragma: no cover - the message says which block failed
            pytest.fail(f"docs/api.md block at line {line} failed: {type(exc).__name__}: {exc}")
    out = capsys.readouterr().out
    assert "/World/Hero/Skeleton" in out and "['squat', 'walk'] walk" in out
    for name in (
        "walk.bvh",
        "character.usda",
        "shot.usda",
        "walk_anim.usda",
        "walk_ref.usda",
        "clip_anim.usda",
        "clip.glb",
    ):
        assert (tmp_path / name).is_file(), name
    assert sorted(os.listdir(tmp_path / "out")) == ["walk.usdc", "wave.usdc"]
