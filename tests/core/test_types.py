"""The three .npz interchange files: round trips, determinism and validation on load."""

from __future__ import annotations

import numpy as np
import pytest

from mocanet_anim import skeleton
from mocanet_anim.errors import InputError
from mocanet_anim.types import Animation, Joints3D, PoseTrack2D, load_any


def _joints(t: int = 5) -> Joints3D:
    rng = np.random.default_rng(0)
    return Joints3D(rng.normal(size=(t, 15, 3)).astype(np.float32), 30.0)


def _track(t: int = 5) -> PoseTrack2D:
    rng = np.random.default_rng(1)
    return PoseTrack2D(rng.uniform(0, 100, (t, 15, 2)), rng.uniform(0, 1, (t, 15)), 25.0, (640, 480))


def _anim(t: int = 4) -> Animation:
    rng = np.random.default_rng(2)
    q = rng.normal(size=(t, 3, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return Animation(
        ("root", "a", "b"),
        [-1, 0, 1],
        rng.normal(size=(3, 3)),
        np.tile([1.0, 0, 0, 0], (3, 1)),
        q,
        rng.normal(size=(t, 3)),
        30.0,
    )


def test_round_trips_are_exact_and_byte_identical(tmp_path):
    for obj, cls in ((_joints(), Joints3D), (_track(), PoseTrack2D), (_anim(), Animation)):
        a, b = tmp_path / f"{cls.__name__}_a.npz", tmp_path / f"{cls.__name__}_b.npz"
        obj.save(a)
        obj.save(b)
        assert a.read_bytes() == b.read_bytes()
        back = cls.load(a)
        assert type(load_any(a)) is cls
        for key in cls.KEYS:
            got, want = getattr(back, key), getattr(obj, key)
            if isinstance(want, np.ndarray):
                np.testing.assert_array_equal(got, want)
            else:
                assert got == want
        with np.load(a, allow_pickle=False) as d:
            assert set(d.files) == set(cls.KEYS)


def test_file_layout_matches_the_interchange_spec(tmp_path):
    path = tmp_path / "t.npz"
    _track(3).save(path)
    with np.load(path, allow_pickle=False) as d:
        assert d["keypoints"].dtype == np.float32 and d["keypoints"].shape == (3, 15, 2)
        assert d["confidence"].dtype == np.float32 and d["confidence"].shape == (3, 15)
        assert d["image_size"].tolist() == [640, 480] and d["image_size"].dtype.kind == "i"
        assert d["joint_names"].dtype.kind == "U" and tuple(d["joint_names"]) == skeleton.JOINT_NAMES
        assert float(d["fps"]) == 25.0


def _save_raw(path, **arrays):
    np.savez(path, **arrays)
    return path


def _good_joint_arrays(t=4):
    return dict(joints=np.zeros((t, 15, 3), np.float32), fps=np.float64(30), joint_names=np.array(skeleton.JOINT_NAMES))


@pytest.mark.parametrize(
    "change, fragment",
    [
        (lambda d: d.pop("fps"), "missing key(s) fps"),
        (lambda d: d.update(joints=np.zeros((4, 14, 3), np.float32)), "shape (4, 14, 3)"),
        (lambda d: d.update(joints=np.zeros((4, 15), np.float32)), "shape (4, 15)"),
        (lambda d: d.update(joints=np.full((4, 15, 3), np.nan, np.float32)), "non-finite"),
        (lambda d: d.update(joints=np.full((4, 15, 3), np.inf, np.float32)), "non-finite"),
        (lambda d: d.update(joints=np.zeros((0, 15, 3), np.float32)), "no frames"),
        (lambda d: d.update(fps=np.float64(-1)), "fps must be a positive"),
        (lambda d: d.update(joint_names=np.array(["a"] * 15)), "joint_names"),
        (lambda d: d.update(joints=np.array([{"x": 1}], dtype=object)), "pickled"),
    ],
)
def test_bad_joint_files_are_rejected_with_one_line(tmp_path, change, fragment):
    arrays = _good_joint_arrays()
    change(arrays)
    path = _save_raw(tmp_path / "bad.npz", **arrays)
    with pytest.raises(InputError) as exc:
        Joints3D.load(path)
    msg = str(exc.value)
    assert fragment in msg and "\n" not in msg and str(path) in msg


def test_single_frame_is_a_valid_sequence(tmp_path):
    path = _save_raw(tmp_path / "one.npz", **_good_joint_arrays(1))
    assert Joints3D.load(path).num_frames == 1


def test_animation_parents_must_precede_children(tmp_path):
    anim = _anim()
    anim.parents = np.array([-1, 2, 0])
    with pytest.raises(InputError, match="parents must precede children"):
        anim.validate()
    anim.parents = np.array([0, -1, 1])
    with pytest.raises(InputError, match="must be the root"):
        anim.validate()


def test_animation_rejects_non_unit_quaternions_and_bad_root():
    anim = _anim()
    anim.rotations = anim.rotations * 2
    with pytest.raises(InputError, match="not unit length"):
        anim.validate()
    anim = _anim()
    anim.root_translation = anim.root_translation[:2]
    with pytest.raises(InputError, match="root_translation"):
        anim.validate()


@pytest.mark.parametrize("content", [b"", b"not a zip at all", b"PK\x03\x04truncated"])
def test_garbage_npz(tmp_path, content):
    path = tmp_path / "g.npz"
    path.write_bytes(content)
    with pytest.raises(InputError, match="not a readable .npz|is not an npz archive"):
        Joints3D.load(path)


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="file not found"):
        load_any(tmp_path / "nope.npz")


def test_pose_track_3d_landmarks_are_optional_and_round_trip(tmp_path):
    plain = _track(6)
    plain.save(tmp_path / "plain.npz")
    assert PoseTrack2D.load(tmp_path / "plain.npz").landmarks_3d is None
    with np.load(tmp_path / "plain.npz") as z:
        assert "landmarks_3d" not in z.files  # a track without them writes the interchange keys only
    lm = np.random.default_rng(0).normal(size=(6, 15, 3)).astype(np.float32)
    track = PoseTrack2D(plain.keypoints, plain.confidence, plain.fps, plain.image_size, landmarks_3d=lm)
    track.save(tmp_path / "a.npz")
    track.save(tmp_path / "b.npz")
    back = PoseTrack2D.load(tmp_path / "a.npz")
    assert np.array_equal(back.landmarks_3d, lm) and np.array_equal(back.keypoints, plain.keypoints)
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    part = back.select(np.array([1, 3, 4]))
    assert part.num_frames == 3 and np.array_equal(part.landmarks_3d, lm[[1, 3, 4]])


@pytest.mark.parametrize(
    "bad, fragment", [(np.zeros((5, 15, 3)), "landmarks_3d"), (np.full((6, 15, 3), np.nan), "landmarks_3d")]
)
def test_pose_track_with_bad_3d_landmarks_is_rejected(tmp_path, bad, fragment):
    t = _track(6)
    np.savez(
        tmp_path / "t.npz",
        keypoints=t.keypoints,
        confidence=t.confidence,
        fps=np.array(30.0),
        image_size=np.array([320, 240]),
        joint_names=np.array(skeleton.JOINT_NAMES),
        landmarks_3d=bad,
    )
    with pytest.raises(InputError, match=fragment):
        PoseTrack2D.load(tmp_path / "t.npz")
