"""Training data: mocap folders and pose-track folders turned into batches of 2D windows.

Mocap pipeline, per sample (numpy, vectorised over the batch):
canonical 3D joints (:func:`mocanet_anim.mocap.load_mocap`, metres, Y up, resampled to ``fps``)
-> a random window of T frames -> 3D augmentation (left/right mirror, whole-body scale)
-> a random camera (yaw uniform over the full circle, small pitch and roll; constant over the
window) -> camera-frame 3D ``(B, T, 15, 3)`` -> orthographic 2D (keep x, y) -> limb scaling (one
global and 8 group factors, constant in time, root fixed) for ``x_s``.

Pose tracks (``.npz`` from ``extract``): pixels (y down) are flipped to y up, centred and scaled so
the figure's 2D height (neck + spine + thigh + shin) equals :data:`REFERENCE_HEIGHT` metres,
resampled to ``fps``; only limb scaling is applied (the camera is already in the data).

Batches are a pure function of ``(seed, step, rank)``: resuming a run reproduces them exactly.

Splits: files are grouped (a CMU subject; a Bandai Namco content x style, all its takes; else the
parent folder, i.e. one performer per folder) and whole groups go to ``test``/``val``/``train``.
"""

from __future__ import annotations

import hashlib
import json
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim._fsutil import write_text_atomic
from mocanet_anim.errors import InputError, MocanetError
from mocanet_anim.model.infer import track_to_model_space
from mocanet_anim.timeseries import REFERENCE_HEIGHT, resample  # noqa: F401 - REFERENCE_HEIGHT: re-exported

SPLIT_FORMAT = "mocanet-anim split"
#: The split of the default model's run on the shared mocap (paths relative to the mocap folder).
BUILTIN_SPLIT = Path(__file__).resolve().parents[1] / "data" / "mocap_split.json"


@dataclass
class Clip:
    """One sequence of canonical joints."""

    name: str  # path relative to its data folder (or the file name)
    joints: np.ndarray  # (T, 15, 3) metres, world frame; (T, 15, 2) for pose tracks
    group: str  # subject / performer / take group used by the split


# ------------------------------------------------------------------------------------ loading


def split_group(rel: str) -> str:
    """The split group of a file path relative to its data folder.

    CMU: the subject (``cmu/przestr_motion-capture/07/07_01.bvh`` -> ``cmu-07``; the acLSTM salsa
    clips are subject 60, its martial-arts clips one group). Bandai Namco: dataset + content +
    style, so every take of that content x style stays together. Otherwise: the parent folder.
    """
    parts = Path(rel).parts
    stem = Path(rel).stem
    if "przestr_motion-capture" in parts:
        return "cmu-" + parts[parts.index("przestr_motion-capture") + 1]
    if "aclstm" in parts:
        sub = parts[parts.index("aclstm") + 1]
        return "cmu-60" if sub == "salsa" else f"cmu-{sub}"
    if stem.startswith("dataset-") and stem.count("_") >= 3:
        dataset, content, style, _take = stem.split("_")[:4]
        return f"bandai-{dataset}-{content}-{style}"
    return "/".join(parts[:-1]) or "."


def _corpus(rel: str) -> str:
    """The top-level folder when files sit below a group folder (``corpus/.../group/file``), else ``.``."""
    parts = Path(rel).parts
    return parts[0] if len(parts) > 2 else "."


