"""Several people at once with the ONNX BlazePose networks: one tracker per person, identities kept.

:class:`MultiPoseTracker` follows every person the detector finds. Each person has its own
:class:`~mocanet_anim.pose.blazepose.BlazePose` state (ROI tracked from its previous landmarks,
MediaPipe's filters); the landmark network runs on all tracked people's crops of a frame in one
batch. Per frame:

1. the tracked people's ROIs go through the landmark network; a person whose pose presence falls
   below ``min_tracking_confidence`` becomes *dormant* (remembered, with its last position and
   velocity);
2. two trackers that landed on the same body (their landmarks within ``duplicate`` body sizes,
   which happens where people cross) are resolved: the one whose previous landmarks are closer to
   the result keeps it, the other becomes dormant — so a person walking in front of another does
   not take over the other's identity;
3. the detector runs when nobody is tracked, while someone is dormant, and every ``detect_every``
   frames otherwise; detections not on a tracked person are checked with the landmark network and
   matched to the dormant people by predicted position (constant velocity, Hungarian assignment),
   or start new people (at most ``max_people``).

Identities are small integers in order of first appearance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mocanet_anim.pose.blazepose import (
    FRAME_STEP_US,
    NUM_LANDMARKS,
    BlazePose,
    Networks,
    PoseResult,
    Rect,
    landmarks_in_roi,
    rect_from_alignment_points,
)


@dataclass
class Person:
    """One tracked person.

    Attributes:
        id: identity (1, 2, ... in order of first appearance).
        tracker: its BlazePose state (``prev_roi`` None while dormant).
        last: its latest result. last_frame / first_frame: frame indices.
        hips: recent ``(frame, x, y)`` mid-hip positions in pixels. size: body size in pixels.
    """

    id: int
    tracker: BlazePose
    last: PoseResult | None = None
    first_frame: int = 0
    last_frame: int = 0
    hips: list[tuple[int, float, float]] = field(default_factory=list)
    size: float = 0.0

    @property
    def active(self) -> bool:
        return self.tracker.prev_roi is not None

    def predict(self, frame: int) -> np.ndarray:
        """Mid-hip position (pixels) extrapolated to ``frame`` (constant velocity, capped at 1 s)."""
        f1, x1, y1 = self.hips[-1]
        if len(self.hips) < 2:
            return np.array([x1, y1])
        f0, x0, y0 = self.hips[max(0, len(self.hips) - 6)]
        if f1 == f0:
            return np.array([x1, y1])
        v = np.array([x1 - x0, y1 - y0]) / (f1 - f0)
        return np.array([x1, y1]) + v * min(frame - f1, 30)


def _hip(res: PoseResult, w: int, h: int) -> np.ndarray:
    return 0.5 * (res.landmarks[23, :2] + res.landmarks[24, :2]) * [w, h]


def _size(res: PoseResult, w: int, h: int) -> float:
    """Body size in pixels: the ROI's side before its 1.25 enlargement."""
    return float(res.roi.width * w / 1.25)


def _landmark_distance(a: PoseResult, b: PoseResult, w: int, h: int) -> float:
    """Median distance (pixels) of the 33 landmarks of two results."""
    return float(np.median(np.linalg.norm((a.landmarks[:, :2] - b.landmarks[:, :2]) * [w, h], axis=1)))


