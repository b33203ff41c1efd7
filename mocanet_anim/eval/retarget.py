"""Retargeting suite (paper Table 2 protocol) on the test split of the shared mocap.

Characters are distinct body proportions, each a ``(14,)`` vector of limb lengths in metres
(:data:`mocanet_anim.skeleton.LIMBS` order): the real performers of the test split (a CMU subject,
a Bandai Namco dataset; the mean limb lengths over their clips) plus limb-scaled variants of them
(one global and 8 group factors, like the stylised bodies of Mixamo's characters).

Motions are one ``T``-frame window per test clip (its middle), canonical world joints
``(T, 15, 3)`` (metres, Y up). Each motion gets one random yaw, shared by every character it is
put on; the camera is that yaw (no pitch or roll), and the 2D input is the orthographic
projection (keep x, y) of camera-frame joints.

"Motion ``m`` on character ``C``" is ``m`` with every limb, in every frame, set to ``C``'s length
and its direction kept (:func:`on_character`): the character's skeleton driven by the motion's
joint rotations. For an ordered pair ``A -> B``:

* source: motion ``m`` on ``A``, in ``m``'s camera, 2D;
* target (structure only): the next motion of the list on ``B``, in its own camera, 2D;
* ground truth: ``m`` on ``B`` in ``m``'s camera, 3D.

Errors are hip-aligned and divided by the target's height
(:func:`mocanet_anim.train.evaluate.retarget_errors`). The table reports each unordered pair
``A <-> B`` (both directions pooled, as the paper does) and the overall mean over pairs.
"""

from __future__ import annotations

import hashlib
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim.errors import InputError, MocanetError
from mocanet_anim.train import data as tdata
from mocanet_anim.train import evaluate as tevaluate

#: Frame rate and window length of the suite (the model's training defaults).
FPS = 30.0
SEQ_LEN = 64
#: Range of the variants' group and global limb factors.
VARIANT_SCALE = (0.8, 1.25)


@dataclass
class Character:
    """A body: a name and its ``(14,)`` limb lengths in metres."""

    name: str
    limbs: np.ndarray


@dataclass
class Motion:
    """A test window ``(T, 15, 3)`` (world, metres), its clip and its yaw (radians)."""

    name: str
    joints: np.ndarray
    yaw: float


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


