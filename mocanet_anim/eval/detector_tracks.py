"""Training pairs of real detector 2D and true 3D: training-split mocap rendered, then posed.

The detector-error fine-tune of the lifter (``configs/lifter_det.toml``) models MediaPipe's 2D error
with hand-set noise, drift, gaps and swaps. This module makes the real thing: each training-split
motion is cut into segments, each segment rendered by :func:`mocanet_anim.render.render_video`
from a random camera (yaw over the full circle, elevation, field of view, image size and the
figure's colours and sizes drawn at random) and posed by :func:`mocanet_anim.pose.extract.extract_track`,
as ``export`` poses a video. Each segment is written as ``NNNNN.npz``:

- ``uv`` ``(T, 15, 2)`` float32: the detector's cleaned 2D track in normalised image coordinates
  (``(x - cx) / f``, ``(cy - y) / f``: x right, y up);
- ``x3d`` ``(T, 15, 3)`` float32: the motion capture in that camera's frame, metres (x right, y up,
  z toward the viewer: the camera looks down -z);
- ``truth_uv`` ``(T, 15, 2)`` float32: the render camera's projection of the mocap, same units;
- ``conf`` ``(T, 15)`` float32: the detector's confidences; ``fps`` (30), ``name`` (the mocap file).

Only clips of the training split of ``split`` are rendered (and never one of a group the built-in
split holds out for testing, which the export benchmarks render). The lifter's fine-tune reads the
folder with ``detector_tracks`` (:class:`DetectorWindows`); what such a fine-tune does on rendered
and real clips: ``docs/RESULTS_lift.md``, "Real detector 2D in the lifter's fine-tune".

Usage::

    python -m mocanet_anim.eval.detector_tracks --config configs/lifter_real.toml -o TRACKS \\
        --seconds 6 --max-frames 100000 --shard 0/2     # and --shard 1/2 beside it
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim._fsutil import atomic_path
from mocanet_anim.errors import InputError
from mocanet_anim.model.lifter import mirror_2d


def camera_frame(joints: np.ndarray, cam) -> np.ndarray:
    """World joints ``(T, 15, 3)`` -> the render camera's frame (x right, y up, z toward the viewer)."""
    pos, right, up, fwd = cam.basis()
    rel = np.asarray(joints, dtype=np.float64) - pos
    return np.stack((rel @ right, rel @ up, -(rel @ fwd)), axis=-1)


def normalised_uv(pixels: np.ndarray, cam) -> np.ndarray:
    """Pixels ``(..., 2)`` (y down) -> ``((x - cx) / f, (cy - y) / f)`` of the render camera."""
    p = np.asarray(pixels, dtype=np.float64)
    f = cam.focal
    return np.stack(((p[..., 0] - 0.5 * cam.width) / f, (0.5 * cam.height - p[..., 1]) / f), axis=-1)


def random_style(rng: np.random.Generator):
    """The renderer's figure with its colours moved by up to 60 per channel and its sizes by -15..+25 %."""
    from mocanet_anim.render import Style

    base = Style()
    changes: dict[str, object] = {}
    for f in dataclasses.fields(Style):
        v = getattr(base, f.name)
        if isinstance(v, tuple):
            changes[f.name] = tuple(int(np.clip(c + rng.integers(-60, 61), 0, 255)) for c in v)
        else:
            changes[f.name] = float(v) * float(rng.uniform(0.85, 1.25))
    return Style(**changes)


def segments(clips, fps: float, seconds: float, max_frames: int, seed: int) -> list[tuple[str, np.ndarray]]:
    """Up to ``max_frames`` frames of ``seconds``-long segments of ``clips``, every clip's first
    segment before any clip's second (and so on), in a seeded order."""
    n = max(int(round(seconds * fps)), 24)
    per_clip = []
    for c in clips:
        T = c.joints.shape[0]
        starts = list(range(0, max(T - n, 0) + 1, n)) if T >= 24 else []
        per_clip.append([(c.name, c.joints[s : s + n]) for s in starts])
    order = np.random.default_rng(seed).permutation(len(per_clip))
    out, total, depth = [], 0, 0
    while total < max_frames and any(depth < len(p) for p in per_clip):
        for k in order:
            if depth < len(per_clip[k]) and total < max_frames:
                name, seg = per_clip[k][depth]
                out.append((name, seg))
                total += seg.shape[0]
        depth += 1
    return out


