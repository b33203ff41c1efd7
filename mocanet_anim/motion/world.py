"""The world frame: the root path from the 2D track, the up axis, the ground, the facing, root motion.

* :func:`root_trajectory` -- the root path in the camera frame from the 2D hip track and the
  per-frame body scale (perspective depth from apparent size).
* :func:`camera_to_world` -- up axis (:func:`estimate_up`) and ground plane recovered, facing
  (:func:`facing_yaw`) turned to +Z, the ground at ``y = 0`` (world frame: right-handed, Y up,
  metres of the model's body, X to the character's left).
* :func:`apply_root_motion_joints` -- the ``full``, ``in-place`` and ``ground`` root motions.
* :func:`rig_ankle_height` -- where a planted ankle sits above the floor on a rig.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim.errors import InputError
from mocanet_anim.motion._common import ANKLES, moving_average, unit
from mocanet_anim.rigs.rotations import shortest_arc_matrix
from mocanet_anim.skeleton import body_size

ROOT_MOTION_MODES = ("full", "in-place", "ground")


def root_trajectory(
    keypoints: np.ndarray, image_size: tuple[int, int], joints_cam: np.ndarray, fps: float, fov: float = 55.0
) -> np.ndarray:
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
    kp = skeleton.recompute_neck_and_hip(np.asarray(keypoints, dtype=np.float64))
    size_px = moving_average(np.maximum(body_size(kp), 1e-3), max(1, int(round(0.5 * fps))))
    L = float(np.median(body_size(np.asarray(joints_cam, dtype=np.float64))))
    w, h = image_size
    f = 0.5 * h / np.tan(np.radians(fov) / 2.0)
    depth = f * L / size_px  # (T,)
    hip = kp[:, skeleton.ROOT]
    x = (hip[:, 0] - 0.5 * w) * depth / f
    y = -(hip[:, 1] - 0.5 * h) * depth / f
    path = np.stack([x, y, -depth], axis=-1)
    return path - path[0]


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation ``(3, 3)`` taking unit vector ``a`` to unit vector ``b``."""
    return np.asarray(shortest_arc_matrix(unit(a), unit(b)), dtype=np.float64)


