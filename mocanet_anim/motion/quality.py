"""Quality measures of an exported clip: jitter, foot skate, bone-length drift, rotation steps and jumps.

:func:`quality_report` gathers them for ``export --report``; the others are the single measures.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim.motion._common import ANKLES, runs
from mocanet_anim.rigs import animation_joints
from mocanet_anim.types import Animation, PoseTrack2D

if TYPE_CHECKING:  # pragma: no cover
    from mocanet_anim.pipeline import PipelineResult


def rotation_steps(anim: Animation) -> np.ndarray:
    """Rotation of every bone between consecutive frames, degrees, ``(T-1, B)``."""
    q = np.asarray(anim.rotations, dtype=np.float64)
    dots = np.abs(np.sum(q[1:] * q[:-1], axis=-1)) / (np.linalg.norm(q[1:], axis=-1) * np.linalg.norm(q[:-1], axis=-1))
    return np.degrees(2 * np.arccos(np.clip(dots, 0.0, 1.0)))


def max_rotation_step(anim: Animation) -> tuple[float, int, str]:
    """Largest rotation of any bone between two frames: (degrees, frame, bone name)."""
    if len(anim.rotations) < 2:
        return 0.0, 0, anim.joint_names[0]
    ang = rotation_steps(anim)  # (T-1, B)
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
    if len(anim.rotations) < 2:
        return []
    step = rotation_steps(anim).max(axis=1)  # (T-1,)
    turn = limb_turn_2d(keypoints)[: len(step)]
    return [int(t + 1) for t in np.nonzero((step[: len(turn)] > limit) & (turn <= limit))[0]]


def foot_skate_cm(joints_m: np.ndarray, contacts: np.ndarray) -> float:
    """Mean horizontal ankle movement per frame while planted, centimetres (``joints_m`` in metres)."""
    moves = []
    for k, a in enumerate(ANKLES):
        for s, e in runs(contacts[:, k]):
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
