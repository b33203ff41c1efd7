"""Smoothing of 3D joints in time (Savitzky-Golay, the filter the pose track is cleaned with)."""

from __future__ import annotations

import numpy as np

from mocanet_anim.timeseries import savgol


def smooth_joints(joints: np.ndarray, fps: float, window_s: float, keep: np.ndarray | None = None) -> np.ndarray:
    """Savitzky-Golay smoothing (order 2) over ``window_s`` seconds; ``keep`` ``(T, 15)`` frames stay as they are."""
    j = np.asarray(joints, dtype=np.float64)
    n = int(round(window_s * fps))
    n += 1 - n % 2
    if window_s <= 0 or n < 5:
        return j.copy()
    out = savgol(j, n, 2)
    if keep is not None:
        out[keep] = j[keep]
    return out
