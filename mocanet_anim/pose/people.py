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
   or start new people (at most ``max_people``);
4. people that overlap are re-identified by motion: each person's position and velocity are kept
   from the last frame no one else was near it, and on a detection frame the poses of the people
   who were close (tracked or found again) are assigned to those people by that prediction; where
   a tracker had slid from one person onto the other (its landmarks followed the person behind),
   the pose changes identity, and the frames since the overlap began that fit the other person's
   prediction better are listed in :attr:`MultiPoseTracker.relabels` (``(frame, old id, new id)``,
   new id 0: a mixed pose to drop) for the caller to move (:func:`mocanet_anim.pose.extract.extract_people`
   does).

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
    #: (frame, x, y, vx, vy): position and velocity the last time no one else was near
    anchor: tuple[int, float, float, float, float] | None = None
    #: (frame, x, y) of the frames since ``anchor``, while someone else was near
    trail: list[tuple[int, float, float]] = field(default_factory=list)

    @property
    def active(self) -> bool:
        return self.tracker.prev_roi is not None

    def velocity(self) -> tuple[float, float]:
        f1, x1, y1 = self.hips[-1]
        f0, x0, y0 = self.hips[max(0, len(self.hips) - 6)]
        if f1 == f0:
            return 0.0, 0.0
        return (x1 - x0) / (f1 - f0), (y1 - y0) / (f1 - f0)

    def predict_isolated(self, frame: int) -> np.ndarray:
        """Mid-hip position at ``frame`` from the last time the person was alone (constant
        velocity, capped at 2 s): while people overlap, their own recent tracks can be mixed up."""
        if self.anchor is None:
            return self.predict(frame)
        f, x, y, vx, vy = self.anchor
        dt = min(frame - f, 60)
        return np.array([x + vx * dt, y + vy * dt])

    def predict(self, frame: int) -> np.ndarray:
        """Mid-hip position (pixels) extrapolated to ``frame`` (constant velocity, capped at 1 s)."""
        f1, x1, y1 = self.hips[-1]
        vx, vy = self.velocity()
        return np.array([x1, y1]) + np.array([vx, vy]) * min(frame - f1, 30)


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
        self.relabels: list[tuple[int, int, int]] = []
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
            for b in ids[i + 1 :]:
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
        self._update_anchors(out, w, h)

        # 3. detection: new people and the return of dormant ones
        dormant = [p for p in self.people if not p.active and self.frame - p.last_frame <= self.max_dormant]
        need = (not out) or bool(dormant) or went_dormant or self.frame % self.detect_every == 0
        room = self.max_people is None or len(out) < self.max_people
        if need and room:
            self._detect(image, out, dormant)
        return out

    def _update_anchors(self, out: dict[int, PoseResult], w: int, h: int) -> None:
        """Anchor (position + velocity) of each person alone in this frame; trail of the others."""
        by_id = {p.id: p for p in self.people}
        hips = {pid: _hip(r, w, h) for pid, r in out.items()}
        for pid, hip in hips.items():
            p = by_id[pid]
            near = any(np.linalg.norm(hip - o) < 1.0 * max(p.size, 1.0) for q, o in hips.items() if q != pid)
            near = near or any(
                np.linalg.norm(hip - d.predict(self.frame)) < 1.0 * max(p.size, 1.0)
                for d in self.people
                if not d.active and d.id != pid and self.frame - d.last_frame <= self.max_dormant
            )
            if not near:
                vx, vy = p.velocity()
                p.anchor = (self.frame, float(hip[0]), float(hip[1]), vx, vy)
                p.trail = []
            else:
                p.trail.append((self.frame, float(hip[0]), float(hip[1])))
                del p.trail[: -self.max_dormant]

    def _reassign(
        self, poses: list[tuple[BlazePose, PoseResult, Person | None]], persons: list[Person], w: int, h: int
    ):
        """Assign poses (tracker, result, current owner) to persons by their isolated prediction.

        Returns ``{pose index: person}``; poses left out are unmatched.
        """
        from scipy.optimize import linear_sum_assignment  # noqa: PLC0415

        cost = np.full((len(poses), len(persons)), 1e6)
        for i, (_, res, _) in enumerate(poses):
            hip, size = _hip(res, w, h), max(_size(res, w, h), 1.0)
            for j, p in enumerate(persons):
                d = np.linalg.norm(hip - p.predict_isolated(self.frame)) / max(size, p.size, 1.0)
                ratio = max(size, p.size) / max(min(size, p.size), 1.0)
                if d <= self.match_distance and ratio < 2.0:
                    cost[i, j] = d + 0.2 * (ratio - 1.0)
        rows, cols = linear_sum_assignment(cost)
        best = {int(i): persons[int(j)] for i, j in zip(rows, cols) if cost[i, j] < 1e6}
        # keep the current labels unless the new assignment is clearly better
        current = {i: o for i, (_, _, o) in enumerate(poses) if o is not None}
        if current and all(best.get(i) is o for i, o in current.items()):
            return best
        idx = {p.id: j for j, p in enumerate(persons)}
        cur_cost = sum(cost[i, idx[o.id]] if o.id in idx else 1e6 for i, o in current.items())
        new_cost = sum(cost[i, idx[best[i].id]] for i in current if i in best)
        if current and not new_cost < 0.5 * cur_cost:
            return {i: o for i, o in current.items()} | {
                i: p for i, p in best.items() if i not in current and p not in current.values()
            }
        return best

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
            dup = any(
                _landmark_distance(res, r, w, h) <= self.duplicate * max(size, _size(r, w, h)) for r in out.values()
            )
            dup = dup or any(_landmark_distance(res, r, w, h) <= self.duplicate * size for _, r in found)
            if not dup:
                found.append((t, res))
        if not found:
            return
        by_id = {p.id: p for p in self.people}
        # the people who were near someone: their poses may belong to each other or to the dormant
        close = [by_id[pid] for pid in out if by_id[pid].trail]
        poses: list[tuple[BlazePose, PoseResult, Person | None]] = [(t, r, None) for t, r in found]
        poses += [(p.tracker, out[p.id], p) for p in close]
        persons = dormant + close
        assigned = self._reassign(poses, persons, w, h) if persons else {}
        # persons whose pose moved elsewhere
        for i, (_tracker, _res, owner) in enumerate(poses):
            new = assigned.get(i)
            if owner is not None and new is not owner:
                del out[owner.id]
        for i, (tracker, res, owner) in enumerate(poses):
            new = assigned.get(i)
            if owner is not None and new is owner:
                continue
            if new is None:
                if owner is not None:  # keeps its own pose (no better owner found)
                    out[owner.id] = res
                    continue
                if self.max_people is not None and len(out) >= self.max_people:
                    continue
                new = Person(id=self._next_id, tracker=tracker, first_frame=self.frame)
                self._next_id += 1
                self.people.append(new)
            elif owner is not None:
                # a tracker that slid from one person onto another: going back from this frame,
                # the frames whose pose fits the new person's prediction better than its owner's
                # (stopping at the first that fits its owner) are given to the new person when they
                # fit it clearly (twice as well), else dropped (mixed poses of the two)
                for f, x, y in reversed(owner.trail):
                    if f >= self.frame:
                        continue
                    xy = np.array([x, y])
                    d_own = np.linalg.norm(xy - owner.predict_isolated(f))
                    d_new = np.linalg.norm(xy - new.predict_isolated(f))
                    if d_new >= d_own:
                        break
                    self.relabels.append((f, owner.id, new.id if d_new < 0.5 * d_own else 0))
            new.tracker = tracker
            out[new.id] = res
            self._record(new, res, w, h)
        for p in close:  # an owner left without a pose becomes dormant, with a fresh idle tracker
            if p.id not in out:
                p.tracker = self._new_tracker()
                p.trail = []


__all__ = ["MultiPoseTracker", "Person", "NUM_LANDMARKS"]
