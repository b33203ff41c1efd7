"""The feet: planted feet found (:func:`detect_contacts`) and held still (:func:`lock_feet`).

Contacts are found on the unsmoothed world joints (ground at ``y = 0``); the lock runs after
smoothing, so a planted ankle stays exactly still; the knee is re-solved with two-bone IK
(:func:`two_bone`) and the pelvis lowered where a target is out of reach.
"""

from __future__ import annotations

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim.motion._common import ANKLES, LEGS, moving_average, runs, unit


def detect_contacts(
    joints: np.ndarray,
    fps: float,
    speed: float = 0.3,
    height: float = 0.08,
    min_frames: int = 3,
    release: float | None = None,
) -> np.ndarray:
    """Planted feet: ankle slower than ``speed`` and lower than ``height`` (both in body heights).

    Args:
        joints: ``(T, 15, 3)`` world frame, ground at ``y = 0``.
        fps: frame rate.
        speed: body heights per second. height: body heights above the clip's lowest ankle level.
        min_frames: shorter contacts are dropped.
        release: with a speed above ``speed``, a contact, once begun, lasts while the ankle stays
            slower than this (and low): a planted foot whose estimate wobbles stays planted, while
            a contact still begins only once the foot has slowed to ``speed`` (a contact begun
            while the foot moves pins it short of where it lands). None: one threshold.

    Returns:
        ``(T, 2)`` bool, right and left ankle.
    """
    j = np.asarray(joints, dtype=np.float64)
    T = j.shape[0]
    h = skeleton.height(j)
    a = moving_average(j[:, list(ANKLES)], 3)  # (T, 2, 3)
    v = np.zeros((T, 2))
    if T > 1:
        d = np.linalg.norm(np.diff(a, axis=0), axis=-1) * fps  # (T-1, 2)
        v[1:] = d
        v[0] = d[0]
        v[1:-1] = 0.5 * (d[:-1] + d[1:])
    floor = np.percentile(a[..., 1], 5)
    low = a[..., 1] - floor < height * h
    c = (v < speed * h) & low
    if release is not None and release > speed:
        slow = (v < release * h) & low
        for k in range(2):  # each slow run is planted from its first frame under ``speed`` on
            for s, e in runs(slow[:, k]):
                begun = np.flatnonzero(c[s:e, k])
                if begun.size:
                    c[s + begun[0] : e, k] = True
    for k in range(2):  # drop short runs
        for s, e in runs(c[:, k]):
            if e - s < min_frames:
                c[s:e, k] = False
    return c


