"""USD stage fixtures shared by the format tests (``tests/formats/test_usd_author.py``) and the API tests.

A Mixamo-style character asset and a shot stage referencing it, built at test time; the fixtures
are imported by ``tests/formats/conftest.py`` and ``tests/api/conftest.py``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mocanet_anim.types import Animation


def mixamo_animation(frames: int = 12, fps: float = 30.0, seed: int = 0) -> Animation:
    """The built-in ``mixamo`` rig moved by smooth random rotations and a walking root (metres)."""
    from mocanet_anim.rigs import load_rig

    rig = load_rig("mixamo")
    anim = rig.to_animation_rest(frames, fps)
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, frames)[:, None, None]
    axes = rng.normal(0.0, 0.5, (1, anim.num_bones, 3))
    wobble = Rotation.from_rotvec((np.sin(2.0 * np.pi * t) * axes).reshape(-1, 3))
    rest = Rotation.from_quat(np.tile(anim.rest_rotations, (frames, 1))[:, [1, 2, 3, 0]])
    q = (rest * wobble).as_quat()[:, [3, 0, 1, 2]].reshape(frames, anim.num_bones, 4)
    root = anim.root_translation.copy()
    root[:, 2] += np.linspace(0.0, 0.8, frames)
    root[:, 1] += 0.03 * np.sin(4.0 * np.pi * t[:, 0, 0])
    return Animation(
        anim.joint_names,
        anim.parents,
        anim.rest_translations,
        anim.rest_rotations,
        q,
        root,
        fps,
        meta={"rig": "mixamo"},
    )


def build_asset(
    path: Path, *, units: str = "m", up_axis: str = "Y", prefix: str = "mixamorig_", root_joint: str | None = None
) -> Path:
    """Write a character asset: ``/Character`` SkelRoot › ``Skeleton`` (joint paths such as
    ``mixamorig_Hips/mixamorig_Spine``, no animation) and a skinned ``Body`` mesh (one small
    quad per joint, rigidly weighted).

    ``root_joint`` adds a joint of that name above the hips, turned 90° about Y and lifted 0.5 m
    (as exporters that keep an armature node do)."""
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt

    from mocanet_anim.formats._math import trs_matrix, world_matrices
    from mocanet_anim.rigs import load_rig

    rig = load_rig("mixamo")
    rest = rig.to_animation_rest(1)
    k = {"m": 1.0, "cm": 100.0}[units]
    elems = [prefix + n.split(":")[-1] for n in rest.joint_names]
    tokens: list[str] = []
    for i, p in enumerate(rest.parents.tolist()):
        tokens.append(elems[i] if p < 0 else f"{tokens[p]}/{elems[i]}")
    axes = np.eye(4)
    if up_axis == "Z":
        axes[:3, :3] = Rotation.from_euler("x", 90, degrees=True).as_matrix()
    world = world_matrices(rest, rest=True)
    world = axes @ world
    world[:, :3, 3] *= k
    local = trs_matrix(k * rest.rest_translations, rest.rest_rotations)
    local[0] = axes @ local[0]
    if root_joint is not None:
        top = np.eye(4)
        top[:3, :3] = Rotation.from_euler("y", 90, degrees=True).as_matrix()
        top[:3, 3] = (0.0, 0.5 * k, 0.0)
        local[0] = np.linalg.inv(top) @ local[0]  # the hips keep their world rest pose
        tokens = [root_joint] + [f"{root_joint}/{t}" for t in tokens]
        world = np.concatenate((top[None], world))
        local = np.concatenate((top[None], local))
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, up_axis)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0 / k)
    root = UsdSkel.Root.Define(stage, "/Character")
    stage.SetDefaultPrim(root.GetPrim())
    skel = UsdSkel.Skeleton.Define(stage, "/Character/Skeleton")
    skel.CreateJointsAttr(Vt.TokenArray(tokens))
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray.FromNumpy(np.ascontiguousarray(world.transpose(0, 2, 1))))
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray.FromNumpy(np.ascontiguousarray(local.transpose(0, 2, 1))))
    mesh = UsdGeom.Mesh.Define(stage, "/Character/Body")
    quad = np.array([[-1, 0, -1], [1, 0, -1], [1, 0, 1], [-1, 0, 1]], dtype=np.float64) * 0.02 * k
    pts = (world[:, None, :3, 3] + quad[None]).reshape(-1, 3)
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(pts.astype(np.float32)))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray([4] * len(tokens)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray(list(range(4 * len(tokens)))))
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mesh.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))]))
    binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
    binding.CreateSkeletonRel().SetTargets([Sdf.Path("/Character/Skeleton")])
    binding.CreateJointIndicesPrimvar(False, 1).Set(Vt.IntArray(np.repeat(np.arange(len(tokens)), 4).tolist()))
    binding.CreateJointWeightsPrimvar(False, 1).Set(Vt.FloatArray([1.0] * len(pts)))
    binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))
    stage.GetRootLayer().Save()
    return path


def build_shot(folder: Path, *, fps: float = 24.0, units: str = "m", up_axis: str = "Y", root_joint: str | None = None):
    """A shot stage ``shot.usda`` at ``fps`` referencing ``asset.usda`` at ``/World/Hero``.

    Returns:
        ``(stage, asset path)``.
    """
    from pxr import Usd, UsdGeom

    asset = build_asset(folder / "asset.usda", units=units, up_axis=up_axis, root_joint=root_joint)
    stage = Usd.Stage.CreateNew(str(folder / "shot.usda"))
    UsdGeom.SetStageUpAxis(stage, up_axis)
    UsdGeom.SetStageMetersPerUnit(stage, {"m": 1.0, "cm": 0.01}[units])
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    hero = stage.DefinePrim("/World/Hero")
    hero.GetReferences().AddReference("./asset.usda")
    stage.GetRootLayer().Save()
    return stage, asset


@pytest.fixture
def shot(tmp_path):
    """``(stage, asset path)``: a 24 fps shot referencing a Mixamo-style character asset."""
    return build_shot(tmp_path)


@pytest.fixture(scope="session")
def clip() -> Animation:
    """A 12-frame, 30 fps animation on the built-in ``mixamo`` rig."""
    return mixamo_animation()


@pytest.fixture
def make_shot():
    """:func:`build_shot`, for tests that need another shot (other units, axes or folder)."""
    return build_shot


@pytest.fixture
def make_clip():
    """:func:`mixamo_animation`, for tests that need another clip."""
    return mixamo_animation
