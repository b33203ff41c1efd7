"""Benchmark the format writers against Blender's own exporters on one long animation.

The animation is the built-in ``mixamo`` rig (65 joints) moving for 18,000 frames (10 minutes at
30 fps): smooth pseudo-random rotations on the bones the rig's IK drives (14, as ``solve_ik``
output has; fingers and end bones keep their rest pose) and a root walking in a circle. Each of our writers is timed
through :func:`mocanet_anim.formats.write` (serialising and writing the file, body mesh included);
in the same run the GLB is imported into Blender (``bpy``) and Blender's exporters write the same
animation (BVH, glTF/GLB, USD), so the baseline comes from this machine. Import time is not counted.

Usage::

    .venv/bin/python benchmarks/bench_formats.py [--frames 18000] [--repeat 3] [--no-blender]

Targets (issue 3; FBX: issue 19): each writer <= 2 s and >= 10x faster than Blender's exporter.
``--formats .fbx`` times one format only (our GLB is always written: Blender imports it).
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import cpu_model
from scipy.spatial.transform import Rotation

from mocanet_anim import formats
from mocanet_anim.rigs import load_rig
from mocanet_anim.types import Animation

EXTS = (".bvh", ".gltf", ".glb", ".usda", ".usdc", ".usdz", ".fbx")


def long_animation(frames: int, fps: float = 30.0, seed: int = 0) -> tuple[Animation, object]:
    """A ``frames``-long animation on the mixamo rig: smooth rotations of the driven bones, root walking in a circle."""
    rig = load_rig("mixamo")
    rest = rig.to_animation_rest(1, fps)
    rng = np.random.default_rng(seed)
    b = rest.num_bones
    t = np.arange(frames) / fps
    freq = rng.uniform(0.2, 1.5, (1, b, 3))
    phase = rng.uniform(0, 2 * np.pi, (1, b, 3))
    amp = rng.uniform(0.05, 0.6, (1, b, 3))
    rotvec = amp * np.sin(2 * np.pi * freq * t[:, None, None] + phase)  # (T, B, 3) radians
    # as after IK: only the bones the rig drives (and the root) move; fingers and ends keep their rest
    still = np.ones(b, dtype=bool)
    still[list(rig.driven_bones) + [0]] = False
    rotvec[:, still] = 0.0
    rest_q = np.tile(rest.rest_rotations[:, [1, 2, 3, 0]], (frames, 1))
    local = Rotation.from_rotvec(rotvec.reshape(-1, 3)) * Rotation.from_quat(rest_q)
    rotations = local.as_quat().reshape(frames, b, 4)[..., [3, 0, 1, 2]]
    radius = 3.0
    root = np.stack(
        [radius * np.sin(0.1 * t), rest.rest_translations[0, 1] + 0.03 * np.sin(4 * t), radius * np.cos(0.1 * t)], -1
    )
    anim = Animation(rest.joint_names, rest.parents, rest.rest_translations, rest.rest_rotations, rotations, root, fps)
    return anim.validate(), rig


def _timed(fn) -> tuple[float, float]:
    """(wall seconds, CPU seconds of this process) of ``fn()``."""
    w0, c0 = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - w0, time.process_time() - c0


def time_ours(
    anim: Animation, rig: object, folder: Path, repeat: int, exts=EXTS
) -> dict[str, tuple[float, float, int]]:
    """Best-of-``repeat`` wall and CPU seconds, and file size (bytes, .gltf + .bin together), per writer."""
    out = {}
    for ext in exts:
        path = folder / f"ours{ext}"
        runs = [_timed(lambda p=path: formats.write(anim, p, rig=rig)) for _ in range(repeat)]
        files = [path] + ([path.with_suffix(".bin")] if ext == ".gltf" else [])
        out[ext] = (min(r[0] for r in runs), min(r[1] for r in runs), sum(p.stat().st_size for p in files))
    return out


def time_blender(glb: Path, frames: int, fps: float, folder: Path, exts=EXTS) -> dict[str, tuple[float, float, int]]:
    """Wall and CPU seconds and size for Blender's exporters, after importing ``glb`` (not timed)."""
    import bpy  # noqa: PLC0415 - optional, and slow to import

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps = int(round(fps))
    bpy.ops.import_scene.gltf(filepath=str(glb))
    scene.frame_start, scene.frame_end = 0, frames - 1
    arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    for o in bpy.data.objects:
        o.select_set(o == arm)
    bpy.context.view_layer.objects.active = arm
    out = {}

    def run(ext: str, fn) -> None:
        if ext not in exts:
            return
        path = folder / f"blender{ext}"
        wall, cpu = _timed(lambda: fn(str(path)))
        size = path.stat().st_size + (path.with_suffix(".bin").stat().st_size if ext == ".gltf" else 0)
        out[ext] = (wall, cpu, size)

    run(".bvh", lambda p: bpy.ops.export_anim.bvh(filepath=p, frame_start=0, frame_end=frames - 1))
    run(".gltf", lambda p: bpy.ops.export_scene.gltf(filepath=p, export_format="GLTF_SEPARATE", export_animations=True))
    run(".glb", lambda p: bpy.ops.export_scene.gltf(filepath=p, export_format="GLB", export_animations=True))
    for ext in (".usda", ".usdc", ".usdz"):
        run(ext, lambda p: bpy.ops.wm.usd_export(filepath=p, export_animation=True, export_armatures=True))
    # FBX: the exporter's defaults (binary 7.4, baked animation of every frame, leaf bones added)
    run(".fbx", lambda p: bpy.ops.export_scene.fbx(filepath=p, bake_anim=True))
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=18000, help="animation length in frames (default 18000)")
    parser.add_argument("--repeat", type=int, default=3, help="runs per writer; the best is reported (default 3)")
    parser.add_argument("--no-blender", action="store_true", help="skip Blender's exporters (no baseline)")
    parser.add_argument(
        "--formats",
        nargs="+",
        default=list(EXTS),
        metavar="EXT",
        help="extensions to time (default: all of " + " ".join(EXTS) + ")",
    )
    args = parser.parse_args(argv)
    exts = tuple(e if e.startswith(".") else "." + e for e in args.formats)

    print(f"machine: {cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    t0 = time.perf_counter()
    anim, rig = long_animation(args.frames)
    print(
        f"animation: mixamo, {anim.num_bones} joints, {anim.num_frames} frames at {anim.fps:g} fps "
        f"({anim.num_frames / anim.fps / 60:.1f} min), built in {time.perf_counter() - t0:.1f} s"
    )
    with tempfile.TemporaryDirectory(prefix="bench-formats-") as tmp:
        folder = Path(tmp)
        ours = time_ours(anim, rig, folder, args.repeat, tuple(dict.fromkeys(exts + (".glb",))))
        theirs = {} if args.no_blender else time_blender(folder / "ours.glb", anim.num_frames, anim.fps, folder, exts)

    print()
    print("seconds: wall clock (CPU time of the process in brackets); ours = best of --repeat runs")
    print(
        f"{'format':<7} {'ours s':>14} {'MB':>6} {'Blender s':>16} {'MB':>6} {'speed-up wall (cpu)':>20}  targets: <= 2 s, >= 10x"
    )
    for ext in exts:
        t, c, size = ours[ext]
        mine = f"{t:6.2f} ({c:5.2f})"
        if ext in theirs:
            bt, bc, bsize = theirs[ext]
            ratio, cratio = bt / t, bc / max(c, 1e-9)
            verdict = "met" if t <= 2.0 and ratio >= 10.0 else "NOT met"
            print(
                f"{ext:<7} {mine:>14} {size / 1e6:6.1f} {bt:7.2f} ({bc:6.2f}) {bsize / 1e6:6.1f} {ratio:9.1f}x ({cratio:5.1f}x)  {verdict}"
            )
        else:
            verdict = "<= 2 s met" if t <= 2.0 else "<= 2 s NOT met"
            print(f"{ext:<7} {mine:>14} {size / 1e6:6.1f} {'-':>16} {'-':>6} {'-':>20}  {verdict}")
    print()
    print("ours: mocanet_anim.formats.write (body mesh included); Blender: bpy 5.0.1 exporters, defaults plus")
    print("export_animations / export_animation (FBX: export_scene.fbx defaults, bake_anim), armature and mesh")
    print("imported from our GLB (import not timed).")
    print(
        f"load average at the end: {' '.join(f'{x:.2f}' for x in os.getloadavg())} (other work on the machine slows both sides)"
    )


if __name__ == "__main__":
    main()
