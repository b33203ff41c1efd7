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
    cost = np.array(unary, dtype=np.float64)
    back = np.zeros((n, 2), dtype=np.int64)
    for k in range(1, n):
        total = cost[:, None] + step[k - 1]  # from state i to state j
        back[k] = np.argmin(total, axis=0)
        cost = total[back[k], [0, 1]] + unary
    state = np.zeros(n, dtype=np.int64)
    state[-1] = int(np.argmin(cost))
    for k in range(n - 1, 0, -1):
        state[k - 1] = back[k, state[k]]
    return state