class MultiPoseTracker:
    """Every person in a video, each with its own identity (see the module docstring).

    Args:
        min_detection_confidence, min_tracking_confidence: as for one person.
        max_people: most people tracked at once (None: no limit).
        detect_every: frames between detector runs while everyone is tracked.
        max_dormant: frames a lost person is remembered for re-identification.
        duplicate: two trackers within this many body sizes (median landmark distance) are on
            the same person.
        match_distance: a re-detected person is matched to a dormant one whose predicted mid-hip
            is within this many body sizes.
        networks: shared ONNX sessions.
    """

    def __init__(
        self,
        min_detection_confidence: float = 0.5,
        min_tracking_confidence: float = 0.5,
        max_people: int | None = None,
        detect_every: int = 5,
        max_dormant: int = 90,
        duplicate: float = 0.15,
        match_distance: float = 1.5,
        networks: Networks | None = None,
    ) -> None:
        self.nets = networks if networks is not None else Networks()
        self.min_det = float(min_detection_confidence)
        self.min_track = float(min_tracking_confidence)
        self.max_people = max_people
        self.detect_every = max(1, int(detect_every))
        self.max_dormant = int(max_dormant)
        self.duplicate = float(duplicate)
        self.match_distance = float(match_distance)
        self.people: list[Person] = []
        self.frame = -1
        self.timestamp_us = 0
        self._next_id = 1

    def _new_tracker(self) -> BlazePose:
        t = BlazePose(self.min_det, self.min_track, networks=self.nets)
        t.timestamp_us = self.timestamp_us
        return t

    def _record(self, p: Person, res: PoseResult, w: int, h: int) -> None:
        p.last = res
        p.last_frame = self.frame
        hx, hy = _hip(res, w, h)
        p.hips.append((self.frame, float(hx), float(hy)))
        del p.hips[:-10]
        p.size = _size(res, w, h)

    def process(self, image: np.ndarray) -> dict[int, PoseResult]:
        """Everyone found in one RGB ``(H, W, 3)`` uint8 frame: ``{person id: result}``."""
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise ValueError(f"expected an (H, W, 3) uint8 RGB image, got {image.shape} {image.dtype}")
        image = np.ascontiguousarray(image)
        self.frame += 1
        self.timestamp_us += FRAME_STEP_US
        h, w = image.shape[:2]
        for p in self.people:
            p.tracker.tick()
        out: dict[int, PoseResult] = {}

        # 1. tracked people, one batch
        active = [p for p in self.people if p.active]
        went_dormant = False
        if active:
            raw = landmarks_in_roi(self.nets, image, [p.tracker.prev_roi for p in active])
            for p, (lm, world, flag) in zip(active, raw):
                roi = p.tracker.prev_roi
                res = p.tracker.accept((w, h), roi, lm, world, flag)
                if res is None:
                    went_dormant = True
                    continue
                out[p.id] = res

        # 2. two trackers on one body: the closer to its own past keeps it
        ids = sorted(out)
        by_id = {p.id: p for p in self.people}
        for i, a in enumerate(ids):
            for b in ids[i + 1:]:
                if a not in out or b not in out:
                    continue
                size = max(_size(out[a], w, h), _size(out[b], w, h), 1.0)
                if _landmark_distance(out[a], out[b], w, h) > self.duplicate * size:
                    continue
                pa, pb = by_id[a], by_id[b]
                da = _landmark_distance(out[a], pa.last, w, h) if pa.last is not None else math.inf
                db = _landmark_distance(out[b], pb.last, w, h) if pb.last is not None else math.inf
                loser = pb if da <= db else pa
                loser.tracker.reset(None)
                del out[loser.id]
                went_dormant = True
        for pid, res in out.items():
            self._record(by_id[pid], res, w, h)

        # 3. detection: new people and the return of dormant ones
        dormant = [p for p in self.people if not p.active and self.frame - p.last_frame <= self.max_dormant]
        need = (not out) or bool(dormant) or went_dormant or self.frame % self.detect_every == 0
        room = self.max_people is None or len(out) < self.max_people
        if need and room:
            self._detect(image, out, dormant)
        return out

    def _detect(self, image: np.ndarray, out: dict[int, PoseResult], dormant: list[Person]) -> None:
        h, w = image.shape[:2]
        det = self.nets.detect(image, self.min_det, tiles=True)
        if not len(det):
            return
        tracked = [(pid, _hip(r, w, h), _size(r, w, h)) for pid, r in out.items()]
        cand_rois: list[Rect] = []
        for i in range(len(det)):
            hip = det.keypoints[i, 0] * [w, h]
            if any(np.linalg.norm(hip - c) < 0.35 * max(s, 1.0) for _, c, s in tracked):
                continue
            cand_rois.append(rect_from_alignment_points(det.keypoints[i, 0], det.keypoints[i, 1], (w, h), 1.25))
        if not cand_rois:
            return
        raw = landmarks_in_roi(self.nets, image, cand_rois)
        found: list[tuple[BlazePose, PoseResult]] = []
        for roi, (lm, world, flag) in zip(cand_rois, raw):
            t = self._new_tracker()
            res = t.accept((w, h), roi, lm, world, flag)
            if res is None:
                continue
            size = max(_size(res, w, h), 1.0)
            dup = any(_landmark_distance(res, r, w, h) <= self.duplicate * max(size, _size(r, w, h)) for r in out.values())
            dup = dup or any(_landmark_distance(res, r, w, h) <= self.duplicate * size for _, r in found)
            if not dup:
                found.append((t, res))
        if not found:
            return
        # match the new poses to dormant people by predicted position (Hungarian assignment)
        assigned: dict[int, Person] = {}
        if dormant:
            from scipy.optimize import linear_sum_assignment  # noqa: PLC0415

            cost = np.full((len(found), len(dormant)), 1e6)
            for i, (_, res) in enumerate(found):
                hip, size = _hip(res, w, h), max(_size(res, w, h), 1.0)
                for j, p in enumerate(dormant):
                    d = np.linalg.norm(hip - p.predict(self.frame)) / max(size, p.size, 1.0)
                    ratio = max(size, p.size) / max(min(size, p.size), 1.0)
                    if d <= self.match_distance and ratio < 2.0:
                        cost[i, j] = d + 0.2 * (ratio - 1.0)
            rows, cols = linear_sum_assignment(cost)
            for i, j in zip(rows, cols):
                if cost[i, j] < 1e6:
                    assigned[i] = dormant[j]
        for i, (t, res) in enumerate(found):
            if self.max_people is not None and len(out) >= self.max_people:
                break
            p = assigned.get(i)
            if p is None:
                p = Person(id=self._next_id, tracker=t, first_frame=self.frame)
                self._next_id += 1
                self.people.append(p)
            else:
                p.tracker = t
            out[p.id] = res
            self._record(p, res, w, h)


__all__ = ["MultiPoseTracker", "Person", "NUM_LANDMARKS"]