def make_split(frames: dict[str, int], val_fraction: float, test_fraction: float) -> dict:
    """Assign whole groups to test, val and train, per corpus (top-level folder), by frame share.

    Groups are visited in the order of a hash of their name (deterministic, independent of the
    file order); test is filled first, then val. Every corpus keeps at least one training group.

    Args:
        frames: file path (relative to the data folder) -> number of frames at the training fps.

    Returns:
        The split table: ``{"format", "version", "groups": {group: split}, "files": {split: [paths]}}``.
    """
    by_corpus: dict[str, dict[str, int]] = {}
    for rel, n in frames.items():
        by_corpus.setdefault(_corpus(rel), {}).setdefault(split_group(rel), 0)
        by_corpus[_corpus(rel)][split_group(rel)] += n
    assign: dict[str, str] = {}
    for _corpus_name, groups in sorted(by_corpus.items()):
        total = sum(groups.values())
        target = {"test": test_fraction * total, "val": val_fraction * total}
        taken = {"test": 0, "val": 0}
        for g in sorted(groups, key=lambda g: hashlib.sha1(g.encode()).hexdigest()):
            # the held-out split furthest below its share takes the group, if the group does not
            # push it past 1.5 times its share
            fits = [k for k in ("test", "val") if taken[k] < target[k] and taken[k] + groups[g] <= 1.5 * target[k]]
            name = min(fits, key=lambda k: taken[k] / target[k], default="train")
            assign[g] = name
            if name != "train":
                taken[name] += groups[g]
        if all(assign[g] != "train" for g in groups):  # keep at least one training group
            assign[max(groups, key=groups.get)] = "train"
    files: dict[str, list[str]] = {"train": [], "val": [], "test": []}
    for rel in sorted(frames):
        files[assign[split_group(rel)]].append(rel)
    return {"format": SPLIT_FORMAT, "version": 1, "groups": dict(sorted(assign.items())), "files": files}


def write_split(path: str | Path, split: dict) -> Path:
    """Write a split table as JSON, atomically."""
    return write_text_atomic(path, json.dumps(split, indent=1) + "\n")


def read_split(path: str | Path) -> dict:
    """Read a split file written by :func:`write_split`."""
    path = Path(path)
    try:
        split = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"split file '{path}' not found") from None
    except (OSError, ValueError) as exc:
        raise InputError(f"split file '{path}' is not readable JSON ({exc})") from None
    if not isinstance(split, dict) or split.get("format") != SPLIT_FORMAT or not isinstance(split.get("files"), dict):
        raise InputError(f"'{path}' is not a mocanet-anim split file")
    return split


def _skip_reason(path: Path, exc: MocanetError) -> tuple[str, str]:
    """Why a BVH file was skipped: ``("corrupt", ...)`` when it does not read as BVH, else
    ``("unmappable", ...)`` (its skeleton matches no mocap profile); with the error's first line."""
    from mocanet_anim.formats.bvh import read_bvh  # noqa: PLC0415

    msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    msg = msg.removeprefix(f"{path}: ")
    try:
        read_bvh(path)
    except MocanetError:
        return "corrupt", msg
    return "unmappable", msg


def load_mocap_clips(folders: list[str], fps: float, min_frames: int) -> list[Clip]:
    """Load every BVH file under ``folders`` as canonical joints at ``fps``.

    Files that cannot be read or mapped onto the canonical skeleton are skipped with a warning
    naming them; clips shorter than ``min_frames`` are skipped with one summary warning.

    Raises:
        InputError: a folder is missing, or no usable file remains.
    """
    from mocanet_anim.mocap import iter_mocap_files, load_mocap

    clips: list[Clip] = []
    skipped: list[str] = []
    corrupt: list[str] = []  # the file cannot be read as BVH
    unmappable: list[str] = []  # a readable BVH whose skeleton matches no mocap profile
    short: list[str] = []
    n_files = 0
    for folder in folders:
        root = Path(folder)
        if not root.is_dir():
            raise InputError(f"data folder '{root}' not found: check 'data' in the config")
        for path in iter_mocap_files(root):
            n_files += 1
            rel = path.relative_to(root).as_posix()
            try:
                j = load_mocap(path, fps=fps)
            except MocanetError as exc:
                reason = _skip_reason(path, exc)
                (corrupt if reason[0] == "corrupt" else unmappable).append(f"{rel} ({reason[1]})")
                skipped.append(rel)
                warnings.warn(f"skipped {path} ({reason[0]}): {reason[1]}", stacklevel=2)
                continue
            if j.joints.shape[0] < min_frames:
                short.append(rel)
                continue
            joints = skeleton.recompute_neck_and_hip(j.joints.astype(np.float32))
            clips.append(Clip(rel, joints, split_group(rel)))
    if short:
        warnings.warn(
            f"skipped {len(short)} clip(s) shorter than {min_frames} frames at {fps:g} fps: "
            + ", ".join(short[:5])
            + (", ..." if len(short) > 5 else ""),
            stacklevel=2,
        )
    if not clips:
        where = ", ".join(folders) or "(none)"
        if n_files == 0:
            raise InputError(f"no .bvh files found in {where}: point 'data' at a folder of BVH files")
        parts = []
        for what, items in (("corrupt", corrupt), ("unmappable", unmappable)):
            if items:
                parts.append(f"{len(items)} {what}: " + "; ".join(items[:3]) + ("; ..." if len(items) > 3 else ""))
        if short:
            parts.append(f"{len(short)} shorter than {min_frames} frames at {fps:g} fps: " + ", ".join(short[:3]))
        raise InputError(f"none of the {n_files} BVH files in {where} could be used: " + " | ".join(parts))
    return clips


