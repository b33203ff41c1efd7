"""BlazePose (detector + full landmark network) on onnxruntime, with MediaPipe's pipeline in numpy.

The two networks are the ones the mediapipe 0.10.21 wheel carries (``pose_detection.tflite`` and
``pose_landmark_full.tflite``, Apache-2.0), converted once to ONNX by
``tools/convert_blazepose.py`` and shipped in :mod:`mocanet_anim.pose.models`. Around them, this
module reimplements what MediaPipe's ``pose_landmark_cpu`` graph does (``model_complexity=1``,
tracking mode), step by step:

1. person detection on the whole frame, letterboxed to 224x224 in [-1, 1]
   (``ImageToTensorCalculator``, zero border);
2. decoding of the 2254 SSD anchors' boxes and 4 key points, sigmoid scores, the score threshold
   (``min_detection_confidence``) and weighted non-maximum suppression (IoU 0.3);
3. the person ROI from the first detection's key points (mid-hip centre, the vector to the second
   key point gives size and rotation; x1.25, squared);
4. the ROI cropped by a perspective (affine) warp to 256x256 in [0, 1], replicated border;
5. 39 landmarks (33 + 6 auxiliary) x (x, y, z, visibility, presence) with sigmoid activations,
   refined from the 64x64 heatmaps (9x9 kernel: the proto default that 0.10.21 runs, not the 7 of
   the current graph text), projected back to the frame; 33 world landmarks
   rotated by the ROI's angle;
6. the pose presence flag (``min_tracking_confidence``): below it the frame has no pose and the next
   frame runs the detector again;
7. the next frame's ROI from the two auxiliary landmarks after MediaPipe's one-euro filter
   (min cutoff 0.01, beta 10, derivative cutoff 1, values scaled by the auxiliary ROI's size),
   x1.25 and squared;
8. optionally (``smooth_landmarks=True``, off in this project, as in
   :class:`~mocanet_anim.pose.detect.PoseDetector`) the landmark filters MediaPipe applies to the
   output: visibility low-pass (alpha 0.1) and one-euro (min cutoff 0.05, beta 80) on the image
   landmarks, one-euro (min cutoff 0.1, beta 40, unscaled) on the world landmarks.

Timestamps follow ``mediapipe.solutions``: 33 333 µs per call, whatever the video's frame rate,
so the filters behave as in the reference.

Several people: :meth:`BlazePose.detect_people` gives every person the detector finds (after
NMS), and :class:`BlazePose` can be started on a given ROI, so one tracker per person is possible
(see :mod:`mocanet_anim.pose.people`).

Steps 2 to 4 (anchors, decoding, NMS, the ROI and the crops) are in
:mod:`~mocanet_anim.pose.blazepose_detect`; its names are importable from here too.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

# re-exported: the names of the detection steps stay importable from this module
from mocanet_anim.pose.blazepose_detect import (
    DETECTOR_SIZE,
    Detections,
    Rect,
    decode_detections,
    pad_roi,
    rect_from_alignment_points,
    ssd_anchors,
    warp_crop,
    weighted_nms,
)
from mocanet_anim.pose.blazepose_detect import NUM_ANCHORS as NUM_ANCHORS
from mocanet_anim.pose.blazepose_detect import _numpy_warp as _numpy_warp
from mocanet_anim.pose.blazepose_detect import crop_matrix as crop_matrix
from mocanet_anim.pose.blazepose_detect import normalize_radians as normalize_radians

MODELS_DIR = Path(__file__).resolve().parent / "models"
DETECTOR_FILE = "pose_detection.onnx"
LANDMARK_FILE = "pose_landmark_full.onnx"

LANDMARK_SIZE = 256
NUM_LANDMARKS = 33
NUM_ALL_LANDMARKS = 39  # 33 + 2 auxiliary (ROI) + 4 unused
#: seconds between two calls, as ``mediapipe.solutions`` simulates (33333 µs)
FRAME_STEP_US = 33333


# ---------------------------------------------------------------------------------------------
# filters
# ---------------------------------------------------------------------------------------------


class OneEuroFilter:
    """MediaPipe's ``OneEuroFilter`` on an array of values (each element filtered on its own)."""

    def __init__(
        self, frequency: float = 30.0, min_cutoff: float = 1.0, beta: float = 0.0, derivate_cutoff: float = 1.0
    ) -> None:
        self.frequency = frequency
        self.min_cutoff = min_cutoff
        self.beta = beta
        self.derivate_cutoff = derivate_cutoff
        self.last_time = 0
        self.raw: np.ndarray | None = None
        self.x: np.ndarray | None = None
        self.dx: np.ndarray | None = None

    def _alpha(self, cutoff):
        te = 1.0 / self.frequency
        tau = 1.0 / (2 * math.pi * cutoff)
        return 1.0 / (1.0 + tau / te)

    def apply(self, timestamp_ns: int, value_scale: float, value: np.ndarray) -> np.ndarray:
        value = np.asarray(value, dtype=np.float64)
        if self.last_time >= timestamp_ns:
            return value
        if self.last_time != 0 and timestamp_ns != 0:
            self.frequency = 1.0 / ((timestamp_ns - self.last_time) * 1e-9)
        self.last_time = timestamp_ns
        dvalue = (value - self.raw) * value_scale * self.frequency if self.raw is not None else np.zeros_like(value)
        a_d = self._alpha(self.derivate_cutoff)
        self.dx = dvalue if self.dx is None else a_d * dvalue + (1 - a_d) * self.dx
        cutoff = self.min_cutoff + self.beta * np.abs(self.dx)
        a = self._alpha(cutoff)
        self.x = value if self.x is None else a * value + (1 - a) * self.x
        self.raw = value
        return self.x


