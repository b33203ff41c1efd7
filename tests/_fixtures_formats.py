"""Fixtures for the format tests: small synthetic animations built at test time."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from _usd_stages import clip, make_clip, make_shot, shot  # noqa: F401  (the USD authoring tests' stages)
from scipy.spatial.transform import Rotation

from mocanet_anim.formats import usd
from mocanet_anim.formats._math import character_height, world_matrices
from mocanet_anim.types import Animation

#: A small humanoid-like tree (names with a namespace, as Mixamo's), offsets in metres (Y up,
#: facing +Z, X to the character's left).
NAMES = (
    "rig:Hips",
    "rig:Spine",
    "rig:Head",
    "rig:HeadTop_End",
    "rig:LeftArm",
    "rig:LeftForeArm",
    "rig:LeftHand",
    "rig:RightArm",
    "rig:RightForeArm",
    "rig:RightHand",
    "rig:LeftUpLeg",
    "rig:LeftLeg",
    "rig:LeftFoot",
    "rig:RightUpLeg",
    "rig:RightLeg",
    "rig:RightFoot",
)
PARENTS = (-1, 0, 1, 2, 1, 4, 5, 1, 7, 8, 0, 10, 11, 0, 13, 14)
OFFSETS = (
    (0, 0.95, 0),
    (0, 0.45, 0),
    (0, 0.15, 0.02),
    (0, 0.18, 0),
    (0.18, 0.02, 0),
    (0.28, 0, 0),
    (0.25, 0, 0),
    (-0.18, 0.02, 0),
    (-0.28, 0, 0),
    (-0.25, 0, 0),
    (0.1, -0.05, 0),
    (0, -0.42, 0),
    (0, -0.42, 0),
    (-0.1, -0.05, 0),
    (0, -0.42, 0),
    (0, -0.42, 0),
)


def synthetic_animation(frames: int = 24, fps: float = 30.0, seed: int = 0, rest_spin: float = 0.3) -> Animation:
    """A smooth random animation on the small tree above.

    Rest rotations are random (so "rest frame != world frame" paths are exercised) but the rest pose
    keeps its offsets, so the figure stands upright with the head above the hips.

    Args:
        frames: number of frames.
        fps: frames per second.
        seed: random seed.
        rest_spin: size (radians) of the random rest rotations.
    """
    rng = np.random.default_rng(seed)
    b = len(NAMES)
    rest_r = Rotation.from_rotvec(rng.normal(0.0, rest_spin, (b, 3)))
    # keep world rest positions equal to the plain offsets: express each offset in the parent's rest frame
    world_rest = [None] * b
    offsets = np.zeros((b, 3))
    for i, p in enumerate(PARENTS):
        world_rest[i] = rest_r[i] if p < 0 else world_rest[p] * rest_r[i]
        offsets[i] = OFFSETS[i] if p < 0 else world_rest[p].inv().apply(OFFSETS[i])
    t = np.arange(frames) / fps
    phase = rng.uniform(0, 2 * np.pi, (1, b, 3))
    amp = rng.uniform(0.1, 0.5, (1, b, 3))
    rotvec = amp * np.sin(2 * np.pi * 0.7 * t[:, None, None] + phase)  # (T, B, 3), smooth
    local = Rotation.from_rotvec(rotvec.reshape(-1, 3)) * Rotation.from_quat(np.tile(rest_r.as_quat(), (frames, 1)))
    rotations = local.as_quat().reshape(frames, b, 4)[..., [3, 0, 1, 2]]
    rest_q = rest_r.as_quat()[:, [3, 0, 1, 2]]
    root = np.stack([0.6 * t, 0.95 + 0.03 * np.sin(4 * t), 0.4 * t], axis=-1)
    return Animation(NAMES, PARENTS, offsets, rest_q, rotations, root, fps, meta={"name": "synthetic"})


@pytest.fixture
def anim() -> Animation:
    """A 24-frame synthetic animation at 30 fps."""
    return synthetic_animation()


def assert_same_animation(got: Animation, want: Animation, rot_tol: float = 1e-5, pos_tol: float = 1e-5) -> None:
    """Same skeleton, frames and fps; local rotations within ``rot_tol`` (up to sign), root within ``pos_tol`` m."""
    assert got.joint_names == want.joint_names
    np.testing.assert_array_equal(got.parents, want.parents)
    assert got.num_frames == want.num_frames
    assert got.fps == pytest.approx(want.fps, rel=1e-9)
    np.testing.assert_allclose(got.rest_translations, want.rest_translations, atol=pos_tol)
    sign = np.sign(np.sum(got.rest_rotations * want.rest_rotations, axis=-1, keepdims=True))
    np.testing.assert_allclose(got.rest_rotations * sign, want.rest_rotations, atol=rot_tol)
    sign = np.sign(np.sum(got.rotations * want.rotations, axis=-1, keepdims=True))
    np.testing.assert_allclose(got.rotations * sign, want.rotations, atol=rot_tol)
    np.testing.assert_allclose(got.root_translation, want.root_translation, atol=pos_tol)


@pytest.fixture
def make_anim():
    """The :func:`synthetic_animation` factory."""
    return synthetic_animation


@pytest.fixture
def same_animation():
    """The :func:`assert_same_animation` check."""
    return assert_same_animation


# --------------------------------------------------------------------------------------------
# Blender checks (used by test_blender.py and test_acceptance.py)


def to_blender(p: np.ndarray) -> np.ndarray:
    """Our Y-up, +Z-forward positions ``(..., 3)`` in Blender's Z-up, -Y-forward frame."""
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def blender_import(bpy, path, fps: float, bvh_scale: float | None = None):
    """Import ``path`` into an empty scene with the importer's defaults; return the armature object."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    ext = path.suffix.lower()
    if ext in (".glb", ".gltf"):
        bpy.context.scene.render.fps = int(round(fps))
        bpy.context.scene.render.fps_base = round(fps) / fps
        bpy.ops.import_scene.gltf(filepath=str(path))
    elif ext in (".usda", ".usdc", ".usdz"):
        bpy.ops.wm.usd_import(filepath=str(path))
    elif ext == ".bvh":
        bpy.ops.import_anim.bvh(filepath=str(path), **({"global_scale": bvh_scale} if bvh_scale else {}))
    else:  # pragma: no cover
        raise ValueError(ext)
    arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    assert len(arms) == 1, [o.name for o in bpy.data.objects]
    return arms[0]


def our_index(anim, imported_names: list[str]) -> list[int]:
    """Our joint index of each imported bone (exact name, USD path element, or BVH's space-free name)."""
    tokens = [t.rsplit("/", 1)[-1] for t in usd.joint_tokens(anim.joint_names, anim.parents)]
    out = []
    for n in imported_names:
        for table in (list(anim.joint_names), [j.replace(" ", "_") for j in anim.joint_names], tokens):
            if n in table:
                out.append(table.index(n))
                break
        else:
            raise AssertionError(f"imported bone {n!r} is not one of ours")
    return out


def sample_armature(bpy, arm) -> tuple[list[str], np.ndarray, np.ndarray, int]:
    """Bone names, world head positions per frame ``(T, B, 3)``, rest heads ``(B, 3)``, frame count."""
    action = arm.animation_data.action
    start, end = (int(round(x)) for x in action.frame_range)
    names = [pb.name for pb in arm.pose.bones]
    mw = np.array(arm.matrix_world)
    rest = np.array([list(b.head_local) for b in arm.data.bones])
    rest = rest @ mw[:3, :3].T + mw[:3, 3]
    out = []
    scene = bpy.context.scene
    for f in range(start, end + 1):
        scene.frame_set(f)
        heads = np.array([list(pb.head) for pb in arm.pose.bones])
        out.append(heads @ mw[:3, :3].T + mw[:3, 3])
    return names, np.array(out), rest, end - start + 1


def blender_round_trip(bpy, anim, path, bvh_scale=None, tol_frac=0.005):
    """Import ``path`` and compare it with ``anim`` as the module docstring says."""
    arm = blender_import(bpy, path, anim.fps, bvh_scale=bvh_scale)
    names, got, rest, frames = sample_armature(bpy, arm)
    assert frames == anim.num_frames
    idx = our_index(anim, names)
    assert sorted(idx) == list(range(anim.num_bones))  # every joint came through
    want = to_blender(world_matrices(anim)[..., :3, 3][:, idx])
    height = character_height(anim)
    err = np.abs(got - want).max()
    assert err <= tol_frac * height, f"{path.name}: max joint error {err:.4g} m > {tol_frac:.1%} of {height:.3f} m"
    # orientation of the rest pose in Blender: head above hips, facing -Y
    want_rest = to_blender(world_matrices(anim, rest=True)[..., :3, 3][idx])
    np.testing.assert_allclose(rest, want_rest, atol=tol_frac * height)
    return names, got, rest


def facing_and_up(anim, rest: np.ndarray, names: list[str], head: str, hips: str, left: str, right: str) -> None:
    """Head above the hips and the character facing -Y, in Blender's frame, for the given joints."""
    idx = our_index(anim, names)
    pos = {anim.joint_names[i]: rest[k] for k, i in enumerate(idx)}
    assert pos[head][2] > pos[hips][2] + 0.2 * character_height(anim)
    to_left = pos[left] - pos[right]
    forward = np.cross(to_left, np.array([0.0, 0.0, 1.0]))
    forward /= np.linalg.norm(forward)
    assert forward @ np.array([0.0, -1.0, 0.0]) > 0.9


@pytest.fixture
def blender_check():
    """The Blender import checks: ``round_trip``, ``facing_and_up``, ``our_index``, ``to_blender``."""
    return SimpleNamespace(
        round_trip=blender_round_trip, facing_and_up=facing_and_up, our_index=our_index, to_blender=to_blender
    )
