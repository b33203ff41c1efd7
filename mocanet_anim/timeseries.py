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

from mocanet_anim.errors import InputError

#: The highest frame rate accepted anywhere (``--fps``, a file's own rate), in frames per second.
MAX_FPS = 1000.0
#: The most frames a sequence may have after resampling (about 9 h at 30 fps, 17 min at 1000 fps);
#: more is refused before anything is allocated.
MAX_FRAMES = 1_000_000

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
    check_frames(grid_frames(n, src_fps, fps), fps)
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
    n = duration * fps + 1e-9
    if not np.isfinite(n) or n > 4 * MAX_FRAMES:
        check_frames(MAX_FRAMES + 1, fps)
    return int(np.floor(n)) + 1


def check_frames(frames: int | float, fps: float, where: str = "") -> None:
    """Refuse a frame rate above :data:`MAX_FPS` or a sequence of more than :data:`MAX_FRAMES` frames.

    Raises:
        InputError: one line naming the bound.
    """
    head = f"{where}: " if where else ""
    if not np.isfinite(fps) or fps > MAX_FPS:
        raise InputError(f"{head}{fps:g} fps is above the highest supported rate, {MAX_FPS:g} fps")
    if not np.isfinite(frames) or frames > MAX_FRAMES:
        raise InputError(
            f"{head}at {fps:g} fps the clip would have {frames:.0f} frames, more than the {MAX_FRAMES} supported; "
            "choose a lower --fps or a shorter --start/--end range"
        )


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