def two_bone(hip: np.ndarray, knee: np.ndarray, ankle: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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
    pole = unit(pole)
    a = (l1**2 - l2**2 + d_c**2) / (2 * d_c)
    r = np.sqrt(np.maximum(l1**2 - a**2, 0.0))
    new_knee = hip + a[:, None] * n + r[:, None] * pole
    new_ankle = hip + d_c[:, None] * n
    return new_knee, new_ankle


#: longest ease into or out of a contact, seconds (a large correction eases over more frames, up to this)
EASE_MAX_S = 0.15


def lock_feet(
    joints: np.ndarray, contacts: np.ndarray, fps: float, blend: float = 0.1, floor: float | None = None
) -> np.ndarray:
    """Hold each planted ankle at one point for the whole contact, easing in and out.

    In every contact the ankle's target is its mean position during the contact (with ``floor``,
    its height is ``floor``: every planted foot stands on the floor, none above it, none below);
    ``blend`` seconds before and after (longer for a large correction: the goal moves at most 1 % of
    the body height per frame, up to :data:`EASE_MAX_S`), the target is cross-faded with the free
    motion. Where a target is out of the leg's reach the whole body is lowered just enough (as an
    animator drops the pelvis), then the knees are re-solved (:func:`two_bone`) so thigh and shin
    keep their lengths, toward goals whose free part moves with the lowered body (a foot easing out
    of a contact does not spring back up by the drop).

    Args:
        joints: ``(T, 15, 3)`` world frame. contacts: ``(T, 2)`` bool (right, left).
        fps: frame rate. blend: seconds of cross-fade before and after a contact.
        floor: the height of a planted ankle (the ground at ``y = 0`` plus the rig's ankle height,
            in the joints' units), or None to keep each contact's own mean height. With a floor, an
            ankle that would be lower in any frame, planted or not, is lifted onto it (knee re-solved).

    Returns:
        ``(T, 15, 3)`` float64.
    """
    out = np.array(joints, dtype=np.float64, copy=True)
    T = out.shape[0]
    nb = max(1, int(round(blend * fps)))
    step = 0.01 * skeleton.height(out)
    cap = max(nb, int(round(EASE_MAX_S * fps)))
    targets, weights = [], []
    for k, (_hip_j, _knee_j, ankle_j) in enumerate(LEGS):
        target = out[:, ankle_j].copy()
        weight = np.zeros(T)
        for s, e in runs(contacts[:, k]):
            p = out[s:e, ankle_j].mean(axis=0)
            if floor is not None:
                p[1] = floor
            # a large correction eases in (out) over more frames: the goal moves at most 1 % of the
            # body height per frame, up to EASE_MAX_S
            n_in, n_out = (
                int(min(max(nb, np.ceil(np.linalg.norm(p - out[f, ankle_j]) / step)), cap)) for f in (s, e - 1)
            )
            for t in range(max(0, s - n_in), min(T, e + n_out)):
                if s <= t < e:
                    wt = 1.0
                elif t < s:
                    wt = 1.0 - (s - t) / (n_in + 1)
                else:
                    wt = 1.0 - (t - e + 1) / (n_out + 1)
                if wt > weight[t]:
                    weight[t] = wt
                    target[t] = p
        targets.append(target)
        weights.append(weight)

    def goals_of(free: np.ndarray) -> list[np.ndarray]:
        return [free[:, a] + w[:, None] * (g - free[:, a]) for (_h, _k, a), g, w in zip(LEGS, targets, weights)]

    # lower the body where a goal is out of reach: |goal - (hip - d*Y)| <= reach, smallest d >= 0
    drop = np.zeros(T)
    for (hip_j, knee_j, ankle_j), goal, w in zip(LEGS, goals_of(out), weights):
        reach = (
            np.linalg.norm(out[:, knee_j] - out[:, hip_j], axis=-1)
            + np.linalg.norm(out[:, ankle_j] - out[:, knee_j], axis=-1)
        ) * (1 - 1e-4)
        g = goal - out[:, hip_j]  # hip -> goal
        # |g + d Y|^2 = reach^2  ->  d^2 + 2 g_y d + |g|^2 - reach^2 = 0
        c = (g**2).sum(-1) - reach**2
        disc = np.maximum(g[:, 1] ** 2 - c, 0.0)
        d = -g[:, 1] - np.sqrt(disc)  # the root nearer zero when the hip is above the goal
        need = (w > 0) & (c > 0)
        drop[need] = np.maximum(drop[need], np.maximum(d[need], 0.0))
    out[..., 1] -= drop[:, None]
    # the goals again from the lowered body, so the free part of an eased goal moves with it
    for (hip_j, knee_j, ankle_j), goal, w in zip(LEGS, goals_of(out), weights):
        m = w > 0
        if m.any():
            knee, ankle = two_bone(out[m, hip_j], out[m, knee_j], out[m, ankle_j], goal[m])
            out[m, knee_j] = knee
            out[m, ankle_j] = ankle
    if floor is not None:  # no ankle under the floor, planted or not: it is lifted onto it
        for hip_j, knee_j, ankle_j in LEGS:
            m = out[:, ankle_j, 1] < floor
            if m.any():
                goal = out[m, ankle_j].copy()
                goal[:, 1] = floor
                out[m, knee_j], out[m, ankle_j] = two_bone(out[m, hip_j], out[m, knee_j], out[m, ankle_j], goal)
    return out