def load_test_clips(data: str | Path, split: str | Path | None = None, max_clips: int | None = None,
                    fps: float = FPS, seq_len: int = SEQ_LEN) -> list[tdata.Clip]:  # fmt: skip
    """The test-split clips of a mocap folder, as canonical joints at ``fps``.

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
    from mocanet_anim.mocap import load_mocap

    clips = []
    for rel in files:
        path = root / rel
        try:
            j = load_mocap(path, fps=fps)
        except MocanetError as exc:
            warnings.warn(f"skipped {path}: {str(exc).splitlines()[0]}", stacklevel=2)
            continue
        if j.joints.shape[0] >= seq_len:
            clips.append(tdata.Clip(rel, skeleton.recompute_neck_and_hip(j.joints.astype(np.float64)), performer(rel)))
    if not clips:
        raise InputError(f"no test clip of the split with {seq_len} frames or more found under '{root}'; check --data")
    return clips


def make_characters(clips: list[tdata.Clip], n_variants: int = 2, seed: int = 0) -> list[Character]:
    """The real performers of ``clips`` plus ``n_variants`` limb-scaled variants (deterministic).

    A performer's limbs are the mean over its clips of each clip's mean limb lengths, left and
    right averaged. Variant ``k`` scales performer ``k mod P`` by factors ~ U(:data:`VARIANT_SCALE`).
    """
    by: dict[str, list[np.ndarray]] = {}
    for c in clips:
        by.setdefault(c.group, []).append(skeleton.limb_lengths(c.joints).mean(axis=0))
    chars = []
    for name in sorted(by):
        limbs = np.mean(by[name], axis=0)
        sym = skeleton.group_scales_to_limb_scales(np.array([limbs[list(g)].mean() for g in skeleton.SCALE_GROUPS]))
        chars.append(Character(name, sym))
    rng = np.random.default_rng([seed, 11])
    for k in range(n_variants):
        base = chars[k % len(by)]
        f = skeleton.group_scales_to_limb_scales(rng.uniform(*VARIANT_SCALE, size=skeleton.NUM_SCALE_GROUPS))
        chars.append(Character(f"variant-{k + 1} ({base.name})", base.limbs * f * rng.uniform(*VARIANT_SCALE)))
    return chars


def make_motions(clips: list[tdata.Clip], seq_len: int = SEQ_LEN, seed: int = 0) -> list[Motion]:
    """One window per clip (its middle ``seq_len`` frames) with one random yaw each (deterministic)."""
    rng = np.random.default_rng([seed, 13])
    out = []
    for c in clips:
        s = (c.joints.shape[0] - seq_len) // 2
        out.append(Motion(c.name, c.joints[s : s + seq_len], float(rng.uniform(0.0, 2.0 * math.pi))))
    return out


def on_character(joints: np.ndarray, limbs: np.ndarray) -> np.ndarray:
    """``(..., 15, 3)`` joints with every limb set to ``limbs`` ``(14,)`` metres (directions kept, root fixed)."""
    cur = skeleton.limb_lengths(joints)
    return skeleton.scale_limbs(joints, np.asarray(limbs) / np.maximum(cur, 1e-9))


def yaw_camera(yaw: float) -> np.ndarray:
    """The ``(3, 3)`` camera rotation of a yaw (radians), no pitch or roll."""
    z = np.zeros(1)
    return tdata.yaw_pitch_roll_np(np.array([yaw]), z, z)[0]


def pair_data(motions: list[Motion], a: Character, b: Character) -> tevaluate.RetargetPairs:
    """The ``A -> B`` pairs over all motions (source, target structure, ground truth, heights)."""
    src3d, tgt3d, gt3d = [], [], []
    for i, m in enumerate(motions):
        R = yaw_camera(m.yaw)
        other = motions[(i + 1) % len(motions)]
        src3d.append(on_character(m.joints, a.limbs) @ R.T)
        gt3d.append(on_character(m.joints, b.limbs) @ R.T)
        tgt3d.append(on_character(other.joints, b.limbs) @ yaw_camera(other.yaw).T)
    src3d, tgt3d, gt3d = np.stack(src3d), np.stack(tgt3d), np.stack(gt3d)
    height = np.array([skeleton.height(j) for j in gt3d])
    return tevaluate.RetargetPairs(src3d[..., :2].astype(np.float32), tgt3d[..., :2].astype(np.float32), gt3d, src3d, height)


def run_retarget(motions: list[Motion], characters: list[Character], model=None) -> RetargetResult:
    """Errors of ``3DGT+IK`` (and ``Ours`` when a model is given) for every pair of characters."""
    if len(characters) < 2:
        raise InputError("the retargeting suite needs at least two characters; add variants or test clips")
    res = RetargetResult([c.name for c in characters], [m.name for m in motions])
    methods = ["3DGT+IK"] + (["Ours"] if model is not None else [])
    sums: dict[str, dict[tuple[str, str], list[dict[str, float]]]] = {k: {} for k in methods}
    for ia, a in enumerate(characters):
        for ib, b in enumerate(characters):
            if ia == ib:
                continue
            p = pair_data(motions, a, b)
            key = (a.name, b.name) if ia < ib else (b.name, a.name)
            errs = {"3DGT+IK": tevaluate.retarget_errors(tevaluate.ik_copy(p.src3d, p.gt3d), p.gt3d, p.height)}
            if model is not None:
                errs["Ours"] = tevaluate.evaluate_retarget(model, p)
            for k, e in errs.items():
                sums[k].setdefault(key, []).append(e)
    for k in methods:
        res.pairs[k] = {key: {m: float(np.mean([e[m] for e in v])) for m in ("mse", "mpjpe")} for key, v in sums[k].items()}
        res.overall[k] = {m: float(np.mean([e[m] for e in res.pairs[k].values()])) for m in ("mse", "mpjpe")}
    return res


def file_sha256(path: str | Path) -> str:
    """Hex SHA-256 of a file."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()
