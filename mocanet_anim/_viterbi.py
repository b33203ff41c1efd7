"""The cheapest path through a chain of two-state choices (used by the swap and depth-flip repairs)."""

from __future__ import annotations

import numpy as np


def two_state_path(step: np.ndarray, unary: np.ndarray) -> np.ndarray:
    """Dynamic programming over ``N`` frames with two states each.

    Args:
        step: ``(N-1, 2, 2)`` cost of going from state ``i`` at frame ``k`` to state ``j`` at ``k+1``.
        unary: ``(2,)`` cost of being in each state at any frame.

    Returns:
        ``(N,)`` int64 states (0 or 1) of the cheapest path; ties go to state 0.
    """
    n = step.shape[0] + 1
    # plain floats: a numpy operation per frame costs more than the arithmetic (7x slower on a
    # 60 s clip's 14 chains); the same IEEE double sums in the same order, so the same path
    u0, u1 = (float(v) for v in unary)
    c0, c1 = u0, u1
    back = [(0, 0)] * n
    for k, ((s00, s01), (s10, s11)) in enumerate(np.asarray(step, dtype=np.float64).tolist(), start=1):
        a0, b0 = c0 + s00, c1 + s10  # into state 0 from 0 / from 1
        a1, b1 = c0 + s01, c1 + s11  # into state 1
        f0 = 0 if a0 <= b0 else 1
        f1 = 0 if a1 <= b1 else 1
        back[k] = (f0, f1)
        c0 = (a0 if f0 == 0 else b0) + u0
        c1 = (a1 if f1 == 0 else b1) + u1
    state = np.zeros(n, dtype=np.int64)
    cur = 0 if c0 <= c1 else 1
    state[-1] = cur
    for k in range(n - 1, 0, -1):
        cur = back[k][cur]
        state[k - 1] = cur
    return state