def rot_y(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def estimate_up(joints: np.ndarray, prior: np.ndarray | None = None) -> tuple[np.ndarray, str]:
    """The world's up direction in the joints' frame, and how it was found.

    ``prior`` (the lifter's up head) or else the body axis (mid-ankles to neck, its per-frame unit
    vectors averaged) gives a first estimate. When the lower foot's positions over the clip span a
    plane (the person moves around), the plane's normal is used instead, provided it lies within 30
    degrees of the first estimate: it keeps the planted feet of the whole path on one floor.

    Args:
        joints: ``(T, 15, 3)``.
        prior: ``(3,)`` a first estimate of the up direction, or None (the body axis).

    Returns:
        ``(3,)`` unit vector and ``"ground plane"``, ``"lifter"`` (the prior) or ``"body axis"``.
    """
    j = np.asarray(joints, dtype=np.float64)
    if prior is not None:
        axis, first = unit(np.asarray(prior, dtype=np.float64)), "lifter"
    else:
        mid_ankle = 0.5 * (j[:, skeleton.R_ANKLE] + j[:, skeleton.L_ANKLE])
        axis, first = unit(unit(j[:, skeleton.NECK] - mid_ankle).mean(axis=0)), "body axis"
    h = skeleton.height(j)
    # the lower ankle of each frame along the body axis
    a = j[:, list(ANKLES)]  # (T, 2, 3)
    low = a[np.arange(len(a)), np.argmin(a @ axis, axis=1)]  # (T, 3)
    if len(low) >= 10:
        centred = low - low.mean(axis=0)
        _, sv, vt = np.linalg.svd(centred, full_matrices=False)
        spread = sv / np.sqrt(len(low))
        normal = vt[2] * np.sign(vt[2] @ axis or 1.0)
        if spread[1] > 0.25 * h and spread[2] < 0.2 * spread[1] and normal @ axis > np.cos(np.radians(30)):
            return unit(normal), "ground plane"
    return axis, first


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


def camera_to_world(
    joints_cam: np.ndarray, fps: float, ankle_height: float = 0.05, up: np.ndarray | None = None
) -> tuple[np.ndarray, dict[str, Any]]:
    """Camera-frame joints -> world frame: Y up, facing +Z at the start, ground at ``y = 0``.

    Args:
        joints_cam: ``(T, 15, 3)``.
        fps: frame rate (the facing is averaged over the first half second).
        ankle_height: height of a planted ankle above the ground, as a fraction of
            :func:`~mocanet_anim.skeleton.height` (the rig's, so its feet meet the floor).
        up: the lifter's estimate of the up direction in the camera frame (its up head,
            :func:`mocanet_anim.model.lifter.lift_windows`), :func:`estimate_up`'s first estimate
            instead of the body axis; None: the body axis.

    Returns:
        ``(T, 15, 3)`` world joints (the root of frame 0 above the origin) and facts about the
        recovery: ``up_source``, ``camera_tilt_deg``, ``yaw_deg``, ``ground_offset``.
    """
    j = np.asarray(joints_cam, dtype=np.float64)
    up, source = estimate_up(j, prior=up)
    R = _rotation_between(up, np.array([0.0, 1.0, 0.0]))
    jw = j @ R.T
    yaw = facing_yaw(jw, int(round(0.5 * fps)))
    Ry = rot_y(yaw)
    jw = jw @ Ry.T
    h = skeleton.height(jw)
    if source == "lifter":  # the lifter's up is the body's: the path's slope is the depth's error
        jw = level_path(jw)
    lowest = np.min(jw[:, list(ANKLES), 1], axis=1)  # (T,)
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


def level_path(joints: np.ndarray, min_span: float = 0.25) -> np.ndarray:
    """World joints whose lower ankle's height no longer follows the root's horizontal path.

    The up direction from the lifter is the body's; the root path's depth comes from the body's
    apparent size and an assumed field of view, so a path walked toward or away from the camera
    can come out sloped, and the planted feet with it. When the root travels at least
    ``min_span`` body heights (standard deviation along its main horizontal direction), the lower
    ankle's height is fitted as a linear function of the position along that direction and the
    slope is taken off every frame (a vertical shift per frame: the body's orientation is kept).
    """
    j = np.array(joints, dtype=np.float64, copy=True)
    if len(j) < 10:
        return j
    root = j[:, skeleton.ROOT, [0, 2]]
    c = root - root.mean(axis=0)
    _, sv, vt = np.linalg.svd(c, full_matrices=False)
    if sv[0] / np.sqrt(len(c)) < min_span * skeleton.height(j):
        return j
    d = c @ vt[0]  # (T,) position along the main direction
    low = np.min(j[:, list(ANKLES), 1], axis=1)
    A = np.stack([d, np.ones_like(d)], axis=1)
    slope = np.linalg.lstsq(A, low, rcond=None)[0][0]
    j[..., 1] -= (slope * d)[:, None]
    return j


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
        low = np.min(j[:, list(ANKLES), 1], axis=1)
        j[..., 1] += (ankle_height * skeleton.height(j) - low)[:, None]
        return j
    raise InputError(f"--root-motion must be one of {', '.join(ROOT_MOTION_MODES)}, got {mode!r}")


def ground_on_contacts(joints: np.ndarray, contacts: np.ndarray, ankle_height: float = 0.05) -> np.ndarray:
    """Raise or lower world joints so that the planted ankles stand, at their median, ``ankle_height``
    body heights above the ground.

    :func:`camera_to_world` puts the ground under the 5th percentile of the lower ankle's height,
    before the planted feet are known. A lifted ankle bobs by centimetres while the foot is planted,
    so that puts the ground below most planted frames (8 cm below them on a held-out walk), and the
    foot lock then pulls every planted ankle down that far, bending the legs. With the contacts
    known, the median planted ankle decides. Unchanged when no foot is planted.

    Args:
        joints: ``(T, 15, 3)`` world frame, ground at ``y = 0``. contacts: ``(T, 2)`` bool (right, left).
        ankle_height: a planted ankle's height above the ground, in body heights (:func:`rig_ankle_height`).

    Returns:
        ``(T, 15, 3)`` joints.
    """
    j = np.array(joints, dtype=np.float64, copy=True)
    planted = j[:, list(ANKLES), 1][np.asarray(contacts, dtype=bool)]
    if planted.size:
        j[..., 1] -= float(np.median(planted)) - ankle_height * skeleton.height(j)
    return j


def rig_ankle_height(rig) -> float:
    """A planted ankle's height above the floor on ``rig``, as a fraction of its height.

    The rig's rest ankle above the floor its rest pose stands on (:meth:`~mocanet_anim.rigs.Rig.rest_ankle_height`),
    kept between 0.02 and 0.12 (0.05 when the rest pose gives none).
    """
    ratio = rig.rest_ankle_height() / max(rig.height, 1e-9)
    return float(np.clip(ratio, 0.02, 0.12)) if ratio > 0.005 else 0.05
