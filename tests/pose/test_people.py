"""Several people: two rendered figures that cross, truth known; one track per person, no identity swap."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("onnxruntime", reason="the ONNX pose backend needs onnxruntime")

from mocanet_anim import render
from mocanet_anim import skeleton as sk
from mocanet_anim.pose import ExtractOptions, extract_people, extract_track, select_people
from mocanet_anim.pose.preview import write_mp4

FRAMES = 75
SIZE = (1280, 720)


def two_crossing(frames: int = FRAMES, size: tuple[int, int] = SIZE):
    """A walks left to right in front, B (smaller, waving) right to left behind: they cross mid-clip."""
    a = render.synthetic_motion("walk", frames, 30.0).joints.copy()
    b = render.synthetic_motion("wave", frames, 30.0, stature=0.9).joints.copy()
    s = np.linspace(0.0, 1.0, frames)[:, None]
    a[..., 0] += -1.3 + 2.6 * s
    a[..., 2] += 0.6
    b[..., 0] += 1.3 - 2.6 * s
    b[..., 2] -= 0.6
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


@pytest.fixture(scope="module")
def crossing_clip(tmp_path_factory):
    images, ta, tb = two_crossing()
    path = tmp_path_factory.mktemp("people") / "two.mp4"
    write_mp4(path, images, SIZE, 30.0)
    return path, ta, tb


@pytest.fixture(scope="module")
def people(crossing_clip):
    return extract_people(crossing_clip[0], ExtractOptions(smooth_window=0.0))


def test_two_people_each_stays_on_its_person(people, crossing_clip):
    _, ta, tb = crossing_clip
    assert len(people) == 2
    truths = {1: ta, 2: tb}  # A is the larger, first found (left); B second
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
    res = cli_runner.invoke(main, ["extract", str(crossing_clip[0]), "-o", str(out), "--person", "all", "--smooth", "0"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "t.person1.npz").is_file() and (tmp_path / "t.person2.npz").is_file()
    assert not out.exists()
    t2 = PoseTrack2D.load(tmp_path / "t.person2.npz")
    assert t2.keypoints.shape == (FRAMES, 15, 2)
    res = cli_runner.invoke(main, ["extract", str(crossing_clip[0]), "-o", str(out), "--person", "zero"])
    assert res.exit_code != 0 and "--person" in (res.output + str(getattr(res, "stderr", "")))
