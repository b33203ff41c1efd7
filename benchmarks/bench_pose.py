"""Benchmark of the pose stage: decode, MediaPipe and whole-``extract`` throughput, and peak memory.

For each resolution (640x360, 1280x720, 1920x1080) a clip of the cartoon person is rendered, then
timed in the same run:

* bare decode: ``imageio.v2.get_reader`` (imageio-ffmpeg), every frame;
* bare decode + MediaPipe: the same reader feeding ``mp.solutions.pose.Pose(model_complexity=1)``
  (construction included) — the baseline;
* pose: the MediaPipe share of that loop (time inside ``Pose.process``);
* bare decode + ONNX: the same reader feeding the ONNX BlazePose backend
  (:class:`mocanet_anim.pose.blazepose.BlazePose`, construction included), same frames, same run;
  its pose share, and the ratio ONNX / MediaPipe of pose frames/s (target >= 1);
* ours, decode only: :func:`mocanet_anim.pose.video.iter_frames`;
* ours, whole extract: :func:`mocanet_anim.pose.extract_track` (probe, decode, pose with the
  default backend, mapping, cleaning, smoothing), and its ratio to the baseline (target ≥ 0.95).

Then peak RSS of ``mocanet-anim extract`` in a child process on 1080p clips of 20 s and 5 min
(made by looping a short clip with ``-stream_loop``, no re-encode), to show memory is bounded and
flat in video length (target ≤ 1 GB). The 5-minute clip is at 10 fps by default to keep the run in
minutes (3000 frames); ``--full`` makes it 30 fps (9000 frames).

Usage::

    .venv/bin/python benchmarks/bench_pose.py            # about 5-6 minutes on 2 cores
    .venv/bin/python benchmarks/bench_pose.py --quick    # fewer frames, no 5-minute clip
    .venv/bin/python benchmarks/bench_pose.py --quick --no-memory   # the throughput table only
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import cpu_model

from mocanet_anim import render
from mocanet_anim.pose import extract_track
from mocanet_anim.pose.preview import write_mp4
from mocanet_anim.pose.video import ffmpeg_exe, iter_frames, probe

RESOLUTIONS = [(640, 360), (1280, 720), (1920, 1080)]


def make_clip(path: Path, size: tuple[int, int], frames: int, fps: float = 30.0) -> Path:
    motion = render.synthetic_motion("walk", frames, fps, turn=40.0)
    cam = render.fit_camera(motion.joints, size[0], size[1], yaw=15.0)
    write_mp4(path, render.render_frames(motion, cam), size, fps)
    return path


def bare_decode(path: Path) -> tuple[int, float]:
    import imageio.v2 as iio

    t0 = time.perf_counter()
    reader = iio.get_reader(str(path), "ffmpeg")
    n = sum(1 for _ in reader)
    reader.close()
    return n, time.perf_counter() - t0


def bare_decode_pose(path: Path) -> tuple[int, float, float, int]:
    import imageio.v2 as iio
    import mediapipe as mp

    t0 = time.perf_counter()
    pose = mp.solutions.pose.Pose(static_image_mode=False, model_complexity=1, smooth_landmarks=False)
    reader = iio.get_reader(str(path), "ffmpeg")
    n = found = 0
    in_pose = 0.0
    for frame in reader:
        t = time.perf_counter()
        res = pose.process(frame)
        in_pose += time.perf_counter() - t
        found += res.pose_landmarks is not None
        n += 1
    reader.close()
    pose.close()
    return n, time.perf_counter() - t0, in_pose, found


def bare_decode_onnx(path: Path) -> tuple[int, float, float, int]:
    import imageio.v2 as iio

    from mocanet_anim.pose.blazepose import BlazePose

    t0 = time.perf_counter()
    pose = BlazePose(smooth_landmarks=False)
    reader = iio.get_reader(str(path), "ffmpeg")
    n = found = 0
    in_pose = 0.0
    for frame in reader:
        t = time.perf_counter()
        res = pose.process(frame)
        in_pose += time.perf_counter() - t
        found += res is not None
        n += 1
    reader.close()
    return n, time.perf_counter() - t0, in_pose, found


def our_decode(path: Path) -> tuple[int, float]:
    t0 = time.perf_counter()
    n = sum(1 for _ in iter_frames(probe(path)))
    return n, time.perf_counter() - t0


def our_extract(path: Path) -> tuple[int, float, int]:
    t0 = time.perf_counter()
    track, report = extract_track(path)
    return report.frames_decoded, time.perf_counter() - t0, report.frames_detected


CHILD = """
import resource, sys, time
from mocanet_anim.cli import main
t0 = time.perf_counter()
try:
    main(["extract", sys.argv[1], "-o", sys.argv[2]])
except SystemExit as e:
    rc = e.code
# VmHWM: this process's own peak (ru_maxrss would include the parent's peak, kept over exec)
hwm = int([l for l in open("/proc/self/status") if l.startswith("VmHWM")][0].split()[1])
print("RESULT", hwm,
      resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, time.perf_counter() - t0, file=sys.stderr)
