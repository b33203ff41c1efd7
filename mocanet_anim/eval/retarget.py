"""Retargeting suite (paper Table 2 protocol) on the test split of the shared mocap.

Characters are distinct bodies. With the mocap files at hand (the usual case) each is a BVH
skeleton (:mod:`mocanet_anim.eval.bodies`): the real performers of the test split, one character
per distinct skeleton (performers whose files share one skeleton, such as every CMU subject of the
cgspeed conversion, or Bandai Namco's two datasets, are one character), plus limb-scaled variants
of them (one global and 8 group factors applied to the performer's rest offsets, like the stylised
bodies of Mixamo's characters). Every character also carries its ``(14,)`` rest limb lengths
(:data:`mocanet_anim.skeleton.LIMBS` order, metres).

Motions are one ``T``-frame window per test clip (its middle), canonical world joints
``(T, 15, 3)`` (metres, Y up, at 30 fps). Each motion gets one random yaw, shared by every
character it is put on; the camera is that yaw (no pitch or roll), and the 2D input is the
orthographic projection (keep x, y) of camera-frame joints.

"Motion ``m`` on character ``C``" (:func:`place`) is ``C``'s skeleton driven by the joint
rotations of ``m``'s performer (:func:`mocanet_anim.eval.bodies.drive`), read back as canonical
joints, resampled and placed in the world exactly as the clip's own joints are (same frames, same
facing and origin). For a scaled copy of the performer that equals the clip's joints scaled; for
another skeleton the limbs point where that skeleton's rest pose and the performer's rotations put
them, not where the performer's limbs point. Without BVH data (hand-made clips), a fallback sets
every limb of ``m`` to ``C``'s length with its direction kept (:func:`on_character`). For an
ordered pair ``A -> B``:

* source: motion ``m`` on ``A``, in ``m``'s camera, 2D (and its 3D for the 3D-input rows);
* target (structure only): the next motion of the list on ``B``, in its own camera, 2D;
* ground truth: ``m`` on ``B`` in ``m``'s camera, 3D.

Rows:

* ``3DGT+IK``: the source's ground-truth 3D joints fitted onto ``B`` by the project's analytic IK
  (:func:`mocanet_anim.rigs.solve` on ``B``'s rig in its rest T-pose,
  :func:`mocanet_anim.eval.bodies.rig_for`) and read back as canonical joints
  (:func:`mocanet_anim.rigs.animation_joints`): the conventional pipeline fed perfect 3D, the lower
  bound. It is small, not zero: IK aims the rig's own bones along the source's limb directions,
  while the ground truth turns ``B``'s rest bones by the source's rotations.
* ``VideoPose3D-style lifter + IK``: the source 2D lifted to root-relative 3D by the supervised
  temporal-convolution lifter (:mod:`mocanet_anim.eval.lifter`), then the same IK onto ``B``.
* ``Ours`` (and ablations): the model's ``cross(x_a, x_b, x_a)`` in metres.

Errors are hip-aligned and divided by the target's height (neck + spine + thigh + shin of the
ground truth; :func:`mocanet_anim.train.evaluate.retarget_errors`). The table reports each
unordered pair ``A <-> B`` (both directions pooled, as the paper does) and the overall mean over
pairs.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim.errors import InputError, MocanetError
from mocanet_anim.eval import bodies
from mocanet_anim.train import data as tdata
from mocanet_anim.train import evaluate as tevaluate

if TYPE_CHECKING:
    from mocanet_anim.formats.bvh import BvhData

#: Frame rate and window length of the suite (the model's training defaults).
FPS = 30.0
SEQ_LEN = 64
#: Range of the variants' group and global limb factors.
VARIANT_SCALE = (0.8, 1.25)
#: Method names of the rows computed without a model.
GT_IK = "3DGT+IK"
LIFTER_IK = "VideoPose3D-style lifter + IK"
OURS = "Ours"


@dataclass
class MocapClip(tdata.Clip):
    """A test clip with the BVH file it was loaded from, the loader's record (``Joints3D.meta``) and its skeleton."""

    bvh: BvhData | None = None
    meta: dict = field(default_factory=dict)
    body: bodies.Body | None = None  # set by clip_body


