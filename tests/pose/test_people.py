"""Several people: two rendered figures that cross, truth known; one track per person, no identity swap."""

from __future__ import annotations

import numpy as np
import pytest

from mocanet_anim import render
from mocanet_anim import skeleton as sk
from mocanet_anim.pose import ExtractOptions, extract_people, extract_track, select_people
from mocanet_anim.pose.preview import write_mp4

FRAMES = 75
SIZE = (1280, 720)


#: (depth of A, depth of B, B's stature, B's motion): A walks left to right, B right to left
CROSSINGS = {
    "behind": (0.6, -0.6, 0.9, "wave"),  # B smaller, far behind: hidden for a while
    "squat": (0.0, -1.0, 1.1, "squat"),  # B squats just behind A: A's tracker slides onto B
}


def two_crossing(frames: int = FRAMES, size: tuple[int, int] = SIZE, how: str = "behind"):
    """Two rendered figures that cross mid-clip (see :data:`CROSSINGS`), and their true joints."""
    za, zb, stature, kind = CROSSINGS[how]
    a = render.synthetic_motion("walk", frames, 30.0).joints.copy()
    b = render.synthetic_motion(kind, frames, 30.0, stature=stature).joints.copy()
    s = np.linspace(0.0, 1.0, frames)[:, None]
    a[..., 0] += -1.3 + 2.6 * s
    a[..., 2] += za
    b[..., 0] += 1.3 - 2.6 * s
    b[..., 2] += zb
    cam = render.fit_camera(np.concatenate([a, b]), size[0], size[1], yaw=0.0, fill=0.7)
    style = render.Style()
    bg = render.background(cam, style)
    sa, sb = sk.height(a) / 1.45, sk.height(b) / 1.45
    images = []
    for fa, fb in zip(a, b):
        canvas = bg.copy()
        render._draw(canvas, render._frame_parts(fa, cam, style, sa) + render._frame_parts(fb, cam, style, sb), style)
        images.append(canvas)
    return images, render.project(a, cam), render.project(b, cam)


def _clip(tmp_path_factory, how):
    images, ta, tb = two_crossing(how=how)
    path = tmp_path_factory.mktemp("people") / f"two_{how}.mp4"
    write_mp4(path, images, SIZE, 30.0)
    return path, ta, tb


@pytest.fixture(scope="module")
def crossing_clip(tmp_path_factory):
    return _clip(tmp_path_factory, "behind")


@pytest.fixture(scope="module")
def people(crossing_clip):
    return extract_people(crossing_clip[0], ExtractOptions(smooth_window=0.0))


@pytest.mark.parametrize("how", list(CROSSINGS))
def test_two_people_each_stays_on_its_person(how, tmp_path_factory, people, crossing_clip):
    if how == "behind":
        _, ta, tb = crossing_clip
    else:
        path, ta, tb = _clip(tmp_path_factory, how)
        people = extract_people(path, ExtractOptions(smooth_window=0.0))
    assert len(people) == 2
    truths = {1: ta, 2: tb}  # A is first found (left, or the larger); B second
    for track, _report in people:
        n = track.meta["person"]
        det = np.asarray(track.meta["detected"], dtype=bool)
        assert det.sum() >= 0.5 * FRAMES
        own = np.linalg.norm(track.keypoints - truths[n], axis=-1).mean(axis=-1)
        other = np.linalg.norm(track.keypoints - truths[3 - n], axis=-1).mean(axis=-1)
        height = np.ptp(truths[n][..., 1], axis=-1)
        # every frame the person was seen, the track is on that person (no identity swap)
        assert np.all(own[det] < other[det]), np.nonzero(own[det] >= other[det])
        assert np.median(own[det] / height[det]) < 0.05


def test_select_people(people):
    assert [t.meta["person"] for t, _ in select_people(people, "all")] == [1, 2]
    assert select_people(people, "largest")[0][0].meta["person"] == 1  # A is nearer the camera
    assert select_people(people, 2)[0][0].meta["person"] == 2
    from mocanet_anim.errors import InputError

    with pytest.raises(InputError, match="--person 3"):
        select_people(people, 3)


def test_default_extract_keeps_one_person(crossing_clip):
    track, report = extract_track(crossing_clip[0], ExtractOptions(smooth_window=0.0))
    assert track.keypoints.shape == (FRAMES, 15, 2) and report.frames_detected >= 0.9 * FRAMES


def test_cli_person_all_writes_one_file_per_person(crossing_clip, tmp_path, cli_runner):
    from mocanet_anim.cli import cli as main
    from mocanet_anim.types import PoseTrack2D

    out = tmp_path / "t.npz"
    res = cli_runner.invoke(
        main, ["extract", str(crossing_clip[0]), "-o", str(out), "--person", "all", "--smooth", "0"]
    )
    assert res.exit_code == 0, res.output
    assert (tmp_path / "t.person1.npz").is_file() and (tmp_path / "t.person2.npz").is_file()
    assert not out.exists()
    t2 = PoseTrack2D.load(tmp_path / "t.person2.npz")
    assert t2.keypoints.shape == (FRAMES, 15, 2)
    res = cli_runner.invoke(main, ["extract", str(crossing_clip[0]), "-o", str(out), "--person", "zero"])
    assert res.exit_code != 0 and "--person" in (res.output + str(getattr(res, "stderr", "")))


