"""The ``export`` pipeline: a 2D pose track -> 3D joints in the world frame -> an animation on a rig.

Each stage is a plain function on numpy arrays, so any of them can be called on its own:

1. :func:`track_to_model_space` -- pose track ``(T, 15, 2)`` pixels (x right, y down) -> model 2D
   ``(T, 15, 2)`` (y up, body height :data:`REFERENCE_HEIGHT`, the root of frame 0 at the origin).
2. :func:`rig_structure_sequence` / :func:`structure_code` -- the target body: the rig's proportions
   drawn into a 2D sequence with the source's motion (or another person's track) and encoded,
   ``(256,)``.
3. :func:`retarget_windows` -- motion and per-frame view from the source, structure from the target:
   ``(T, 15, 3)`` joints in the source camera frame (x image right, y up, z toward the viewer), model
   units. Any length works: the clip is cut into overlapping windows that are decoded in one batch
   and blended back in the learning space (root-relative joints + root velocity).
4. :func:`root_trajectory` -- the root path in the camera frame from the 2D hip track and the
   per-frame body scale (perspective depth from apparent size).
5. :func:`camera_to_world` -- up axis and ground plane recovered, facing turned to +Z, the ground
   at ``y = 0`` (world frame: right-handed, Y up, metres of the model's body, X to the character's
   left).
6. :func:`detect_contacts` -- planted feet found from ankle speed and height (on the unsmoothed
   joints; ``ground`` root motion is applied before, so contacts see the final heights).
7. :func:`smooth_joints` -- Savitzky-Golay smoothing in time; then :func:`lock_feet` holds each
   planted ankle at one point (after smoothing, so it stays exactly still), the knee re-solved with
   two-bone IK and the pelvis lowered where a target is out of reach.
8. :func:`apply_root_motion_joints` -- ``in-place`` removes the horizontal root path last (``full``
   keeps it; ``ground`` was applied at step 6).
9. IK on the rig (:func:`mocanet_anim.rigs.solve_ik`) and a writer (:mod:`mocanet_anim.formats`).

:func:`run_pipeline` chains 1-9 on a :class:`~mocanet_anim.types.PoseTrack2D`; :func:`quality_report`
measures the result (jitter, foot skate in cm, bone-length drift, largest per-frame rotation).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim._viterbi import two_state_path
from mocanet_anim.errors import InputError, ModelError
from mocanet_anim.types import Animation, Joints3D, PoseTrack2D

PathLike = str | os.PathLike[str]

#: 2D body height the model's inputs are normalised to: the value of
#: :data:`mocanet_anim.train.data.REFERENCE_HEIGHT` (kept here so importing the pipeline needs no torch;
#: a test checks that the two agree).
REFERENCE_HEIGHT = 1.37
#: Where the packaged default model lives once it ships.
DEFAULT_MODEL = Path(__file__).resolve().parent / "data" / "mocanet_default.safetensors"
ROOT_MOTION_MODES = ("full", "in-place", "ground")
_ANKLES = (skeleton.R_ANKLE, skeleton.L_ANKLE)
_LEGS = ((skeleton.R_HIP, skeleton.R_KNEE, skeleton.R_ANKLE), (skeleton.L_HIP, skeleton.L_KNEE, skeleton.L_ANKLE))
_PICKLE_MAGIC = (b"PK\x03\x04", b"\x80\x02", b"\x80\x03", b"\x80\x04", b"\x80\x05")

#: ``stage(name, seconds)``: called after each stage of :func:`run_pipeline`.
StageFn = Callable[[str, float], None]


@dataclass(frozen=True)
class PipelineOptions:
    """Settings of :func:`run_pipeline` (defaults are what ``mocanet-anim export`` uses).

    Attributes:
        root_motion: ``full`` (the whole root path), ``in-place`` (horizontal path removed) or
            ``ground`` (horizontal path kept, height set every frame so the lower foot is on the ground).
        foot_lock: detect planted feet and hold them still.
        smooth: Savitzky-Golay window in seconds for the 3D joints (0 turns it off).
        window: frames per model window (a multiple of 8, at least 24).
        overlap: frames shared by neighbouring windows, blended with a cross-fade.
        fov: assumed vertical field of view of the camera in degrees (depth from apparent size).
        contact_speed: an ankle slower than this many body heights per second may be planted.
        contact_height: ... and lower than this many body heights above the ground.
        depth_flips: repair bones whose depth flips sign for a few frames (:func:`fix_depth_flips`).
        pose3d_weight: weight in [0, 1] of the pose estimator's own 3D landmarks, when the track
            has them, in each bone's direction (:func:`blend_pose3d`); 0 uses the model alone.
    """

    root_motion: str = "full"
    foot_lock: bool = True
    smooth: float = 0.2
    window: int = 64
    overlap: int = 32
    fov: float = 55.0
    contact_speed: float = 0.3
    contact_height: float = 0.08
    depth_flips: bool = True
    pose3d_weight: float = 0.5

    def __post_init__(self) -> None:
        if not 0.0 <= self.pose3d_weight <= 1.0:
            raise InputError(f"--pose3d-weight must be between 0 and 1, got {self.pose3d_weight}")
        if self.root_motion not in ROOT_MOTION_MODES:
            raise InputError(f"--root-motion must be one of {', '.join(ROOT_MOTION_MODES)}, got {self.root_motion!r}")
        if self.window < 24 or self.window % 8:
            raise InputError(f"window must be a multiple of 8 of at least 24 frames, got {self.window}")
        if not 0 <= self.overlap < self.window:
            raise InputError(f"overlap must be between 0 and the window length - 1, got {self.overlap}")
        if self.smooth < 0:
            raise InputError(f"--smooth must be a non-negative number of seconds, got {self.smooth}")


@dataclass
class PipelineResult:
    """Everything :func:`run_pipeline` produced.

    Attributes:
        joints: final world-frame joints ``(T, 15, 3)`` in the model's units (before IK scaling).
        camera_joints: ``(T, 15, 3)`` camera-frame joints straight from the model (root path added).
        animation: the IK result on the rig (``None`` for the canonical joints output).
        contacts: ``(T, 2)`` bool, right and left foot planted.
        world: facts of the world-frame recovery (tilt, yaw, ground source).
        seconds: wall time per stage.
    """

    joints: np.ndarray
    camera_joints: np.ndarray
    animation: Animation | None
    contacts: np.ndarray
    world: dict[str, Any]
    fps: float
    seconds: dict[str, float] = field(default_factory=dict)


# --------------------------------------------------------------------------------------------
# model file


def load_export_model(path: PathLike | None):
    """Load the model for ``export``: ``path``, or the packaged default when ``path`` is None.

    Pickle-based files (``torch.save`` zip archives, raw pickles) are refused by their first bytes,
    before anything is parsed, and everything else goes through safetensors, which cannot execute
    code.

    Raises:
        ModelError: no default model is installed, or the file is missing, pickle-based or corrupt.
    """
    if path is None:
        if not DEFAULT_MODEL.is_file():
            raise ModelError(
                "no default model is installed in this copy of mocanet-anim: pass --model PATH "
                "(a .safetensors model made by 'mocanet-anim train')"
            )
        path = DEFAULT_MODEL
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"model file '{path}' not found: give the path of a .safetensors model")
    with open(path, "rb") as fh:
        head = fh.read(8)
    if any(head.startswith(m) for m in _PICKLE_MAGIC):
        raise ModelError(
            f"'{path}' is a pickle/torch.save file; mocanet-anim loads only .safetensors models "
            "(pickle can run code), so it was not opened: use a model saved by 'mocanet-anim train'"
        )
    from mocanet_anim.model import load_model  # noqa: PLC0415 - torch is imported only here

    return load_model(path)


# --------------------------------------------------------------------------------------------
# stage 1: pose track -> model 2D


def track_to_model_space(keypoints: np.ndarray) -> tuple[np.ndarray, float]:
    """Pixels ``(T, 15, 2)`` (y down) -> model 2D ``(T, 15, 2)`` (y up, height :data:`REFERENCE_HEIGHT`).

    Same normalisation as the training data (neck and mid-hip recomputed, root of frame 0 at 0).

    Returns:
        The model-space sequence (float32) and the factor ``k`` (model units per pixel).
    """
    xy = np.asarray(keypoints, dtype=np.float64) * np.array([1.0, -1.0])
    if xy.ndim != 3 or xy.shape[1:] != (skeleton.NUM_JOINTS, 2) or xy.shape[0] < 1:
        raise InputError(f"pose track has shape {xy.shape}, expected (T, 15, 2)")
    if not np.all(np.isfinite(xy)):
        raise InputError("pose track has NaN or infinite keypoints; re-extract it")
    xy = skeleton.recompute_neck_and_hip(xy)
    h = skeleton.height(xy)
    if not np.isfinite(h) or h <= 1e-6:
        raise InputError("pose track has no body extent (all joints at one point); check the track")
    k = REFERENCE_HEIGHT / h
    return ((xy - xy[0, skeleton.ROOT]) * k).astype(np.float32), float(k)


# --------------------------------------------------------------------------------------------
# stage 2: target structure


def rig_structure_sequence(source2d: np.ndarray, rest_joints: np.ndarray) -> np.ndarray:
    """The source's 2D motion redrawn with the proportions of a rig.

    Each limb group of the source (its longest 2D extent, as the training code measures it) is
    scaled to the rig's rest length, both relative to the body height, and the result is brought
    back to :data:`REFERENCE_HEIGHT`.

    Args:
        source2d: ``(T, 15, 2)`` model 2D.
        rest_joints: ``(15, 3)`` the rig's canonical rest joints, metres.

    Returns:
        ``(T, 15, 2)`` float32.
    """
    src = np.asarray(source2d, dtype=np.float64)
    rig_g = skeleton.group_lengths(np.asarray(rest_joints, dtype=np.float64)[None])
    rig_g = rig_g / max(skeleton.height(np.asarray(rest_joints)[None]), 1e-9)
    src_g = skeleton.group_lengths(src) / max(skeleton.height(src), 1e-9)
    factors = np.where(src_g > 1e-6, rig_g / np.maximum(src_g, 1e-6), 1.0)
    out = skeleton.scale_limbs(src, skeleton.group_scales_to_limb_scales(np.clip(factors, 0.5, 2.0)))
    out = skeleton.recompute_neck_and_hip(out)
    out = (out - out[0, skeleton.ROOT]) * (REFERENCE_HEIGHT / max(skeleton.height(out), 1e-9))
    return out.astype(np.float32)


def _window_layout(T: int, window: int, overlap: int) -> tuple[int, list[int]]:
    """Window length and start frames covering ``T`` frames (the last window ends at T)."""
    from mocanet_anim.model.infer import MIN_FRAMES  # noqa: PLC0415

    if T < 2:
        raise InputError(f"a clip of {T} frame(s) is too short to animate; give at least 2 frames")
    if T <= window:
        return max(MIN_FRAMES, -(-T // 8) * 8), [0]
    hop = window - overlap
    starts = list(range(0, T - window + 1, hop))
    if starts[-1] != T - window:
        starts.append(T - window)
    return window, starts


def _windows(seq: np.ndarray, W: int, starts: list[int]) -> np.ndarray:
    """``(T, 15, D)`` -> ``(N, W, 15, D)``; a window running past the end repeats the last frame."""
    T = seq.shape[0]
    if T < W:
        seq = np.concatenate((seq, np.repeat(seq[-1:], W - T, axis=0)))
    return np.stack([seq[s : s + W] for s in starts])


def blend_weights(W: int, overlap: int) -> np.ndarray:
    """Cross-fade weights ``(W,)`` of a window: raised-cosine ramps of ``overlap`` frames at both ends."""
    w = np.ones(W)
    if overlap > 0:
        ramp = 0.5 - 0.5 * np.cos(np.pi * (np.arange(overlap) + 0.5) / overlap)
        w[:overlap] = ramp
        w[W - overlap :] = np.minimum(w[W - overlap :], ramp[::-1])
    return np.maximum(w, 1e-3)


class _OneThread:
    """Run torch on one thread: the networks are small, and thread hand-offs cost more than they
    save (with another busy process on the machine, 2 threads made the model stage 50x slower)."""

    def __enter__(self) -> "_OneThread":
        import torch  # noqa: PLC0415

        self._n = torch.get_num_threads()
        torch.set_num_threads(1)
        return self

    def __exit__(self, *exc: object) -> None:
        import torch  # noqa: PLC0415

        torch.set_num_threads(self._n)


def structure_code(model, target2d: np.ndarray, window: int = 64, batch: int = 32):
    """Pooled structure code ``(256,)`` of a target 2D sequence ``(T, 15, 2)``, averaged over windows."""
    import torch  # noqa: PLC0415

    W, starts = _window_layout(target2d.shape[0], window, window // 2)
    wins = _windows(np.asarray(target2d, dtype=np.float32), W, starts)
    codes = []
    with torch.no_grad(), _OneThread():
        for i in range(0, len(wins), batch):
            x = model.joints_to_input(torch.from_numpy(wins[i : i + batch]))
            codes.append(model.encode_structure(x)[0])
    return torch.cat(codes).mean(dim=0)


def at_model_rate(seq: np.ndarray, fps: float, model_fps: float) -> np.ndarray:
    """``(T, ...)`` resampled in time (linearly) to the rate the model was trained at.

    The model learned motion at ``model_fps``: a 5 fps clip fed as it is looks six times too fast.
    """
    if abs(fps - model_fps) < 1e-6:
        return seq
    from mocanet_anim.train.data import resample  # noqa: PLC0415

    return resample(seq, fps, model_fps)


def from_model_rate(seq: np.ndarray, model_fps: float, fps: float, frames: int) -> np.ndarray:
    """The inverse of :func:`at_model_rate`: ``frames`` samples at ``fps`` (linear interpolation)."""
    if abs(fps - model_fps) < 1e-6:
        return seq[:frames]
    t = np.arange(frames) / fps * model_fps  # positions on the model-rate grid
    i0 = np.clip(np.floor(t).astype(int), 0, seq.shape[0] - 1)
    i1 = np.minimum(i0 + 1, seq.shape[0] - 1)
    w = np.clip(t - i0, 0.0, 1.0).reshape((-1,) + (1,) * (seq.ndim - 1))
    return (1 - w) * seq[i0] + w * seq[i1]


def retarget_windows(model, source2d: np.ndarray, s_target, window: int = 64, overlap: int = 32,
                     batch: int = 16) -> np.ndarray:  # fmt: skip
    """``cross3d(src, tgt, src)`` over a clip of any length, in overlapping windows.

    Every window is decoded with the source's motion and per-frame view and the target structure
    ``s_target``; the learning-space slots (root-relative joints and root velocity) of the windows
    are blended with :func:`blend_weights` and the root path is integrated once at the end.

    Args:
        model: a :class:`~mocanet_anim.model.MoCaNet`.
        source2d: ``(T, 15, 2)`` model 2D (y up).
        s_target: ``(256,)`` torch structure code.
        window: window length (multiple of 8, >= 24). overlap: frames shared by neighbours.

    Returns:
        ``(T, 15, 3)`` float64 camera-frame joints, model units; the root starts at the source's
        frame-0 root (depth 0).
    """
    import torch  # noqa: PLC0415

    from mocanet_anim.model import space  # noqa: PLC0415

    src = np.asarray(source2d, dtype=np.float32)
    T = src.shape[0]
    W, starts = _window_layout(T, window, overlap)
    wins = _windows(src, W, starts)
    w = blend_weights(W, overlap if len(starts) > 1 else 0)
    acc = np.zeros((T, skeleton.NUM_JOINTS, 3))
    wsum = np.zeros(T)
    model.eval()
    with torch.no_grad(), _OneThread():
        for i in range(0, len(wins), batch):
            xa = model.joints_to_input(torch.from_numpy(wins[i : i + batch]))  # (B, 30, W)
            m = model.encode_motion(xa)
            X = model.decode(m, s_target[None].expand(xa.shape[0], -1))
            X = model.rotate(X, model.view_matrices(model.encode_view(xa)))  # (B, 45, W)
            slots = space.denormalize(space.from_channels(X, 3), model.mean, model.std).double().numpy()
            for b, s in enumerate(starts[i : i + batch]):
                n = min(W, T - s)
                sl = slots[b, :n]  # (n, 15, 3)
                ww = w[:n].copy()
                if s > 0:
                    ww[0] = 1e-6  # a window's first velocity has no previous frame: trust its neighbour
                acc[s : s + n] += sl * ww[:, None, None]
                wsum[s : s + n] += ww
    slots = acc / wsum[:, None, None]
    vel = slots[:, space.VELOCITY_SLOT].copy()
    vel[0] = 0.0
    root = np.cumsum(vel, axis=0)
    root[:, :2] += src[0, skeleton.ROOT]
    rel = slots[:, : space.VELOCITY_SLOT] + root[:, None]
    out = np.concatenate((rel[:, : skeleton.ROOT], root[:, None], rel[:, skeleton.ROOT :]), axis=1)
    if not np.all(np.isfinite(out)):
        raise ModelError("the model produced NaN or infinite joints; the model file is damaged or untrained")
    return out


# --------------------------------------------------------------------------------------------
# stage 4-5: root path and world frame


def _moving_average(x: np.ndarray, n: int) -> np.ndarray:
    """Centred moving average of ``(T, ...)`` over ``n`` frames (edges use the frames available)."""
    if n <= 1 or x.shape[0] < 2:
        return np.asarray(x, dtype=np.float64).copy()
    x = np.asarray(x, dtype=np.float64)
    c = np.concatenate((np.zeros((1,) + x.shape[1:]), np.cumsum(x, axis=0)))
    T = x.shape[0]
    lo = np.clip(np.arange(T) - n // 2, 0, T)
    hi = np.clip(np.arange(T) + n // 2 + 1, 0, T)
    return (c[hi] - c[lo]) / (hi - lo).reshape((-1,) + (1,) * (x.ndim - 1))


def fix_depth_flips(joints: np.ndarray, flip_cost: float = 0.15) -> np.ndarray:
    """Repair bones whose depth flips sign for a few frames, keeping the 2D projection exactly.

    Seen by an orthographic camera, a bone and its mirror image in depth (``z`` negated) project
    to the same 2D, so a lifter can flip between the two from one frame to the next -- a limb
    snapping forward and back. Each bone vector (child minus parent, camera frame) is chosen per
    frame between the model's and its depth mirror by dynamic programming over the whole clip:
    the cost is the angle the bone turns between frames plus ``flip_cost`` radians per frame
    where the mirror is used, so isolated flips are undone while a consistent choice of the
    model stands. Positions are rebuilt from the root; x and y of every joint are unchanged.

    Args:
        joints: ``(T, 15, 3)`` camera-frame joints (x right, y up, z toward the viewer).
        flip_cost: price of using the mirror in one frame, radians of turning.

    Returns:
        ``(T, 15, 3)`` joints.
    """
    J = np.asarray(joints, dtype=np.float64)
    T = J.shape[0]
    if T < 3:
        return J.copy()
    mirror = np.array([1.0, 1.0, -1.0])
    out = _bone_vectors(J)
    for child in range(skeleton.NUM_JOINTS):
        parent = skeleton.PARENTS[child]
        if parent < 0:
            continue
        d = out[:, child]  # (T, 3)
        cand = np.stack((d, d * mirror), axis=1)  # (T, 2, 3): state 0 = the model's, 1 = mirrored
        unit = cand / np.maximum(np.linalg.norm(cand, axis=-1, keepdims=True), 1e-9)
        # turning angle between every pair of states of consecutive frames: (T-1, 2, 2)
        turn = np.arccos(np.clip(np.einsum("tik,tjk->tij", unit[:-1], unit[1:]), -1.0, 1.0))
        state = two_state_path(turn, np.array([0.0, flip_cost]))
        out[:, child] = cand[np.arange(T), state]
    return _from_bone_vectors(J[:, skeleton.ROOT], out)


def _bone_vectors(joints: np.ndarray) -> np.ndarray:
    """``(T, 15, 3)`` child minus parent per joint (zero for the root)."""
    J = np.asarray(joints, dtype=np.float64)
    out = np.zeros_like(J)
    for child, parent in enumerate(skeleton.PARENTS):
        if parent >= 0:
            out[:, child] = J[:, child] - J[:, parent]
    return out


def _from_bone_vectors(root: np.ndarray, bones: np.ndarray) -> np.ndarray:
    """Joint positions rebuilt from the root's ``(T, 3)`` and the bone vectors of :func:`_bone_vectors`."""
    pos = np.empty_like(bones)
    pos[:, skeleton.ROOT] = root
    done = {skeleton.ROOT}
    while len(done) < skeleton.NUM_JOINTS:  # in the canonical order a parent may follow its child
        for child, parent in enumerate(skeleton.PARENTS):
            if child not in done and parent in done:
                pos[:, child] = pos[:, parent] + bones[:, child]
                done.add(child)
    return pos