class LandmarksSmoother:
    """``LandmarksSmoothingCalculator`` with a one-euro filter (pixels in, pixels out; reset on loss).

    The value scale is 1 / the object scale: given (MediaPipe's ``OBJECT_SCALE_ROI``, the size of
    the ROI of the auxiliary landmarks), or else the mean of the points' bounding-box sides; none
    with ``scale_by_object=False`` (world landmarks).
    """

    def __init__(self, min_cutoff: float, beta: float, derivate_cutoff: float, scale_by_object: bool = True) -> None:
        self.params = (min_cutoff, beta, derivate_cutoff)
        self.scale_by_object = scale_by_object
        self.filter: OneEuroFilter | None = None

    def reset(self) -> None:
        self.filter = None

    def apply(self, timestamp_ns: int, points: np.ndarray, object_scale: float | None = None) -> np.ndarray:
        if self.filter is None:
            self.filter = OneEuroFilter(30.0, *self.params)
        value_scale = 1.0
        if self.scale_by_object:
            size = object_scale
            if size is None:
                size = ((points[:, 0].max() - points[:, 0].min()) + (points[:, 1].max() - points[:, 1].min())) / 2.0
            if size < 1e-6:
                return points
            value_scale = 1.0 / size
        return self.filter.apply(timestamp_ns, value_scale, points)


class LowPass:
    """``VisibilitySmoothingCalculator`` (low-pass, alpha) on an array; reset on loss."""

    def __init__(self, alpha: float) -> None:
        self.alpha = alpha
        self.state: np.ndarray | None = None

    def reset(self) -> None:
        self.state = None

    def apply(self, value: np.ndarray) -> np.ndarray:
        value = np.asarray(value, dtype=np.float64)
        self.state = value if self.state is None else self.alpha * value + (1 - self.alpha) * self.state
        return self.state


# ---------------------------------------------------------------------------------------------
# the networks
# ---------------------------------------------------------------------------------------------


