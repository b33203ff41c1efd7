"""BlazePose's geometry in numpy: the detector's SSD anchors, box decoding and weighted NMS, the person
ROI and the crops (steps 2 to 4 of :mod:`mocanet_anim.pose.blazepose`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

DETECTOR_SIZE = 224
NUM_ANCHORS = 2254


# ---------------------------------------------------------------------------------------------
# anchors, decoding, NMS
# ---------------------------------------------------------------------------------------------


def ssd_anchors(
    input_size: int = DETECTOR_SIZE,
    strides: tuple[int, ...] = (8, 16, 32, 32, 32),
    offset: float = 0.5,
    anchors_per_layer: int = 2,
) -> np.ndarray:
    """Anchor centres ``(2254, 2)`` (x, y in [0, 1]) of the pose detector.

    As ``SsdAnchorsCalculator`` with MediaPipe's pose options (5 layers, aspect ratio 1 plus the
    interpolated one, fixed anchor size): consecutive layers of equal stride share one grid, the
    anchors of a cell are consecutive, cells are in row-major order.
    """
    out: list[np.ndarray] = []
    i = 0
    while i < len(strides):
        j = i
        while j < len(strides) and strides[j] == strides[i]:
            j += 1
        n = (j - i) * anchors_per_layer
        fm = int(math.ceil(input_size / strides[i]))
        ys, xs = np.meshgrid(np.arange(fm), np.arange(fm), indexing="ij")
        centers = np.stack([(xs + offset) / fm, (ys + offset) / fm], axis=-1).reshape(-1, 1, 2)
        out.append(np.repeat(centers, n, axis=1).reshape(-1, 2))
        i = j
    return np.concatenate(out).astype(np.float64)


@dataclass
class Detections:
    """Person detections in normalised coordinates of an image.

    Attributes:
        boxes: ``(N, 4)`` xmin, ymin, xmax, ymax (the face box).
        keypoints: ``(N, 4, 2)`` mid-hip centre, full-body size/rotation point, mid-shoulder centre,
            upper-body size/rotation point.
        scores: ``(N,)`` in [0, 1], best first.
    """

    boxes: np.ndarray
    keypoints: np.ndarray
    scores: np.ndarray

    def __len__(self) -> int:
        return int(len(self.scores))

    def take(self, idx) -> Detections:
        return Detections(self.boxes[idx], self.keypoints[idx], self.scores[idx])


def decode_detections(
    raw_boxes: np.ndarray, raw_scores: np.ndarray, anchors: np.ndarray, min_score: float
) -> Detections:
    """Decode the detector's ``(2254, 12)`` regressors and ``(2254,)`` logits (``TensorsToDetections``).

    Boxes are (x centre, y centre, w, h) and the 4 key points (x, y), in 224-pixel units relative to
    each anchor centre (fixed anchor size 1); scores are ``sigmoid(clip(logit, -100, 100))``.
    """
    raw_boxes = np.asarray(raw_boxes, dtype=np.float64).reshape(-1, 12)
    logits = np.clip(np.asarray(raw_scores, dtype=np.float64).reshape(-1), -100.0, 100.0)
    scores = 1.0 / (1.0 + np.exp(-logits))
    keep = np.nonzero(scores >= min_score)[0]
    s = float(DETECTOR_SIZE)
    rb = raw_boxes[keep]
    an = anchors[keep]
    xc = rb[:, 0] / s + an[:, 0]
    yc = rb[:, 1] / s + an[:, 1]
    w = rb[:, 2] / s
    h = rb[:, 3] / s
    boxes = np.stack([xc - w / 2, yc - h / 2, xc + w / 2, yc + h / 2], axis=-1)
    kps = rb[:, 4:12].reshape(-1, 4, 2) / s + an[:, None, :]
    return Detections(boxes, kps, scores[keep])


def _iou(box: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    ix0 = np.maximum(box[0], boxes[:, 0])
    iy0 = np.maximum(box[1], boxes[:, 1])
    ix1 = np.minimum(box[2], boxes[:, 2])
    iy1 = np.minimum(box[3], boxes[:, 3])
    inter = np.clip(ix1 - ix0, 0, None) * np.clip(iy1 - iy0, 0, None)
    area = (box[2] - box[0]) * (box[3] - box[1])
    areas = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    union = area + areas - inter
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where((inter > 0) & (union > 0), inter / np.where(union > 0, union, 1.0), 0.0)
    return out


def weighted_nms(det: Detections, iou_threshold: float = 0.3, max_detections: int = -1) -> Detections:
    """MediaPipe's WEIGHTED non-maximum suppression.

    Detections are taken best first; every remaining one overlapping the best by IoU > threshold
    (the best included) is merged into it: box and key points averaged with the scores as weights,
    the best one's score kept.
    """
    order = np.argsort(-det.scores, kind="stable")
    boxes, kps, scores = [], [], []
    remaining = order
    while remaining.size:
        top = remaining[0]
        sim = _iou(det.boxes[top], det.boxes[remaining])
        cand = remaining[sim > iou_threshold]
        rest = remaining[~(sim > iou_threshold)]
        if cand.size:
            w = det.scores[cand]
            tot = w.sum()
            boxes.append((det.boxes[cand] * w[:, None]).sum(0) / tot)
            kps.append((det.keypoints[cand] * w[:, None, None]).sum(0) / tot)
        else:
            boxes.append(det.boxes[top])
            kps.append(det.keypoints[top])
        scores.append(det.scores[top])
        if max_detections > 0 and len(scores) >= max_detections:
            break
        if rest.size == remaining.size:
            break
        remaining = rest
    if not scores:
        return Detections(np.zeros((0, 4)), np.zeros((0, 4, 2)), np.zeros(0))
    return Detections(np.array(boxes), np.array(kps), np.array(scores))


# ---------------------------------------------------------------------------------------------
# rectangles and crops
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Rect:
    """A rotated rectangle in normalised image coordinates (MediaPipe's ``NormalizedRect``).

    ``rotation`` is in radians, clockwise on screen (x right, y down).
    """

    x_center: float
    y_center: float
    width: float
    height: float
    rotation: float = 0.0

    def pixels(self, w: int, h: int) -> tuple[float, float, float, float, float]:
        return self.x_center * w, self.y_center * h, self.width * w, self.height * h, self.rotation


def normalize_radians(angle: float) -> float:
    return angle - 2 * math.pi * math.floor((angle + math.pi) / (2 * math.pi))


def rect_from_alignment_points(
    center: np.ndarray,
    scale_point: np.ndarray,
    image_size: tuple[int, int],
    scale: float,
    target_angle_deg: float = 90.0,
) -> Rect:
    """``AlignmentPointsRectsCalculator`` + ``RectTransformationCalculator`` (``square_long``).

    Args:
        center, scale_point: normalised (x, y) of the two alignment points.
        image_size: (width, height) in pixels.
        scale: enlargement of the squared rectangle.
    """
    w, h = image_size
    x0, y0 = float(center[0]) * w, float(center[1]) * h
    x1, y1 = float(scale_point[0]) * w, float(scale_point[1]) * h
    box = 2.0 * math.hypot(x1 - x0, y1 - y0)
    rotation = normalize_radians(math.radians(target_angle_deg) - math.atan2(-(y1 - y0), x1 - x0))
    long_side = max(box, box)  # square already (the box is box x box pixels)
    return Rect(x0 / w, y0 / h, long_side / w * scale, long_side / h * scale, rotation)


def _box_points(cx: float, cy: float, w: float, h: float, rotation: float) -> np.ndarray:
    """Corners of a rotated rect as ``cv2.boxPoints``: bottom-left, top-left, top-right, bottom-right."""
    c, s = math.cos(rotation), math.sin(rotation)
    local = np.array([[-w / 2, h / 2], [-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2]])
    rot = np.array([[c, -s], [s, c]])
    return (local @ rot.T + [cx, cy]).astype(np.float32)


def crop_matrix(roi_px: tuple[float, float, float, float, float], out_w: int, out_h: int) -> np.ndarray:
    """2x3 affine map from image pixels to the ``out_w x out_h`` crop of a rotated rect (pixels)."""
    cx, cy, w, h, rot = roi_px
    src = _box_points(cx, cy, w, h, rot).astype(np.float64)
    dst = np.array([[0, out_h], [0, 0], [out_w, 0], [out_w, out_h]], dtype=np.float64)
    # solve the affine map through 3 of the corners (the 4th is consistent: it is a rectangle)
    a = np.concatenate([src[:3], np.ones((3, 1))], axis=1)
    m = np.linalg.solve(a, dst[:3]).T
    return m


def pad_roi(w: float, h: float, out_w: int, out_h: int) -> tuple[float, float, tuple[float, float, float, float]]:
    """``PadRoi`` (keep aspect ratio): the padded ROI size and the letterbox padding (l, t, r, b)."""
    tensor_ar = out_h / out_w
    roi_ar = h / w
    if tensor_ar > roi_ar:
        vp = (1.0 - roi_ar / tensor_ar) / 2.0
        return w, w * tensor_ar, (0.0, vp, 0.0, vp)
    hp = (1.0 - tensor_ar / roi_ar) / 2.0
    return h / tensor_ar, h, (hp, 0.0, hp, 0.0)


try:  # opencv-contrib comes with mediapipe, opencv-python-headless without it
    import cv2 as _cv2
except ImportError:  # pragma: no cover - exercised where OpenCV is absent
    _cv2 = None


def warp_crop(image: np.ndarray, roi_px, out_w: int, out_h: int, zero_border: bool) -> np.ndarray:
    """The ``out_h x out_w x 3`` uint8 crop of a rotated rect (bilinear), as MediaPipe's OpenCV converter.

    With OpenCV this is ``getPerspectiveTransform`` on ``boxPoints`` then ``warpPerspective`` (the
    same calls as MediaPipe); without it, a numpy bilinear warp of the same geometry.
    """
    if _cv2 is not None:
        cx, cy, w, h, rot = roi_px
        src = _cv2.boxPoints(((float(cx), float(cy)), (float(w), float(h)), float(rot) * 180.0 / math.pi))
        dst = np.array([[0, out_h], [0, 0], [out_w, 0], [out_w, out_h]], dtype=np.float32)
        m = _cv2.getPerspectiveTransform(src.astype(np.float32), dst)
        border = _cv2.BORDER_CONSTANT if zero_border else _cv2.BORDER_REPLICATE
        return _cv2.warpPerspective(image, m, (out_w, out_h), flags=_cv2.INTER_LINEAR, borderMode=border)
    return _numpy_warp(image, crop_matrix(roi_px, out_w, out_h), out_w, out_h, zero_border)


def _numpy_warp(image: np.ndarray, m: np.ndarray, out_w: int, out_h: int, zero_border: bool) -> np.ndarray:
    inv = np.linalg.inv(np.vstack([m, [0, 0, 1]]))[:2]
    ys, xs = np.mgrid[0:out_h, 0:out_w].astype(np.float64)
    sx = inv[0, 0] * xs + inv[0, 1] * ys + inv[0, 2]
    sy = inv[1, 0] * xs + inv[1, 1] * ys + inv[1, 2]
    x0 = np.floor(sx).astype(np.int64)
    y0 = np.floor(sy).astype(np.int64)
    fx = (sx - x0)[..., None]
    fy = (sy - y0)[..., None]
    h, w = image.shape[:2]
    img = image.astype(np.float32)

    def at(yy, xx):
        if zero_border:
            ok = ((xx >= 0) & (xx < w) & (yy >= 0) & (yy < h))[..., None]
            return np.where(ok, img[np.clip(yy, 0, h - 1), np.clip(xx, 0, w - 1)], 0.0)
        return img[np.clip(yy, 0, h - 1), np.clip(xx, 0, w - 1)]

    out = (
        at(y0, x0) * (1 - fx) * (1 - fy)
        + at(y0, x0 + 1) * fx * (1 - fy)
        + at(y0 + 1, x0) * (1 - fx) * fy
        + at(y0 + 1, x0 + 1) * fx * fy
    )
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)