@dataclass
class Character:
    """A body: a name, its ``(14,)`` rest limb lengths in metres, and its skeleton when known.

    ``performers`` lists the real performers the character stands for (empty for a variant).
    """

    name: str
    limbs: np.ndarray
    body: bodies.Body | None = None
    performers: tuple[str, ...] = ()


@dataclass
class Motion:
    """A test window ``(T, 15, 3)`` (world, metres), its clip and its yaw (radians).

    ``clip`` (with BVH data) and ``start`` (the window's first frame in the loaded clip) let the
    motion be put on other skeletons (:func:`place`).
    """

    name: str
    joints: np.ndarray
    yaw: float
    clip: MocapClip | None = None
    start: int = 0


@dataclass
class RetargetResult:
    """Errors per unordered character pair and overall, for each method.

    ``pairs[method][(a, b)] = {"mse": ..., "mpjpe": ...}`` with ``a < b`` in character order;
    ``overall[method]`` is the mean over pairs.
    """

    characters: list[str]
    motions: list[str]
    pairs: dict[str, dict[tuple[str, str], dict[str, float]]] = field(default_factory=dict)
    overall: dict[str, dict[str, float]] = field(default_factory=dict)


def performer(rel: str) -> str:
    """The performer of a mocap file (path relative to the mocap folder).

    CMU: the subject (``cmu-07``); Bandai Namco: the dataset (``bandai-dataset-1``); otherwise the
    split group of :func:`mocanet_anim.train.data.split_group`.
    """
    group = tdata.split_group(rel)
    if group.startswith("bandai-"):
        return "-".join(group.split("-")[:3])
    return group


def load_test_clips(
    data: str | Path,
    split: str | Path | None = None,
    max_clips: int | None = None,
    fps: float = FPS,
    seq_len: int = SEQ_LEN,
) -> list[MocapClip]:
    """The test-split clips of a mocap folder, as canonical joints at ``fps`` (with their BVH data).

    Args:
        data: the mocap folder the split's paths are relative to.
        split: a split file (:func:`mocanet_anim.train.data.read_split`); the built-in one when ``None``.
        max_clips: keep at most this many clips, spread evenly over the sorted test list.

    Raises:
        InputError: the folder or split is missing, or no test clip of ``seq_len`` frames loads.
    """
    root = Path(data)
    if not root.is_dir():
        raise InputError(f"mocap folder '{root}' not found: pass --data with the folder the split refers to")
    table = tdata.read_split(tdata.BUILTIN_SPLIT if split is None else split)
    files = sorted(table["files"].get("test", []))
    if max_clips is not None and 0 < max_clips < len(files):
        files = [files[i] for i in np.linspace(0, len(files) - 1, max_clips).round().astype(int)]
    from mocanet_anim.formats.bvh import read_bvh

    clips = []
    for rel in files:
        path = root / rel
        try:
            clip = mocap_clip(read_bvh(path), rel, fps)
        except MocanetError as exc:
            warnings.warn(f"skipped {path}: {str(exc).splitlines()[0]}", stacklevel=2)
            continue
        if clip.joints.shape[0] >= seq_len:
            clips.append(clip)
    if not clips:
        raise InputError(f"no test clip of the split with {seq_len} frames or more found under '{root}'; check --data")
    return clips


def mocap_clip(bvh: BvhData, rel: str, fps: float = FPS) -> MocapClip:
    """A :class:`MocapClip` of parsed BVH data (canonical joints at ``fps``, as the training data loads)."""
    from mocanet_anim.mocap import load_mocap_bvh

    j = load_mocap_bvh(bvh, fps=fps)
    return MocapClip(
        rel, skeleton.recompute_neck_and_hip(j.joints.astype(np.float64)), performer(rel), bvh=bvh, meta=dict(j.meta)
    )