def track_to_metres(keypoints: np.ndarray) -> np.ndarray:
    """Pixels ``(T, 15, 2)`` (y down) -> model units (y up, metres-like, hip of frame 0 at 0).

    The scale makes the track's 2D height (:func:`mocanet_anim.skeleton.height` on 2D, which takes
    the longest observed limbs) equal :data:`REFERENCE_HEIGHT`: the normalisation ``export`` feeds
    the model (:func:`mocanet_anim.model.infer.track_to_model_space`).
    """
    return track_to_model_space(keypoints)[0]


def load_track_clips(folders: list[str], fps: float, min_frames: int) -> list[Clip]:
    """Load every pose-track ``.npz`` under ``folders`` (2D, model units, at ``fps``).

    Unreadable tracks are skipped with a warning naming them.

    Raises:
        InputError: a folder is missing, or no usable track remains.
    """
    from mocanet_anim.types import PoseTrack2D

    clips: list[Clip] = []
    n_files = 0
    for folder in folders:
        root = Path(folder)
        if not root.is_dir():
            raise InputError(f"pose-track folder '{root}' not found: check 'pose_tracks' in the config")
        for path in sorted(root.rglob("*.npz")):
            n_files += 1
            rel = path.relative_to(root).as_posix()
            try:
                track = PoseTrack2D.load(path)
                xy = resample(track_to_metres(track.keypoints), float(track.fps), fps).astype(np.float32)
            except MocanetError as exc:
                warnings.warn(f"skipped {path}: {str(exc).splitlines()[0]}", stacklevel=2)
                continue
            if xy.shape[0] < min_frames:
                warnings.warn(
                    f"skipped {path}: {xy.shape[0]} frames at {fps:g} fps, fewer than {min_frames}", stacklevel=2
                )
                continue
            clips.append(Clip(rel, xy, split_group(rel)))
    if not clips:
        raise InputError(f"no usable pose tracks (.npz) in {', '.join(folders)} ({n_files} files found)")
    return clips


# ------------------------------------------------------------------------------------ sampling


