"""Benchmark: analytic IK on the ``mixamo`` rig, frames per second for T = 18,000 frames.

Motion: the canonical rig driven by smooth random rotations of every driven bone (synthetic but
realistic: limbs bend and straighten, the spine bends, the root walks), turned into canonical
joints by forward kinematics. The baseline, measured in the same run, is the same IK called frame
by frame in a Python loop on a few hundred frames, extrapolated to frames per second.

Run: ``.venv/bin/python benchmarks/bench_ik.py [--frames 18000] [--repeat 3]``
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np
from _common import cpu_model

from mocanet_anim.rigs import animation_joints, load_rig, solve_ik
from mocanet_anim.rigs import rotations as rot

TARGET_FPS = 50_000


def synthetic_joints(num_frames: int, seed: int = 0) -> np.ndarray:
    """``(T, 15, 3)`` metres: the canonical rig under smooth random rotations, 30 fps."""
    rng = np.random.default_rng(seed)
    rig = load_rig("canonical")
    anim = rig.to_animation_rest(num_frames)
    t = np.arange(num_frames) / 30.0
    for b in rig.driven_bones:
        axis = np.broadcast_to(rng.normal(size=3), (num_frames, 3))
        angle = rng.uniform(0.2, 1.2) * np.sin(2 * np.pi * rng.uniform(0.2, 1.0) * t + rng.uniform(0, 6))
        anim.rotations[:, b] = rot.matrix_to_quat(rot.axis_angle_to_matrix(axis, angle))
    anim.root_translation[:] += np.stack([0.3 * np.sin(t), 0.05 * np.cos(3 * t), 1.2 * t], axis=-1)
    return animation_joints(anim, rig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=18_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--baseline-frames", type=int, default=300)
    args = ap.parse_args()

    rig = load_rig("mixamo")
    joints = synthetic_joints(args.frames)
    solve_ik(joints[:10], rig)  # warm-up (caches, imports)

    wall, cpu = [], []
    for _ in range(args.repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        anim = solve_ik(joints, rig, fps=30.0)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    assert anim.rotations.shape == (args.frames, rig.num_bones, 4) and np.all(np.isfinite(anim.rotations))
    best = min(wall)
    fps = args.frames / best

    n = min(args.baseline_frames, args.frames)
    t0 = time.perf_counter()
    for i in range(n):
        solve_ik(joints[i : i + 1], rig, fps=30.0)
    base_fps = n / (time.perf_counter() - t0)

    rows = [
        (
            "machine",
            f"{cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}",
        ),
        ("rig", f"{rig.name} ({rig.num_bones} bones, {len(rig.driven_bones)} driven)"),
        ("frames", f"{args.frames}"),
        ("vectorised IK, best of " + str(args.repeat), f"{best:.3f} s wall = {fps:,.0f} frames/s"),
        (
            "  same, on CPU time (less sensitive to a busy machine)",
            f"{min(cpu):.3f} s = {args.frames / min(cpu):,.0f} frames/s",
        ),
        (f"baseline: frame-by-frame loop ({n} frames)", f"{base_fps:,.0f} frames/s"),
        ("speed-up over baseline", f"{fps / base_fps:,.0f}x"),
        ("target (wall clock)", f"{TARGET_FPS:,} frames/s: {'met' if fps >= TARGET_FPS else 'NOT met'}"),
    ]
    width = max(len(k) for k, _ in rows)
    print(f"{'measure':<{width}} | value")
    print(f"{'-' * width}-+-{'-' * 40}")
    for k, v in rows:
        print(f"{k:<{width}} | {v}")


if __name__ == "__main__":
    main()
