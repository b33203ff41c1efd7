"""Issue #20: the 15 defects a hostile but realistic user met, one test (or more) each.

Nothing a user had is lost, no file claims what it isn't, no input reads outside its folder, and
every message names the real cause. Each test fails on the code before the fix.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from _helpers import assert_clean_error, invoke, no_new_files
from mocanet_anim.errors import InputError, MocanetError

FAKE_VIDEO = b"\x00\x00\x00\x18ftypmp42 not really a video"


def _cli_limited(args: list, memory: int = 3 << 30, prelude: str = "") -> subprocess.CompletedProcess:
    """The CLI in a child process with its address space capped: a regression (an unbounded read,
    a huge allocation, an unhandled signal) fails this test instead of taking the test run down."""
    code = (
        f"import resource, sys; resource.setrlimit(resource.RLIMIT_AS, ({memory}, {memory}));{prelude}"
        "from mocanet_anim.cli import main; main(sys.argv[1:])"
    )
    return subprocess.run(
        [sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True, timeout=300, check=False
    )


def _one_line(res: subprocess.CompletedProcess, *fragments: str) -> None:
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    for frag in fragments:
        assert frag.lower() in lines[0].lower(), lines[0]


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def _two_joint_bvh(offset: str = "0 10 0", value: str = "0") -> str:
    return (
        "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
        f"  JOINT Chest\n  {{\n    OFFSET {offset}\n    CHANNELS 3 Zrotation Xrotation Yrotation\n"
        "    End Site\n    {\n      OFFSET 0 10 0\n    }\n  }\n}\n"
        f"MOTION\nFrames: 2\nFrame Time: 0.0333333\n0 90 0 0 0 0 0 0 0\n0 90 0 {value} 0 0 0 0 0\n"
    )


# --------------------------------------------------------------------------------------------
# 1, 2: an output that is an input is refused before any work


@pytest.mark.parametrize("link", ["same", "symlink", "hardlink"])
def test_01_preview_naming_the_input_video_is_refused(tmp_path, cli_runner, link):
    video = tmp_path / "clip.mp4"
    video.write_bytes(FAKE_VIDEO)
    preview = video
    if link == "symlink":
        preview = tmp_path / "alias.mp4"
        preview.symlink_to(video)
    elif link == "hardlink":
        preview = tmp_path / "alias.mp4"
        os.link(video, preview)
    before = _snapshot(tmp_path)
    for args in (
        ["extract", video, "-o", tmp_path / "t.npz", "--preview", preview],
        ["export", video, "--rig", "mixamo", "-o", tmp_path / "o.glb", "--preview", preview],
        ["canonicalize", video, "--view", "-o", tmp_path / "j.npz", "--preview", preview],
        ["retarget", video, "--target", video, "-o", tmp_path / "j.npz", "--preview", preview],
    ):
        res = invoke(cli_runner, args, exit_code=1)
        assert_clean_error(res, "--preview", "is the input")
    assert _snapshot(tmp_path) == before


def test_02_output_naming_the_rig_file_or_target_video_is_refused(tmp_path, cli_runner, walk_track):
    character = tmp_path / "hero.glb"
    character.write_bytes(b"glTF character the user made")
    target = tmp_path / "target.mp4"
    target.write_bytes(FAKE_VIDEO)
    model = tmp_path / "m.glb"  # a model file given an output's name
    model.write_bytes(b"model")
    before = _snapshot(tmp_path)
    cases = [
        (["export", walk_track, "--rig", character, "--embed", "-o", character], "--rig file"),
        (["export", walk_track, "--rig", character, "-o", character], "--rig file"),
        (
            [
                "export",
                walk_track,
                "--rig",
                "mixamo",
                "--target-video",
                target,
                "-o",
                tmp_path / "x.glb",
                "--preview",
                target,
            ],
            "--target-video",
        ),
        (["export", walk_track, "--rig", "mixamo", "--model", model, "-o", model], "--model file"),
        (["convert", tmp_path / "hero.bvh", "--rig", character, "-o", character], "--rig file"),
    ]
    (tmp_path / "hero.bvh").write_text(_two_joint_bvh())
    before["hero.bvh"] = (tmp_path / "hero.bvh").read_bytes()
    for args, fragment in cases:
        res = invoke(cli_runner, args, exit_code=1)
        assert_clean_error(res, fragment)
    hard = tmp_path / "hero_link.glb"
    os.link(character, hard)
    before["hero_link.glb"] = hard.read_bytes()
    res = invoke(cli_runner, ["export", walk_track, "--rig", character, "-o", hard], exit_code=1)
    assert_clean_error(res, "is the --rig file")
    assert _snapshot(tmp_path) == before


# --------------------------------------------------------------------------------------------
# 3: disk full while writing the preview


def test_03_a_preview_that_cannot_be_written_is_an_error_without_ffmpeg_noise(tmp_path, walk_video):
    video, _ = walk_video
    out = tmp_path / "track.npz"
    out.write_bytes(b"the user's old track")
    before = _snapshot(tmp_path)
    code = (
        "import resource, sys; resource.setrlimit(resource.RLIMIT_FSIZE, (6000, 6000));"
        "from mocanet_anim.cli import main; sys.argv[0] = 'mocanet-anim-test'; main(sys.argv[1:])"
    )
    res = subprocess.run(
        [sys.executable, "-c", code, "extract", str(video), "-o", str(out), "--preview", str(tmp_path / "p.mp4")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 1, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("Error: --preview"), res.stderr
    assert "could not be written" in lines[0]
    assert "Wrote" not in res.stdout
    assert _snapshot(tmp_path) == before
    no_new_files(tmp_path, set(before))


def test_03_a_truncated_mp4_is_caught_before_it_is_committed(tmp_path, monkeypatch):
    from mocanet_anim.errors import FormatError
    from mocanet_anim.pose import preview as pp

    frames = [np.full((32, 32, 3), 10 * i, np.uint8) for i in range(10)]
    pp.write_mp4(tmp_path / "ok.mp4", frames, (32, 32), 30.0)
    pp.check_mp4(tmp_path / "ok.mp4", 10)
    bad = tmp_path / "cut.mp4"
    bad.write_bytes((tmp_path / "ok.mp4").read_bytes()[:300])
    with pytest.raises(FormatError, match="could not be written"):
        pp.check_mp4(bad, 10)
    with pytest.raises(FormatError, match="holds"):
        pp.check_mp4(tmp_path / "ok.mp4", 11)


# --------------------------------------------------------------------------------------------
# 4: a run that fails after writing -o leaves the existing output as it was


def test_04_a_failure_after_the_output_was_written_commits_nothing(
    tmp_path, cli_runner, model_file, walk_track, monkeypatch
):
    from mocanet_anim import preview as preview_module
    from mocanet_anim.errors import FormatError

    out, rep = tmp_path / "squat.glb", tmp_path / "squat.json"
    out.write_bytes(b"the user's animation")
    rep.write_text("{}\n")
    before = _snapshot(tmp_path)

    def broken(path, *a, **k):
        from mocanet_anim._fsutil import staged_path

        assert staged_path(out) != out  # the output is staged, not yet in place
        raise FormatError(f"--preview {path}: the preview could not be written (no space left on the device)")

    monkeypatch.setattr(preview_module, "write_preview", broken)
    res = invoke(
        cli_runner,
        [
            "export",
            walk_track,
            "--rig",
            "mixamo",
            "-o",
            out,
            "--model",
            model_file,
            "--preview",
            tmp_path / "p.mp4",
            "--report",
            rep,
        ],
        exit_code=1,
    )
    assert_clean_error(res, "no space left")
    assert _snapshot(tmp_path) == before
    no_new_files(tmp_path, set(before))


def test_04_staged_outputs_commit_together_or_not_at_all(tmp_path):
    from mocanet_anim._fsutil import staged_outputs, write_text_atomic

    (tmp_path / "a.txt").write_text("old a")
    with pytest.raises(RuntimeError), staged_outputs():
        write_text_atomic(tmp_path / "a.txt", "new a")
        write_text_atomic(tmp_path / "b.txt", "new b")
        raise RuntimeError("the run failed after writing both")
    assert _snapshot(tmp_path) == {"a.txt": b"old a"}
    with staged_outputs() as stage:
        write_text_atomic(tmp_path / "a.txt", "new a")
        write_text_atomic(tmp_path / "b.txt", "new b")
        assert stage.path(tmp_path / "a.txt").read_text() == "new a"
        assert (tmp_path / "a.txt").read_text() == "old a"
    assert _snapshot(tmp_path) == {"a.txt": b"new a", "b.txt": b"new b"}


# --------------------------------------------------------------------------------------------
# 5: SIGTERM / SIGHUP handled like SIGINT (the full signal test is tests/cli/test_signals.py)


def test_05_sigterm_and_sighup_become_interrupts_with_their_exit_status(tmp_path):
    import signal

    bvh = tmp_path / "a.bvh"
    bvh.write_text(_two_joint_bvh())
    out = tmp_path / "a.npz"
    out.write_bytes(b"old")
    for signum in (signal.SIGTERM, signal.SIGHUP, signal.SIGINT):
        prelude = (
            "import signal; from mocanet_anim import conversion;"
            f"conversion.load_source = lambda *a, **k: signal.raise_signal({int(signum)});"
        )
        res = _cli_limited(["convert", bvh, "--rig", "canonical", "-o", out], prelude=prelude)
        assert res.returncode == 128 + signum, res.stderr
        assert res.stderr.strip() in ("Interrupted.", "Terminated.", "Hung up.")
        assert out.read_bytes() == b"old"
    no_new_files(tmp_path, {"a.bvh", "a.npz"})


def test_05_a_signal_whose_exception_python_drops_still_stops_the_run(tmp_path):
    """A signal handler that runs inside a ``__del__`` method has its exception dropped by Python
    ("Exception ignored"), and the run went on to replace the user's file with exit status 0. The
    stop is recorded: no file is replaced, and the command ends with the signal's status."""
    import signal

    from _fixtures_formats import synthetic_animation

    from mocanet_anim import formats

    bvh = tmp_path / "a.bvh"
    formats.write(synthetic_animation(), bvh)  # converts onto mixamo (checked below, without the signal)
    out = tmp_path / "a.npz"
    out.write_bytes(b"old")
    for signum in (signal.SIGTERM, signal.SIGINT):
        prelude = (
            "\nimport signal\nfrom mocanet_anim import conversion\nreal = conversion.load_source\n"
            f"class Drop:\n    def __del__(self):\n        signal.raise_signal({int(signum)})\n"
            "def load(*a, **k):\n    Drop()\n    return real(*a, **k)\n"
            "conversion.load_source = load\n"
        )
        res = _cli_limited(["convert", bvh, "--rig", "mixamo", "-o", out], prelude=prelude)
        assert "Exception ignored" in res.stderr  # Python did drop it
        assert res.returncode == 128 + signum, res.stderr
        assert res.stderr.strip().splitlines()[-1] in ("Interrupted.", "Terminated.")
        assert out.read_bytes() == b"old"
    no_new_files(tmp_path, {"a.bvh", "a.npz"})
    res = _cli_limited(["convert", bvh, "--rig", "mixamo", "-o", out])  # without the signal: replaced
    assert res.returncode == 0 and out.read_bytes() != b"old", res.stderr


