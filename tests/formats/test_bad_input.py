"""Bad input to the format layer: one-line message, exit != 0, no traceback, no partial file."""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
import zlib
from pathlib import Path

import pytest

from _helpers import assert_clean_error, invoke, no_new_files
from mocanet_anim import formats
from mocanet_anim.cli import LAZY_COMMANDS
from mocanet_anim.errors import FormatError, InputError

INSPECT = "mocanet_anim.cli.inspect:inspect_command"


@pytest.fixture(autouse=True)
def _inspect_wired(monkeypatch):
    if "inspect" not in LAZY_COMMANDS:
        monkeypatch.setitem(LAZY_COMMANDS, "inspect", INSPECT)


def _png() -> bytes:
    """A tiny valid PNG: a file of another kind."""
    raw = b"\0\xff\0\0"
    chunk = lambda kind, data: (  # noqa: E731
        len(data).to_bytes(4, "big") + kind + data + zlib.crc32(kind + data).to_bytes(4, "big")
    )
    ihdr = (1).to_bytes(4, "big") * 2 + bytes([8, 2, 0, 0, 0])
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")


def test_unknown_output_extension_lists_the_supported_ones(tmp_path, anim):
    with pytest.raises(FormatError) as err:
        formats.write(anim, tmp_path / "clip.abc")
    msg = str(err.value)
    assert "'.abc'" in msg and all(ext in msg for ext in formats.SUPPORTED_EXTENSIONS)
    assert list(tmp_path.iterdir()) == []


def test_convert_to_unknown_extension_is_a_clean_error(tmp_path, cli_runner, anim):
    src = tmp_path / "anim.npz"
    anim.save(src)
    before = {p.name for p in tmp_path.iterdir()}
    result = invoke(cli_runner, ["convert", src, "-o", tmp_path / "out.abc"], exit_code=1)
    assert_clean_error(result, ".abc", ".glb", ".usdz", ".bvh")
    no_new_files(tmp_path, before)


def test_inspect_unknown_extension_lists_the_readable_ones(tmp_path, cli_runner):
    f = tmp_path / "clip.abc"
    f.write_bytes(b"Ogawa\0")
    result = invoke(cli_runner, ["inspect", f], exit_code=1)
    assert_clean_error(result, "unsupported", ".abc", ".glb", ".usdc", ".bvh")


def test_unwritable_folder(tmp_path, cli_runner, anim):
    src = tmp_path / "anim.npz"
    anim.save(src)
    if os.geteuid() == 0:
        folder = Path("/sys")  # root may write anywhere a permission bit forbids; sysfs refuses it too
    else:
        folder = tmp_path / "locked"
        folder.mkdir()
        folder.chmod(0o555)
    before = {p.name for p in folder.iterdir()}
    try:
        for ext in (".glb", ".gltf", ".usdc"):
            result = invoke(cli_runner, ["convert", src, "-o", folder / f"out{ext}"], exit_code=1)
            assert_clean_error(result, str(folder))
        no_new_files(folder, before)
    finally:
        if folder != Path("/sys"):
            folder.chmod(0o755)


def test_missing_output_folder(tmp_path, anim):
    with pytest.raises(InputError, match="does not exist"):
        formats.write(anim, tmp_path / "nowhere" / "clip.glb")


_WRITE_SCRIPT = """
import sys
from mocanet_anim.errors import MocanetError
from mocanet_anim.types import Animation
from mocanet_anim import formats
try:
    formats.write(Animation.load(sys.argv[1]), sys.argv[2])
except MocanetError as exc:
    print(exc, file=sys.stderr)
    sys.exit(1)
"""


def _limit_file_size(limit: int):
    def apply() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # get EFBIG from write() instead of a signal
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return apply