sys.exit(rc)
"""


def peak_rss(path: Path, out: Path) -> tuple[float, float, float]:
    """(python MB, ffmpeg MB, seconds) of ``mocanet-anim extract`` on ``path`` in a child process."""
    proc = subprocess.run([sys.executable, "-c", CHILD, str(path), str(out)], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr[-2000:])
    line = [ln for ln in proc.stderr.splitlines() if ln.startswith("RESULT")][-1].split()
    return int(line[1]) / 1024, int(line[2]) / 1024, float(line[3])


def loop_clip(src: Path, dst: Path, seconds: float, fps: float) -> Path:
    """Repeat ``src`` (re-timed to ``fps``) to ``seconds`` long without re-encoding the loops."""
    base = dst.with_name(dst.stem + "_base.mp4")
    subprocess.run(
        [
            ffmpeg_exe(),
            "-hide_banner",
            "-loglevel",
            "error",
            "-y",
            "-i",
            str(src),
            "-r",
            f"{fps:g}",
            "-c:v",
            "libx264",
            "-pix_fmt",
            "yuv420p",
            str(base),
        ],
        check=True,
    )
    subprocess.run(
        [
            ffmpeg_exe(),
            "-hide_banner",
            "-loglevel",
            "error",
            "-y",
            "-stream_loop",
            "-1",
            "-i",
            str(base),
            "-t",
            f"{seconds:g}",
            "-c",
            "copy",
            str(dst),
        ],
        check=True,
    )
    return dst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=150, help="frames per resolution clip (default 150 = 5 s)")
    ap.add_argument("--quick", action="store_true", help="60 frames per clip and no 5-minute clip")
    ap.add_argument("--repeats", type=int, default=2, help="runs of each measurement; the best is kept (default 2)")
    ap.add_argument("--full", action="store_true", help="5-minute clip at 30 fps (9000 frames) instead of 10 fps")
    ap.add_argument("--no-memory", action="store_true", help="skip the peak-RSS runs on long 1080p clips")
    args = ap.parse_args()
    frames = 60 if args.quick else args.frames
    if args.quick:
        args.repeats = 1
    print(f"machine: {cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}, {platform.system()}")
    print(
        f"clips: cartoon walk, {frames} frames at 30 fps, H.264; fps = frames per second of wall time, best of {args.repeats}\n"
    )
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        head = (
            f"{'size':>10} | {'bare decode':>11} | {'bare dec+MP':>11} | {'pose (MP)':>9} | {'dec+ONNX':>8} | "
            f"{'pose (ONNX)':>11} | {'ONNX/MP':>7} | {'our decode':>10} | {'extract':>8} | {'extract/bare':>12} | detected"
        )
        print(head)
        print("-" * len(head))
        clips = {}
        for w, h in RESOLUTIONS:
            clip = make_clip(tmp / f"c{w}x{h}.mp4", (w, h), frames)
            clips[(w, h)] = clip
            bare_decode_pose(clip)  # warm the page cache and MediaPipe's first load
            # best of `repeats`, baseline and ours interleaved, so both see the same machine load
            best: dict[str, tuple] = {}
            for _ in range(args.repeats):
                for name, fn in (
                    ("dec", bare_decode),
                    ("bare", bare_decode_pose),
                    ("onnx", bare_decode_onnx),
                    ("ours", our_decode),
                    ("ext", our_extract),
                ):
                    r = fn(clip)
                    if name not in best or r[1] < best[name][1]:
                        best[name] = r
            n_d, t_d = best["dec"]
            n_b, t_b, t_p, found_b = best["bare"]
            n_x, t_x, t_xp, found_x = best["onnx"]
            n_o, t_o = best["ours"]
            n_e, t_e, found_e = best["ext"]
            bare_fps, ext_fps = n_b / t_b, n_e / t_e
            print(
                f"{f'{w}x{h}':>10} | {n_d / t_d:11.1f} | {bare_fps:11.1f} | {n_b / t_p:9.1f} | {n_x / t_x:8.1f} | "
                f"{n_x / t_xp:11.1f} | {(n_x / t_xp) / (n_b / t_p):7.2f} | {n_o / t_o:10.1f} | "
                f"{ext_fps:8.1f} | {ext_fps / bare_fps:12.3f} | {found_e}/{n_e} (MP {found_b}/{n_b}, ONNX {found_x}/{n_x})"
            )
        print()
        if args.no_memory:
            print("targets: ONNX/MP >= 1; extract/bare >= 0.95")
            return
        src = clips[(1920, 1080)]
        rows = [("20 s", 20.0, 30.0)]
        if not args.quick:
            rows.append(("5 min", 300.0, 30.0 if args.full else 10.0))
        print(
            f"{'1080p clip':>12} | {'frames':>6} | {'python peak RSS':>15} | {'ffmpeg peak RSS':>15} | {'wall s':>7} | {'fps':>5}"
        )
        for label, seconds, fps in rows:
            clip = loop_clip(src, tmp / f"long{int(seconds)}.mp4", seconds, fps)
            n = probe(clip).expected_frames
            py_mb, ff_mb, wall = peak_rss(clip, tmp / "t.npz")
            print(
                f"{label + f' @{fps:g}fps':>12} | {n:6d} | {py_mb:12.0f} MB | {ff_mb:12.0f} MB | {wall:7.1f} | {n / wall:5.1f}"
            )
        print("\ntargets: ONNX/MP >= 1; extract/bare >= 0.95; peak RSS <= 1 GB and flat in video length")


if __name__ == "__main__":
    main()