# --------------------------------------------------------------------------------------------
# 6: --fps and frame counts are bounded


def test_06_fps_and_frame_counts_are_bounded(tmp_path, cli_runner):
    from mocanet_anim.types import Joints3D

    for cmd in (
        ["convert", tmp_path / "x.bvh", "--rig", "mixamo", "-o", tmp_path / "y.bvh"],
        ["export", tmp_path / "x.npz", "--rig", "mixamo", "-o", tmp_path / "y.glb"],
    ):
        res = invoke(cli_runner, [*cmd, "--fps", "1e9"], exit_code=2)
        assert "at most 1000" in res.stderr
    slow = tmp_path / "slow.npz"
    joints = np.zeros((100, 15, 3), np.float32)
    Joints3D(joints, 0.01).save(slow)  # 100 frames over 9900 s: 9.9 million frames at 1000 fps
    res = _cli_limited(["convert", slow, "--rig", "canonical", "-o", tmp_path / "fast.npz", "--fps", "1000"])
    assert res.returncode == 1, res.stderr
    _one_line(res, "more than the 1000000 supported")
    from mocanet_anim.timeseries import MAX_FRAMES, resample

    with pytest.raises(InputError, match="supported"):
        resample(np.zeros((10, 2)), 1e-3, 1000.0)
    assert MAX_FRAMES == 1_000_000


