"""Turning per-frame detections into a clean, regular 2D track.

All arrays are in pixels (x right, y down): keypoints ``(T, 15, 2)``, confidences ``(T, 15)`` in
[0, 1] and a per-frame ``detected`` flag ``(T,)``. The steps, in the order
:func:`mocanet_anim.pose.extract.extract_track` runs them:

1. :func:`resample_to_grid` puts detections made at decoded frame times onto the regular grid
   ``t_k = k / fps`` (identity for constant-frame-rate video; variable frame rate is handled by the
   timestamps).
2. :func:`find_identity_jumps` flags frames where the tracked figure teleports or changes size
   abruptly: the tracker has jumped to another person.
3. :func:`fix_left_right_swaps` relabels frames where the detector swapped the left and right
   arms or legs (continuity over the clip decides).
4. :func:`fill_gaps` interpolates frames where nobody was found (confidence 0 marks them) and
   returns the gaps as frame ranges, long ones to be reported.
5. :func:`savgol_smooth` applies a light zero-lag Savitzky–Golay filter over detected stretches.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim._viterbi import two_state_path
from mocanet_anim.skeleton import body_size
from mocanet_anim.timeseries import savgol


@dataclass(frozen=True)
class Gap:
    """Frames ``start..end`` (inclusive) where nobody was detected."""

    start: int
    end: int

    @property
    def length(self) -> int:
        return self.end - self.start + 1


@dataclass(frozen=True)
class Jump:
    """The tracked figure changed abruptly between frames ``before`` and ``frame``.

    Attributes:
        frame: first frame of the new figure.
        before: last detected frame before it.
        displacement: centre displacement in body sizes (torso or shoulder width).
        size_ratio: body size after / before.
    """

    frame: int
    before: int
    displacement: float
    size_ratio: float


def resample_to_grid(
    times: np.ndarray,
    points: np.ndarray,
    conf: np.ndarray,
    detected: np.ndarray,
    fps: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Resample detections at decoded frame times onto the regular grid ``k / fps``.

    A grid slot takes the decoded frame within a quarter frame of it; otherwise it is linearly
    interpolated between the two decoded frames around it (when both were detected).

    Args:
        times: ``(N,)`` seconds, increasing, the first at 0.
        points: ``(N, 15, 2)`` pixels. conf: ``(N, 15)``. detected: ``(N,)`` bool.
        fps: the grid's frame rate.

    Returns:
        ``(T, 15, 2)`` points, ``(T, 15)`` confidences, ``(T,)`` detected flags.
    """
    times = np.asarray(times, dtype=np.float64)
    n = len(times)
    slots = np.rint(times * fps).astype(np.int64)
    if n and np.all(np.abs(times * fps - slots) < 0.25) and np.all(np.diff(slots) == 1) and slots[0] == 0:
        return points.copy(), conf.copy(), detected.copy()
    t = int(np.rint(times[-1] * fps)) + 1 if n else 0
    out_p = np.zeros((t,) + points.shape[1:], dtype=np.float64)
    out_c = np.zeros((t,) + conf.shape[1:], dtype=np.float64)
    out_d = np.zeros(t, dtype=bool)
    for k in range(t):
        tk = k / fps
        j = int(np.searchsorted(times, tk))  # times[j-1] < tk <= times[j]
        cands = [i for i in (j - 1, j) if 0 <= i < n]
        near = min(cands, key=lambda i: abs(times[i] - tk))
        if abs(times[near] - tk) * fps < 0.25 or len(cands) == 1:
            out_p[k], out_c[k], out_d[k] = points[near], conf[near], detected[near]
            continue
        a, b = cands
        if detected[a] and detected[b]:
            w = (tk - times[a]) / (times[b] - times[a])
            out_p[k] = (1 - w) * points[a] + w * points[b]
            out_c[k] = np.minimum(conf[a], conf[b])
            out_d[k] = True
    return out_p, out_c, out_d


