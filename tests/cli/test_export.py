"""``mocanet-anim export`` end to end on clips rendered at test time, and its bad-input cases."""

from __future__ import annotations

import json
import pickle
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from _helpers import assert_clean_error, invoke, no_new_files
from mocanet_anim import formats, render, skeleton
from mocanet_anim.model import infer
from mocanet_anim.model import lifter as mlifter
from mocanet_anim.motion._common import ANKLES
from mocanet_anim.preview import preview_source_frames
from mocanet_anim.rigs import animation_joints, load_rig
from mocanet_anim.types import Animation, Joints3D

REPO = Path(__file__).resolve().parents[2]


def _files(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir()}


def _check_animation(anim: Animation, rig_name: str) -> None:
    """Upright, finite, on the ground, facing +Z at the start."""
    j = animation_joints(anim, load_rig(rig_name))
    assert np.all(np.isfinite(j))
    assert np.all(j[:, skeleton.NOSE, 1] > j[:, skeleton.MID_HIP, 1])
    assert np.all(j[:, skeleton.MID_HIP, 1] > j[:, list(ANKLES), 1].max(axis=1))
    assert abs(np.percentile(j[:, list(ANKLES), 1].min(axis=1), 5)) < 0.15  # near the floor
    left = j[0, skeleton.L_HIP] - j[0, skeleton.R_HIP]
    assert left[0] > 0.8 * np.linalg.norm(left)  # X to the character's left: facing +Z


def test_video_to_glb_with_preview_report_and_json(tmp_path, cli_runner, model_file, walk_video):
    video, _ = walk_video
    out, prev, rep = tmp_path / "walk.glb", tmp_path / "walk_preview.mp4", tmp_path / "walk.json"
    res = invoke(
        cli_runner,
        [
            "export",
            video,
            "--rig",
            "mixamo",
            "-o",
            out,
            "--model",
            model_file,
            "--preview",
            prev,
            "--report",
            rep,
            "--json",
        ],
    )
    summary = json.loads(res.stdout)
    assert summary["event"] == "done" and summary["frames"] == 60 and summary["files"] == [str(out)]
    lines = [json.loads(ln) for ln in res.stderr.splitlines() if ln.strip()]
    stages = [ln["stage"] for ln in lines]
    assert "pose" in stages and {"model", "world", "ik", "write", "preview"} <= set(stages)
    assert all(ln["event"] in ("progress", "stage") for ln in lines)
    anim = formats.read(out)
    assert anim.num_frames == 60 and anim.fps == 30.0
    _check_animation(anim, "mixamo")
    report = json.loads(rep.read_text())
    q = report["quality"]
    assert q["detection_coverage"] == 1.0 and q["nan_free"] and q["upright"]
    assert q["checks"]["read_back"] == "ok"
    assert report["pose3d_weight"] == 0.5  # the video's track carries MediaPipe's 3D landmarks: MoCaNet's weight
    for key in ("jitter_cm", "foot_skate_cm", "bone_length_drift", "max_rotation_step_deg"):
        assert key in q
    import imageio.v3 as iio

    frame = iio.imread(prev, index=0)
    assert frame.shape[0] == 320 and frame.shape[1] == 320 * 3  # input + camera view + side view


@pytest.mark.parametrize("ext", [".bvh", ".usda", ".npz"])
def test_track_to_bvh_usd_npz(tmp_path, cli_runner, model_file, walk_track, ext):
    out = tmp_path / f"squat{ext}"
    invoke(cli_runner, ["export", walk_track, "--rig", "mixamo", "-o", out, "--model", model_file])
    anim = Animation.load(out) if ext == ".npz" else formats.read(out)
    assert anim.num_frames == 70
    _check_animation(anim, "mixamo")


def test_canonical_rig_writes_3d_joints(tmp_path, cli_runner, model_file, walk_track):
    out = tmp_path / "j.npz"
    invoke(cli_runner, ["export", walk_track, "--rig", "canonical", "-o", out, "--model", model_file])
    j = Joints3D.load(out)
    assert j.joints.shape == (70, 15, 3) and np.all(np.isfinite(j.joints))
    assert abs(skeleton.height(j.joints) - load_rig("canonical").height) < 1e-3  # metres, rig-sized


