"""Repairs of the model's camera-frame joints: depth flips undone, the pose estimator's 3D blended in,
one length per bone.

Both work on bone vectors (child minus parent, :func:`bone_vectors`) and rebuild positions from the
root (:func:`from_bone_vectors`). Joints are ``(T, 15, 3)`` in the camera frame (x right, y up, z
toward the viewer), model units.
"""

from __future__ import annotations

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim._viterbi import two_state_path

#: estimator landmarks (x right, y down, z away from the camera) -> camera frame (y up, z toward)
_LANDMARK_TO_CAMERA = np.array([1.0, -1.0, -1.0])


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
    out = bone_vectors(J)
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
    return from_bone_vectors(J[:, skeleton.ROOT], out)


def steady_limbs(joints: np.ndarray) -> np.ndarray:
    """Give every bone one length for the whole clip, the same on the left and the right.

    A network that lifts frame windows does not keep a body's proportions: the shipped lifter's
    thighs and forearms change length by 4-9 % from frame to frame (the sample clip), and its two
    legs differ by centimetres. The ankles then jitter, so planted feet are not found, and the IK,
    which keeps the rig's own bone lengths, turns the changes into feet that float and slide. Each
    bone keeps its direction per frame; its length becomes the median of its lengths over the clip,
    averaged with its mirror bone's; positions are rebuilt from the root.

    Args:
        joints: ``(T, 15, 3)`` joints (any frame and units).

    Returns:
        ``(T, 15, 3)`` joints.
    """
    J = np.asarray(joints, dtype=np.float64)
    d = bone_vectors(J)
    length = np.linalg.norm(d, axis=-1)  # (T, 15)
    target = np.median(length, axis=0)
    target = 0.5 * (target + target[list(skeleton.MIRROR)])
    scale = np.where(length > 1e-9, target / np.maximum(length, 1e-9), 1.0)
    return from_bone_vectors(J[:, skeleton.ROOT], d * scale[..., None])


def bone_vectors(joints: np.ndarray) -> np.ndarray:
    """``(T, 15, 3)`` child minus parent per joint (zero for the root)."""
    J = np.asarray(joints, dtype=np.float64)
    out = np.zeros_like(J)
    for child, parent in enumerate(skeleton.PARENTS):
        if parent >= 0:
            out[:, child] = J[:, child] - J[:, parent]
    return out


def from_bone_vectors(root: np.ndarray, bones: np.ndarray) -> np.ndarray:
    """Joint positions rebuilt from the root's ``(T, 3)`` and the bone vectors of :func:`bone_vectors`."""
    pos = np.empty_like(bones)
    pos[:, skeleton.ROOT] = root
    done = {skeleton.ROOT}
    while len(done) < skeleton.NUM_JOINTS:  # in the canonical order a parent may follow its child
        for child, parent in enumerate(skeleton.PARENTS):
            if child not in done and parent in done:
                pos[:, child] = pos[:, parent] + bones[:, child]
                done.add(child)
    return pos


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
    d = bone_vectors(J)
    e = bone_vectors(np.asarray(landmarks, dtype=np.float64)[: len(J)] * _LANDMARK_TO_CAMERA)
    length = np.linalg.norm(d, axis=-1, keepdims=True)
    de = np.linalg.norm(e, axis=-1, keepdims=True)
    ud = d / np.maximum(length, 1e-9)
    ue = np.where(de > 1e-6, e / np.maximum(de, 1e-9), ud)  # a degenerate landmark bone defers to the model
    mix = (1.0 - weight) * ud + weight * ue
    norm = np.linalg.norm(mix, axis=-1, keepdims=True)
    mix = np.where(norm > 1e-6, mix / np.maximum(norm, 1e-9), ud)  # opposite directions: keep the model's
    return from_bone_vectors(J[:, skeleton.ROOT], mix * length)
