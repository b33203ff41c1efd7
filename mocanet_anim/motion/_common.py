"""Small helpers shared by the motion stages: joint index groups, a moving average, runs of a mask."""

from __future__ import annotations

import numpy as np

from mocanet_anim import skeleton

#: the two ankles, right then left (the order of a contacts array's columns)
ANKLES = (skeleton.R_ANKLE, skeleton.L_ANKLE)
#: (hip, knee, ankle) of the right and the left leg
LEGS = ((skeleton.R_HIP, skeleton.R_KNEE, skeleton.R_ANKLE), (skeleton.L_HIP, skeleton.L_KNEE, skeleton.L_ANKLE))


def moving_average(x: np.ndarray, n: int) -> np.ndarray:
    """Centred moving average of ``(T, ...)`` over ``n`` frames (edges use the frames available)."""
    if n <= 1 or x.shape[0] < 2:
        return np.asarray(x, dtype=np.float64).copy()
    x = np.asarray(x, dtype=np.float64)
    c = np.concatenate((np.zeros((1,) + x.shape[1:]), np.cumsum(x, axis=0)))
    T = x.shape[0]
    lo = np.clip(np.arange(T) - n // 2, 0, T)
    hi = np.clip(np.arange(T) + n // 2 + 1, 0, T)
    return (c[hi] - c[lo]) / (hi - lo).reshape((-1,) + (1,) * (x.ndim - 1))


def unit(v: np.ndarray) -> np.ndarray:
    """``v`` divided by its length along the last axis (a zero vector stays zero)."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12)


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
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
