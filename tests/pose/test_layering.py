"""The pose layer never imports torch or the formats package (nor does the renderer)."""

from __future__ import annotations

import subprocess
import sys
import textwrap


def test_pose_layer_imports_neither_torch_nor_formats(walk_clip, tmp_path):
    code = textwrap.dedent(
        f"""
        import sys
        class Block:
            def find_spec(self, name, path=None, target=None):
                if name == "torch" or name.startswith("torch.") or name.startswith("mocanet_anim.formats"):
                    raise ImportError("blocked by the test: " + name)
        sys.meta_path.insert(0, Block())
        import mocanet_anim.pose, mocanet_anim.cli.extract, mocanet_anim.render
        from mocanet_anim.cli import main
        try:
            main(["extract", {str(walk_clip.path)!r}, "-o", {str(tmp_path / "t.npz")!r}, "--end", "0.2"])
        except SystemExit as exc:
            assert exc.code in (0, None), exc.code
        bad = [m for m in sys.modules if m == "torch" or m.startswith("mocanet_anim.formats")]
        assert not bad, bad
        print("ok")
        """
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "ok" in proc.stdout and (tmp_path / "t.npz").is_file()
