"""IK acceptance on real motion capture (CMU and Bandai Namco clips from ``../shared/data``).

BVH -> canonical joints (:func:`mocanet_anim.mocap.load_mocap`) -> IK on a rig -> forward
kinematics of the rig. Clips are trimmed and resampled to 30 fps to keep the run short.
"""

from __future__ import annotations

import numpy as np
import pytest

from _helpers import FLOOR_SINK_TOL, assert_on_the_floor, planted_foot_clearance
from mocanet_anim import skeleton
from mocanet_anim.rigs import animation_joints, forward_kinematics, list_rigs, load_rig, solve_ik
from mocanet_anim.rigs import rotations as rot
from mocanet_anim.rigs.ik import SMOOTH_HI, leg_length

pytestmark = pytest.mark.shared

CLIPS = {
    "cmu_walk": ("mocap/cmu/przestr_motion-capture/07/07_01.bvh", 0.0, 10.0),
    "cmu_salsa": ("mocap/cmu/aclstm/salsa/01.bvh", 2.0, 10.0),
    "bandai1_dance": ("mocap/bandai_namco/dataset-1/data/dataset-1_dance-short_normal_001.bvh", 0.0, 10.0),
    "bandai2_wave": ("mocap/bandai_namco/dataset-2/data/dataset-2_wave-left-hand_normal_001.bvh", 0.0, 10.0),
}
RIGS = ("mixamo", "ue5_mannequin", "smpl")


@pytest.fixture(scope="module")
def clips(shared_data):
    from mocanet_anim.mocap import load_mocap

    out = {}
    for key, (rel, start, end) in CLIPS.items():
        joints = load_mocap(shared_data / rel, fps=30.0, start=start, end=end)
        assert joints.joints.shape[1:] == (15, 3) and 60 <= joints.num_frames <= 400, (key, joints.joints.shape)
        out[key] = joints
    return out