@pytest.mark.shared
def test_two_real_people_side_by_side(shared_data):
    """Real footage with two people: the two shared clips side by side in one 1440x1280 frame.

    Each person found must stay on its own side's person, and agree with that clip's own
    one-person tracking (the same pixels, another crop history) within a few pixels.
    """
    import cv2

    from mocanet_anim.pose import blazepose as bp
    from mocanet_anim.pose.people import MultiPoseTracker
    from mocanet_anim.pose.video import iter_frames, probe

    video = shared_data / "video"
    a = [f.image for f in iter_frames(probe(video / "tfjs_pose_squats/pose_squats.mp4"))][:40]
    b = [
        cv2.resize(f.image, (720, 1280), interpolation=cv2.INTER_AREA)
        for f in iter_frames(probe(video / "mmhuman3d_single_person/single_person_demo.mp4"))
    ][:40]
    nets = bp.Networks()
    single_a, single_b = bp.BlazePose(networks=nets), bp.BlazePose(networks=nets)
    ref = [(single_a.process(x), single_b.process(y)) for x, y in zip(a, b)]
    tracker = MultiPoseTracker(networks=nets)
    seen: dict[int, list[tuple[int, float, float]]] = {}
    for k, (x, y) in enumerate(zip(a, b)):
        for pid, res in tracker.process(np.ascontiguousarray(np.concatenate([x, y], axis=1))).items():
            p = res.landmarks[:, :2] * [1440, 1280]
            ra, rb = ref[k]
            ea = np.median(np.linalg.norm(p - ra.landmarks[:, :2] * [720, 1280], axis=1))
            eb = np.median(np.linalg.norm(p - (rb.landmarks[:, :2] * [720, 1280] + [720, 0]), axis=1))
            seen.setdefault(pid, []).append((k, ea, eb))
    assert sorted(seen) == [1, 2]
    first = {pid: v[0][0] for pid, v in seen.items()}
    assert first[1] == 0 and first[2] <= 10  # the smaller person is found by the periodic detection
    for pid, rows in seen.items():
        own = np.array([r[1] if pid == 1 else r[2] for r in rows])
        other = np.array([r[2] if pid == 1 else r[1] for r in rows])
        assert len(rows) >= 30 and np.all(own < other), (pid, own, other)  # no identity swap
        assert np.median(own) < 6.0, (pid, np.median(own))


def test_export_person_animates_that_person(crossing_clip, tmp_path, cli_runner, model_file):
    """``export VIDEO --person N`` writes what ``extract --person N`` then ``export TRACK`` writes."""
    from mocanet_anim.cli import cli as main

    video = str(crossing_clip[0])
    common = ["--rig", "mixamo", "--model", str(model_file), "--workers", "1"]
    outs = {}
    for n in ("1", "2"):
        track = tmp_path / f"t{n}.npz"
        res = cli_runner.invoke(main, ["extract", video, "-o", str(track), "--person", n, "--workers", "1"])
        assert res.exit_code == 0, res.output
        via_track, direct = tmp_path / f"via_track{n}.bvh", tmp_path / f"direct{n}.bvh"
        res = cli_runner.invoke(main, ["export", str(track), "-o", str(via_track), *common])
        assert res.exit_code == 0, res.output
        res = cli_runner.invoke(main, ["export", video, "--person", n, "-o", str(direct), *common])
        assert res.exit_code == 0, res.output
        assert direct.read_bytes() == via_track.read_bytes()
        outs[n] = direct.read_bytes()
    assert outs["1"] != outs["2"]  # two people, two animations
    # 'all' is extract's; a pose track is one person's already; a person who is not there
    for args, text in (
        ([video, "--person", "all"], "extract --person all"),
        ([str(tmp_path / "t1.npz"), "--person", "1"], "a pose track is one person's already"),
        ([video, "--person", "3"], "the video has 2 person(s)"),
    ):
        out = tmp_path / "never.bvh"
        res = cli_runner.invoke(main, ["export", *args, "-o", str(out), *common])
        assert res.exit_code != 0 and text in res.output + (res.stderr or ""), res.output
        assert not out.exists()


def test_cli_person_all_commits_every_file_or_none(crossing_clip, tmp_path, cli_runner):
    """One person's file cannot be written: no person's track or preview is committed."""
    from mocanet_anim.cli import cli as main

    (tmp_path / "p.person2.mp4").mkdir()  # person 2's preview cannot be written there
    args = ["extract", str(crossing_clip[0]), "-o", str(tmp_path / "t.npz"), "--person", "all"]
    res = cli_runner.invoke(main, [*args, "--preview", str(tmp_path / "p.mp4"), "--workers", "1"])
    assert res.exit_code == 1, res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.person2.mp4"]