def _symmetric(limbs: np.ndarray) -> np.ndarray:
    return skeleton.group_scales_to_limb_scales(np.array([limbs[list(g)].mean() for g in skeleton.SCALE_GROUPS]))


def clip_body(clip: MocapClip) -> bodies.Body:
    """The BVH skeleton a clip was performed on (cached on the clip)."""
    assert clip.bvh is not None
    if clip.body is None:
        clip.body = bodies.body_from_bvh(clip.bvh, clip.group)
    return clip.body


def make_characters(clips: Sequence[tdata.Clip], n_variants: int = 2, seed: int = 0) -> list[Character]:
    """The real performers of ``clips`` plus ``n_variants`` limb-scaled variants (deterministic).

    With BVH data (:class:`MocapClip`), performers sharing one skeleton make one character, named
    by the performers' common prefix (``cmu``, ``bandai``); variant ``k`` scales the rest offsets of
    character ``k mod P`` by group factors ~ U(:data:`VARIANT_SCALE`) times a global one. Without
    BVH data, a performer's limbs are the mean over its clips of each clip's mean limb lengths,
    left and right averaged, and variants scale those.
    """
    rng = np.random.default_rng([seed, 11])
    chars: list[Character] = []
    mocap = [c for c in clips if isinstance(c, MocapClip) and c.bvh is not None]
    if clips and len(mocap) == len(clips):
        by: dict[tuple, list[str]] = {}
        first: dict[tuple, bodies.Body] = {}
        for c in mocap:
            b = clip_body(c)
            key = b.fingerprint()
            first.setdefault(key, b)
            if c.group not in by.setdefault(key, []):
                by[key].append(c.group)
        named = sorted((sorted(v), k) for k, v in by.items())
        prefixes = [v[0].split("-")[0] for v, _ in named]
        for (perf, key), prefix in zip(named, prefixes):
            name = prefix if prefixes.count(prefix) == 1 else "+".join(perf)
            body = first[key]
            body = dataclasses.replace(body, name=name)
            chars.append(Character(name, skeleton.limb_lengths(body.rest_joints()), body, tuple(perf)))
        for k in range(n_variants):
            base = chars[k % len(named)]
            f = rng.uniform(*VARIANT_SCALE, size=skeleton.NUM_SCALE_GROUPS) * rng.uniform(*VARIANT_SCALE)
            name = f"variant-{k + 1} ({base.name})"
            assert base.body is not None
            body = base.body.scaled(f, name)
            chars.append(Character(name, skeleton.limb_lengths(body.rest_joints()), body))
        return chars
    by_limbs: dict[str, list[np.ndarray]] = {}
    for clip in clips:
        by_limbs.setdefault(clip.group, []).append(skeleton.limb_lengths(clip.joints).mean(axis=0))
    for name in sorted(by_limbs):
        chars.append(Character(name, _symmetric(np.mean(by_limbs[name], axis=0)), performers=(name,)))
    for k in range(n_variants):
        base = chars[k % len(by_limbs)]
        f = skeleton.group_scales_to_limb_scales(rng.uniform(*VARIANT_SCALE, size=skeleton.NUM_SCALE_GROUPS))
        chars.append(Character(f"variant-{k + 1} ({base.name})", base.limbs * f * rng.uniform(*VARIANT_SCALE)))
    return chars


def make_motions(clips: Sequence[tdata.Clip], seq_len: int = SEQ_LEN, seed: int = 0) -> list[Motion]:
    """One window per clip (its middle ``seq_len`` frames) with one random yaw each (deterministic)."""
    rng = np.random.default_rng([seed, 13])
    out = []
    for c in clips:
        s = (c.joints.shape[0] - seq_len) // 2
        clip = c if isinstance(c, MocapClip) and c.bvh is not None else None
        out.append(Motion(c.name, c.joints[s : s + seq_len], float(rng.uniform(0.0, 2.0 * math.pi)), clip, s))
    return out