def test_root_motion_in_place_and_no_foot_lock(tmp_path, cli_runner, model_file, walk_track):
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    invoke(
        cli_runner,
        ["export", walk_track, "--rig", "mixamo", "-o", a, "--model", model_file, "--root-motion", "in-place"],
    )
    invoke(
        cli_runner,
        ["export", walk_track, "--rig", "mixamo", "-o", b, "--model", model_file, "--no-foot-lock", "--smooth", "0"],
    )
    ja = animation_joints(Animation.load(a), "mixamo")
    assert np.abs(ja[:, skeleton.MID_HIP][:, [0, 2]] - ja[0, skeleton.MID_HIP, [0, 2]]).max() < 1e-3
    assert not np.allclose(Animation.load(a).rotations, Animation.load(b).rotations)


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_several_inputs_one_bad(tmp_path, cli_runner, model_file, walk_track, jobs):
    folder = tmp_path / "in"
    folder.mkdir()
    (folder / "good.npz").write_bytes(walk_track.read_bytes())
    (folder / "broken.mp4").write_bytes(b"")
    outdir = tmp_path / "out"
    outdir.mkdir()
    res = invoke(
        cli_runner,
        ["export", folder, "--rig", "mixamo", "-o", outdir, "--model", model_file, "--format", "bvh", "--jobs", jobs],
        exit_code=1,
    )
    assert _files(outdir) == {"good.bvh", "manifest.jsonl"}  # the batch's record (mocanet_anim.batch)
    assert formats.read(outdir / "good.bvh").num_frames == 70
    err = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert any(ln.startswith("Error:") and "broken.mp4" in ln for ln in err)
    assert err[-1] == "1 of 2 inputs exported; 1 failed: broken.mp4"
    assert "Traceback" not in res.stderr + res.stdout


def test_several_inputs_need_an_output_folder(tmp_path, cli_runner, model_file, walk_track):
    res = invoke(
        cli_runner,
        ["export", walk_track, walk_track.parent, "--rig", "mixamo", "-o", tmp_path / "x.glb", "--model", model_file],
        exit_code=1,
    )
    assert_clean_error(res, "folder")


@pytest.mark.parametrize(
    "name, content, fragment",
    [
        ("missing.mp4", None, "not found"),
        ("empty.mp4", b"", "empty"),
        ("notes.mp4", b"Shopping list: eggs, milk, bread.\n" * 30, "not a video"),
    ],
)
def test_unreadable_videos(tmp_path, cli_runner, model_file, name, content, fragment):
    src = tmp_path / name
    if content is not None:
        src.write_bytes(content)
    before = _files(tmp_path)
    res = invoke(
        cli_runner,
        [
            "export",
            src,
            "--rig",
            "mixamo",
            "-o",
            tmp_path / "a.glb",
            "--model",
            model_file,
            "--preview",
            tmp_path / "p.mp4",
            "--report",
            tmp_path / "r.json",
        ],
        exit_code=1,
    )
    assert_clean_error(res, fragment, name)
    no_new_files(tmp_path, before)


def test_video_with_nobody_and_target_video_with_nobody(tmp_path, cli_runner, model_file, walk_track):
    from mocanet_anim.pose.preview import write_mp4

    cam = render.Camera(256, 256)
    empty = tmp_path / "room.mp4"
    write_mp4(empty, [render.background(cam)] * 15, (256, 256), 30.0)
    (tmp_path / "a.glb").write_bytes(b"the user's old file")
    before = _files(tmp_path)
    res = invoke(
        cli_runner, ["export", empty, "--rig", "mixamo", "-o", tmp_path / "a.glb", "--model", model_file], exit_code=1
    )
    assert_clean_error(res, "nobody was detected")
    res = invoke(
        cli_runner,
        [
            "export",
            walk_track,
            "--rig",
            "mixamo",
            "-o",
            tmp_path / "a.glb",
            "--model",
            model_file,
            "--target-video",
            empty,
        ],
        exit_code=1,
    )
    assert_clean_error(res, "nobody was detected", "room.mp4")
    no_new_files(tmp_path, before)
    assert (tmp_path / "a.glb").read_bytes() == b"the user's old file"


def test_target_video_gives_the_body(tmp_path, cli_runner, model_file, walk_track, walk_video):
    out = tmp_path / "t.npz"
    invoke(
        cli_runner,
        ["export", walk_track, "--rig", "mixamo", "-o", out, "--model", model_file, "--target-video", walk_video[0]],
    )
    _check_animation(Animation.load(out), "mixamo")


class _Boom:
    """Unpickling this would create a marker file."""

    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (Path(self.marker),))