# --------------------------------------------------------------------------------------------
# 7: glTF URIs stay inside the file's folder


def _gltf_with_uri(uri: str, length: int = 16) -> str:
    return json.dumps({"asset": {"version": "2.0"}, "buffers": [{"uri": uri, "byteLength": length}]})


@pytest.mark.parametrize(
    "uri",
    ["/etc/passwd", "../../../../dev/zero", "file:///etc/passwd", "%2Fetc%2Fpasswd", "sub/../../x.bin", "link.bin"],
)
def test_07_gltf_buffer_uris_outside_the_folder_are_refused(tmp_path, uri):
    from mocanet_anim import formats

    folder = tmp_path / "char"
    folder.mkdir()
    (folder / "link.bin").symlink_to("/dev/zero")
    path = folder / "evil.gltf"
    path.write_text(_gltf_with_uri(uri))
    (tmp_path / "t.npz").write_bytes(b"PK\x05\x06" + b"\0" * 18)
    for args in (["inspect", path], ["export", tmp_path / "t.npz", "--rig", path, "-o", tmp_path / "o.glb"]):
        res = _cli_limited(args)
        assert res.returncode == 1, res.stderr
        _one_line(res, "folder")
        assert "outside the file's folder" in res.stderr or "link out of the file's folder" in res.stderr, res.stderr
    if "zero" not in uri and "link" not in uri:  # in-process only where a regression cannot read without end
        with pytest.raises(MocanetError, match="folder"):
            formats.read(path)