def _angle_deg(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    u, v = rot.normalize(u), rot.normalize(v)
    return np.degrees(np.arccos(np.clip(np.sum(u * v, axis=-1), -1.0, 1.0)))


def _reference(x: np.ndarray, d) -> tuple[np.ndarray, np.ndarray] | None:
    """The input's twist reference of a drive ``(T, 3)`` and the sine of its angle to the aim ``(T,)``."""
    a = x[:, d.aim[1]] - x[:, d.aim[0]]
    if d.plane is not None:
        pa, pb, pc = d.plane
        u1, u2 = x[:, pb] - x[:, pa], x[:, pc] - x[:, pb]
        r = np.cross(u1, u2)
        return r, np.linalg.norm(r, axis=-1) / (np.linalg.norm(u1, axis=-1) * np.linalg.norm(u2, axis=-1))
    if d.twist is not None:
        r = x[:, d.twist[1]] - x[:, d.twist[0]]
        return r, np.linalg.norm(np.cross(rot.normalize(a), rot.normalize(r)), axis=-1)
    return None


def _rotation_step_deg(r: np.ndarray) -> np.ndarray:
    """Angle of the rotation between successive frames of ``(T, 3, 3)`` -> ``(T-1,)`` degrees."""
    rel = np.swapaxes(r[:-1], -1, -2) @ r[1:]
    return np.degrees(np.arccos(np.clip((np.trace(rel, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)))


@pytest.mark.parametrize("rig_name", RIGS)
@pytest.mark.parametrize("clip", list(CLIPS))
def test_ik_on_real_mocap(clips, clip, rig_name):
    joints = clips[clip]
    x = joints.joints.astype(np.float64)
    rig = load_rig(rig_name)
    anim = solve_ik(joints, rig)
    assert anim.fps == pytest.approx(30.0)
    assert np.all(np.isfinite(anim.rotations)) and np.all(np.isfinite(anim.root_translation))
    anim.validate()
    pos, world = forward_kinematics(anim)
    y = rig.joints_from_pose(pos, world)
    assert np.all(np.isfinite(y))

    # every driven bone's direction (its aim joints on the posed rig) against the input's
    errors = np.stack(
        [_angle_deg(y[:, d.aim[1]] - y[:, d.aim[0]], x[:, d.aim[1]] - x[:, d.aim[0]]) for d in rig.drives]
    )
    assert errors.max() <= 2.0, f"{clip}/{rig_name}: worst aim error {errors.max():.3f}°"
    assert np.median(errors) <= 0.5

    # no frame-to-frame jump over 30° that the input limb does not have: the limb's change is its
    # direction's, plus its twist reference's (limb plane normal, hip or shoulder line) where that
    # reference is well defined in both frames
    for d in rig.drives:
        a = x[:, d.aim[1]] - x[:, d.aim[0]]
        limb_change = _angle_deg(a[1:], a[:-1])
        ref = _reference(x, d)
        if ref is not None:
            r, sine = ref
            sure = (sine[1:] >= SMOOTH_HI) & (sine[:-1] >= SMOOTH_HI)
            limb_change = limb_change + np.where(sure, _angle_deg(r[1:], r[:-1]), 0.0)
        for b in d.bones:
            excess = _rotation_step_deg(world[:, b]) - limb_change
            k = int(np.argmax(excess))
            assert excess[k] < 30.0, (
                f"{clip}/{rig_name}: bone {rig.bone_names[b]} turns {excess[k] + limb_change[k]:.1f}° at frame {k} "
                f"while its limb turns {limb_change[k]:.1f}°"
            )

    # the root follows the input's mid-hip, scaled to the rig's legs and raised by one constant
    # that stands the rig on the floor
    scale = anim.meta["scale"]
    assert scale == pytest.approx(leg_length(rig.canonical_rest_joints()) / leg_length(x))
    lift = np.array([0.0, anim.meta["ground_offset"], 0.0])
    np.testing.assert_allclose(y[:, skeleton.MID_HIP] - lift, scale * x[:, skeleton.MID_HIP], atol=1e-9)


def _layout_with_lengths(x: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """The limb directions of ``x`` ``(T, 15, 3)`` laid out with ``lengths`` ``(14,)`` from its mid-hip."""
    out = np.zeros_like(x)
    out[:, skeleton.MID_HIP] = x[:, skeleton.MID_HIP]
    child_limb = {c: k for k, (_, c) in enumerate(skeleton.LIMBS)}
    for j in skeleton.TOPO_ORDER:
        if j == skeleton.MID_HIP:
            continue
        k = child_limb[j]
        p, c = skeleton.LIMBS[k]
        out[:, c] = out[:, p] + lengths[k] * rot.normalize(x[:, c] - x[:, p])
    return out


@pytest.mark.parametrize("clip", list(CLIPS))
def test_canonical_rig_gives_positions_back(clips, clip):
    rig = load_rig("canonical")
    x = clips[clip].joints.astype(np.float64)
    # real directions with the canonical rig's own limb lengths, then another body height
    lengths = skeleton.limb_lengths(rig.canonical_rest_joints())
    target = _layout_with_lengths(x, lengths) * 1.23
    np.testing.assert_allclose(skeleton.height(target), 1.23 * rig.height, rtol=1e-12)
    anim = solve_ik(target, rig, fps=30.0, ground=False)
    assert anim.meta["scale"] == pytest.approx(1 / 1.23)
    back = animation_joints(anim, rig) / anim.meta["scale"]
    err = np.abs(back - target).max()
    assert err < 1e-5, f"{clip}: canonical round trip off by {err:.2e} m"
    # on the floor: the same positions, all raised or lowered by one constant
    shift = animation_joints(solve_ik(target, rig, fps=30.0), rig) / anim.meta["scale"] - back
    np.testing.assert_allclose(shift - [0.0, shift[0, 0, 1], 0.0], 0.0, atol=1e-5)


@pytest.mark.parametrize("rig_name", list_rigs())
def test_a_walk_on_every_rig_stands_on_the_floor(clips, rig_name, tmp_path):
    """The CMU walk on each built-in rig, written and read back: planted feet on the floor ``y = 0``.

    The lowest foot joint of a planted foot sits at its rest height above the floor (median within
    2 cm, never 3 cm under); glTF keeps it (the file as a viewer imports it).
    """
    from mocanet_anim import formats

    joints = clips["cmu_walk"]
    rig = load_rig(rig_name)
    anim = solve_ik(joints, rig)
    formats.write(anim, tmp_path / "walk.glb", rig=rig)
    back = formats.read(tmp_path / "walk.glb")
    clearance = planted_foot_clearance(back, rig)
    np.testing.assert_allclose(clearance, planted_foot_clearance(anim, rig), atol=1e-4)
    if len(rig.feet()[0]) > 1:
        assert_on_the_floor(clearance, f"cmu_walk on {rig_name}")
        return
    # a rig with no joint below the ankle (canonical): its ankle lifts with the walker's heel as
    # much as the walker's own ankle rises over its planted level (scaled to the rig), and never sinks
    from mocanet_anim.motion.feet import detect_contacts

    assert clearance.min() >= -FLOOR_SINK_TOL
    x = joints.joints.astype(np.float64)
    ankles = x[:, [skeleton.R_ANKLE, skeleton.L_ANKLE], 1]
    rise = anim.meta["scale"] * (ankles[detect_contacts(x, 30.0)] - np.percentile(ankles.min(axis=1), 5))
    assert np.median(clearance) <= np.median(rise) + 0.01


def test_a_long_legged_character_file_stands_on_the_floor(clips, tmp_path):
    """A character read from a GLB (Mixamo names with a prefix, bone rolls, A-pose, legs 25% longer,
    rest pose standing on y = 0) under the CMU walk: planted feet on the floor, read back."""
    from _characters import a_posed_rolled

    from mocanet_anim import formats
    from mocanet_anim.characters import resolve_rig

    base = load_rig("mixamo")
    for b, name in enumerate(base.bone_names):
        if name.endswith(("tLeg", "Foot")):  # Left/RightLeg, Left/RightFoot: the knee and ankle offsets
            base.offsets[b] *= 1.25
    base.offsets[0, 1] += 0.25 * 0.85  # the longer legs keep the feet on y = 0
    base._cache.clear()
    formats.write(
        a_posed_rolled(base).to_animation_rest(1), tmp_path / "hero.glb", rig=a_posed_rolled(base), mesh=False
    )
    rig = resolve_rig(tmp_path / "hero.glb")
    assert rig.rest_floor() == 0.0 and rig.rest_ankle_height() == pytest.approx(0.09, abs=1e-4)
    anim = solve_ik(clips["cmu_walk"], rig)
    assert anim.meta["scale"] == pytest.approx(1.25 * 0.85 / leg_length(clips["cmu_walk"].joints), rel=1e-3)
    formats.write(anim, tmp_path / "walk.glb", rig=rig)
    assert_on_the_floor(planted_foot_clearance(formats.read(tmp_path / "walk.glb"), rig), "cmu_walk on a character")
