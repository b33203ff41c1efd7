"""BlazePose (full model) person landmarks and the 33 → 15 joint mapping.

Two backends give the same outputs:

* ``"onnx"``: the BlazePose networks of the mediapipe 0.10.21 wheel converted to ONNX (shipped in
  the package) run by onnxruntime, with MediaPipe's pipeline reimplemented in numpy
  (:mod:`mocanet_anim.pose.blazepose`); no mediapipe needed, any Python and numpy 2.
* ``"mediapipe"``: mediapipe 0.10.21's ``solutions.pose`` itself (``model_complexity=1``, whose
  weights ship inside its wheel), the reference.

The default (``backend=None``) is ``$MOCANET_POSE_BACKEND`` if set, else ``"onnx"`` where
onnxruntime is installed, else ``"mediapipe"``. Nothing is ever downloaded. The detector runs in
tracking mode (the person found in one frame is followed into the next); MediaPipe's own landmark
smoothing is off, the track is smoothed later by :mod:`mocanet_anim.pose.clean` with a filter the
user controls.

Landmarks come out in pixels of the frame given (x right, y down); MediaPipe's "left" is the
person's left, as is the canonical skeleton's ``l_*``.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import time

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim.errors import ConfigError

#: MediaPipe landmark index of each canonical joint; -1 for the two midpoints (neck, mid-hip).
MEDIAPIPE_INDEX: tuple[int, ...] = (
    0,  # nose
    -1,  # neck = mid-shoulders (11, 12)
    12,  # r_shoulder
    14,  # r_elbow
    16,  # r_wrist
    11,  # l_shoulder
    13,  # l_elbow
    15,  # l_wrist
    -1,  # mid_hip = mid-hips (23, 24)
    24,  # r_hip
    26,  # r_knee
    28,  # r_ankle
    23,  # l_hip
    25,  # l_knee
    27,  # l_ankle
)
NUM_LANDMARKS = 33
BACKENDS = ("onnx", "mediapipe")


def default_backend() -> str:
    """``$MOCANET_POSE_BACKEND``, else ``"onnx"`` where onnxruntime imports, else ``"mediapipe"``."""
    env = os.environ.get("MOCANET_POSE_BACKEND", "").strip().lower()
    if env:
        if env not in BACKENDS:
            raise ConfigError(f"MOCANET_POSE_BACKEND={env!r}: must be one of {', '.join(BACKENDS)}")
        return env
    import importlib.util  # noqa: PLC0415

    return "onnx" if importlib.util.find_spec("onnxruntime") is not None else "mediapipe"


def landmarks_to_canonical(points: np.ndarray, visibility: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Map MediaPipe's 33 landmarks onto the 15 canonical joints.

    Neck is the midpoint of the shoulders and mid-hip the midpoint of the hips; their confidence is
    the smaller of the two visibilities.

    Args:
        points: ``(..., 33, 2)`` landmark positions (any units).
        visibility: ``(..., 33)`` MediaPipe visibilities in [0, 1].

    Returns:
        ``(..., 15, 2)`` positions and ``(..., 15)`` confidences in [0, 1].
    """
    points = np.asarray(points, dtype=np.float64)
    visibility = np.asarray(visibility, dtype=np.float64)
    idx = np.array([max(i, 0) for i in MEDIAPIPE_INDEX])
    out = points[..., idx, :].copy()
    conf = visibility[..., idx].copy()
    out[..., skeleton.NECK, :] = 0.5 * (points[..., 11, :] + points[..., 12, :])
    conf[..., skeleton.NECK] = np.minimum(visibility[..., 11], visibility[..., 12])
    out[..., skeleton.MID_HIP, :] = 0.5 * (points[..., 23, :] + points[..., 24, :])
    conf[..., skeleton.MID_HIP] = np.minimum(visibility[..., 23], visibility[..., 24])
    return out, np.clip(conf, 0.0, 1.0)