def find_identity_jumps(
    points: np.ndarray,
    detected: np.ndarray,
    fps: float,
    max_step: float | None = None,
    max_size_ratio: float = 1.8,
    max_frames_apart: int = 15,
) -> list[Jump]:
    """Find frames where tracking jumped to another person.

    Between two detected frames at most ``max_frames_apart`` apart, a jump is a centre displacement
    larger than ``max_step`` body sizes per frame, or a body-size change larger than
    ``max_size_ratio``. A fast sprinter moves about a third of a torso per frame at 30 fps, far
    below the default step of one body size per frame (``max(1, 10 / fps)`` for slow frame rates).

    Args:
        points: ``(T, 15, 2)`` pixels. detected: ``(T,)`` bool. fps: frames per second.

    Returns:
        The jumps, in frame order.
    """
    if max_step is None:
        max_step = max(1.0, 10.0 / fps)
    idx = np.flatnonzero(detected)
    if len(idx) < 2:
        return []
    centre = 0.5 * (points[:, skeleton.NECK] + points[:, skeleton.MID_HIP])  # (T, 2)
    size = np.maximum(body_size(points), 1e-6)
    jumps: list[Jump] = []
    recent: list[float] = [float(size[idx[0]])]
    for a, b in zip(idx[:-1], idx[1:]):
        gap = int(b - a)
        ref = float(np.median(recent[-5:]))
        if gap <= max_frames_apart:
            disp = float(np.linalg.norm(centre[b] - centre[a])) / ref
            ratio = float(size[b]) / ref
            if disp > max_step * gap or not (1.0 / max_size_ratio <= ratio <= max_size_ratio):
                jumps.append(Jump(frame=int(b), before=int(a), displacement=disp, size_ratio=ratio))
                recent = []
        else:
            recent = []
        recent.append(float(size[b]))
    return jumps


#: left/right joint pairs the detector can swap, as two groups that swap independently
SWAP_GROUPS: tuple[tuple[tuple[int, int], ...], ...] = (
    (
        (skeleton.R_SHOULDER, skeleton.L_SHOULDER),
        (skeleton.R_ELBOW, skeleton.L_ELBOW),
        (skeleton.R_WRIST, skeleton.L_WRIST),
    ),
    ((skeleton.R_HIP, skeleton.L_HIP), (skeleton.R_KNEE, skeleton.L_KNEE), (skeleton.R_ANKLE, skeleton.L_ANKLE)),
)