@pytest.mark.parametrize("kind", ["missing", "corrupt", "truncated", "pickle", "torch_zip", "not_a_model"])
def test_bad_model_files(tmp_path, cli_runner, walk_track, model_file, kind):
    marker = tmp_path / "executed"
    model = tmp_path / "m.safetensors"
    if kind == "corrupt":
        model.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{not json" + bytes(range(256)))
    elif kind == "truncated":
        data = model_file.read_bytes()
        model.write_bytes(data[: len(data) // 2])
    elif kind == "pickle":
        model.write_bytes(pickle.dumps(_Boom(str(marker)), protocol=4))
    elif kind == "torch_zip":
        import torch

        torch.save({"x": _Boom(str(marker))}, model)
    elif kind == "not_a_model":
        from safetensors.numpy import save_file

        save_file({"w": np.zeros(3, np.float32)}, str(model))
    work = tmp_path / "work"
    work.mkdir()
    res = invoke(
        cli_runner, ["export", walk_track, "--rig", "mixamo", "-o", work / "a.glb", "--model", model], exit_code=1
    )
    fragment = {
        "missing": "not found",
        "corrupt": "corrupt",
        "truncated": "corrupt",
        "pickle": "pickle",
        "torch_zip": "pickle",
        "not_a_model": "not a mocanet-anim model",
    }[kind]
    assert_clean_error(res, fragment)
    assert not marker.exists()
    no_new_files(work, set())


def test_no_default_model_asks_for_model(tmp_path, cli_runner, walk_track, monkeypatch):
    monkeypatch.setattr(infer, "DEFAULT_MODEL", tmp_path / "none.safetensors")
    args = ["export", walk_track, "--rig", "mixamo", "-o", tmp_path / "a.glb", "--lift", "mocanet"]
    assert_clean_error(invoke(cli_runner, args, exit_code=1), "--model")
    monkeypatch.setattr(mlifter, "DEFAULT_LIFTER", tmp_path / "none.safetensors")
    res = invoke(cli_runner, ["export", walk_track, "--rig", "mixamo", "-o", tmp_path / "a.glb"], exit_code=1)
    assert_clean_error(res, "--lift mocanet")
    assert not (tmp_path / "a.glb").exists()


def test_lift_chooses_the_network(tmp_path, cli_runner, walk_track, walk_video):
    """The packaged lifter by default (its exact-2D network for exact 2D), MoCaNet with --lift
    mocanet, a lifter file by its kind; the combinations that cannot work are refused before
    anything is written."""
    out = {k: tmp_path / f"{k}.glb" for k in ("default", "lifter", "mocanet", "exact", "file")}
    base = ["export", walk_track, "--rig", "mixamo", "-o"]
    invoke(cli_runner, [*base, out["default"], "--report", tmp_path / "r.json"])
    invoke(cli_runner, [*base, out["lifter"], "--lift", "lifter"])
    invoke(cli_runner, [*base, out["mocanet"], "--lift", "mocanet"])
    invoke(cli_runner, [*base, out["exact"], "--model", mlifter.EXACT_LIFTER])
    invoke(cli_runner, [*base, out["file"], "--model", mlifter.DEFAULT_LIFTER])
    data = {k: p.read_bytes() for k, p in out.items()}
    # the squat's 2D is exact (every confidence 1): the exact-2D lifter lifts it, averaged with its
    # mirror image's lift (given by path, the same file lifts alone)
    assert data["default"] == data["lifter"]
    assert len({data["default"], data["exact"], data["file"], data["mocanet"]}) == 4
    assert json.loads((tmp_path / "r.json").read_text())["lifter"] == mlifter.EXACT_LIFTER.name
    # the same 2D with a detector's confidences: the default lifter
    track = np.load(walk_track)
    det = tmp_path / "det.npz"
    np.savez(
        det, **{k: track[k] for k in track.files if k != "confidence"}, confidence=np.full((70, 15), 0.99, np.float32)
    )
    det_out = {k: tmp_path / f"det_{k}.glb" for k in ("default", "file")}
    invoke(cli_runner, ["export", det, "--rig", "mixamo", "-o", det_out["default"], "--report", tmp_path / "d.json"])
    invoke(cli_runner, ["export", det, "--rig", "mixamo", "-o", det_out["file"], "--model", mlifter.DEFAULT_LIFTER])
    assert det_out["default"].read_bytes() == det_out["file"].read_bytes()
    assert json.loads((tmp_path / "d.json").read_text())["lifter"] == mlifter.DEFAULT_LIFTER.name
    before = _files(tmp_path)
    res = invoke(
        cli_runner, [*base, tmp_path / "t.glb", "--lift", "lifter", "--target-video", walk_video[0]], exit_code=1
    )
    assert_clean_error(res, "--lift mocanet")
    res = invoke(
        cli_runner, [*base, tmp_path / "t.glb", "--lift", "mocanet", "--model", mlifter.DEFAULT_LIFTER], exit_code=1
    )
    assert_clean_error(res, "is a lifter file")
    assert _files(tmp_path) == before


def test_rig_lacking_bones_ik_needs(tmp_path, cli_runner, model_file, walk_track):
    from mocanet_anim.rigs import DATA_DIR

    text = (DATA_DIR / "canonical.toml").read_text()
    broken = tmp_path / "broken.toml"
    broken.write_text(re.sub(r"(?m)^l_ankle\s*=.*\n", "", text).replace('name = "canonical"', 'name = "broken"'))
    work = tmp_path / "work"
    work.mkdir()
    res = invoke(
        cli_runner, ["export", walk_track, "--rig", broken, "-o", work / "a.glb", "--model", model_file], exit_code=1
    )
    assert_clean_error(res, "l_ankle")
    no_new_files(work, set())


@pytest.mark.parametrize(
    "args, fragment, code",
    [
        (["--start", "1.0", "--end", "0.5"], "must be after", 2),
        (["--start", "-1"], "non-negative", 2),
        (["--preview", "p.gif"], "mp4", 1),
        (["--report", "r.txt"], "json", 1),
        (["-o", "a.abc"], "unsupported output extension", 1),
        (["--fps", "-3"], "--fps", 2),
        (["--fps", "nan"], "--fps", 2),
        (["--jobs", "0"], "--jobs", 2),
        (["--pose3d-weight", "1.5"], "--pose3d-weight", 1),
    ],
)
def test_bad_options(tmp_path, cli_runner, model_file, walk_track, args, fragment, code, monkeypatch):
    """Bad option values are usage errors (exit 2, click's usage line); bad paths are input errors (exit 1)."""
    monkeypatch.chdir(tmp_path)
    base = ["export", walk_track, "--rig", "mixamo", "--model", model_file]
    if "-o" not in args:
        base += ["-o", "a.glb"]
    res = invoke(cli_runner, base + args, exit_code=code)
    assert fragment in res.stderr and "Traceback" not in res.stderr
    if code == 2:
        assert "Usage:" in res.stderr
    else:
        assert_clean_error(res, fragment)
    no_new_files(tmp_path, set())


REAL_VIDEOS = ["mmhuman3d_single_person/single_person_demo.mp4", "tfjs_pose_squats/pose_squats.mp4"]


@pytest.mark.parametrize("rel", REAL_VIDEOS)
def test_real_video_to_glb_bvh_usd(shared_data, tmp_path, cli_runner, model_file, rel):
    """The first 2.5 s of each real video: all three formats written and read back, upright, finite."""
    video = shared_data / "video" / rel
    track = tmp_path / "track.npz"
    invoke(cli_runner, ["extract", video, "-o", track, "--end", "2.5"])
    for ext in (".glb", ".bvh", ".usda"):
        out = tmp_path / f"a{ext}"
        extra = ["--report", tmp_path / "r.json"] if ext == ".glb" else []
        invoke(cli_runner, ["export", track, "--rig", "mixamo", "-o", out, "--model", model_file, *extra])
        anim = formats.read(out)
        j = animation_joints(anim, load_rig("mixamo"))
        assert np.all(np.isfinite(j)) and np.all(j[:, skeleton.NECK, 1] > j[:, skeleton.MID_HIP, 1])
    q = json.loads((tmp_path / "r.json").read_text())["quality"]
    assert q["checks"]["read_back"] == "ok" and q["upright"] and q["nan_free"]
    # the report's largest turn between frames is the written file's: recomputed from the GLB read back
    glb = formats.read(tmp_path / "a.glb")
    rot = (
        Rotation.from_quat(glb.rotations[..., [1, 2, 3, 0]].reshape(-1, 4))
        .as_matrix()
        .reshape(glb.rotations.shape[:2] + (3, 3))
    )
    rel_rot = np.einsum("tbji,tbjk->tbik", rot[:-1], rot[1:])  # R_t^T R_{t+1}
    steps = np.degrees(np.arccos(np.clip((np.trace(rel_rot, axis1=-2, axis2=-1) - 1) / 2, -1.0, 1.0)))
    t, b = np.unravel_index(int(np.argmax(steps)), steps.shape)
    step = q["max_rotation_step_deg"]
    assert abs(step["degrees"] - steps[t, b]) < 0.05 and step["frame"] == t + 1 and step["bone"] == glb.joint_names[b]
    assert isinstance(q["rotation_jumps"], list)


def _slow_track(walk_track: Path, tmp_path: Path, step: int = 3) -> Path:
    """The walk track at a third of its rate (10 fps, 24 frames)."""
    from mocanet_anim.types import PoseTrack2D

    t = PoseTrack2D.load(walk_track)
    slow = PoseTrack2D(t.keypoints[::step], t.confidence[::step], t.fps / step, t.image_size)
    path = tmp_path / "slow.npz"
    slow.save(path)
    return path


def test_slow_input_is_animated_at_the_model_rate(tmp_path, cli_runner, model_file, walk_track):
    """Under 24 fps the animation is written at the model's 30 fps, same duration; --fps keeps any rate."""
    slow = _slow_track(walk_track, tmp_path)
    out, rep = tmp_path / "a.npz", tmp_path / "r.json"
    res = invoke(cli_runner, ["export", slow, "--rig", "mixamo", "-o", out, "--model", model_file, "--report", rep])
    anim = Animation.load(out)
    assert anim.fps == 30.0 and anim.num_frames == 70  # (24 - 1) * 3 + 1: 2.3 s either way
    report = json.loads(rep.read_text())
    assert report["fps"] == 30.0 and report["source_fps"] == 10.0
    assert "at 30 fps (the input is 10 fps)" in res.output
    invoke(cli_runner, ["export", slow, "--rig", "mixamo", "-o", out, "--model", model_file, "--fps", "10"])
    anim = Animation.load(out)
    assert anim.fps == 10.0 and anim.num_frames == 24
    invoke(cli_runner, ["export", walk_track, "--rig", "mixamo", "-o", out, "--model", model_file])
    assert Animation.load(out).fps == 30.0 and Animation.load(out).num_frames == 70  # 30 fps stays


def test_preview_shows_each_frames_own_moment(tmp_path, cli_runner, model_file):
    """A 10 fps video animated at 30 fps: the preview's input panel holds each video frame 3 times."""
    assert list(preview_source_frames(7, 10.0, 30.0)) == [0, 0, 0, 1, 1, 1, 2]
    assert list(preview_source_frames(4, 30.0, 15.0)) == [0, 2, 4, 6]
    assert list(preview_source_frames(3, 25.0, 25.0)) == [0, 1, 2]
    motion = render.synthetic_motion("walk", 20, 10.0, turn=30.0)
    cam = render.fit_camera(motion.joints, 256, 256, yaw=20.0, pitch=10.0)
    video, prev = tmp_path / "slow.mp4", tmp_path / "p.mp4"
    render.render_video(motion, video, cam, 10.0)
    invoke(
        cli_runner,
        ["export", video, "--rig", "mixamo", "-o", tmp_path / "a.glb", "--model", model_file, "--preview", prev],
    )
    import imageio.v3 as iio

    frames = iio.imread(prev)
    assert frames.shape[0] == 58  # (20 - 1) * 3 + 1
    src = iio.imread(video)
    panel = frames[:, :, :320].astype(np.float64)
    import cv2

    want = np.stack([cv2.resize(f, (320, 320), interpolation=cv2.INTER_AREA) for f in src]).astype(np.float64)
    # the panel is the video frame with the skeleton and a label drawn over it: the closest frame wins
    band = (slice(40, 320), slice(0, 320))
    err = np.array([[np.abs(panel[t][band] - want[s][band]).mean() for s in range(len(src))] for t in range(0, 58, 7)])
    assert list(err.argmin(axis=1)) == list(preview_source_frames(58, 10.0, 30.0)[::7])


def test_real_videos_with_the_shipped_model(shared_data, tmp_path, cli_runner):
    """Whole real clips with the default model: GLB, BVH and USD pass their checks, upright, finite,
    preview and report written, and no rotation jump the 2D track does not show."""
    for rel in REAL_VIDEOS:
        video, track = shared_data / "video" / rel, tmp_path / "track.npz"
        out, rep, prev = tmp_path / "a.glb", tmp_path / "r.json", tmp_path / "p.mp4"
        invoke(cli_runner, ["export", video, "--rig", "mixamo", "-o", out, "--report", rep, "--preview", prev])
        report = json.loads(rep.read_text())
        q = report["quality"]
        assert report["fps"] == 30.0 and report["source_fps"] in (5.0, 12.0)  # both clips are slow
        assert report["pose3d_weight"] == 0.25  # the default lifter's blend with MediaPipe's 3D
        assert q["checks"] == {"read_back": "ok", "gltf_validator": "ok"} and q["upright"] and q["nan_free"]
        assert q["rotation_jumps"] == [], (rel, q["max_rotation_step_deg"])
        import imageio.v3 as iio

        assert len(iio.imread(prev)) == formats.read(out).num_frames
        invoke(cli_runner, ["extract", video, "-o", track])
        for ext in (".bvh", ".usda"):
            invoke(cli_runner, ["export", track, "--rig", "mixamo", "-o", tmp_path / f"a{ext}", "--report", rep])
            q = json.loads(rep.read_text())["quality"]
            verdict = "usd_checker" if ext == ".usda" else "read_back"
            assert q["checks"]["read_back"] == "ok" and q["checks"][verdict] == "ok", q["checks"]
            assert q["upright"] and q["nan_free"] and q["rotation_jumps"] == [], (rel, ext, q["max_rotation_step_deg"])


def test_the_sample_clip_exported_stands_on_the_floor(tmp_path, cli_runner):
    """``export samples/clip.mp4`` (the shipped model, ``--root-motion full``): read back from the GLB,
    each planted foot is on the floor, neither floating nor sinking (without one length per bone the
    right foot floated 5 cm while the left stood)."""
    from _helpers import assert_each_foot_on_the_floor  # noqa: PLC0415

    out = tmp_path / "anim.glb"
    invoke(cli_runner, ["export", REPO / "samples" / "clip.mp4", "--rig", "smpl", "-o", out])
    assert_each_foot_on_the_floor(formats.read(out), load_rig("smpl"), "export of the sample clip")


_SPY_START = """
import sys
from mocanet_anim.pose import chunks, extract
start = extract._start_workers
HEAVY = ("scipy", "pygltflib", "onnxruntime", "cv2", "mocanet_anim.formats", "mocanet_anim.pipeline")
def spy(*args, **kwargs):
    print("loaded when the pose workers start:", sorted(m for m in HEAVY if m in sys.modules))
    return start(*args, **kwargs)
extract._start_workers = chunks._start_workers = spy
from mocanet_anim.cli import main
try:
    main(sys.argv[1:])
finally:
    print("pose runs never collected:", len(extract._PENDING))
"""


def test_pose_workers_start_before_the_heavy_imports(tmp_path, walk_video):
    """A video's pose workers are started before the formats, the rigs (scipy) and onnxruntime load:
    that second of imports overlaps with posing instead of coming before it. Without ``--workers``
    (the usable cores) the run collects them: they are not left to be stopped, with a traceback,
    while a second set poses the video again."""
    import subprocess
    import sys

    out = tmp_path / "walk.glb"
    cmd = [sys.executable, "-c", _SPY_START, "export", str(walk_video[0]), "--rig", "mixamo", "-o", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    # once: the run collects the workers it started first (none started again after the imports)
    assert proc.stdout.count("loaded when the pose workers start:") == 1, proc.stdout
    assert "loaded when the pose workers start: []" in proc.stdout, proc.stdout
    assert "pose runs never collected: 0" in proc.stdout, proc.stdout
    assert "Traceback" not in proc.stderr, proc.stderr[-2000:]
    assert formats.read(out).num_frames == 60


def test_a_run_that_fails_after_the_pose_started_stops_its_workers(tmp_path, cli_runner, walk_video, monkeypatch):
    """-o is checked after the pose workers start: a bad one stops them (none left running or pending)."""
    import multiprocessing

    from mocanet_anim.pose import extract

    monkeypatch.chdir(tmp_path)
    res = invoke(cli_runner, ["export", walk_video[0], "--rig", "mixamo", "-o", "a.abc"], exit_code=1)
    assert_clean_error(res, "unsupported output extension")
    assert extract._PENDING == {} and multiprocessing.active_children() == []
    no_new_files(tmp_path, set())
