"""Time series on a frame grid (ground layer: numpy only).

The one place where sequences ``(T, ...)`` sampled at ``fps`` are resampled in time, and the
reference body height the model's 2D units are normalised to.

* :func:`resample`: a sequence from ``src_fps`` to ``fps`` on the grid ``t = k / fps``.
* :func:`sample_frames`: a sequence read at fractional frame positions (the interpolation
  :func:`resample` uses; also the way back from the model's rate to the clip's).
* :func:`interp_times`: per-channel :func:`numpy.interp` of values at given times onto other times
  (what readers of keyframed files and the 3D-joint resampler use).
"""

from __future__ import annotations

import numpy as np

#: 2D figure height (neck + spine + thigh + shin) that pose tracks are scaled to, in metres; the
#: median 3D height of the shared mocap training clips.
REFERENCE_HEIGHT = 1.37


def sample_frames(seq: np.ndarray, pos: np.ndarray, *, clamp: bool = False) -> np.ndarray:
    """``seq`` ``(T, ...)`` read at fractional frame positions ``pos`` ``(N,)`` (linear).

    Positions past the last frame hold the last frame's value.

    Args:
        seq: ``(T, ...)`` samples on a regular grid.
        pos: ``(N,)`` positions in frames of ``seq`` (``0`` = the first frame).
        clamp: clip the interpolation weight to ``[0, 1]`` (no extrapolation before the first frame).

    Returns:
        ``(N, ...)`` float array: ``(1 - w) * seq[i0] + w * seq[i0 + 1]``, ``i0 = floor(pos)``.
    """
    n = seq.shape[0]
    i0 = np.clip(np.floor(pos).astype(int), 0, n - 1)
    i1 = np.minimum(i0 + 1, n - 1)
    w = pos - i0
    if clamp:
        w = np.clip(w, 0.0, 1.0)
    w = w.reshape((-1,) + (1,) * (seq.ndim - 1))
    return (1 - w) * seq[i0] + w * seq[i1]


def resample(seq: np.ndarray, src_fps: float, fps: float) -> np.ndarray:
    """Linear resampling in time of ``(T, ...)`` from ``src_fps`` to ``fps`` (grid ``t = k/fps``).

    The output covers the input's duration ``(T - 1) / src_fps``; ``seq`` itself is returned when
    the rates agree within 1e-6.
    """
    if abs(src_fps - fps) < 1e-6:
        return seq
    n = seq.shape[0]
    t = np.arange(0.0, (n - 1) / src_fps + 1e-9, 1.0 / fps) * src_fps
    return sample_frames(seq, t)


def interp_times(t_out: np.ndarray, t_in: np.ndarray, values: np.ndarray) -> np.ndarray:
    """``values`` ``(N, C)`` known at times ``t_in`` ``(N,)``, interpolated at ``t_out`` ``(M,)``.

    Each channel goes through :func:`numpy.interp` (linear, the end values held outside
    ``t_in``). Returns ``(M, C)`` float64.
    """
    return np.stack([np.interp(t_out, t_in, values[:, c]) for c in range(values.shape[1])], axis=-1)


def grid_frames(num_frames: int, src_fps: float, fps: float) -> int:
    """Frames of the ``fps`` grid ``k / fps`` inside a ``num_frames`` clip at ``src_fps``."""
    duration = (num_frames - 1) / src_fps
    return int(np.floor(duration * fps + 1e-9)) + 1


def _savgol_matrix(window: int, order: int) -> np.ndarray:
    """Rows: least-squares polynomial fit of ``window`` samples evaluated at each sample."""
    x = np.arange(window, dtype=np.float64) - (window - 1) / 2.0
    vander = np.vander(x, order + 1, increasing=True)  # (W, P)
    return vander @ np.linalg.pinv(vander)  # (W, W): fitted values at each position


def savgol(values: np.ndarray, window: int, order: int = 2) -> np.ndarray:
    """Savitzky–Golay filter along axis 0 (edges fitted on the first/last full window).

    Args:
        values: ``(N, ...)``. window: odd number of samples. order: polynomial order (< window).

    Returns:
        Array of the same shape; unchanged when ``N < window``.
    """
    values = np.asarray(values, dtype=np.float64)
    n = values.shape[0]
    if window < order + 2 or n < window:
        return values.copy()
    half = window // 2
    proj = _savgol_matrix(window, order)
    flat = values.reshape(n, -1)
    out = np.empty_like(flat)
    centre = proj[half]  # (W,)
    # windows over the interior: out[i] = sum_j centre[j] * flat[i - half + j]
    stacked = np.lib.stride_tricks.sliding_window_view(flat, window, axis=0)  # (n-W+1, C, W)
    out[half : n - half] = stacked @ centre
    out[:half] = proj[:half] @ flat[:window]
    out[n - half :] = proj[half + 1 :] @ flat[n - window :]
    return out.reshape(values.shape)