def yaw_pitch_roll_np(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """Camera rotations ``Rz(roll) @ Rx(pitch) @ Ry(yaw)``, ``(B,)`` -> ``(B, 3, 3)`` (numpy twin of
    :func:`mocanet_anim.model.net.yaw_pitch_roll`)."""

    def rot(axis: int, a: np.ndarray) -> np.ndarray:
        c, s = np.cos(a), np.sin(a)
        R = np.zeros(a.shape + (3, 3))
        i, j = [(1, 2), (2, 0), (0, 1)][axis]
        R[..., axis, axis] = 1.0
        R[..., i, i], R[..., i, j], R[..., j, i], R[..., j, j] = c, -s, s, c
        return R

    return rot(2, roll) @ rot(0, pitch) @ rot(1, yaw)


def random_limb_scales(rng: np.random.Generator, n: int, low: float, high: float) -> np.ndarray:
    """``(n, 14)`` limb factors: one global factor times the factor of the limb's group, each ~ U(low, high)."""
    g = rng.uniform(low, high, size=(n, 1))
    groups = rng.uniform(low, high, size=(n, skeleton.NUM_SCALE_GROUPS))
    return skeleton.group_scales_to_limb_scales(groups) * g


def mirror(joints: np.ndarray) -> np.ndarray:
    """Left/right mirror of world joints ``(..., 15, 3)``: x -> -x and left/right joints swapped."""
    out = joints[..., list(skeleton.MIRROR), :].copy()
    out[..., 0] *= -1.0
    return out


class WindowSampler:
    """Random T-frame windows of a list of clips, drawn uniformly over all window starts, or with
    ``by_clip`` uniformly over the clips and then over the clip's starts (a 70-frame take is then
    drawn as often as a 2,000-frame one, not 7 times in 1,937)."""

    def __init__(self, clips: list[Clip], seq_len: int, by_clip: bool = False):
        self.clips = [c for c in clips if c.joints.shape[0] >= seq_len]
        if not self.clips:
            raise InputError(f"no clip has {seq_len} frames or more; lower seq_len or add longer clips")
        self.seq_len = seq_len
        self.by_clip = by_clip
        counts = np.array([c.joints.shape[0] - seq_len + 1 for c in self.clips])
        self.offsets = np.concatenate(([0], np.cumsum(counts)))
        self.num_windows = int(self.offsets[-1])

    def windows(self, rng: np.random.Generator, n: int, speed: tuple[float, float] = (1.0, 1.0)) -> np.ndarray:
        """``(n, T, 15, D)`` float64 windows; with a ``speed`` range, each window is played back at a
        random speed factor (log-uniform; linear resampling in time, limited by the clip's length)."""
        idx = None
        if self.by_clip:  # a clip, then a start in it (drawn first: uniform over windows keeps its old draws)
            ci = rng.integers(0, len(self.clips), size=n)
            counts = self.offsets[ci + 1] - self.offsets[ci]
            idx = self.offsets[ci] + (rng.uniform(size=n) * counts).astype(int)
        if speed[0] == speed[1] == 1.0:
            idx = rng.integers(0, self.num_windows, size=n) if idx is None else idx
            ci = np.searchsorted(self.offsets, idx, side="right") - 1
            starts = idx - self.offsets[ci]
            return np.stack([self.clips[c].joints[s : s + self.seq_len] for c, s in zip(ci, starts)]).astype(np.float64)
        f = np.exp(rng.uniform(np.log(speed[0]), np.log(speed[1]), size=n))
        idx = rng.integers(0, self.num_windows, size=n) if idx is None else idx
        u = rng.uniform(size=n)
        ci = np.searchsorted(self.offsets, idx, side="right") - 1
        out = []
        T = self.seq_len
        for c, fk, uk in zip(ci, f, u):
            joints = self.clips[c].joints
            span = min((T - 1) * fk, joints.shape[0] - 1)  # frames covered by the window
            start = uk * (joints.shape[0] - 1 - span)
            t = start + np.linspace(0.0, span, T)
            i0 = np.clip(np.floor(t).astype(int), 0, joints.shape[0] - 1)
            i1 = np.minimum(i0 + 1, joints.shape[0] - 1)
            w = (t - i0)[:, None, None]
            out.append((1 - w) * joints[i0] + w * joints[i1])
        return np.stack(out).astype(np.float64)


def random_cameras(rng: np.random.Generator, n: int, pitch_deg: float, roll_deg: float) -> np.ndarray:
    """``(n, 3, 3)`` camera rotations: yaw ~ U[0, 2pi), pitch ~ U(+-pitch), roll ~ U(+-roll)."""
    yaw = rng.uniform(0.0, 2.0 * math.pi, size=n)
    pitch = np.radians(rng.uniform(-pitch_deg, pitch_deg, size=n))
    roll = np.radians(rng.uniform(-roll_deg, roll_deg, size=n))
    return yaw_pitch_roll_np(yaw, pitch, roll)


def augment_3d(
    rng: np.random.Generator, joints: np.ndarray, scale: tuple[float, float], mirror_prob: float
) -> np.ndarray:
    """Random mirror and whole-body scale of world windows ``(n, T, 15, 3)``."""
    flip = rng.uniform(size=joints.shape[0]) < mirror_prob
    out = joints.copy()
    if flip.any():
        out[flip] = mirror(joints[flip])
    s = rng.uniform(scale[0], scale[1], size=(joints.shape[0], 1, 1, 1))
    return out * s


def heading(joints: np.ndarray) -> np.ndarray:
    """Mean facing yaw of world windows ``(n, T, 15, 3)`` -> ``(n,)`` radians.

    Forward = (left hip - right hip) x up, averaged over the window in the ground plane; the yaw
    ``h`` is the one for which ``Ry(h)`` takes +Z to it (0 for a body facing +Z).
    """
    lat = joints[..., skeleton.JOINT_NAMES.index("l_hip"), :] - joints[..., skeleton.JOINT_NAMES.index("r_hip"), :]
    fwd = np.stack((-lat[..., 2], np.zeros_like(lat[..., 0]), lat[..., 0]), axis=-1)  # lat x (0, 1, 0)
    f = fwd.mean(axis=1)  # (n, 3)
    return np.arctan2(f[:, 0], f[:, 2])


def perspective(x3d: np.ndarray, dist: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """Pinhole projection of camera-frame windows ``(n, T, 15, 3)`` -> ``(n, T, 15, 2)``, metre-scaled.

    The camera looks down -z from ``dist`` ``(n,)`` metres in front of the window's mean hip, its
    centre moved by ``offset`` ``(n, 2)`` (x, y); image coordinates are scaled by ``dist`` so a point
    at the hips' depth keeps its orthographic size (nearer parts look larger, as in a video).
    """
    root_z = x3d[..., skeleton.ROOT, 2].mean(axis=1)[:, None, None]  # (n, 1, 1)
    depth = np.maximum(dist[:, None, None] - (x3d[..., 2] - root_z), 0.3)  # (n, T, 15) distance along the view axis
    o = offset[:, None, None, :]
    return (x3d[..., :2] + o) * (dist[:, None, None] / depth)[..., None] - o


#: left/right joint pairs swapped by a detector: arms, legs
_ARM_PAIRS = ((2, 5), (3, 6), (4, 7))
_LEG_PAIRS = ((9, 12), (10, 13), (11, 14))


def corrupt_2d(
    rng: np.random.Generator,
    xy: np.ndarray,
    noise_std: float,
    gap_prob: float,
    swap_prob: float,
    swap_frames: int = 8,
    drift_std: float = 0.0,
    drift_frames: float = 2.0,
) -> np.ndarray:
    """Detector-like errors on 2D windows ``(n, k, T, 15, 2)`` (the k twins of a window share them).

    Left/right swaps (arms, legs or both, 1-``swap_frames`` frames), missed detections (1-3 spans
    of 2-12 frames of one joint or of the whole body, linearly interpolated between the frames
    around them, held at the window's ends), then Gaussian noise with a per-window std ~ U(0,
    ``noise_std``) independent per frame, and a slowly varying error (``drift_std`` > 0): per-joint
    white noise smoothed in time by a Gaussian of ``drift_frames`` frames, scaled to a per-window
    std ~ U(0, ``drift_std``). MediaPipe's error on rendered clips is mostly of the second kind
    (frame-to-frame correlation 0.93 at 30 fps; docs/RESULTS_lift.md).
    """
    out = xy.copy()
    n, _, T = xy.shape[:3]
    for i in range(n):
        if swap_prob > 0 and rng.uniform() < swap_prob:
            kind = rng.integers(0, 3)
            pairs = (_ARM_PAIRS, _LEG_PAIRS, _ARM_PAIRS + _LEG_PAIRS)[kind]
            L = int(rng.integers(1, min(swap_frames, T) + 1))
            t0 = int(rng.integers(0, T - L + 1))
            a = [p[0] for p in pairs]
            b = [p[1] for p in pairs]
            seg = out[i, :, t0 : t0 + L].copy()
            out[i, :, t0 : t0 + L, a] = seg[:, :, b].transpose(2, 0, 1, 3)
            out[i, :, t0 : t0 + L, b] = seg[:, :, a].transpose(2, 0, 1, 3)
        if gap_prob > 0 and rng.uniform() < gap_prob:
            for _ in range(int(rng.integers(1, 4))):
                L = int(rng.integers(2, 13))
                t0 = int(rng.integers(0, T - L + 1))
                joints = (
                    list(range(skeleton.NUM_JOINTS))
                    if rng.uniform() < 0.3
                    else [int(rng.integers(0, skeleton.NUM_JOINTS))]
                )
                lo, hi = t0 - 1, t0 + L  # the detected frames around the gap
                t = np.arange(t0, t0 + L)
                for j in joints:
                    if lo < 0 and hi >= T:
                        continue
                    a = out[i, :, lo, j] if lo >= 0 else out[i, :, hi, j]
                    b = out[i, :, hi, j] if hi < T else out[i, :, lo, j]
                    w = ((t - lo) / (hi - lo))[None, :, None]
                    out[i, :, t0 : t0 + L, j] = (1 - w) * a[:, None] + w * b[:, None]
    if noise_std > 0:
        sigma = rng.uniform(0.0, noise_std, size=(n, 1, 1, 1, 1))
        out = out + sigma * rng.standard_normal(out.shape[:1] + (1,) + out.shape[2:])  # the same noise on the twins
    if drift_std > 0:
        from scipy.ndimage import gaussian_filter1d  # noqa: PLC0415

        white = rng.standard_normal(out.shape[:1] + (1,) + out.shape[2:])
        slow = gaussian_filter1d(white, drift_frames, axis=2, mode="reflect")
        slow /= np.sqrt((slow**2).mean(axis=(2, 3, 4), keepdims=True)) + 1e-12
        out = out + rng.uniform(0.0, drift_std, size=(n, 1, 1, 1, 1)) * slow
    return out


def to_camera(joints: np.ndarray, R: np.ndarray) -> np.ndarray:
    """World windows ``(n, T, 15, 3)`` -> camera frame with per-window rotations ``(n, 3, 3)``."""
    return np.einsum("nij,ntkj->ntki", R, joints)


class BatchSource:
    """Batches of 2D windows (``x``, its limb-scaled twin ``x_s``, and the camera-frame 3D when known).

    Args:
        clips: mocap clips (3D) and/or pose-track clips (2D).
        cfg: the training config (``seq_len``, augmentation and view ranges, ``limb_scale``).
        seed: base seed; a batch is a pure function of ``(seed, step, rank)``.
    """

    def __init__(self, clips: list[Clip], cfg, seed: int):
        self.cfg = cfg
        self.seed = seed
        mocap = [c for c in clips if c.joints.shape[-1] == 3]
        tracks = [c for c in clips if c.joints.shape[-1] == 2]
        by_clip = getattr(cfg, "sample_by", "window") == "clip"
        self.mocap = WindowSampler(mocap, cfg.seq_len, by_clip) if mocap else None
        self.tracks = WindowSampler(tracks, cfg.seq_len, by_clip) if tracks else None
        if self.mocap is None and self.tracks is None:
            raise InputError("no training clips")

    def rng(self, step: int, rank: int = 0, stream: int = 0) -> np.random.Generator:
        return np.random.default_rng([self.seed, stream, step, rank])

    def camera_3d(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``(n, T, 15, 3)`` augmented camera-frame mocap windows."""
        return self.camera_3d_view(rng, n)[0]

    def camera_3d_view(self, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Augmented camera-frame mocap windows ``(n, T, 15, 3)`` and their true views ``(n, 3, 3)``.

        The view maps the canonical view (the body facing the camera, +Z, with Y up: the world
        turned by the window's mean heading, :func:`heading`) to the camera frame.
        """
        assert self.mocap is not None
        speed = tuple(getattr(self.cfg, "speed", (1.0, 1.0)))
        joints = augment_3d(rng, self.mocap.windows(rng, n, speed), tuple(self.cfg.aug_scale), self.cfg.mirror_prob)
        R_cam = random_cameras(rng, n, self.cfg.pitch_deg, self.cfg.roll_deg)
        h = heading(joints)
        R_view = R_cam @ yaw_pitch_roll_np(h, np.zeros_like(h), np.zeros_like(h))
        return to_camera(joints, R_cam), R_view

    def batch(self, step: int, n: int, rank: int = 0, stream: int = 0) -> dict[str, np.ndarray]:
        """One batch: ``x2d``, ``x2d_s`` ``(n, T, 15, 2)``; for its first ``n_mocap`` samples (mocap) the
        camera-frame 3D ``x3d``, ``x3d_s`` ``(n_mocap, T, 15, 3)`` and the true view ``R_view`` ``(n_mocap, 3, 3)``.

        Mocap and pose-track windows are mixed in proportion to their window counts.
        """
        rng = self.rng(step, rank, stream)
        n_mocap = n
        if self.mocap is not None and self.tracks is not None:
            share = self.mocap.num_windows / (self.mocap.num_windows + self.tracks.num_windows)
            n_mocap = int(rng.binomial(n, share))
        elif self.mocap is None:
            n_mocap = 0
        parts, x3d = [], np.zeros((0, self.cfg.seq_len, skeleton.NUM_JOINTS, 3))
        R_view = np.zeros((0, 3, 3))
        if n_mocap:
            x3d, R_view = self.camera_3d_view(rng, n_mocap)
            parts.append(x3d[..., :2])
        if n - n_mocap:
            assert self.tracks is not None
            parts.append(self.tracks.windows(rng, n - n_mocap))
        x2d = np.concatenate(parts)
        scales = random_limb_scales(rng, n, *self.cfg.limb_scale)
        x2d_s = skeleton.scale_limbs(x2d, scales[:, None, :])
        cfg = self.cfg
        if n_mocap and getattr(cfg, "persp_prob", 0.0) > 0:  # pinhole cameras for a share of the mocap windows
            use = rng.uniform(size=n_mocap) < cfg.persp_prob
            dist = rng.uniform(cfg.persp_dist[0], cfg.persp_dist[1], size=n_mocap)
            off = rng.uniform(-cfg.persp_offset, cfg.persp_offset, size=(n_mocap, 2))
            if use.any():
                x2d[:n_mocap][use] = perspective(x3d[use], dist[use], off[use])
                x3d_s_use = skeleton.scale_limbs(x3d[use], scales[:n_mocap][use][:, None, :])
                x2d_s[:n_mocap][use] = perspective(x3d_s_use, dist[use], off[use])
        if n_mocap and (
            getattr(cfg, "noise_std", 0.0) > 0
            or getattr(cfg, "gap_prob", 0.0) > 0
            or getattr(cfg, "swap_prob", 0.0) > 0
            or getattr(cfg, "drift_std", 0.0) > 0
        ):
            pick = np.arange(n_mocap)
            if getattr(cfg, "corrupt_prob", 1.0) < 1.0:
                pick = np.flatnonzero(rng.uniform(size=n_mocap) < cfg.corrupt_prob)
            if pick.size:
                both = corrupt_2d(
                    rng,
                    np.stack((x2d[pick], x2d_s[pick]), axis=1),
                    cfg.noise_std,
                    cfg.gap_prob,
                    cfg.swap_prob,
                    getattr(cfg, "swap_frames", 8),
                    getattr(cfg, "drift_std", 0.0),
                    getattr(cfg, "drift_frames", 2.0),
                )
                x2d[pick], x2d_s[pick] = both[:, 0], both[:, 1]
        x3d_s = skeleton.scale_limbs(x3d, scales[:n_mocap, None, :])  # the 3D of x2d_s (scaling commutes with o)
        return {
            "x2d": x2d.astype(np.float32),
            "x2d_s": x2d_s.astype(np.float32),
            "x3d": x3d.astype(np.float32),
            "x3d_s": x3d_s.astype(np.float32),
            "R_view": R_view.astype(np.float32),
        }

    def stats_sample(self, n: int) -> np.ndarray:
        """``(n, T, 15, 3)`` camera-frame windows for the learning-space statistics.

        Pose tracks have no depth: their x is repeated as depth (the official widening of 2D statistics).
        """
        rng = self.rng(0, 0, stream=99)
        out = []
        n_mocap = n if self.tracks is None else (0 if self.mocap is None else n // 2)
        if n_mocap:
            out.append(self.camera_3d(rng, n_mocap))
        if n - n_mocap:
            assert self.tracks is not None
            xy = self.tracks.windows(rng, n - n_mocap)
            out.append(np.concatenate((xy, xy[..., :1]), axis=-1))
        return np.concatenate(out).astype(np.float32)