#: estimator landmarks (x right, y down, z away from the camera) -> camera frame (y up, z toward)
_LANDMARK_TO_CAMERA = np.array([1.0, -1.0, -1.0])


def blend_pose3d(joints: np.ndarray, landmarks: np.ndarray, weight: float = 0.5) -> np.ndarray:
    """Blend each bone's direction with that of the pose estimator's own 3D landmarks.

    The model and MediaPipe's world landmarks err differently (the model is trained without 3D
    labels and is weakest in depth; MediaPipe's 3D comes from a single frame), so their average
    direction is closer to the truth than either: on rendered test-split clips, exported MPJPE
    0.099 (model alone) and 0.092 (MediaPipe's landmarks alone) against 0.088 blended
    (``benchmarks/bench_export.py --accuracy``, docs/method.md §8). Per bone and frame the unit directions are mixed
    ``(1 - weight) * model + weight * landmarks`` and renormalised; bone lengths are the model's
    (so the target body's proportions stay) and positions are rebuilt from the root.

    Args:
        joints: ``(T, 15, 3)`` camera-frame joints (x right, y up, z toward the viewer).
        landmarks: ``(T, 15, 3)`` the track's ``landmarks_3d`` (x right, y down, z away).
        weight: share of the landmarks, 0 (model alone) to 1 (their directions alone).

    Returns:
        ``(T, 15, 3)`` joints.
    """
    J = np.asarray(joints, dtype=np.float64)
    if weight <= 0.0:
        return J.copy()
    d = _bone_vectors(J)
    e = _bone_vectors(np.asarray(landmarks, dtype=np.float64)[: len(J)] * _LANDMARK_TO_CAMERA)
    length = np.linalg.norm(d, axis=-1, keepdims=True)
    de = np.linalg.norm(e, axis=-1, keepdims=True)
    ud = d / np.maximum(length, 1e-9)
    ue = np.where(de > 1e-6, e / np.maximum(de, 1e-9), ud)  # a degenerate landmark bone defers to the model
    mix = (1.0 - weight) * ud + weight * ue
    norm = np.linalg.norm(mix, axis=-1, keepdims=True)
    mix = np.where(norm > 1e-6, mix / np.maximum(norm, 1e-9), ud)  # opposite directions: keep the model's
    return _from_bone_vectors(J[:, skeleton.ROOT], mix * length)