@pytest.mark.parametrize("ext", [".bvh", ".glb", ".gltf", ".usdc", ".usda"])
def test_a_write_failing_half_way_leaves_nothing_behind(tmp_path, anim, ext):
    # a real failure, not a mock: the child process may only write files of up to 4 KiB, so the
    # write stops part-way through (as on a full disk)
    src = tmp_path / "anim.npz"
    anim.save(src)
    out = tmp_path / f"clip{ext}"
    out.write_bytes(b"an existing file the user cares about")
    if ext == ".gltf":
        (tmp_path / "clip.bin").write_bytes(b"an existing buffer")
    before = {p.name for p in tmp_path.iterdir()}
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    proc = subprocess.run(
        [sys.executable, "-c", _WRITE_SCRIPT, str(src), str(out)],
        capture_output=True,
        text=True,
        env=env,
        preexec_fn=_limit_file_size(4096),
        timeout=120,
        check=False,
    )
    assert proc.returncode == 1, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "nothing was written" in lines[0] and "Traceback" not in proc.stderr
    assert out.read_bytes() == b"an existing file the user cares about"
    if ext == ".gltf":
        assert (tmp_path / "clip.bin").read_bytes() == b"an existing buffer"
    no_new_files(tmp_path, before)


def _glb(tmp_path, anim) -> bytes:
    p = tmp_path / "good.glb"
    formats.write(anim, p)
    data = p.read_bytes()
    p.unlink()
    return data


def _usdc(tmp_path, anim) -> bytes:
    p = tmp_path / "good.usdc"
    formats.write(anim, p)
    data = p.read_bytes()
    p.unlink()
    return data


def _bvh(tmp_path, anim) -> bytes:
    p = tmp_path / "good.bvh"
    formats.write(anim, p)
    data = p.read_bytes()
    p.unlink()
    return data


BAD_FILES = {
    "truncated_hierarchy.bvh": lambda tp, a: _bvh(tp, a)[:300],
    "truncated_motion.bvh": lambda tp, a: _bvh(tp, a)[: len(_bvh(tp, a)) - 100],
    "png.bvh": lambda tp, a: _png(),
    "usda.bvh": lambda tp, a: b"#usda 1.0\n",
    "bvh.glb": lambda tp, a: _bvh(tp, a),
    "truncated.glb": lambda tp, a: _glb(tp, a)[: len(_glb(tp, a)) // 2],
    "header_only.glb": lambda tp, a: _glb(tp, a)[:12],
    "corrupt_json.glb": lambda tp, a: _glb(tp, a)[:20] + b"\x00\xff{{{" + _glb(tp, a)[25:],
    "png.glb": lambda tp, a: _png(),
    "empty.gltf": lambda tp, a: b"",
    "truncated.usdc": lambda tp, a: _usdc(tp, a)[: len(_usdc(tp, a)) // 2],
    "corrupt.usdc": lambda tp, a: _usdc(tp, a)[:64] + bytes(range(256)) * 8 + _usdc(tp, a)[64 + 2048 :],
    "glb.usdc": lambda tp, a: _glb(tp, a),
    "png.usda": lambda tp, a: _png(),
    "text.usdz": lambda tp, a: b"#usda 1.0\n",
    "png.npz": lambda tp, a: _png(),
}


@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_inspect_bad_file_is_a_clean_error(tmp_path, cli_runner, anim, name):
    f = tmp_path / name
    f.write_bytes(BAD_FILES[name](tmp_path, anim))
    before = {p.name for p in tmp_path.iterdir()}
    result = invoke(cli_runner, ["inspect", f], exit_code=1)
    assert_clean_error(result, name)
    no_new_files(tmp_path, before)


def test_inspect_gltf_whose_buffer_is_missing(tmp_path, cli_runner, anim):
    formats.write(anim, tmp_path / "clip.gltf")
    (tmp_path / "clip.bin").unlink()
    result = invoke(cli_runner, ["inspect", tmp_path / "clip.gltf"], exit_code=1)
    assert_clean_error(result, "clip.bin", "missing")


def test_inspect_missing_file(tmp_path, cli_runner):
    result = invoke(cli_runner, ["inspect", tmp_path / "absent.glb"], exit_code=1)
    assert_clean_error(result, "not found")


def test_inspect_a_glb_without_skin(tmp_path, cli_runner):
    import pygltflib as g

    doc = g.GLTF2(asset=g.Asset(version="2.0"), scenes=[g.Scene(nodes=[0])], nodes=[g.Node(name="empty")])
    f = tmp_path / "noskin.gltf"
    f.write_text(doc.to_json())
    result = invoke(cli_runner, ["inspect", f], exit_code=1)
    assert_clean_error(result, "no skin")