def build(
    clips,
    out_dir: Path,
    fps: float = 30.0,
    seconds: float = 6.0,
    max_frames: int = 60000,
    seed: int = 123,
    shard: tuple[int, int] = (0, 1),
    log=print,
) -> int:
    """Render and pose this shard's segments into ``out_dir`` (a segment already written is kept).

    Returns:
        The number of segments written by this call.
    """
    from mocanet_anim import render
    from mocanet_anim.pose.extract import ExtractOptions, extract_track

    out_dir.mkdir(parents=True, exist_ok=True)
    segs = segments(clips, fps, seconds, max_frames, seed)
    k, n = shard
    written, t0 = 0, time.perf_counter()
    for i, (name, seg) in enumerate(segs):
        if i % n != k:
            continue
        path = out_dir / f"{i:05d}.npz"
        if path.is_file():
            continue
        rng = np.random.default_rng([seed, i])
        size = int(rng.choice([320, 384, 448, 512]))
        cam = render.fit_camera(
            seg,
            size,
            size,
            yaw=float(rng.uniform(-180.0, 180.0)),
            pitch=float(rng.uniform(-5.0, 30.0)),
            fill=float(rng.uniform(0.6, 0.9)),
            fov=float(rng.uniform(30.0, 60.0)),
        )
        with tempfile.TemporaryDirectory() as tmp:
            clip = Path(tmp) / "clip.mp4"
            render.render_video(seg, clip, cam, fps, style=random_style(rng))
            try:
                track, _ = extract_track(clip, ExtractOptions(workers=1))
            except InputError as exc:  # nobody found (a figure mostly out of view): skip the segment
                log(f"{i:05d} {name}: skipped ({exc})")
                continue
        if track.keypoints.shape[0] != seg.shape[0]:
            log(f"{i:05d} {name}: skipped ({track.keypoints.shape[0]} posed frames for {seg.shape[0]})")
            continue
        with atomic_path(path) as tmp_path:  # a killed run leaves no half-written pair
            np.savez_compressed(
                tmp_path,
                uv=normalised_uv(track.keypoints, cam).astype(np.float32),
                x3d=camera_frame(seg, cam).astype(np.float32),
                truth_uv=normalised_uv(render.project(seg, cam), cam).astype(np.float32),
                conf=np.asarray(track.confidence, dtype=np.float32),
                fps=np.float32(fps),
                name=np.str_(name),
            )
        written += 1
        if written % 10 == 0:
            log(f"{written} segments in {time.perf_counter() - t0:.0f} s (segment {i + 1} of {len(segs)})")
    return written


class DetectorWindows:
    """Random windows of the pairs :func:`build` wrote: ``x2d`` ``(n, T, 15, 2)`` (the detector's 2D,
    image coordinates times the window's mean hip distance: the pinhole convention of
    :func:`mocanet_anim.train.data.perspective`) and ``x3d`` ``(n, T, 15, 3)`` (camera-frame truth),
    each window mirrored left/right with probability ``mirror_prob``.

    Raises:
        InputError: the folders hold no pair of at least ``seq_len`` frames.
    """

    def __init__(self, folders: list[str], seq_len: int, mirror_prob: float = 0.5):
        self.seq_len = seq_len
        self.mirror_prob = mirror_prob
        self.uv: list[np.ndarray] = []
        self.x3d: list[np.ndarray] = []
        for folder in folders:
            for p in sorted(Path(folder).glob("*.npz")):
                if p.name.endswith(".tmp.npz"):
                    continue
                with np.load(p) as z:
                    if z["uv"].shape[0] >= seq_len:
                        self.uv.append(z["uv"].astype(np.float64))
                        self.x3d.append(z["x3d"].astype(np.float64))
        if not self.uv:
            raise InputError(f"no detector pairs of {seq_len} frames or more in {', '.join(map(str, folders))}")

    def __len__(self) -> int:
        return len(self.uv)

    def windows(self, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
        T = self.seq_len
        x2d = np.empty((n, T, skeleton.NUM_JOINTS, 2))
        x3d = np.empty((n, T, skeleton.NUM_JOINTS, 3))
        picks = rng.integers(0, len(self.uv), size=n)
        flips = rng.uniform(size=n) < self.mirror_prob
        for i, k in enumerate(picks):
            s = int(rng.integers(0, self.uv[k].shape[0] - T + 1))
            uv, X = self.uv[k][s : s + T], self.x3d[k][s : s + T]
            dist = -X[:, skeleton.ROOT, 2].mean()
            x2d[i], x3d[i] = uv * dist, X
            if flips[i]:
                x2d[i], x3d[i] = mirror_2d(x2d[i]), mirror_2d(x3d[i])
        return x2d, x3d


def main(argv: list[str] | None = None) -> int:
    """Render and pose training-split motion into detector/truth pairs for the lifter's fine-tune."""
    from mocanet_anim.eval.lifter import training_clips
    from mocanet_anim.train import data as tdata
    from mocanet_anim.train.config import load_config

    ap = argparse.ArgumentParser(prog="python -m mocanet_anim.eval.detector_tracks", description=main.__doc__)
    ap.add_argument("--config", required=True, help="training config: its data, split and fps")
    ap.add_argument("-o", "--out", required=True, type=Path, help="folder of NNNNN.npz pairs (resumed)")
    ap.add_argument("--seconds", type=float, default=6.0, help="segment length")
    ap.add_argument("--max-frames", type=int, default=60000, help="frames over all segments")
    ap.add_argument("--seed", type=int, default=123)
    ap.add_argument("--shard", default="0/1", help="K/N: this process does segments i with i %% N == K")
    args = ap.parse_args(argv)
    cfg = load_config(args.config)
    k, n = (int(v) for v in args.shard.split("/"))
    if not 0 <= k < n:
        raise SystemExit(f"--shard {args.shard}: K must be in 0..N-1")
    held = {g for g, s in tdata.read_split(tdata.BUILTIN_SPLIT).get("groups", {}).items() if s == "test"}
    clips = [c for c in training_clips(cfg) if tdata.split_group(c.name) not in held and c.group not in held]
    print(f"{len(clips)} training clips")
    done = build(clips, args.out, cfg.fps, args.seconds, args.max_frames, args.seed, (k, n))
    print(f"wrote {done} segments to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