def test_07_gltf_buffer_sizes_are_checked_before_reading(tmp_path):
    from mocanet_anim import formats

    (tmp_path / "small.bin").write_bytes(b"\0" * 8)
    path = tmp_path / "a.gltf"
    path.write_text(_gltf_with_uri("small.bin", 1 << 40))
    with pytest.raises(MocanetError, match="1 GiB"):
        formats.read(path)
    path.write_text(_gltf_with_uri("small.bin", 64))
    with pytest.raises(MocanetError, match="shorter than declared"):
        formats.read(path)


def test_07_usd_layers_outside_the_folder_are_refused(tmp_path):
    from mocanet_anim import formats

    path = tmp_path / "evil.usda"
    path.write_text("#usda 1.0\n(\n    subLayers = [@/etc/passwd@]\n)\n")
    with pytest.raises(MocanetError, match="outside the file's folder"):
        formats.read(path)
    path.write_text('#usda 1.0\n\ndef "A" (\n    references = @../../x.usda@</B>\n)\n{\n}\n')
    with pytest.raises(MocanetError, match="outside the file's folder"):
        formats.read(path)


# --------------------------------------------------------------------------------------------
# 8: unwritable --preview / --report / addon -o folders get a clean message


def test_08_unwritable_system_folders_get_a_clean_message(tmp_path, cli_runner, walk_track):
    forbidden = Path("/proc")  # not writable even for root
    res = invoke(cli_runner, ["addon", "build", "-o", forbidden / "x.zip"], exit_code=1)
    assert_clean_error(res, "-o", "/proc")
    assert "Internal error" not in res.stderr
    for opt, name in (("--preview", "p.mp4"), ("--report", "r.json")):
        res = invoke(
            cli_runner,
            ["export", walk_track, "--rig", "mixamo", "-o", tmp_path / "o.glb", opt, forbidden / name],
            exit_code=1,
        )
        assert_clean_error(res, opt)
        assert "Internal error" not in res.stderr
    no_new_files(tmp_path, set())


# --------------------------------------------------------------------------------------------
# 9, 10, 14: BVH limits


def test_09_a_deeply_nested_bvh_is_refused_without_recursion(tmp_path, cli_runner):
    depth = 3000
    head = "".join(
        f"{'JOINT' if i else 'ROOT'} J{i}\n{{\nOFFSET 0 1 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n"
        for i in range(depth)
    )
    text = (
        "HIERARCHY\n"
        + head
        + "}\n" * depth
        + "MOTION\nFrames: 1\nFrame Time: 0.033\n"
        + " ".join(["0"] * 3 * depth)
        + "\n"
    )
    path = tmp_path / "deep.bvh"
    path.write_text(text)
    res = invoke(cli_runner, ["inspect", path], exit_code=1)
    assert_clean_error(res, "nested more than 256 levels", "line")


def test_10_huge_bvh_values_name_the_line_and_no_warning_escapes(tmp_path, cli_runner):
    path = tmp_path / "huge.bvh"
    path.write_text(_two_joint_bvh(value="1e308"))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = invoke(cli_runner, ["convert", path, "--rig", "canonical", "-o", tmp_path / "o.npz"], exit_code=1)
    assert_clean_error(res, "line 20", "beyond the supported")
    assert "RuntimeWarning" not in res.stderr


def test_14_a_huge_bvh_offset_is_refused_with_its_line(tmp_path, cli_runner):
    path = tmp_path / "far.bvh"
    path.write_text(_two_joint_bvh(offset="0 1e30 0"))
    res = invoke(cli_runner, ["convert", path, "--rig", "canonical", "-o", tmp_path / "o.npz"], exit_code=1)
    assert_clean_error(res, "line 8", "OFFSET y", "beyond the supported")


