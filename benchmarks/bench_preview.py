"""Benchmark of ``export --preview``'s writer: frames/s of the preview video, beside the writer it replaced.

The clip is the one ``--preview`` was first timed on: 4.1 s of 1280x720 at 50 fps (205 frames, a
rendered walk; ``--seconds``/``--fps``/``--size`` change it). It is posed and animated once with the
default export chain; then, alternating, ``--repeat`` times each:

* **as filed**: the preview writer as it was when the preview was first timed, rebuilt here from
  the same drawing helpers: frames decoded as RGB at up to 4x the panel size (ffmpeg's ``area``
  scaler), resized per frame with OpenCV, every panel a fresh array drawn on a copy and
  concatenated, encoded by ``imageio_ffmpeg.write_frames`` at libx264's default preset;
* **shipped**: :func:`mocanet_anim.preview.write_preview`.

Each row gives the median wall seconds, frames/s, and the CPU seconds of this process and its
children (the decoding and encoding ffmpegs), warm (the writer's modules already imported), and
the wall seconds of one cold call in a new process (the first preview a user's ``export`` writes:
OpenCV and the writer's modules imported by the call). Then ``mocanet-anim export CLIP --preview``
runs as a user runs it, and the preview stage's seconds come from its ``--json`` events.

Usage::

    .venv/bin/python benchmarks/bench_preview.py               # the 4.1 s 1280x720 50 fps clip
    .venv/bin/python benchmarks/bench_preview.py --repeat 7 --fps 30 --seconds 10
"""

from __future__ import annotations

import argparse
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from bench_export import machine_line, make_clip, run_export


def cpu_seconds() -> float:
    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def preview_as_filed(path: Path, source: Path, track, result, panel: int = 320) -> Path:
    """The preview writer as it was when ``--preview`` was first timed (same drawing, same output)."""
    import cv2
    import imageio_ffmpeg

    from mocanet_anim import skeleton
    from mocanet_anim._fsutil import atomic_path
    from mocanet_anim.pose.preview import draw_skeleton, even_size, pad_even
    from mocanet_anim.pose.video import iter_frames, probe
    from mocanet_anim.preview import _view_points, preview_source_frames

    T = result.joints.shape[0]
    w_img, h_img = track.image_size
    k = panel / max(h_img, 1)
    pw = max(2, int(round(w_img * k)))
    cam_view = _view_points(result.camera_joints, panel, (0, 1))
    side_view = _view_points(result.joints, panel, (2, 1))
    ones = np.ones(skeleton.NUM_JOINTS)

    def inputs():
        info = probe(source)
        decoded = iter_frames(info, None, None, max(panel * 4, 64))
        img, index = np.full((panel, pw, 3), 40, np.uint8), -1
        for want in preview_source_frames(T, info.fps, track.fps):
            while index < want:
                fr = next(decoded, None)
                if fr is None:
                    break
                img, index = cv2.resize(fr.image, (pw, panel), interpolation=cv2.INTER_AREA), index + 1
            yield img

    w, h = even_size(pw + 2 * panel, panel)
    with atomic_path(path, suffix=".mp4") as tmp:
        writer = imageio_ffmpeg.write_frames(
            str(tmp),
            (w, h),
            fps=float(result.fps),
            codec="libx264",
            quality=6,
            macro_block_size=1,
            ffmpeg_log_level="error",
            output_params=["-movflags", "+faststart"],
        )
        writer.send(None)
        try:
            for t, img in zip(range(T), inputs()):
                i = min(t, track.num_frames - 1)
                left = draw_skeleton(img, track.keypoints[i] * k, track.confidence[i], True, f"input  frame {t}")
                mid = draw_skeleton(
                    np.full((panel, panel, 3), 235, np.uint8), cam_view[t], ones, True, "3D, camera view"
                )
                side = draw_skeleton(
                    np.full((panel, panel, 3), 215, np.uint8), side_view[t], ones, True, "3D, side view"
                )
                writer.send(np.ascontiguousarray(pad_even(np.concatenate((left, mid, side), axis=1))))
        finally:
            writer.close()
    return path


def frame_count(path: Path) -> int:
    import cv2

    cap = cv2.VideoCapture(str(path))
    try:
        return int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    finally:
        cap.release()