def fix_left_right_swaps(
    points: np.ndarray,
    conf: np.ndarray,
    detected: np.ndarray,
    swap_cost: float = 0.01,
    mirror_channel: int | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Undo frames where the detector swapped a person's left and right joints.

    Pose estimators confuse a person seen from the front with one seen from behind (a bow, a
    head turned away, a plain figure): the left and right arms, or legs, trade labels for some
    frames, which in 2D is a jump of the whole limb across the body and after smoothing a limb
    folded through the torso. Per group (arms with shoulders, legs with hips) each detected frame
    is labelled as detected or swapped by dynamic programming over the clip: the cost is the
    group's joint displacement between consecutive detected frames, in body sizes, plus
    ``swap_cost`` per swapped frame, so the detector's labels stand unless continuity says
    otherwise. A real turn moves the joints continuously and keeps its labels; of two stretches
    that disagree, the shorter is relabelled.

    Args:
        points: ``(T, 15, C)``, pixels in the first two channels (further channels, such as 3D
            landmarks, are swapped with them). conf: ``(T, 15)``. detected: ``(T,)`` bool.
        swap_cost: cost of relabelling one frame, in body sizes of displacement.
        mirror_channel: a channel negated on relabelled joints: the depth of 3D landmarks, since a
            detector that took a front view for a back view placed them as the mirror image in depth.

    Returns:
        Points and confidences with the swaps undone, and the ``(T,)`` bool of frames changed.
    """
    pts = np.array(points, dtype=np.float64, copy=True)
    cf = np.array(conf, dtype=np.float64, copy=True)
    idx = np.flatnonzero(detected)
    changed = np.zeros(len(detected), dtype=bool)
    if len(idx) < 2:
        return pts, cf, changed
    sub = pts[idx, :, :2]
    size = np.maximum(body_size(sub), 1e-6)
    ref = 0.5 * (size[1:] + size[:-1])
    for group in SWAP_GROUPS:
        a = np.array([r for r, _ in group] + [left for _, left in group])
        b = np.array([left for _, left in group] + [r for r, _ in group])
        states = np.stack((sub[:, a], sub[:, b]), axis=1)  # (N, 2, J, 2): 0 as detected, 1 swapped
        step = (
            np.linalg.norm(states[1:, None] - states[:-1, :, None], axis=-1).mean(-1) / ref[:, None, None]
        )  # (N-1, from, to)
        state = two_state_path(step, np.array([0.0, swap_cost]))
        frames = idx[state == 1]
        if frames.size:
            pts[np.ix_(frames, a)] = points[np.ix_(frames, b)]
            cf[np.ix_(frames, a)] = conf[np.ix_(frames, b)]
            if mirror_channel is not None:
                pts[np.ix_(frames, a, [mirror_channel])] *= -1.0
            changed[frames] = True
    return pts, cf, changed


def find_gaps(detected: np.ndarray) -> list[Gap]:
    """Runs of frames with ``detected == False``, as inclusive frame ranges."""
    gaps: list[Gap] = []
    t = len(detected)
    k = 0
    while k < t:
        if detected[k]:
            k += 1
            continue
        s = k
        while k < t and not detected[k]:
            k += 1
        gaps.append(Gap(s, k - 1))
    return gaps


def fill_gaps(points: np.ndarray, conf: np.ndarray, detected: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[Gap]]:
    """Fill frames where nobody was detected; their confidence becomes 0.

    Interior gaps are linearly interpolated between the frames around them, gaps at the start or
    end hold the nearest detected pose.

    Args:
        points: ``(T, 15, 2)``. conf: ``(T, 15)``. detected: ``(T,)`` bool, at least one True.

    Returns:
        Filled points, confidences and the list of gaps.
    """
    points = np.array(points, dtype=np.float64, copy=True)
    conf = np.array(conf, dtype=np.float64, copy=True)
    gaps = find_gaps(detected)
    idx = np.flatnonzero(detected)
    if len(idx) == 0:
        raise ValueError("fill_gaps needs at least one detected frame")
    t = np.arange(len(detected), dtype=np.float64)
    flat = points.reshape(len(detected), -1)  # (T, 30)
    for c in range(flat.shape[1]):
        flat[:, c] = np.interp(t, idx.astype(np.float64), flat[idx, c])
    conf[~detected] = 0.0
    return flat.reshape(points.shape), conf, gaps


def savgol_smooth(points: np.ndarray, detected: np.ndarray, fps: float, window_s: float, order: int = 2) -> np.ndarray:
    """Smooth each detected stretch with a Savitzky–Golay filter of about ``window_s`` seconds.

    The window in frames is ``round(window_s * fps)`` made odd; windows shorter than
    ``order + 2`` frames leave the track as it is (so a 5 fps video is not smoothed by the default).

    Args:
        points: ``(T, 15, 2)``. detected: ``(T,)`` bool. fps: frames per second.
        window_s: window length in seconds (0 disables smoothing).

    Returns:
        Smoothed ``(T, 15, 2)`` (undetected frames unchanged).
    """
    out = np.array(points, dtype=np.float64, copy=True)
    window = int(round(window_s * fps))
    if window % 2 == 0:
        window += 1
    if window_s <= 0 or window < order + 2:
        return out
    k = 0
    t = len(detected)
    while k < t:
        if not detected[k]:
            k += 1
            continue
        s = k
        while k < t and detected[k]:
            k += 1
        out[s:k] = savgol(points[s:k], window, order)
    return out