# --------------------------------------------------------------------------------------------
# 11: extensions tell the truth


def test_11_extract_output_must_be_an_npz(tmp_path, cli_runner):
    video = tmp_path / "clip.mp4"
    video.write_bytes(FAKE_VIDEO)
    for name in ("x.glb", "x.bvh", "x"):
        res = invoke(cli_runner, ["extract", video, "-o", tmp_path / name], exit_code=1)
        assert_clean_error(res, "pose track", ".npz")
    no_new_files(tmp_path, {"clip.mp4"})


# --------------------------------------------------------------------------------------------
# 12: train says which files it skipped and why


def test_12_training_names_the_skipped_files_and_why(tmp_path):
    from mocanet_anim.train.data import load_mocap_clips

    (tmp_path / "broken.bvh").write_text("HIERARCHY\nROOT Hips\n{\n OFFSET 0 0\n")
    (tmp_path / "tiny.bvh").write_text(_two_joint_bvh())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(InputError) as err:
            load_mocap_clips([str(tmp_path)], 30.0, 8)
    msg = str(err.value)
    assert "see the warnings above" not in msg
    assert "1 corrupt: broken.bvh (line" in msg
    assert "1 unmappable: tiny.bvh (" in msg


# --------------------------------------------------------------------------------------------
# 13: messages name the real cause


def test_13_a_one_pixel_video_is_too_small_not_damaged(tmp_path, cli_runner):
    import imageio_ffmpeg

    video = tmp_path / "dot.mp4"
    subprocess.run(
        [
            imageio_ffmpeg.get_ffmpeg_exe(),
            "-v",
            "error",
            "-f",
            "lavfi",
            "-i",
            "color=c=red:s=1x1:d=0.5",
            "-pix_fmt",
            "yuv444p",
            "-c:v",
            "libx264",
            str(video),
        ],
        check=True,
    )
    res = invoke(cli_runner, ["extract", video, "-o", tmp_path / "t.npz"], exit_code=1)
    assert_clean_error(res, "1x1 pixels", "too small")
    assert "damaged" not in res.stderr


def test_13_bad_preview_and_report_folders_name_their_option(tmp_path, cli_runner, walk_track):
    for opt, name in (("--preview", "p.mp4"), ("--report", "r.json")):
        res = invoke(
            cli_runner,
            ["export", walk_track, "--rig", "mixamo", "-o", tmp_path / "o.glb", opt, tmp_path / "nope" / name],
            exit_code=1,
        )
        assert_clean_error(res, opt, "does not exist", f"another {opt} path")
        assert "-o path" not in res.stderr


def test_13_a_parent_that_is_a_file_is_not_a_folder(tmp_path, cli_runner, walk_track):
    (tmp_path / "afile").write_text("x")
    res = invoke(cli_runner, ["export", walk_track, "--rig", "mixamo", "-o", tmp_path / "afile" / "o.glb"], exit_code=1)
    assert_clean_error(res, "is not a folder")
    res = invoke(
        cli_runner,
        ["export", walk_track, "--rig", "mixamo", "-o", tmp_path / "afile" / "deeper" / "o.glb"],
        exit_code=1,
    )
    assert_clean_error(res, "is not a folder")


def test_13_a_text_file_named_npz_is_not_an_npz_archive(tmp_path, cli_runner):
    path = tmp_path / "notes.npz"
    path.write_text("just some notes\n")
    for args in (
        ["export", path, "--rig", "mixamo", "-o", tmp_path / "o.glb"],
        ["convert", path, "--rig", "mixamo", "-o", tmp_path / "o.bvh"],
    ):
        res = invoke(cli_runner, args, exit_code=1)
        assert_clean_error(res, "is not an npz archive", "text file")
        assert "pickle" not in res.stderr.lower()


# --------------------------------------------------------------------------------------------
# 15: 23.976 fps is film rate


def test_15_film_rate_video_keeps_its_rate():
    from types import SimpleNamespace

    from mocanet_anim.export_job import output_fps

    model = SimpleNamespace(fps=30.0)
    assert output_fps(24000 / 1001, model, None) is None
    assert output_fps(23.976, model, None) is None
    assert output_fps(24.0, model, None) is None
    assert output_fps(15.0, model, None) == 30.0
    assert output_fps(23.0, model, None) == 30.0
    assert output_fps(23.976, model, 60.0) == 60.0