COLD = r"""
import pickle, sys, time
sys.path.insert(0, sys.argv[1])
track, result = pickle.loads(open(sys.argv[3], "rb").read())
t0 = time.perf_counter()
if sys.argv[2] == "as filed":
    from bench_preview import preview_as_filed as writer
else:
    from mocanet_anim.preview import write_preview as writer
writer(sys.argv[5], sys.argv[4], track, result)
print(time.perf_counter() - t0)
"""


def cold_seconds(name: str, state: Path, clip: Path, out: Path) -> float:
    """One call of the writer ``name`` in a new process, its imports included."""
    import subprocess

    here = str(Path(__file__).resolve().parent)
    run = subprocess.run(
        [sys.executable, "-c", COLD, here, name, str(state), str(clip), str(out)],
        capture_output=True,
        text=True,
        check=True,
    )
    out.unlink()
    return float(run.stdout.split()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=4.1)
    ap.add_argument("--fps", type=float, default=50.0)
    ap.add_argument("--size", default="1280x720", help="WxH of the clip")
    ap.add_argument("--repeat", type=int, default=5, help="runs of each writer (alternating)")
    args = ap.parse_args()
    size = tuple(int(v) for v in args.size.lower().split("x"))
    frames = int(round(args.seconds * args.fps))

    from mocanet_anim import pipeline
    from mocanet_anim.model.lifter import load_export_lifter
    from mocanet_anim.pose.extract import extract_track
    from mocanet_anim.preview import write_preview
    from mocanet_anim.rigs import load_rig

    print(machine_line())
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        clip = make_clip(tmp / "clip.mp4", size, frames, args.fps)
        track, _ = extract_track(clip)
        result = pipeline.run_pipeline(track, load_export_lifter(), load_rig("mixamo"))
        n = result.joints.shape[0]
        print(f"clip: {size[0]}x{size[1]}, {frames} frames at {args.fps:g} fps; preview: {n} frames")

        writers = {"as filed": preview_as_filed, "shipped": write_preview}
        times: dict[str, list[float]] = {k: [] for k in writers}
        cpus: dict[str, list[float]] = {k: [] for k in writers}
        counts: dict[str, int] = {}
        for _ in range(args.repeat):
            for name, fn in writers.items():
                out = tmp / f"{name.replace(' ', '_')}.mp4"
                c0, t0 = cpu_seconds(), time.perf_counter()
                fn(out, clip, track, result)
                times[name].append(time.perf_counter() - t0)
                cpus[name].append(cpu_seconds() - c0)
                counts[name] = frame_count(out)
                out.unlink()

        import pickle

        state = tmp / "state.pkl"
        state.write_bytes(pickle.dumps((track, result)))
        cold = {name: cold_seconds(name, state, clip, tmp / "cold.mp4") for name in writers}

        base, base_cold = statistics.median(times["as filed"]), cold["as filed"]
        print()
        print(
            f"| writer | frames written | warm: wall s (median of {args.repeat}) | frames/s | CPU s | speed-up "
            "| cold: wall s (new process) | frames/s | speed-up |"
        )
        print("|---|---|---|---|---|---|---|---|---|")
        for name in writers:
            wall = statistics.median(times[name])
            cpu = statistics.median(cpus[name])
            print(
                f"| {name} | {counts[name]} | {wall:.3f} | {n / wall:.1f} | {cpu:.2f} | {base / wall:.2f}x "
                f"| {cold[name]:.3f} | {n / cold[name]:.1f} | {base_cold / cold[name]:.2f}x |"
            )

        # the whole process, as a user runs it
        r = run_export(clip, tmp / "a.glb", ["--preview", str(tmp / "p.mp4"), "--report", str(tmp / "r.json")])
        pv = r["stages"].get("preview")
        print()
        print("| `mocanet-anim export CLIP --preview p.mp4 --report r.json` | seconds |")
        print("|---|---|")
        print(f"| whole process | {r['wall']:.2f} |")
        if pv is not None:
            print(f"| preview stage | {pv:.3f} ({n / pv:.1f} frames/s) |")
        for k, v in r["stages"].items():
            if k != "preview":
                print(f"| {k} stage | {v:.3f} |")


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    main()