def _session(path: Path, threads: int | None):
    try:
        import onnxruntime as ort  # noqa: PLC0415
    except ImportError as exc:  # pragma: no cover
        raise ImportError("the ONNX pose backend needs onnxruntime (pip install onnxruntime)") from exc
    if not path.is_file():
        raise FileNotFoundError(f"{path}: BlazePose ONNX model missing (run tools/convert_blazepose.py)")
    n = threads if threads is not None else int(os.environ.get("MOCANET_POSE_THREADS", "0") or 0)
    if n <= 0:  # half the cores (1 to 4): the rest decode the video; on 2 cores 1 thread was fastest
        n = max(1, min(4, (os.cpu_count() or 2) // 2))

    def options(level) -> Any:
        so = ort.SessionOptions()
        so.intra_op_num_threads = n
        so.inter_op_num_threads = 1
        # no busy-waiting between the small kernels: on a loaded machine spinning threads only compete
        so.add_session_config_entry("session.intra_op.allow_spinning", "0")
        so.graph_optimization_level = level
        so.log_severity_level = 3
        return so

    providers = ["CPUExecutionProvider"]
    cached = _optimized_path(path, ort.__version__)
    if cached is not None and cached.is_file():
        try:  # the graph optimised on this machine before: loads in a fifth of the time, same kernels
            return ort.InferenceSession(
                str(cached), sess_options=options(ort.GraphOptimizationLevel.ORT_DISABLE_ALL), providers=providers
            )
        except Exception:  # noqa: BLE001 - a damaged cache entry: optimise again, below
            pass
    so = options(ort.GraphOptimizationLevel.ORT_ENABLE_ALL)
    tmp = None
    if cached is not None:
        try:
            cached.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{cached.name}.", suffix=".tmp", dir=cached.parent)
            os.close(fd)
            so.optimized_model_filepath = tmp
        except OSError:  # no writable cache: optimise every time
            tmp = None
    try:
        sess = ort.InferenceSession(str(path), sess_options=so, providers=providers)
        if tmp is not None and cached is not None and os.path.getsize(tmp) > 0:
            os.replace(tmp, cached)
            tmp = None
    finally:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
    return sess


def _optimized_path(path: Path, ort_version: str) -> Path | None:
    """Where the graph of ``path``, as onnxruntime ``ort_version`` optimises it for this CPU, is cached
    (``<cache>/ort``, :func:`mocanet_anim._fsutil.cache_root`); None when the model cannot be read.

    onnxruntime's full optimisation (fused and re-laid-out kernels) takes about 0.08 s per network
    at every start and its result depends on the CPU, so the key is the model file (its path, size
    and modification time: a model replaced in place is optimised again; hashing its 6 MB at every
    worker start would cost more than half of what the cache saves), the onnxruntime version and the
    CPU's model and feature flags."""
    import hashlib  # noqa: PLC0415
    import platform  # noqa: PLC0415

    from mocanet_anim._fsutil import cache_root  # noqa: PLC0415

    try:
        st = path.resolve().stat()
    except OSError:
        return None
    h = hashlib.sha256(f"{path.resolve()}|{st.st_size}|{st.st_mtime_ns}".encode())
    h.update(f"|{ort_version}|{platform.machine()}|".encode())
    with contextlib.suppress(OSError):
        with open("/proc/cpuinfo", "rb") as fh:
            for line in fh:
                if line.startswith((b"model name", b"flags")):
                    h.update(line)
                if line.startswith(b"flags"):
                    break
    return cache_root() / "ort" / f"{path.stem}-{h.hexdigest()[:20]}.onnx"


class Networks:
    """The two ONNX sessions and their I/O names (shared by several trackers)."""

    def __init__(self, models_dir: Path | None = None, threads: int | None = None) -> None:
        d = Path(models_dir) if models_dir is not None else MODELS_DIR
        self.detector = _session(d / DETECTOR_FILE, threads)
        self.landmark = _session(d / LANDMARK_FILE, threads)
        self.det_in = self.detector.get_inputs()[0].name
        self.lm_in = self.landmark.get_inputs()[0].name
        self.det_nchw = self.detector.get_inputs()[0].shape[1] == 3
        self.lm_nchw = self.landmark.get_inputs()[0].shape[1] == 3
        self._det_out = self._sort_outputs(self.detector, {"boxes": 12, "scores": 1})
        self._lm_out = self._landmark_outputs()
        self.anchors = ssd_anchors()

    @staticmethod
    def _sort_outputs(sess, want: dict[str, int]) -> dict[str, str]:
        out = {}
        for o in sess.get_outputs():
            for k, last in want.items():
                if o.shape and o.shape[-1] == last and k not in out:
                    out[k] = o.name
                    break
        return out

    def _landmark_outputs(self) -> dict[str, str]:
        out: dict[str, str] = {}
        for o in self.landmark.get_outputs():
            shape = [d if isinstance(d, int) else -1 for d in o.shape]
            numel = int(np.prod([d for d in shape if d > 0]))
            if numel == 195 and "landmarks" not in out:
                out["landmarks"] = o.name  # (1, 195): 39 x 5 image landmarks (first of the two)
            elif numel == 117:
                out["world"] = o.name
            elif numel == 1:
                out["flag"] = o.name
            elif numel == 64 * 64 * 39:
                out["heatmap"] = o.name
        return out

    def detect(self, image: np.ndarray, min_score: float, tiles: bool = False) -> Detections:
        """Every person in the frame (normalised to the frame), best first.

        The whole frame is letterboxed to 224x224 as MediaPipe does. With ``tiles``, square tiles
        along the frame's long side (as many as it is times longer than the short one, rounded
        up) are searched too, in the same batch, and all detections merged by the weighted NMS:
        people that are small in a wide frame (a face of less than about 8 detector pixels) are
        then found as well. One person's tracking (MediaPipe's behaviour) uses no tiles.
        """
        h, w = image.shape[:2]
        regions = [(w / 2.0, h / 2.0, float(w), float(h))]
        if tiles and max(w, h) > 1.2 * min(w, h):
            side = float(min(w, h))
            n = int(math.ceil(max(w, h) / side))
            for c in np.linspace(side / 2.0, max(w, h) - side / 2.0, n):
                regions.append((c, h / 2.0, side, side) if w >= h else (w / 2.0, c, side, side))
        crops, maps = [], []
        for cx, cy, rw, rh in regions:
            pw, ph, pad = pad_roi(rw, rh, DETECTOR_SIZE, DETECTOR_SIZE)
            crops.append(warp_crop(image, (cx, cy, pw, ph, 0.0), DETECTOR_SIZE, DETECTOR_SIZE, zero_border=True))
            maps.append((cx, cy, pw, ph))
        x = np.stack(crops).astype(np.float32) * np.float32(2.0 / 255.0) - np.float32(1.0)
        if self.det_nchw:
            x = x.transpose(0, 3, 1, 2)
        outs = self.detector.run(
            [self._det_out["boxes"], self._det_out["scores"]], {self.det_in: np.ascontiguousarray(x)}
        )
        parts = []
        for k, (cx, cy, pw, ph) in enumerate(maps):
            d = decode_detections(outs[0][k], outs[1][k], self.anchors, min_score)
            # crop-normalised -> frame-normalised (the crop is the padded region, axis-aligned)
            x0, y0 = (cx - pw / 2.0) / w, (cy - ph / 2.0) / h
            sx, sy = pw / w, ph / h
            d.boxes = d.boxes * [sx, sy, sx, sy] + [x0, y0, x0, y0]
            d.keypoints = d.keypoints * [sx, sy] + [x0, y0]
            parts.append(d)
        if len(parts) == 1:
            merged = parts[0]
        else:
            merged = Detections(
                np.concatenate([p.boxes for p in parts]).reshape(-1, 4),
                np.concatenate([p.keypoints for p in parts]).reshape(-1, 4, 2),
                np.concatenate([p.scores for p in parts]),
            )
        return weighted_nms(merged, 0.3)

    def landmarks(self, crops: np.ndarray) -> dict[str, np.ndarray]:
        """Run the landmark network on ``(B, 256, 256, 3)`` float32 crops in [0, 1]."""
        x = crops.transpose(0, 3, 1, 2) if self.lm_nchw else crops
        names = [self._lm_out[k] for k in ("landmarks", "flag", "heatmap", "world")]
        res = self.landmark.run(names, {self.lm_in: np.ascontiguousarray(x, dtype=np.float32)})
        hm = res[2]
        if hm.ndim == 4 and hm.shape[1] == NUM_ALL_LANDMARKS and hm.shape[-1] != NUM_ALL_LANDMARKS:
            hm = hm.transpose(0, 2, 3, 1)  # NCHW -> NHWC
        b = crops.shape[0]
        return {
            "landmarks": res[0].reshape(b, NUM_ALL_LANDMARKS, 5),
            "flag": res[1].reshape(b),
            "heatmap": hm.reshape(b, 64, 64, NUM_ALL_LANDMARKS),
            "world": res[3].reshape(b, NUM_ALL_LANDMARKS, 3),
        }


def _sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


def refine_from_heatmap(lm: np.ndarray, heatmap: np.ndarray, kernel: int = 9, min_conf: float = 0.5) -> np.ndarray:
    """``RefineLandmarksFromHeatmapCalculator``: x, y (normalised to the crop) from the heatmaps.

    For each landmark, the sigmoid of its heatmap in a ``kernel x kernel`` window around the
    landmark's cell (cut at the heatmap's edges) weights the cell indices; the landmark moves to
    that mean if the window's largest confidence is at least ``min_conf``. Landmarks outside the
    heatmap are kept.
    """
    hh, hw, nc = heatmap.shape
    out = lm.copy()
    off = (kernel - 1) // 2
    col = np.trunc(lm[:nc, 0] * hw).astype(np.int64)  # C++ float -> int truncates toward zero
    row = np.trunc(lm[:nc, 1] * hh).astype(np.int64)
    inside = (col >= 0) & (col < hw) & (row >= 0) & (row < hh)
    idx = np.nonzero(inside)[0]
    if idx.size == 0:
        return out
    d = np.arange(-off, off + 1)
    rr = row[idx, None, None] + d[None, :, None]  # (n, k, 1)
    cc = col[idx, None, None] + d[None, None, :]  # (n, 1, k)
    valid = (rr >= 0) & (rr < hh) & (cc >= 0) & (cc < hw)
    vals = heatmap[np.clip(rr, 0, hh - 1), np.clip(cc, 0, hw - 1), idx[:, None, None]].astype(np.float64)
    conf = np.where(valid, 1.0 / (1.0 + np.exp(-vals)), 0.0)  # outside the heatmap: no weight
    total = conf.sum(axis=(1, 2))
    best = conf.max(axis=(1, 2))
    ok = (best >= min_conf) & (total > 0)
    wc = (conf * cc).sum(axis=(1, 2))
    wr = (conf * rr).sum(axis=(1, 2))
    sel = idx[ok]
    out[sel, 0] = wc[ok] / hw / total[ok]
    out[sel, 1] = wr[ok] / hh / total[ok]
    return out


@dataclass
class PoseResult:
    """One person's pose in one frame.

    Attributes:
        landmarks: ``(33, 5)`` normalised x, y (to the frame), z (x-scaled), visibility, presence.
        world: ``(33, 3)`` metres, hip-centred (x right, y down, z away from the camera).
        presence: the pose presence score.
        roi: the rectangle the landmarks were found in.
        auxiliary: ``(2, 2)`` normalised auxiliary (ROI) landmarks, unfiltered.
    """

    landmarks: np.ndarray
    world: np.ndarray
    presence: float
    roi: Rect
    auxiliary: np.ndarray


def landmarks_in_roi(nets: Networks, image: np.ndarray, rois: list[Rect]) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Landmarks of each ROI (batched): ``[(39x5 landmarks normalised to the frame, 33x3 world, presence)]``."""
    h, w = image.shape[:2]
    crops, pads = [], []
    for roi in rois:
        cx, cy, rw, rh, rot = roi.pixels(w, h)
        pw, ph, pad = pad_roi(rw, rh, LANDMARK_SIZE, LANDMARK_SIZE)
        crops.append(warp_crop(image, (cx, cy, pw, ph, rot), LANDMARK_SIZE, LANDMARK_SIZE, zero_border=False))
        pads.append(pad)
    x = np.stack(crops).astype(np.float32) * np.float32(1.0 / 255.0)
    out = nets.landmarks(x)
    results = []
    for k, roi in enumerate(rois):
        raw = out["landmarks"][k].astype(np.float64)
        lm = np.empty((NUM_ALL_LANDMARKS, 5))
        lm[:, 0] = raw[:, 0] / LANDMARK_SIZE
        lm[:, 1] = raw[:, 1] / LANDMARK_SIZE
        lm[:, 2] = raw[:, 2] / LANDMARK_SIZE
        lm[:, 3] = _sigmoid(raw[:, 3])
        lm[:, 4] = _sigmoid(raw[:, 4])
        lm = refine_from_heatmap(lm, out["heatmap"][k])
        pad_l, pad_t, pad_r, pad_b = pads[k]
        lm[:, 0] = (lm[:, 0] - pad_l) / (1.0 - pad_l - pad_r)
        lm[:, 1] = (lm[:, 1] - pad_t) / (1.0 - pad_t - pad_b)
        lm[:, 2] = lm[:, 2] / (1.0 - pad_l - pad_r)
        # LandmarkProjectionCalculator
        c, s = math.cos(roi.rotation), math.sin(roi.rotation)
        px, py = lm[:, 0] - 0.5, lm[:, 1] - 0.5
        lm[:, 0] = (c * px - s * py) * roi.width + roi.x_center
        lm[:, 1] = (s * px + c * py) * roi.height + roi.y_center
        lm[:, 2] = lm[:, 2] * roi.width
        wl = out["world"][k].astype(np.float64)[:NUM_LANDMARKS]
        world = np.stack([c * wl[:, 0] - s * wl[:, 1], s * wl[:, 0] + c * wl[:, 1], wl[:, 2]], axis=-1)
        results.append((lm, world, float(out["flag"][k])))
    return results


class BlazePose:
    """One person followed through frames, as MediaPipe's ``Pose(model_complexity=1)`` in tracking mode.

    Args:
        min_detection_confidence: detector score threshold.
        min_tracking_confidence: pose presence threshold; below it the next frame re-detects.
        smooth_landmarks: apply MediaPipe's output landmark filters (off in this project).
        networks: share loaded sessions between trackers.
        static_image_mode: detect on every frame (no tracking, no filters).
    """

    def __init__(
        self,
        min_detection_confidence: float = 0.5,
        min_tracking_confidence: float = 0.5,
        smooth_landmarks: bool = False,
        networks: Networks | None = None,
        static_image_mode: bool = False,
    ) -> None:
        self.nets = networks if networks is not None else Networks()
        self.min_det = float(min_detection_confidence)
        self.min_track = float(min_tracking_confidence)
        self.smooth = bool(smooth_landmarks)
        self.static = bool(static_image_mode)
        self.timestamp_us = 0
        self.prev_roi: Rect | None = None
        self.last_detection_frame = False
        self._aux_vis = LowPass(0.1)
        # the filters of mediapipe 0.10.21's PoseLandmarkFiltering graph
        self._aux = LandmarksSmoother(0.01, 10.0, 1.0)
        self._vis = LowPass(0.1)
        self._lm = LandmarksSmoother(0.05, 80.0, 1.0)
        self._world_vis = LowPass(0.1)
        self._world = LandmarksSmoother(0.1, 40.0, 1.0, scale_by_object=False)

    def reset(self, roi: Rect | None = None) -> None:
        """Forget the tracked person (or start from ``roi`` on the next frame)."""
        self.prev_roi = roi
        for f in (self._aux_vis, self._aux, self._vis, self._lm, self._world_vis, self._world):
            f.reset()

    def _lost(self) -> None:
        self.reset(None)

    def process(self, image: np.ndarray) -> PoseResult | None:
        """The person in one RGB ``(H, W, 3)`` uint8 frame, or None (frames in time order)."""
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise ValueError(f"expected an (H, W, 3) uint8 RGB image, got {image.shape} {image.dtype}")
        self.tick()
        h, w = image.shape[:2]
        roi = None if self.static else self.prev_roi
        self.last_detection_frame = roi is None
        if roi is None:
            det = self.nets.detect(image, self.min_det)
            if not len(det):
                self._lost()
                return None
            roi = rect_from_alignment_points(det.keypoints[0, 0], det.keypoints[0, 1], (w, h), 1.25)
        lm, world, flag = landmarks_in_roi(self.nets, image, [roi])[0]
        return self.accept((w, h), roi, lm, world, flag)

    def accept(
        self, image_size: tuple[int, int], roi: Rect, lm: np.ndarray, world: np.ndarray, flag: float
    ) -> PoseResult | None:
        """The second half of :meth:`process`: the landmark network's result for ``roi`` (from
        :func:`landmarks_in_roi`) checked against the presence threshold, the next frame's ROI
        from the filtered auxiliary landmarks, the optional output filters. For callers that run
        several people's ROIs in one batch; call :meth:`tick` once per frame before it.
        """
        w, h = image_size
        if flag < self.min_track:
            self._lost()
            return None
        aux = lm[NUM_LANDMARKS : NUM_LANDMARKS + 2, :2].copy()
        ts_ns = self.timestamp_us * 1000
        # object scale of the filters: the size of the auxiliary landmarks' (unscaled) ROI, pixels
        scale = 2.0 * math.hypot((aux[1, 0] - aux[0, 0]) * w, (aux[1, 1] - aux[0, 1]) * h)
        if not self.static:
            # next frame's ROI: the auxiliary landmarks after MediaPipe's (always on) one-euro filter
            pix = np.stack([aux[:, 0] * w, aux[:, 1] * h, lm[NUM_LANDMARKS : NUM_LANDMARKS + 2, 2] * w], axis=-1)
            filt = self._aux.apply(ts_ns, pix, scale)
            self.prev_roi = rect_from_alignment_points(filt[0, :2] / [w, h], filt[1, :2] / [w, h], (w, h), 1.25)
        out = lm[:NUM_LANDMARKS].copy()
        if self.smooth and not self.static:
            out[:, 3] = self._vis.apply(out[:, 3])
            pix = np.stack([out[:, 0] * w, out[:, 1] * h, out[:, 2] * w], axis=-1)
            pix = self._lm.apply(ts_ns, pix, scale)
            out[:, 0], out[:, 1], out[:, 2] = pix[:, 0] / w, pix[:, 1] / h, pix[:, 2] / w
            world = self._world.apply(ts_ns, world)
        return PoseResult(landmarks=out, world=world, presence=flag, roi=roi, auxiliary=aux)

    def tick(self) -> None:
        """Advance the simulated clock by one frame (what :meth:`process` does first)."""
        self.timestamp_us += FRAME_STEP_US

    def detect_people(self, image: np.ndarray, tiles: bool = True) -> tuple[Detections, list[Rect]]:
        """Every person the detector finds in a frame, and the landmark ROI of each."""
        h, w = image.shape[:2]
        det = self.nets.detect(image, self.min_det, tiles=tiles)
        rois = [
            rect_from_alignment_points(det.keypoints[i, 0], det.keypoints[i, 1], (w, h), 1.25) for i in range(len(det))
        ]
        return det, rois
