"""Benchmark of ``export``: end-to-end speed per stage, and accuracy against ground truth.

**Speed** (default): a 720p 30 fps clip of the cartoon person is rendered, then timed in one run:

* baseline: bare decode + MediaPipe (``imageio`` reader feeding ``mp.solutions.pose.Pose``);
* ours, per stage: pose (``extract_track``: decode, MediaPipe, cleaning), model (windows,
  encoders, decoder), world (root path, up axis, facing, ground), feet + smoothing, IK, write (GLB);
  end-to-end frames/s, the ratio to the baseline, and the share of wall time after pose estimation
  (targets on the 2-core machine: >= 30 frames/s, <= 5 %).

**Accuracy** (``--accuracy --model M``): clips rendered from test-split motions of the shared mocap
(several views) are exported on ``mixamo`` (the default export, and the model alone with
``--pose3d-weight 0``) and read back from the written GLB; MPJPE of the rig's
15 joints against the ground truth put through the same IK, hip-aligned (per frame) and divided by
the rig's height (the paper's protocol), next to the baseline "MediaPipe's own 3D world landmarks
+ the same world-frame recovery + the same IK" on the same clips. Both are facing-aligned the same
way (the first half second turned to +Z).

**Memory** (``--rss``): peak RSS of ``mocanet-anim export`` in a child process on a short and a
4x longer clip (flat in video length).

Usage::

    .venv/bin/python benchmarks/bench_export.py                      # speed, 150 frames of 720p
    .venv/bin/python benchmarks/bench_export.py --frames 300 --rss   # + peak memory
    .venv/bin/python benchmarks/bench_export.py --accuracy --model M.safetensors [--clips 6]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import cpu_model

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("MOCANET_SHARED_DATA", REPO.parent / "shared" / "data"))


def machine_line() -> str:
    return f"machine: {cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}"


def make_clip(path: Path, size: tuple[int, int], frames: int, fps: float = 30.0) -> Path:
    from mocanet_anim import render
    from mocanet_anim.pose.preview import write_mp4

    motion = render.synthetic_motion("walk", frames, fps, turn=40.0)
    cam = render.fit_camera(motion.joints, size[0], size[1], yaw=15.0)
    write_mp4(path, render.render_frames(motion, cam), size, fps)
    return path


def baseline_mediapipe(path: Path) -> float:
    """Seconds of bare decode + MediaPipe over the clip."""
    import imageio.v2 as iio
    import mediapipe as mp

    t0 = time.perf_counter()
    with mp.solutions.pose.Pose(static_image_mode=False, model_complexity=1, smooth_landmarks=False) as pose:
        for frame in iio.get_reader(str(path)):
            pose.process(frame)
    return time.perf_counter() - t0


def speed(args) -> None:
    from mocanet_anim import formats, pipeline
    from mocanet_anim.pose.extract import extract_track
    from mocanet_anim.rigs import load_rig

    model = load_model_or_fixture(args.model)
    rig = load_rig("mixamo")
    with tempfile.TemporaryDirectory() as tmp:
        clip = make_clip(Path(tmp) / "clip.mp4", (1280, 720), args.frames)
        base = baseline_mediapipe(clip)
        t0 = time.perf_counter()
        track, _ = extract_track(clip)
        t_pose = time.perf_counter() - t0
        res = pipeline.run_pipeline(track, model, rig)
        t0 = time.perf_counter()
        formats.write(res.animation, Path(tmp) / "out.glb", rig=rig)
        t_write = time.perf_counter() - t0
    stages = {"pose": t_pose, **res.seconds, "write": t_write}
    total = sum(stages.values())
    n = track.num_frames
    print(machine_line())
    print(f"clip: 1280x720, {n} frames at 30 fps; model: {args.model or 'random-init fixture (same cost)'}")
    print(f"{'stage':<14}{'seconds':>10}{'share':>9}")
    for k, v in stages.items():
        print(f"{k:<14}{v:>10.3f}{100 * v / total:>8.1f}%")
    after = total - t_pose
    print(f"{'total':<14}{total:>10.3f}")
    print(
        f"end to end: {n / total:.1f} frames/s (target >= 30); after pose: {100 * after / total:.2f}% of wall time (target <= 5%)"
    )
    print(
        f"baseline bare decode + MediaPipe: {base:.3f} s = {n / base:.1f} frames/s; ours / baseline speed = {base / total:.3f}"
    )


def load_model_or_fixture(path: str | None):
    """The model at ``path``, or a randomly initialised one (same cost) when none is given."""
    if path:
        from mocanet_anim.model.infer import load_export_model

        return load_export_model(path)
    from mocanet_anim.model import MoCaNet

    return MoCaNet().eval()


def rss(args) -> None:
    """Peak RSS of the export command in a child process, short and 4x longer clip."""
    model = args.model
    with tempfile.TemporaryDirectory() as tmp:
        if not model:
            from mocanet_anim.model import MoCaNet, save_model

            model = str(Path(tmp) / "m.safetensors")
            save_model(model, MoCaNet())
        rows = []
        for n in (args.frames, 4 * args.frames):
            clip = make_clip(Path(tmp) / f"c{n}.mp4", (1280, 720), n)
            code = (
                "import resource,sys; from mocanet_anim.cli import main\n"
                "try:\n main(sys.argv[1:])\nexcept SystemExit: pass\n"
                "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr)"
            )
            proc = subprocess.run(
                [
                    sys.executable,
                    "-c",
                    code,
                    "export",
                    str(clip),
                    "--rig",
                    "mixamo",
                    "-o",
                    str(Path(tmp) / "o.glb"),
                    "--model",
                    model,
                ],
                capture_output=True,
                text=True,
            )
            kb = int(proc.stderr.strip().splitlines()[-1])
            from mocanet_anim import formats

            out = Path(tmp) / "o.glb"
            if not out.exists() or formats.read(out).num_frames != n:
                raise SystemExit(f"the export of the {n}-frame clip failed: {proc.stderr.strip().splitlines()[-2:]}")
            out.unlink()
            rows.append((n, kb / 1024))
        print("peak RSS of 'mocanet-anim export' (child process):")
        for n, mb in rows:
            print(f"  {n:>6} frames: {mb:8.1f} MB")
        print(f"  ratio long/short: {rows[1][1] / rows[0][1]:.2f} (flat = about 1)")


def test_clips(n: int) -> list[Path]:
    """Up to ``n`` test-split mocap files, spread over the corpora."""
    from mocanet_anim.mocap import iter_mocap_files
    from mocanet_anim.train.data import BUILTIN_SPLIT, read_split, split_group

    split = read_split(BUILTIN_SPLIT)["groups"]
    root = SHARED / "mocap"
    files = [p for p in iter_mocap_files(root) if split.get(split_group(str(p.relative_to(root)))) == "test"]
    if not files:
        raise SystemExit(f"no test-split mocap under {root}")
    step = max(1, len(files) // n)
    return files[::step][:n]


def mediapipe_world(path: Path) -> np.ndarray:
    """MediaPipe's 3D world landmarks mapped to the 15 joints, in the model's camera frame ``(T, 15, 3)``."""
    import imageio.v2 as iio
    import mediapipe as mp

    from mocanet_anim.pose.detect import landmarks_to_canonical

    out, last = [], None
    with mp.solutions.pose.Pose(static_image_mode=False, model_complexity=1, smooth_landmarks=True) as pose:
        for frame in iio.get_reader(str(path)):
            r = pose.process(frame)
            if r.pose_world_landmarks is not None:
                lm = np.array([(p.x, p.y, p.z) for p in r.pose_world_landmarks.landmark])
                vis = np.ones(33)
                xy, _ = landmarks_to_canonical(lm[:, :2], vis)
                z, _ = landmarks_to_canonical(lm[:, 2:], vis)
                last = np.concatenate((xy, z), axis=-1) * np.array(
                    [1.0, -1.0, -1.0]
                )  # y down, z away -> y up, z toward
            out.append(last if last is not None else np.zeros((15, 3)))
    first = next(i for i, v in enumerate(out) if v is not None and np.any(v))
    for i in range(first):
        out[i] = out[first]
    return np.stack(out)


def mpjpe(pred: np.ndarray, gt: np.ndarray, height: float) -> float:
    """Hip-aligned, height-normalised MPJPE of ``(T, 15, 3)`` joints."""
    from mocanet_anim import skeleton

    p = pred - pred[:, skeleton.ROOT : skeleton.ROOT + 1]
    g = gt - gt[:, skeleton.ROOT : skeleton.ROOT + 1]
    return float(np.linalg.norm(p - g, axis=-1).mean() / height)


def bone_angles(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Angles in degrees between the 14 limb directions of ``(T, 15, 3)`` joints, ``(T, 14)``."""
    from mocanet_anim import skeleton

    a, b = skeleton.limb_vectors(pred), skeleton.limb_vectors(gt)
    cos = np.sum(a * b, -1) / np.maximum(np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1), 1e-12)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def accuracy(args) -> None:
    from mocanet_anim import formats, pipeline, render
    from mocanet_anim.mocap import load_mocap
    from mocanet_anim.model.infer import load_export_model
    from mocanet_anim.motion.world import camera_to_world, facing_yaw, rig_ankle_height, rot_y
    from mocanet_anim.pose.extract import extract_track
    from mocanet_anim.rigs import animation_joints, load_rig, solve_ik
    from mocanet_anim.types import Joints3D

    if not args.model:
        raise SystemExit("--accuracy needs --model PATH")
    model = load_export_model(args.model)
    rig = load_rig("mixamo")
    views = [(20.0, 8.0), (-60.0, 15.0), (120.0, 5.0)]
    rows = []
    angles: dict[str, list[np.ndarray]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for i, bvh in enumerate(test_clips(args.clips)):
            gt3 = load_mocap(bvh, fps=30.0, end=args.seconds)
            if gt3.num_frames < 24:
                continue
            yaw, pitch = views[i % len(views)]
            cam = render.fit_camera(gt3.joints, 384, 384, yaw=yaw, pitch=pitch)
            clip = Path(tmp) / f"c{i}.mp4"
            render.render_video(gt3, clip, cam, 30.0)
            track, _ = extract_track(clip)
            res = pipeline.run_pipeline(track, model, rig)
            out = Path(tmp) / f"c{i}.glb"
            formats.write(res.animation, out, rig=rig)
            ours = animation_joints(formats.read(out), rig)
            alone = pipeline.run_pipeline(track, model, rig, pipeline.PipelineOptions(pose3d_weight=0.0))
            formats.write(alone.animation, out, rig=rig)
            model_only = animation_joints(formats.read(out), rig)
            # ground truth on the same rig, facing +Z the same way
            gtj = gt3.joints.astype(np.float64)
            gtj = gtj @ rot_y(facing_yaw(gtj, 15)).T
            gt_rig = animation_joints(solve_ik(Joints3D(gtj.astype(np.float32), 30.0), rig), rig)
            # baseline: MediaPipe world landmarks -> same world recovery -> same IK
            mpw = mediapipe_world(clip)[: gt3.num_frames]
            mpw_world, _ = camera_to_world(mpw, 30.0, rig_ankle_height(rig))
            base = animation_joints(solve_ik(Joints3D(mpw_world.astype(np.float32), 30.0), rig), rig)
            n = min(len(ours), len(gt_rig), len(base), len(model_only))
            h = rig.height
            rows.append(
                (
                    bvh.name,
                    yaw,
                    n,
                    mpjpe(ours[:n], gt_rig[:n], h),
                    mpjpe(base[:n], gt_rig[:n], h),
                    mpjpe(model_only[:n], gt_rig[:n], h),
                )
            )
            for key, pred in (("export", ours), ("model alone", model_only), ("baseline", base)):
                angles.setdefault(key, []).append(bone_angles(pred[:n], gt_rig[:n]).ravel())
            print(
                f"  {bvh.name:<40} yaw {yaw:>6.0f}  {n:>4} frames  export {rows[-1][3]:.4f}  "
                f"model alone {rows[-1][5]:.4f}  baseline {rows[-1][4]:.4f}",
                flush=True,
            )
    print(machine_line())
    print(f"model: {args.model}")
    ours_m = float(np.mean([r[3] for r in rows]))
    base_m = float(np.mean([r[4] for r in rows]))
    alone_m = float(np.mean([r[5] for r in rows]))
    print(
        f"MPJPE (hip-aligned, / rig height) over {len(rows)} test clips: export (default, --pose3d-weight 0.5) "
        f"{ours_m:.4f}; model alone (--pose3d-weight 0) {alone_m:.4f}; baseline MediaPipe world + IK {base_m:.4f}; "
        f"ratio export/baseline {ours_m / base_m:.3f} (target < 1), model alone/baseline {alone_m / base_m:.3f}"
    )
    med = {k: float(np.median(np.concatenate(v))) for k, v in angles.items()}
    print(
        "median limb direction error, degrees (all frames and limbs): "
        + ", ".join(f"{k} {v:.1f}" for k, v in med.items())
    )
    if args.json:
        print(
            json.dumps(
                {"ours": ours_m, "model_alone": alone_m, "baseline": base_m, "limb_angle_median": med, "clips": rows}
            )
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=150, help="frames of the 720p speed clip")
    ap.add_argument("--model", default=None, help="a .safetensors model (speed: a random-init model when omitted)")
    ap.add_argument("--accuracy", action="store_true", help="measure MPJPE on rendered test-split mocap clips")
    ap.add_argument("--clips", type=int, default=6, help="test clips for --accuracy")
    ap.add_argument("--seconds", type=float, default=4.0, help="seconds of each accuracy clip")
    ap.add_argument("--rss", action="store_true", help="also measure peak RSS on a short and a 4x longer clip")
    ap.add_argument("--rss-only", action="store_true", help="only the peak-RSS measurement")
    ap.add_argument("--json", action="store_true", help="print the accuracy rows as JSON too")
    args = ap.parse_args()
    if args.accuracy:
        accuracy(args)
        return
    if not args.rss_only:
        speed(args)
    if args.rss or args.rss_only:
        rss(args)


if __name__ == "__main__":
    main()