class _QuietStderr:
    """Point file descriptor 2 at /dev/null until :meth:`restore` (idempotent).

    MediaPipe's native libraries log from background threads while they load their models, just
    after the graph starts; Python's own ``sys.stderr`` is unaffected when it is not descriptor 2.
    """

    def __init__(self) -> None:
        self._saved: int | None = None
        try:
            self._saved = os.dup(2)
            with open(os.devnull, "wb") as null:
                os.dup2(null.fileno(), 2)
        except OSError:
            self._saved = None

    def restore(self) -> None:
        if self._saved is not None:
            with contextlib.suppress(Exception):
                ctypes.CDLL(None).fflush(None)
            os.dup2(self._saved, 2)
            os.close(self._saved)
            self._saved = None


class PoseDetector:
    """One person's 33 landmarks per frame, from BlazePose full (tracking mode).

    Use as a context manager, or call :meth:`close`. Frames must be given in time order.

    Args:
        min_detection_confidence: person-detector threshold (MediaPipe's default 0.5).
        min_tracking_confidence: below this the tracker re-runs the detector (default 0.5).
        backend: ``"onnx"``, ``"mediapipe"`` or None (:func:`default_backend`).
    """

    def __init__(
        self,
        min_detection_confidence: float = 0.5,
        min_tracking_confidence: float = 0.5,
        backend: str | None = None,
    ) -> None:
        self.backend = backend or default_backend()
        if self.backend not in BACKENDS:
            raise ConfigError(f"pose backend {self.backend!r}: must be one of {', '.join(BACKENDS)}")
        self.world: np.ndarray | None = None
        self._frames = 0
        self._pose = None
        if self.backend == "onnx":
            from mocanet_anim.pose.blazepose import BlazePose  # noqa: PLC0415

            self._quiet = None
            self._onnx = BlazePose(min_detection_confidence, min_tracking_confidence, smooth_landmarks=False)
            return
        self._onnx = None
        os.environ.setdefault("GLOG_minloglevel", "2")
        os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
        self._quiet = _QuietStderr()
        self._started = time.monotonic()
        self._landmark_frames = 0
        try:
            import mediapipe as mp  # noqa: PLC0415 - heavy, imported on first use

            self._pose = mp.solutions.pose.Pose(
                static_image_mode=False,
                model_complexity=1,
                smooth_landmarks=False,
                enable_segmentation=False,
                min_detection_confidence=min_detection_confidence,
                min_tracking_confidence=min_tracking_confidence,
            )
        except BaseException:
            self._quiet.restore()
            raise

    def __enter__(self) -> PoseDetector:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Release MediaPipe's graph (or the ONNX sessions)."""
        self._onnx = None
        if self._pose is not None:
            self._pose.close()
            self._pose = None
        if self._quiet is not None:
            self._quiet.restore()

    def process(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Find the person in one RGB frame.

        Args:
            image: ``(H, W, 3)`` uint8 RGB.

        Returns:
            ``((33, 2) pixels, (33,) visibility)``, or None when nobody is found. MediaPipe's 3D
            world landmarks of the same frame are left in :attr:`world`: ``(33, 3)`` metres,
            hip-centred, x right, y down, z away from the camera (None when nobody is found).
        """
        h, w = image.shape[:2]
        if self._onnx is not None:
            self._frames += 1
            res = self._onnx.process(np.ascontiguousarray(image))
            self.world = None
            if res is None:
                return None
            self.world = res.world.astype(np.float64)
            pts = res.landmarks[:, :2] * np.array([w, h], dtype=np.float64)
            return pts, np.clip(res.landmarks[:, 3], 0.0, 1.0)
        result = self._pose.process(image)
        self._frames += 1
        self._landmark_frames += result.pose_landmarks is not None
        if self._landmark_frames >= 2 or (self._frames >= 10 and time.monotonic() - self._started > 1.0):
            self._quiet.restore()  # both models have loaded (or the detector alone keeps running)
        self.world = None
        if result.pose_landmarks is None:
            return None
        if result.pose_world_landmarks is not None:
            wl = result.pose_world_landmarks.landmark
            self.world = np.array([(p.x, p.y, p.z) for p in wl], dtype=np.float64)  # (33, 3) metres
        lm = result.pose_landmarks.landmark
        arr = np.array([(p.x, p.y, p.visibility) for p in lm], dtype=np.float64)  # (33, 3)
        pts = arr[:, :2] * np.array([w, h], dtype=np.float64)
        return pts, np.clip(arr[:, 2], 0.0, 1.0)