def on_character(joints: np.ndarray, limbs: np.ndarray) -> np.ndarray:
    """``(..., 15, 3)`` joints with every limb set to ``limbs`` ``(14,)`` metres (directions kept, root fixed)."""
    cur = skeleton.limb_lengths(joints)
    return skeleton.scale_limbs(joints, np.asarray(limbs) / np.maximum(cur, 1e-9))


def driven(motion: Motion, body: bodies.Body) -> np.ndarray:
    """``(T, 15, 3)`` the motion's window on ``body``, driven by the performer's rotations.

    The frames are the loaded clip's (the same source frames and linear interpolation at
    :data:`FPS` as :func:`mocanet_anim.mocap.load_mocap`), placed in the clip's world frame by the
    loader's own transform (``p' = Ry(-yaw_removed) p + shift``).
    """
    clip = motion.clip
    assert clip is not None and clip.bvh is not None
    meta, T = clip.meta, motion.joints.shape[0]
    src_fps, first = float(meta["source_fps"]), int(meta["dropped_frames"])
    pos_f = (float(meta.get("start_s", 0.0)) * FPS + motion.start + np.arange(T)) * src_fps / FPS
    n = clip.bvh.num_frames - first
    lo = np.clip(np.floor(pos_f + 1e-6).astype(np.int64), 0, n - 1)
    hi = np.minimum(lo + 1, n - 1)
    w = np.clip(pos_f - lo, 0.0, 1.0)
    w[np.abs(w) < 1e-6] = 0.0
    need = np.unique(np.concatenate([lo, hi]))
    src = clip_body(clip)
    pelvis, rot = bodies.source_pose(clip.bvh, src, need + first)
    pos, world = bodies.drive(src, pelvis, rot, body)
    joints = body.canonical(pos, world)
    a, b = np.searchsorted(need, lo), np.searchsorted(need, hi)
    out = joints[a] * (1.0 - w)[:, None, None] + joints[b] * w[:, None, None]
    yaw = math.radians(float(meta["yaw_removed_deg"]))
    c, s = math.cos(-yaw), math.sin(-yaw)
    rot_y = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return np.einsum("ij,tkj->tki", rot_y, out) + np.asarray(meta["shift_m"], dtype=np.float64)


def place(motion: Motion, character: Character) -> np.ndarray:
    """``(T, 15, 3)`` motion ``m`` on character ``C`` (rotation-driven, or the limb-scaled fallback)."""
    if character.body is not None and motion.clip is not None:
        return driven(motion, character.body)
    return on_character(motion.joints, character.limbs)


def yaw_camera(yaw: float) -> np.ndarray:
    """The ``(3, 3)`` camera rotation of a yaw (radians), no pitch or roll."""
    z = np.zeros(1)
    return tdata.yaw_pitch_roll_np(np.array([yaw]), z, z)[0]


class _Placed:
    """Memo of :func:`place` per (motion, character)."""

    def __init__(self, motions: list[Motion]):
        self.motions = motions
        self.memo: dict[tuple[int, str], np.ndarray] = {}

    def __call__(self, i: int, c: Character) -> np.ndarray:
        key = (i, c.name)
        if key not in self.memo:
            self.memo[key] = place(self.motions[i], c)
        return self.memo[key]


def pair_data(
    motions: list[Motion], a: Character, b: Character, placed: _Placed | None = None
) -> tevaluate.RetargetPairs:
    """The ``A -> B`` pairs over all motions (source, target structure, ground truth, heights)."""
    placed = placed or _Placed(motions)
    src3d, tgt3d, gt3d = [], [], []
    for i, m in enumerate(motions):
        R = yaw_camera(m.yaw)
        j = (i + 1) % len(motions)
        src3d.append(placed(i, a) @ R.T)
        gt3d.append(placed(i, b) @ R.T)
        tgt3d.append(placed(j, b) @ yaw_camera(motions[j].yaw).T)
    src3d, tgt3d, gt3d = np.stack(src3d), np.stack(tgt3d), np.stack(gt3d)
    height = np.array([skeleton.height(j) for j in gt3d])
    return tevaluate.RetargetPairs(
        src3d[..., :2].astype(np.float32), tgt3d[..., :2].astype(np.float32), gt3d, src3d, height
    )