def root_trajectory(keypoints: np.ndarray, image_size: tuple[int, int], joints_cam: np.ndarray, fps: float,
                    fov: float = 55.0) -> np.ndarray:  # fmt: skip
    """The root path ``(T, 3)`` in the camera frame, model units, from the 2D hip track and body scale.

    The apparent body size ``s_t`` (pixels; max of torso length and shoulder width, averaged over
    half a second) and the 3D body's own size ``L`` give the depth ``d_t = f L / s_t`` (pinhole with
    focal ``f`` from ``fov``); the hip pixel then unprojects to ``x = (u - c_x) d_t / f``, ``y = -(v - c_y) d_t / f``.
    The path is relative to frame 0.

    Args:
        keypoints: ``(T, 15, 2)`` pixels of the pose track.
        image_size: ``(width, height)``.
        joints_cam: ``(T, 15, 3)`` the model's camera-frame joints (for ``L``).
        fps: frame rate. fov: vertical field of view, degrees.
    """
    from mocanet_anim.pose.clean import body_size  # noqa: PLC0415

    kp = skeleton.recompute_neck_and_hip(np.asarray(keypoints, dtype=np.float64))
    size_px = _moving_average(np.maximum(body_size(kp), 1e-3), max(1, int(round(0.5 * fps))))
    L = float(np.median(body_size(np.asarray(joints_cam, dtype=np.float64))))
    w, h = image_size
    f = 0.5 * h / np.tan(np.radians(fov) / 2.0)
    depth = f * L / size_px  # (T,)
    hip = kp[:, skeleton.ROOT]
    x = (hip[:, 0] - 0.5 * w) * depth / f
    y = -(hip[:, 1] - 0.5 * h) * depth / f
    path = np.stack([x, y, -depth], axis=-1)
    return path - path[0]


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12)


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation ``(3, 3)`` taking unit vector ``a`` to unit vector ``b``."""
    from mocanet_anim.rigs.rotations import shortest_arc_matrix  # noqa: PLC0415

    return np.asarray(shortest_arc_matrix(_unit(a), _unit(b)), dtype=np.float64)


def _rot_y(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def estimate_up(joints: np.ndarray) -> tuple[np.ndarray, str]:
    """The world's up direction in the joints' frame, and how it was found.

    The body axis (mid-ankles to neck, its per-frame unit vectors averaged) gives a first estimate.
    When the lower foot's positions over the clip span a plane (the person moves around), the
    plane's normal is used instead, provided it lies within 30 degrees of the body axis.

    Args:
        joints: ``(T, 15, 3)``.

    Returns:
        ``(3,)`` unit vector and ``"ground plane"`` or ``"body axis"``.
    """
    j = np.asarray(joints, dtype=np.float64)
    mid_ankle = 0.5 * (j[:, skeleton.R_ANKLE] + j[:, skeleton.L_ANKLE])
    axis = _unit(_unit(j[:, skeleton.NECK] - mid_ankle).mean(axis=0))
    h = skeleton.height(j)
    # the lower ankle of each frame along the body axis
    a = j[:, list(_ANKLES)]  # (T, 2, 3)
    low = a[np.arange(len(a)), np.argmin(a @ axis, axis=1)]  # (T, 3)
    if len(low) >= 10:
        centred = low - low.mean(axis=0)
        _, sv, vt = np.linalg.svd(centred, full_matrices=False)
        spread = sv / np.sqrt(len(low))
        normal = vt[2] * np.sign(vt[2] @ axis or 1.0)
        if spread[1] > 0.25 * h and spread[2] < 0.2 * spread[1] and normal @ axis > np.cos(np.radians(30)):
            return _unit(normal), "ground plane"
    return axis, "body axis"


def facing_yaw(joints: np.ndarray, frames: int) -> float:
    """Yaw (radians about +Y) that turns the body's mean facing over the first ``frames`` to +Z.

    Facing is ``left x up`` with ``left`` the hip and shoulder lines (right to left), Y-up joints.
    """
    j = np.asarray(joints, dtype=np.float64)[: max(1, frames)]
    left = (j[:, skeleton.L_HIP] - j[:, skeleton.R_HIP]) + (j[:, skeleton.L_SHOULDER] - j[:, skeleton.R_SHOULDER])
    fwd = np.cross(left, np.array([0.0, 1.0, 0.0])).mean(axis=0)
    if np.hypot(fwd[0], fwd[2]) < 1e-9:
        return 0.0
    return float(-np.arctan2(fwd[0], fwd[2]))


def camera_to_world(joints_cam: np.ndarray, fps: float, ankle_height: float = 0.05) -> tuple[np.ndarray, dict[str, Any]]:
    """Camera-frame joints -> world frame: Y up, facing +Z at the start, ground at ``y = 0``.

    Args:
        joints_cam: ``(T, 15, 3)``.
        fps: frame rate (the facing is averaged over the first half second).
        ankle_height: height of a planted ankle above the ground, as a fraction of
            :func:`~mocanet_anim.skeleton.height` (the rig's, so its feet meet the floor).

    Returns:
        ``(T, 15, 3)`` world joints (the root of frame 0 above the origin) and facts about the
        recovery: ``up_source``, ``camera_tilt_deg``, ``yaw_deg``, ``ground_offset``.
    """
    j = np.asarray(joints_cam, dtype=np.float64)
    up, source = estimate_up(j)
    R = _rotation_between(up, np.array([0.0, 1.0, 0.0]))
    jw = j @ R.T
    yaw = facing_yaw(jw, int(round(0.5 * fps)))
    Ry = _rot_y(yaw)
    jw = jw @ Ry.T
    h = skeleton.height(jw)
    lowest = np.min(jw[:, list(_ANKLES), 1], axis=1)  # (T,)
    ground = float(np.percentile(lowest, 5)) - ankle_height * h
    jw[..., 1] -= ground
    jw[..., 0] -= jw[0, skeleton.ROOT, 0]
    jw[..., 2] -= jw[0, skeleton.ROOT, 2]
    info = {
        "up_source": source,
        "camera_tilt_deg": float(np.degrees(np.arccos(np.clip(up @ np.array([0.0, 1.0, 0.0]), -1, 1)))),
        "yaw_deg": float(np.degrees(yaw)),
        "ground_offset": ground,
    }
    return jw, info


# --------------------------------------------------------------------------------------------
# stage 6: contacts and foot locking


def detect_contacts(joints: np.ndarray, fps: float, speed: float = 0.3, height: float = 0.08,
                    min_frames: int = 3) -> np.ndarray:  # fmt: skip
    """Planted feet: ankle slower than ``speed`` and lower than ``height`` (both in body heights).

    Args:
        joints: ``(T, 15, 3)`` world frame, ground at ``y = 0``.
        fps: frame rate.
        speed: body heights per second. height: body heights above the clip's lowest ankle level.
        min_frames: shorter contacts are dropped.

    Returns:
        ``(T, 2)`` bool, right and left ankle.
    """
    j = np.asarray(joints, dtype=np.float64)
    T = j.shape[0]
    h = skeleton.height(j)
    a = _moving_average(j[:, list(_ANKLES)], 3)  # (T, 2, 3)
    v = np.zeros((T, 2))
    if T > 1:
        d = np.linalg.norm(np.diff(a, axis=0), axis=-1) * fps  # (T-1, 2)
        v[1:] = d
        v[0] = d[0]
        v[1:-1] = 0.5 * (d[:-1] + d[1:])
    floor = np.percentile(a[..., 1], 5)
    c = (v < speed * h) & (a[..., 1] - floor < height * h)
    for k in range(2):  # drop short runs
        t = 0
        while t < T:
            if not c[t, k]:
                t += 1
                continue
            s = t
            while t < T and c[t, k]:
                t += 1
            if t - s < min_frames:
                c[s:t, k] = False
    return c


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[start, end)`` of the True runs of a 1D bool array."""
    out = []
    t, T = 0, len(mask)
    while t < T:
        if mask[t]:
            s = t
            while t < T and mask[t]:
                t += 1
            out.append((s, t))
        else:
            t += 1
    return out


def _two_bone(hip: np.ndarray, knee: np.ndarray, ankle: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Re-solve a leg ``(T, 3)`` so the ankle reaches ``target``, keeping both lengths and the knee's plane.

    Returns the new knee and ankle (the ankle stops short of a target out of reach).
    """
    l1 = np.linalg.norm(knee - hip, axis=-1)
    l2 = np.linalg.norm(ankle - knee, axis=-1)
    d_vec = target - hip
    d = np.linalg.norm(d_vec, axis=-1)
    d_c = np.clip(d, np.abs(l1 - l2) + 1e-6, l1 + l2 - 1e-6)
    n = d_vec / np.maximum(d, 1e-12)[:, None]
    pole = (knee - hip) - ((knee - hip) * n).sum(-1, keepdims=True) * n
    bad = np.linalg.norm(pole, axis=-1) < 1e-9
    if bad.any():  # straight leg: bend the knee forward (+Z)
        fwd = np.array([0.0, 0.0, 1.0])
        pole[bad] = fwd - (fwd * n[bad]).sum(-1, keepdims=True) * n[bad]
    pole = _unit(pole)
    a = (l1**2 - l2**2 + d_c**2) / (2 * d_c)
    r = np.sqrt(np.maximum(l1**2 - a**2, 0.0))
    new_knee = hip + a[:, None] * n + r[:, None] * pole
    new_ankle = hip + d_c[:, None] * n
    return new_knee, new_ankle


def lock_feet(joints: np.ndarray, contacts: np.ndarray, fps: float, blend: float = 0.1) -> np.ndarray:
    """Hold each planted ankle at one point for the whole contact, easing in and out.

    In every contact the ankle's target is its mean position during the contact; ``blend`` seconds
    before and after, the target is cross-faded with the free motion. Where a target is out of the
    leg's reach the whole body is lowered just enough (as an animator drops the pelvis), then the
    knees are re-solved (:func:`_two_bone`) so thigh and shin keep their lengths.

    Args:
        joints: ``(T, 15, 3)`` world frame. contacts: ``(T, 2)`` bool (right, left).

    Returns:
        ``(T, 15, 3)`` float64.
    """
    out = np.array(joints, dtype=np.float64, copy=True)
    T = out.shape[0]
    nb = max(1, int(round(blend * fps)))
    goals, masks = [], []
    for k, (_hip_j, _knee_j, ankle_j) in enumerate(_LEGS):
        target = out[:, ankle_j].copy()
        weight = np.zeros(T)
        for s, e in _runs(contacts[:, k]):
            p = out[s:e, ankle_j].mean(axis=0)
            for t in range(max(0, s - nb), min(T, e + nb)):
                if s <= t < e:
                    wt = 1.0
                elif t < s:
                    wt = 1.0 - (s - t) / (nb + 1)
                else:
                    wt = 1.0 - (t - e + 1) / (nb + 1)
                if wt > weight[t]:
                    weight[t] = wt
                    target[t] = p
        goals.append(out[:, ankle_j] + weight[:, None] * (target - out[:, ankle_j]))
        masks.append(weight > 0)
    # lower the body where a goal is out of reach: |goal - (hip - d*Y)| <= reach, smallest d >= 0
    drop = np.zeros(T)
    for (hip_j, knee_j, ankle_j), goal, m in zip(_LEGS, goals, masks):
        reach = (np.linalg.norm(out[:, knee_j] - out[:, hip_j], axis=-1) + np.linalg.norm(out[:, ankle_j] - out[:, knee_j], axis=-1)) * (1 - 1e-4)
        g = goal - out[:, hip_j]  # hip -> goal
        # |g + d Y|^2 = reach^2  ->  d^2 + 2 g_y d + |g|^2 - reach^2 = 0
        c = (g**2).sum(-1) - reach**2
        disc = np.maximum(g[:, 1] ** 2 - c, 0.0)
        d = -g[:, 1] - np.sqrt(disc)  # the root nearer zero when the hip is above the goal
        need = m & (c > 0)
        drop[need] = np.maximum(drop[need], np.maximum(d[need], 0.0))
    out[..., 1] -= drop[:, None]
    for (hip_j, knee_j, ankle_j), goal, m in zip(_LEGS, goals, masks):
        if m.any():
            knee, ankle = _two_bone(out[m, hip_j], out[m, knee_j], out[m, ankle_j], goal[m])
            out[m, knee_j] = knee
            out[m, ankle_j] = ankle
    return out


# --------------------------------------------------------------------------------------------
# stage 7-8: smoothing and root motion


def smooth_joints(joints: np.ndarray, fps: float, window_s: float, keep: np.ndarray | None = None) -> np.ndarray:
    """Savitzky-Golay smoothing (order 2) over ``window_s`` seconds; ``keep`` ``(T, 15)`` frames stay as they are."""
    from mocanet_anim.pose.clean import savgol  # noqa: PLC0415

    j = np.asarray(joints, dtype=np.float64)
    n = int(round(window_s * fps))
    n += 1 - n % 2
    if window_s <= 0 or n < 5:
        return j.copy()
    out = savgol(j, n, 2)
    if keep is not None:
        out[keep] = j[keep]
    return out


def apply_root_motion_joints(joints: np.ndarray, mode: str, ankle_height: float = 0.05) -> np.ndarray:
    """Root motion of world joints ``(T, 15, 3)``.

    ``full`` keeps everything; ``in-place`` removes the root's horizontal path (X, Z) so the body
    stays over the origin; ``ground`` keeps the horizontal path and moves the body vertically so that
    in every frame the lower ankle is ``ankle_height`` body heights above the ground.
    """
    j = np.array(joints, dtype=np.float64, copy=True)
    if mode == "full":
        return j
    if mode == "in-place":
        j[..., 0] -= j[:, skeleton.ROOT : skeleton.ROOT + 1, 0]
        j[..., 2] -= j[:, skeleton.ROOT : skeleton.ROOT + 1, 2]
        return j
    if mode == "ground":
        low = np.min(j[:, list(_ANKLES), 1], axis=1)
        j[..., 1] += (ankle_height * skeleton.height(j) - low)[:, None]
        return j
    raise InputError(f"--root-motion must be one of {', '.join(ROOT_MOTION_MODES)}, got {mode!r}")


def rig_ankle_height(rig) -> float:
    """A planted ankle's height above the floor on ``rig``, as a fraction of its height."""
    pos, _ = rig.rest_world()
    rest = rig.canonical_rest_joints()
    ratio = (min(rest[skeleton.R_ANKLE, 1], rest[skeleton.L_ANKLE, 1]) - pos[:, 1].min()) / max(rig.height, 1e-9)
    return float(np.clip(ratio, 0.02, 0.12)) if ratio > 0.005 else 0.05


# --------------------------------------------------------------------------------------------
# the whole chain


def run_pipeline(track: PoseTrack2D, model, rig, options: PipelineOptions | None = None,
                 target: PoseTrack2D | None = None, stage: StageFn | None = None, ik: bool = True) -> PipelineResult:  # fmt: skip
    """Pose track -> world joints -> animation on ``rig``.

    Args:
        track: the source's pose track (pixels).
        model: a loaded :class:`~mocanet_anim.model.MoCaNet`.
        rig: a :class:`~mocanet_anim.rigs.Rig`; its proportions are the target structure unless
            ``target`` is given.
        options: see :class:`PipelineOptions`.
        target: another person's pose track whose body is used instead of the rig's proportions.
        stage: called with (stage name, seconds) after each stage.
        ik: run IK on the rig (off: ``animation`` is None; for the 3D-joints output).

    Returns:
        A :class:`PipelineResult`.
    """
    from mocanet_anim.rigs import solve_ik  # noqa: PLC0415

    opts = options or PipelineOptions()
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()

    def done(name: str) -> None:
        nonlocal t0
        now = time.perf_counter()
        seconds[name] = seconds.get(name, 0.0) + now - t0
        t0 = now
        if stage is not None:
            stage(name, seconds[name])

    fps = float(track.fps)
    src2d, _ = track_to_model_space(track.keypoints)
    if target is not None:
        tgt2d, _ = track_to_model_space(target.keypoints)
    else:
        tgt2d = rig_structure_sequence(src2d, rig.canonical_rest_joints())
    model_fps = float(getattr(model, "fps", 30.0))
    s_tgt = structure_code(model, at_model_rate(tgt2d, target.fps if target is not None else fps, model_fps), opts.window)
    cam = retarget_windows(model, at_model_rate(src2d, fps, model_fps), s_tgt, opts.window, opts.overlap)
    cam = from_model_rate(cam, model_fps, fps, src2d.shape[0])
    pose3d = opts.pose3d_weight if track.landmarks_3d is not None else 0.0
    if pose3d > 0:
        cam = blend_pose3d(cam, track.landmarks_3d, pose3d)
    if opts.depth_flips:
        cam = fix_depth_flips(cam)
    done("model")

    path = root_trajectory(track.keypoints, track.image_size, cam, fps, opts.fov)
    cam = cam - cam[:, skeleton.ROOT : skeleton.ROOT + 1] + (path + cam[0, skeleton.ROOT])[:, None]
    ankle_h = rig_ankle_height(rig)
    world, info = camera_to_world(cam, fps, ankle_h)
    info["pose3d_weight"] = pose3d
    if opts.root_motion == "ground":
        world = apply_root_motion_joints(world, "ground", ankle_h)
    done("world")

    contacts = detect_contacts(world, fps, opts.contact_speed, opts.contact_height)
    smoothed = smooth_joints(world, fps, opts.smooth)
    if opts.foot_lock:
        smoothed = lock_feet(smoothed, contacts, fps)
    if opts.root_motion == "in-place":
        smoothed = apply_root_motion_joints(smoothed, "in-place")
    if not np.all(np.isfinite(smoothed)):
        raise ModelError("the 3D joints came out NaN or infinite; the model file is damaged or untrained")
    done("feet+smooth")

    anim = solve_ik(Joints3D(smoothed.astype(np.float32), fps), rig) if ik else None
    if ik:
        done("ik")
    return PipelineResult(joints=smoothed, camera_joints=cam, animation=anim, contacts=contacts, world=info, fps=fps,
                          seconds=seconds)  # fmt: skip


# --------------------------------------------------------------------------------------------
# quality report


def max_rotation_step(anim: Animation) -> tuple[float, int, str]:
    """Largest rotation of any bone between two frames: (degrees, frame, bone name)."""
    q = np.asarray(anim.rotations, dtype=np.float64)
    if q.shape[0] < 2:
        return 0.0, 0, anim.joint_names[0]
    dots = np.abs(np.sum(q[1:] * q[:-1], axis=-1)) / (np.linalg.norm(q[1:], axis=-1) * np.linalg.norm(q[:-1], axis=-1))
    ang = np.degrees(2 * np.arccos(np.clip(dots, 0.0, 1.0)))  # (T-1, B)
    t, b = np.unravel_index(int(np.argmax(ang)), ang.shape)
    return float(ang[t, b]), int(t + 1), anim.joint_names[b]


def limb_turn_2d(keypoints: np.ndarray) -> np.ndarray:
    """Largest turn of any limb between two frames that the 2D track itself shows, degrees, ``(T-1,)``.

    A limb's 2D vector changes direction when it turns in the image plane, and changes length when
    it turns in depth (foreshortening). Each limb's full length is taken as the 95th percentile of
    its 2D length over the clip; a 2D vector ``u`` of a limb of length ``L`` then has the 3D
    direction ``(u, sqrt(L^2 - |u|^2))`` up to the sign of the depth, and the smallest 3D turn the
    track implies between two frames is the angle between two such directions with the same depth
    sign (a turn in the image plane alone is the 2D angle).
    """
    v = skeleton.limb_vectors(np.asarray(keypoints, dtype=np.float64))  # (T, 14, 2)
    if v.shape[0] < 2:
        return np.zeros(0)
    length2d = np.linalg.norm(v, axis=-1)  # (T, 14)
    full = np.maximum(np.percentile(length2d, 95, axis=0), 1e-9)  # (14,)
    depth = np.sqrt(np.maximum(full**2 - length2d**2, 0.0))
    d3 = np.concatenate((v, depth[..., None]), axis=-1)
    d3 /= np.maximum(np.linalg.norm(d3, axis=-1, keepdims=True), 1e-9)
    ang = np.degrees(np.arccos(np.clip(np.sum(d3[1:] * d3[:-1], axis=-1), -1.0, 1.0)))  # (T-1, 14)
    return ang.max(axis=1)


def rotation_jumps(anim: Animation, keypoints: np.ndarray, limit: float = 30.0) -> list[int]:
    """Frames where a bone turns more than ``limit`` degrees while no limb of the 2D track does.

    "Does" counts turns in depth too, as far as the 2D track shows them (:func:`limb_turn_2d`).
    """
    q = np.asarray(anim.rotations, dtype=np.float64)
    if q.shape[0] < 2:
        return []
    dots = np.abs(np.sum(q[1:] * q[:-1], axis=-1)) / (np.linalg.norm(q[1:], axis=-1) * np.linalg.norm(q[:-1], axis=-1))
    step = np.degrees(2 * np.arccos(np.clip(dots, 0.0, 1.0))).max(axis=1)  # (T-1,)
    turn = limb_turn_2d(keypoints)[: len(step)]
    return [int(t + 1) for t in np.nonzero((step[: len(turn)] > limit) & (turn <= limit))[0]]


def foot_skate_cm(joints_m: np.ndarray, contacts: np.ndarray) -> float:
    """Mean horizontal ankle movement per frame while planted, centimetres (``joints_m`` in metres)."""
    moves = []
    for k, a in enumerate(_ANKLES):
        for s, e in _runs(contacts[:, k]):
            if e - s >= 2:
                d = np.diff(joints_m[s:e, a][:, [0, 2]], axis=0)
                moves.append(np.linalg.norm(d, axis=-1))
    return float(np.mean(np.concatenate(moves)) * 100.0) if moves else 0.0


def quality_report(result: PipelineResult, rig, track: PoseTrack2D) -> dict[str, Any]:
    """Measures of an exported clip, on the rig's joints read from the animation (metres, rig scale).

    Keys: ``frames``, ``fps``, ``detection_coverage`` (share of frames with a person), ``jitter_cm``
    (mean joint acceleration per frame, cm), ``foot_skate_cm``, ``contact_frames``,
    ``bone_length_drift`` (mean and max coefficient of variation of the 14 limb lengths of the 3D
    joints before IK), ``max_rotation_step_deg`` (+ frame and bone), ``rotation_jumps`` (frames
    where a bone turns more than 30 degrees while no 2D limb does), ``upright`` (head above hips
    in every frame), ``nan_free``, ``world`` (up axis / facing recovery).
    """
    from mocanet_anim.rigs import animation_joints  # noqa: PLC0415

    det = track.meta.get("detected")
    coverage = float(np.mean(det)) if det is not None else float(np.mean(track.confidence.max(axis=1) > 0))
    if result.animation is not None:
        rj = animation_joints(result.animation, rig)
    else:
        rj = result.joints
    acc = np.linalg.norm(np.diff(rj, n=2, axis=0), axis=-1) if len(rj) > 2 else np.zeros((1, 15))
    limbs = skeleton.limb_lengths(result.joints)  # (T, 14)
    cv = limbs.std(axis=0) / np.maximum(limbs.mean(axis=0), 1e-9)
    up = rj[:, skeleton.NECK, 1] - rj[:, skeleton.MID_HIP, 1]
    rep: dict[str, Any] = {
        "frames": int(rj.shape[0]),
        "fps": result.fps,
        "detection_coverage": round(coverage, 4),
        "jitter_cm": round(float(acc.mean() * 100.0), 3),
        "foot_skate_cm": round(foot_skate_cm(rj, result.contacts), 3),
        "contact_frames": [int(c) for c in result.contacts.sum(axis=0)],
        "bone_length_drift": {"mean": round(float(cv.mean()), 4), "max": round(float(cv.max()), 4)},
        "upright": bool(np.all(up > 0)),
        "nan_free": bool(np.all(np.isfinite(rj))),
        "world": result.world,
        "stage_seconds": {k: round(v, 4) for k, v in result.seconds.items()},
    }
    if result.animation is not None:
        deg, frame, bone = max_rotation_step(result.animation)
        rep["max_rotation_step_deg"] = {"degrees": round(deg, 2), "frame": frame, "bone": bone}
        rep["rotation_jumps"] = rotation_jumps(result.animation, track.keypoints)
    return rep


def check_written(path: Path, anim: Animation | None) -> dict[str, Any]:
    """Validators' verdicts on a written file: read back, and the glTF / USD validators when installed."""
    verdict: dict[str, Any] = {}
    ext = path.suffix.lower()
    if anim is not None and ext != ".npz":
        from mocanet_anim import formats  # noqa: PLC0415

        try:
            back = formats.read(path)
            verdict["read_back"] = "ok" if back.num_frames == anim.num_frames else f"{back.num_frames} frames"
        except Exception as exc:  # noqa: BLE001 - the verdict reports any failure
            verdict["read_back"] = f"failed: {exc}"
    if ext in (".gltf", ".glb"):
        from mocanet_anim.formats import checks  # noqa: PLC0415

        try:
            rep = checks.validate_gltf(path)
            n_err = int(rep.get("issues", {}).get("numErrors", 0))
            verdict["gltf_validator"] = "ok" if n_err == 0 else f"{n_err} errors"
        except Exception as exc:  # noqa: BLE001
            verdict["gltf_validator"] = f"not run ({exc})"
    elif ext in (".usda", ".usdc", ".usdz"):
        from mocanet_anim.formats import checks  # noqa: PLC0415

        try:
            problems = checks.validate_usd(path)
            verdict["usd_checker"] = "ok" if not problems else "; ".join(problems[:3])
        except Exception as exc:  # noqa: BLE001
            verdict["usd_checker"] = f"not run ({exc})"
    return verdict


# --------------------------------------------------------------------------------------------
# preview


def _view_points(joints: np.ndarray, size: int, axes: tuple[int, int], flip_x: bool = False) -> np.ndarray:
    """Orthographic drawing coordinates ``(T, 15, 2)`` of ``joints`` on a ``size`` square panel."""
    p = np.asarray(joints, dtype=np.float64)[..., list(axes)]
    if flip_x:
        p[..., 0] = -p[..., 0]
    lo, hi = p.reshape(-1, 2).min(axis=0), p.reshape(-1, 2).max(axis=0)
    span = max(float((hi - lo).max()), 1e-6)
    centre = 0.5 * (lo + hi)
    q = (p - centre) / span * (0.85 * size)
    return np.stack([0.5 * size + q[..., 0], 0.5 * size - q[..., 1]], axis=-1)


def preview_source_frames(frames: int, video_fps: float, track_fps: float) -> np.ndarray:
    """The video frame shown with each of a track's ``frames``: the last one at or before its time.

    A track resampled to another rate (``export --fps``, or a slow video animated at the model's
    rate) has more or fewer frames than the video; each keeps the picture of its own moment.
    """
    ratio = float(video_fps) / float(track_fps) if video_fps > 0 and track_fps > 0 else 1.0
    return np.floor(np.arange(frames) * ratio + 1e-6).astype(np.int64)


def write_preview(path: PathLike, source: PathLike, track: PoseTrack2D, result: PipelineResult,
                  start: float | None = None, panel: int = 320) -> Path:  # fmt: skip
    """An mp4 of three panels: the input with its 2D skeleton, the 3D result seen from the camera, and from the side.

    Args:
        path: the ``.mp4`` to write (atomically).
        source: the input video (a pose-track input gets a blank first panel).
        track: the pose track the result was made from (pixels).
        result: :func:`run_pipeline`'s result (world joints; the side view looks along -X).
        start: the ``--start`` the track was extracted with.
        panel: panel height in pixels.
    """
    from mocanet_anim.pose.preview import draw_skeleton, write_mp4  # noqa: PLC0415

    T = result.joints.shape[0]
    w_img, h_img = track.image_size
    k = panel / max(h_img, 1)
    pw = max(2, int(round(w_img * k)))
    cam_view = _view_points(result.camera_joints, panel, (0, 1))  # x right, y up
    side_view = _view_points(result.joints, panel, (2, 1))  # world Z to the right: the character's right side
    ones = np.ones(skeleton.NUM_JOINTS)
    src = Path(source)
    is_video = src.suffix.lower() != ".npz"

    def inputs():
        if is_video:
            import cv2  # noqa: PLC0415

            from mocanet_anim.pose.video import iter_frames, probe  # noqa: PLC0415

            info = probe(src)
            decoded = iter_frames(info, start, None, max(panel * 4, 64))
            img, index = np.full((panel, pw, 3), 40, np.uint8), -1
            for want in preview_source_frames(T, info.fps, track.fps):
                while index < want:
                    fr = next(decoded, None)
                    if fr is None:
                        break
                    img, index = cv2.resize(fr.image, (pw, panel), interpolation=cv2.INTER_AREA), index + 1
                yield img
        else:
            while True:
                yield np.full((panel, pw, 3), 40, np.uint8)

    def frames():
        for t, img in zip(range(T), inputs()):
            left = draw_skeleton(img, track.keypoints[min(t, track.num_frames - 1)] * k, track.confidence[min(t, track.num_frames - 1)], True, f"input  frame {t}")
            mid = draw_skeleton(np.full((panel, panel, 3), 235, np.uint8), cam_view[t], ones, True, "3D, camera view")
            side = draw_skeleton(np.full((panel, panel, 3), 215, np.uint8), side_view[t], ones, True, "3D, side view")
            yield np.concatenate((left, mid, side), axis=1)

    return write_mp4(path, frames(), (pw + 2 * panel, panel), result.fps)
