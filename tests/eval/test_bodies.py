"""Rotation-driven ground truth on BVH skeletons: hand-made skeletons, then the real performers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mocanet_anim import skeleton
from mocanet_anim.eval import bodies, retarget
from mocanet_anim.formats.bvh import read_bvh
from mocanet_anim.train import evaluate as tevaluate

#: A CMU-like T-pose skeleton (cm): name, parent, offset.
BONES = [
    ("hip", None, (0, 0, 0)),
    ("abdomen", "hip", (0, 20, 0)),
    ("chest", "abdomen", (0, 20, 0)),
    ("neck", "chest", (0, 20, 0)),
    ("head", "neck", (0, 8, 0)),
    ("rCollar", "chest", (-3, 18, 0)),
    ("rShldr", "rCollar", (-12, 0, 0)),
    ("rForeArm", "rShldr", (-28, 0, 0)),
    ("rHand", "rForeArm", (-24, 0, 0)),
    ("lCollar", "chest", (3, 18, 0)),
    ("lShldr", "lCollar", (12, 0, 0)),
    ("lForeArm", "lShldr", (28, 0, 0)),
    ("lHand", "lForeArm", (24, 0, 0)),
    ("rThigh", "hip", (-9, -3, 0)),
    ("rShin", "rThigh", (0, -42, 0)),
    ("rFoot", "rShin", (0, -42, 0)),
    ("lThigh", "hip", (9, -3, 0)),
    ("lShin", "lThigh", (0, -42, 0)),
    ("lFoot", "lShin", (0, -42, 0)),
]


def write_bvh(path, bones=BONES, frames: int = 48, seed: int = 0, tilt: dict | None = None) -> str:
    """A BVH file of ``bones`` with smooth random joint rotations and a walking root (cm, 30 fps).

    ``tilt`` replaces some offsets (a skeleton whose rest bones point differently).
    """
    tilt = tilt or {}
    kids: dict[str | None, list] = {}
    for name, parent, off in bones:
        kids.setdefault(parent, []).append((name, tilt.get(name, off)))
    lines, order = ["HIERARCHY"], []

    def emit(name, off, depth, root=False):
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if root else 'JOINT'} {name}")
        lines.append(pad + "{")
        lines.append(f"{pad}  OFFSET {off[0]} {off[1]} {off[2]}")
        ch = "Xposition Yposition Zposition Zrotation Xrotation Yrotation" if root else "Zrotation Xrotation Yrotation"
        lines.append(f"{pad}  CHANNELS {6 if root else 3} {ch}")
        order.append(name)
        children = kids.get(name, [])
        for c, o in children:
            emit(c, o, depth + 1)
        if not children:
            lines.extend([f"{pad}  End Site", pad + "  {", f"{pad}    OFFSET 0 5 0", pad + "  }"])
        lines.append(pad + "}")

    root_name, _, root_off = bones[0]
    emit(root_name, root_off, 0, root=True)
    rng = np.random.default_rng(seed)
    amp = rng.uniform(-25, 25, size=(len(order), 3))
    phase = rng.uniform(0, 2 * math.pi, size=(len(order), 3))
    t = np.arange(frames) / 30.0
    lines += ["MOTION", f"Frames: {frames}", "Frame Time: 0.0333333"]
    for k in range(frames):
        row = [0.02 * k * 100 * 0.3, 95.0 + 2 * math.sin(6 * t[k]), 30.0 * t[k]]
        rots = amp * np.sin(2 * math.pi * 0.7 * t[k] + phase)
        for i, _ in enumerate(order):
            row += list(rots[i] * (0.3 if i == 0 else 1.0))
        lines.append(" ".join(f"{v:.5f}" for v in row))
    path.write_text("\n".join(lines) + "\n")
    return str(path)


@pytest.fixture
def two_skeletons(tmp_path):
    """Clips of performer ``a`` (the skeleton above) and ``b`` (hands forward, shins back)."""
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    tilt = {"rHand": (-23, 0, 7), "lHand": (23, 0, 7), "rFoot": (0, -41.5, -6), "lFoot": (0, -41.5, -6)}
    clips = []
    for i in range(2):
        clips.append(retarget.mocap_clip(read_bvh(write_bvh(tmp_path / "a" / f"a{i}.bvh", seed=i)), f"a/a{i}.bvh"))
        clips.append(
            retarget.mocap_clip(
                read_bvh(write_bvh(tmp_path / "b" / f"b{i}.bvh", seed=10 + i, tilt=tilt)), f"b/b{i}.bvh"
            )
        )
    return clips


def hip_rel(j: np.ndarray) -> np.ndarray:
    return j - j[..., skeleton.ROOT : skeleton.ROOT + 1, :]


def test_own_skeleton_gives_the_clip_back(two_skeletons):
    motions = retarget.make_motions(two_skeletons, seq_len=32)
    chars = retarget.make_characters(two_skeletons, n_variants=0)
    assert [c.name for c in chars] == ["a", "b"] and all(c.body.rest_kind == "zero pose" for c in chars)
    for m in motions:
        own = chars[0] if m.name.startswith("a/") else chars[1]
        d = retarget.place(m, own)
        # every joint but the nose (sized from the rest pose, not the first frame) exactly as loaded
        np.testing.assert_allclose(
            np.delete(d, skeleton.NOSE, axis=1), np.delete(m.joints, skeleton.NOSE, axis=1), atol=1e-6
        )
        assert np.abs(d[:, skeleton.NOSE] - m.joints[:, skeleton.NOSE]).max() < 5e-3


def test_scaled_copy_equals_the_limb_scaled_motion(two_skeletons):
    clip = two_skeletons[0]
    body = retarget.clip_body(clip)
    m = retarget.make_motions([clip], seq_len=32)[0]
    own = retarget.driven(m, body)
    copy = retarget.driven(m, body.scaled(np.full(8, 1.3), "a x1.3"))
    np.testing.assert_allclose(hip_rel(copy), 1.3 * hip_rel(own), atol=1e-9)
    scaled = retarget.on_character(own, 1.3 * skeleton.limb_lengths(own))
    np.testing.assert_allclose(hip_rel(copy), hip_rel(scaled), atol=1e-9)


def test_another_skeleton_differs_from_the_limb_scaled_motion(two_skeletons):
    chars = retarget.make_characters(two_skeletons, n_variants=0)
    m = retarget.make_motions(two_skeletons, seq_len=32)[0]  # performed by a
    on_b = retarget.place(m, chars[1])
    limb_scaled = retarget.on_character(m.joints, skeleton.limb_lengths(on_b))
    # same limb lengths, other directions: the forearm and shin point where b's rest pose puts them
    np.testing.assert_allclose(skeleton.limb_lengths(limb_scaled), skeleton.limb_lengths(on_b), rtol=1e-9)
    err = np.linalg.norm(hip_rel(on_b) - hip_rel(limb_scaled), axis=-1)  # (T, 15) metres
    assert err[:, [skeleton.R_WRIST, skeleton.L_WRIST, skeleton.R_ANKLE, skeleton.L_ANKLE]].min() > 0.02
    assert err[:, [skeleton.R_SHOULDER, skeleton.L_SHOULDER, skeleton.R_HIP, skeleton.L_HIP]].max() < 1e-6
    v_b, v_l = skeleton.limb_vectors(on_b)[:, 3], skeleton.limb_vectors(limb_scaled)[:, 3]  # right forearm
    cos = (v_b * v_l).sum(-1) / np.linalg.norm(v_b, axis=-1) / np.linalg.norm(v_l, axis=-1)
    expected = math.cos(math.atan2(7, 23))  # b's hand 7 cm forward of its 23 cm forearm, a's straight
    np.testing.assert_allclose(cos, expected, atol=1e-6)


def test_gt_ik_small_but_not_zero_and_deterministic(two_skeletons):
    motions = retarget.make_motions(two_skeletons, seq_len=32)
    chars = retarget.make_characters(two_skeletons, n_variants=1)
    assert chars[2].name == "variant-1 (a)"
    res = retarget.run_retarget(motions, chars)
    gt = res.overall[retarget.GT_IK]
    assert 1e-4 < gt["mpjpe"] < 0.05 and 0 < gt["mse"] < 0.01
    # the b skeleton (other rest directions) is further from a than a's own variant
    pairs = res.pairs[retarget.GT_IK]
    assert pairs[("a", "b")]["mpjpe"] > pairs[("a", "variant-1 (a)")]["mpjpe"]
    again = retarget.run_retarget(
        retarget.make_motions(two_skeletons, seq_len=32), retarget.make_characters(two_skeletons, 1)
    )
    assert again.overall == res.overall and again.pairs == res.pairs


def test_variant_scales_offsets_by_group(two_skeletons):
    body = retarget.clip_body(two_skeletons[0])
    f = np.arange(1.0, 9.0) / 4
    v = body.scaled(f, "v")
    ratio = np.linalg.norm(v.offsets, axis=1) / np.maximum(np.linalg.norm(body.offsets, axis=1), 1e-12)
    by_name = dict(zip(body.names, ratio))
    assert by_name["abdomen"] == pytest.approx(f[4]) and by_name["chest"] == pytest.approx(f[4])  # spine
    assert by_name["rShldr"] == pytest.approx(f[1]) and by_name["rCollar"] == pytest.approx(f[1])  # shoulders
    assert by_name["rForeArm"] == pytest.approx(f[2]) and by_name["rHand"] == pytest.approx(f[3])
    assert by_name["rThigh"] == pytest.approx(f[5]) and by_name["rShin"] == pytest.approx(f[6])
    assert by_name["rFoot"] == pytest.approx(f[7]) and by_name["head"] == pytest.approx(f[0])


def test_real_performers(shared_data):
    clips = retarget.load_test_clips(shared_data / "mocap", max_clips=8)
    chars = retarget.make_characters(clips, n_variants=1)
    kinds = {c.name: c.body.rest_kind for c in chars}
    assert kinds["bandai"] == "built T-pose" and kinds["cmu"] == "zero pose"
    for c in chars[:2]:  # the T-pose: arms out, legs down, facing +Z
        j = c.body.rest_joints()
        assert j[skeleton.L_WRIST, 0] > j[skeleton.L_SHOULDER, 0] + 0.3 and j[skeleton.L_ANKLE, 1] < -0.6
        assert j[skeleton.NOSE, 2] > j[skeleton.NECK, 2]
    motions = retarget.make_motions(clips)
    for m in motions:
        own = next(c for c in chars if m.clip.group in c.performers)
        np.testing.assert_allclose(
            np.delete(retarget.place(m, own), 0, axis=1), np.delete(m.joints, 0, axis=1), atol=1e-5
        )
    # Bandai motion on the CMU skeleton: not the limb-scaled motion, and the IK fit is close but not exact
    m = next(m for m in motions if m.name.startswith("bandai"))
    b = next(c for c in chars if c.name == "cmu")
    on_b = retarget.place(m, b)
    err = np.linalg.norm(hip_rel(on_b) - hip_rel(retarget.on_character(m.joints, skeleton.limb_lengths(on_b))), axis=-1)
    assert err.mean() > 0.01
    ik = retarget.ik_onto(m.joints[None], b, on_b[None])
    e = tevaluate.retarget_errors(ik, on_b[None], np.array([skeleton.height(on_b)]))
    assert 1e-3 < e["mpjpe"] < 0.05


def test_rig_of_a_body_is_in_its_t_pose(two_skeletons):
    body = retarget.clip_body(two_skeletons[1])
    rig = bodies.rig_for(body)
    np.testing.assert_allclose(hip_rel(rig.canonical_rest_joints()), hip_rel(body.rest_joints()), atol=1e-9)