def ik_onto(joints3d: np.ndarray, target: Character, gt3d: np.ndarray) -> np.ndarray:
    """3D joints ``(N, T, 15, 3)`` fitted onto ``target`` by the rig IK and read back as canonical joints.

    Each sequence is solved on its own. Without a skeleton (the fallback), each limb is set to the
    ground truth's mean length instead (:func:`mocanet_anim.train.evaluate.ik_copy`).
    """
    if target.body is None:
        return tevaluate.ik_copy(joints3d, gt3d)
    from mocanet_anim.rigs import animation_joints, solve

    rig = _rig(target)
    return np.stack([animation_joints(solve(np.asarray(j, dtype=np.float64), rig, fps=FPS), rig) for j in joints3d])


_RIGS: dict[int, tuple[bodies.Body, object]] = {}


def _rig(c: Character):
    """The IK rig of a character's body (built once per body)."""
    body = c.body
    assert body is not None
    cached = _RIGS.get(id(body))
    if cached is None or cached[0] is not body:
        cached = (body, bodies.rig_for(body))
        _RIGS[id(body)] = cached
    return cached[1]


#: A 2D -> 3D method for the "+IK" rows: ``(N, T, 15, 2)`` camera-frame 2D -> ``(N, T, 15, 3)`` root-relative 3D.
Lift = Callable[[np.ndarray], np.ndarray]


def run_retarget(
    motions: list[Motion],
    characters: list[Character],
    model=None,
    lifter: Lift | None = None,
    models: dict[str, object] | None = None,
) -> RetargetResult:
    """Errors of every row for every pair of characters.

    Args:
        model: the model of the ``Ours`` row (skipped when ``None``).
        lifter: the lifter of the ``VideoPose3D-style lifter + IK`` row (skipped when ``None``).
        models: further models by row name (the ablations), evaluated like ``Ours``.
    """
    if len(characters) < 2:
        raise InputError("the retargeting suite needs at least two characters; add variants or test clips")
    res = RetargetResult([c.name for c in characters], [m.name for m in motions])
    nets = ({OURS: model} if model is not None else {}) | dict(models or {})
    methods = [GT_IK] + ([LIFTER_IK] if lifter is not None else []) + list(nets)
    sums: dict[str, dict[tuple[str, str], list[dict[str, float]]]] = {k: {} for k in methods}
    placed = _Placed(motions)
    lifted = None
    for ia, a in enumerate(characters):
        for ib, b in enumerate(characters):
            if ia == ib:
                continue
            p = pair_data(motions, a, b, placed)
            key = (a.name, b.name) if ia < ib else (b.name, a.name)
            errs = {GT_IK: tevaluate.retarget_errors(ik_onto(p.src3d, b, p.gt3d), p.gt3d, p.height)}
            if lifter is not None:
                lifted = lifter(p.src2d)
                errs[LIFTER_IK] = tevaluate.retarget_errors(ik_onto(lifted, b, p.gt3d), p.gt3d, p.height)
            for name, net in nets.items():
                errs[name] = tevaluate.evaluate_retarget(net, p)
            for k, e in errs.items():
                sums[k].setdefault(key, []).append(e)
    for k in methods:
        res.pairs[k] = {
            key: {m: float(np.mean([e[m] for e in v])) for m in ("mse", "mpjpe")} for key, v in sums[k].items()
        }
        res.overall[k] = {m: float(np.mean([e[m] for e in res.pairs[k].values()])) for m in ("mse", "mpjpe")}
    return res
