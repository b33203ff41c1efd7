"""Benchmark of ``export``: whole processes as a user runs them, per stage, and accuracy against ground truth.

**Whole processes** (default): ``mocanet-anim export CLIP --rig mixamo -o out.glb --json`` in a
new process each time, on a 4 s and a 60 s 720p 30 fps clip (rendered; the long one the short one
looped) and, with ``--real``, real footage from the shared data looped to 60 s; wall time, time to
the first posed frame, per-stage seconds from the ``--json`` events, start-up + everything after
pose as a share of wall time, peak RSS (main process, and with its pose workers), CPU seconds of
the whole process tree, next to bare sequential decode + MediaPipe on the same frames. The pose
workers start before the model and the rig load, so the ``pose`` stage event (its seconds count
from when the main process comes to collect them) understates the pose; ``fixed %`` counts the
pose from when its first frame decoder runs (seen in ``/proc``) to the end of the stage instead. ``--rss``: peak RSS on a 1080p clip and one 4x
longer (flat in length). The package's bytecode is compiled first, as ``pip install`` does
(``--no-bytecode``: left as it is).

**Speed** (``--in-process``): a 720p 30 fps clip of the cartoon person is rendered, then timed in one run:

* baseline: bare decode + MediaPipe (``imageio`` reader feeding ``mp.solutions.pose.Pose``);
* ours, per stage: pose (``extract_track``: decode, MediaPipe, cleaning), model (windows,
  encoders, decoder), world (root path, up axis, facing, ground), feet + smoothing, IK, write (GLB);
  end-to-end frames/s, the ratio to the baseline, and the share of wall time after pose estimation
  (targets on the 2-core machine: >= 30 frames/s, <= 5 %).

**Accuracy** (``--accuracy [--model M]``; the default export's lifter when ``--model`` is omitted): clips rendered from test-split motions of the shared mocap
(several views) are exported on ``mixamo`` (the default export, and the model alone with
``--pose3d-weight 0``) and read back from the written GLB; MPJPE of the rig's
15 joints against the ground truth put through the same IK, hip-aligned (per frame) and divided by
the rig's height (the paper's protocol), next to the baseline "MediaPipe's own 3D world landmarks
+ the same world-frame recovery + the same IK" on the same clips. Both are facing-aligned the same
way (the first half second turned to +Z).

**Memory** (``--rss``): peak RSS of ``mocanet-anim export`` in a child process on a short and a
4x longer clip (flat in video length).

Usage::

    .venv/bin/python benchmarks/bench_export.py                      # whole processes, 4 s and 60 s, as a user runs them
    .venv/bin/python benchmarks/bench_export.py --short --workers 1 2 # the 4 s clip, 1 and 2 workers
    .venv/bin/python benchmarks/bench_export.py --workers 2 1 --repeat 3  # each run three times
    .venv/bin/python benchmarks/bench_export.py --real               # + real footage
    .venv/bin/python benchmarks/bench_export.py --rss                # peak memory, 10 s and 40 s 1080p
    .venv/bin/python benchmarks/bench_export.py --in-process         # the old in-process stage timing
    .venv/bin/python benchmarks/bench_export.py --accuracy [--model M.safetensors] [--clips 6]
    .venv/bin/python benchmarks/bench_export.py --lifts lifter mocanet  # both lifts, in one run
    .venv/bin/python benchmarks/bench_export.py --short --install checkout wheel  # + as a pip install runs it
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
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


# ---------------------------------------------------------------------------------------------- whole processes


def ffmpeg() -> str:
    import imageio_ffmpeg

    return imageio_ffmpeg.get_ffmpeg_exe()


def loop_clip(src: Path, out: Path, seconds: float, size: tuple[int, int] | None = None, fps: float = 30.0) -> Path:
    """``src`` looped to ``seconds`` (and scaled to ``size``, resampled to ``fps``), h264."""
    vf = [f"fps={fps:g}"] + ([f"scale={size[0]}:{size[1]}"] if size else [])
    cmd = [ffmpeg(), "-y", "-v", "error", "-stream_loop", "-1", "-i", str(src), "-t", f"{seconds:g}"]
    cmd += ["-vf", ",".join(vf), "-c:v", "libx264", "-preset", "veryfast", "-crf", "20", "-pix_fmt", "yuv420p"]
    subprocess.run([*cmd, str(out)], check=True)
    return out


def _tree(pid: int) -> list[int]:
    """A process and all its descendants, from /proc (cheap: no page tables are read)."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        try:
            with open(f"/proc/{p}/task/{p}/children") as fh:
                todo += [int(c) for c in fh.read().split()]
        except (OSError, ValueError):
            continue
    return out


def _decoding(pids: list[int]) -> bool:
    """Whether one of ``pids`` is a frame decoder (an ffmpeg writing raw frames: a pose loop has its
    detector ready)."""
    for p in pids:
        try:
            with open(f"/proc/{p}/cmdline", "rb") as fh:
                if b"\0rawvideo\0" in fh.read():
                    return True
        except OSError:
            continue
    return False


def _tree_rss_kb(pid: int) -> int:
    """Memory of a process and all its descendants (kB): the sum of their PSS (shared pages counted
    once, split between the processes sharing them), from /proc. Reading a process's PSS walks its
    page tables: about 20 ms of CPU for an export's whole tree mid-pose, so it is sampled sparingly."""
    total = 0
    for p in _tree(pid):
        try:
            with open(f"/proc/{p}/smaps_rollup") as fh:
                total += next((int(line.split()[1]) for line in fh if line.startswith("Pss:")), 0)
        except (OSError, ValueError):
            continue
    return total


#: Seconds between two samples of the tree's PSS. Each costs ~20 ms of CPU mid-pose, CPU the export
#: would otherwise have: sampled every 50 ms (and every 20 ms until the pose began), as before, it took
#: about a third of a core from the export it measured.
PSS_EVERY = 1.0


def run_export(
    clip: Path, out: Path, extra: list[str] | None = None, exe: list[str] | None = None, env: dict | None = None
) -> dict:
    """``mocanet-anim export CLIP --rig mixamo -o OUT --json`` as a user runs it: wall, CPU, stages, RSS,
    when the pose loop started (its first frame decoder) and when the pose stage ended.

    ``exe``: the command that runs ``mocanet-anim`` (default: the console script beside this Python);
    ``env``: its environment (default: this one).
    """
    import threading

    exe = exe or [str(Path(sys.executable).with_name("mocanet-anim"))]
    cmd = [*exe, "export", str(clip), "--rig", "mixamo", "-o", str(out), "--json", *(extra or [])]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    peak = [0]
    pose_start: list[float] = []
    stop = threading.Event()

    def sample() -> None:
        last_pss = -PSS_EVERY
        while not stop.is_set():
            if time.perf_counter() - t0 - last_pss >= PSS_EVERY:
                peak[0] = max(peak[0], _tree_rss_kb(proc.pid))
                last_pss = time.perf_counter() - t0
            if not pose_start and _decoding(_tree(proc.pid)):
                pose_start.append(time.perf_counter() - t0)
            stop.wait(0.01 if not pose_start else 0.05)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    first_frame = pose_end = None
    stages: dict[str, float] = {}
    err_tail: list[str] = []
    assert proc.stderr is not None
    for line in proc.stderr:
        try:
            ev = json.loads(line)
        except ValueError:
            err_tail.append(line)
            continue
        if ev.get("event") == "progress" and ev.get("stage") == "pose" and first_frame is None:
            first_frame = time.perf_counter() - t0
        elif ev.get("event") == "stage":
            stages[ev["stage"]] = float(ev["seconds"])
            if ev["stage"] == "pose":
                pose_end = time.perf_counter() - t0
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    stop.set()
    sampler.join()
    done = json.loads(proc.stdout.read().strip().splitlines()[-1]) if proc.returncode == 0 else {}
    if proc.returncode != 0:
        raise SystemExit(f"export of {clip} failed: {''.join(err_tail[-5:])}")
    return {
        "wall": wall,
        "first_frame": first_frame,
        "pose_start": pose_start[0] if pose_start else None,
        "pose_end": pose_end,
        "stages": stages,
        "frames": done.get("frames"),
        "cpu": usage.ru_utime + usage.ru_stime,  # the process and every child it waited for (workers, ffmpeg)
        "validator": done.get("quality", {}).get("checks", {}).get("gltf_validator", "-"),
        "rss_main_mb": usage.ru_maxrss / 1024,
        "rss_tree_mb": peak[0] / 1024,
    }


BARE = r"""
import sys, time, resource
import imageio.v2 as iio
import mediapipe as mp
def cpu():
    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime
t0, c0 = time.perf_counter(), cpu()
n = 0
with mp.solutions.pose.Pose(static_image_mode=False, model_complexity=1, smooth_landmarks=False) as pose:
    for frame in iio.get_reader(sys.argv[1]):
        pose.process(frame)
        n += 1
print(n, time.perf_counter() - t0, cpu() - c0)
"""


def run_bare(clip: Path) -> tuple[int, float, float]:
    """Bare sequential decode + MediaPipe (imageio reader) in a child: frames, loop seconds, loop CPU seconds."""
    out = subprocess.run([sys.executable, "-c", BARE, str(clip)], capture_output=True, text=True, check=True)
    n, secs, cpu = out.stdout.split()
    return int(n), float(secs), float(cpu)


def wheel_install(tmp: Path) -> tuple[list[str], dict[str, str], str]:
    """The checkout built as a wheel and installed by pip into a folder of its own (bytecode compiled,
    console script written), beside this Python's other packages: ``mocanet-anim`` as a user who ran
    ``pip install`` has it. A wheel holds no ``formats/conformance``, so its exports skip the Khronos
    validator's verdict, as a pip install's do. Returns the command, its environment and a line that
    says what was installed where."""
    wheels, site, src = tmp / "wheel", tmp / "site", tmp / "src"
    # built from a copy of the source files (tracked, and untracked but not ignored): setuptools builds
    # in the tree it is given (build/, egg-info), and a stale build/ would go into the wheel
    listed = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=REPO,
        capture_output=True,
        check=True,
    ).stdout.split(b"\0")
    for name in filter(None, (n.decode() for n in listed)):
        if (REPO / name).is_file():
            (src / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / name, src / name)

    def pip(*args: str) -> None:
        done = subprocess.run([sys.executable, "-m", "pip", "-q", *args], capture_output=True, text=True, check=False)
        if done.returncode != 0:
            raise SystemExit(f"pip {args[0]} failed: {done.stderr.strip()[-2000:]}")

    pip("wheel", "--no-deps", "-w", str(wheels), str(src))
    wheel = next(wheels.glob("mocanet_anim-*.whl"))
    pip("install", "--no-deps", "--target", str(site), str(wheel))
    env = dict(os.environ, PYTHONPATH=str(site))
    where = subprocess.run(
        [sys.executable, "-c", "import mocanet_anim, pathlib; print(pathlib.Path(mocanet_anim.__file__).parent)"],
        env=env,
        cwd=tmp,  # as the console script: not this checkout on sys.path
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    if Path(where) != site / "mocanet_anim":
        raise SystemExit(f"the wheel's package is not the one imported ({where}); uninstall other copies first")
    compiled = any((site / "mocanet_anim" / "__pycache__").glob("*.pyc"))
    line = f"wheel: {wheel.name} installed with pip --target (bytecode {'compiled' if compiled else 'NOT compiled'})"
    return [str(site / "bin" / "mocanet-anim")], env, line


def compile_package() -> str:
    """Compile the package's bytecode as ``pip install`` of the wheel does; returns a line that says so.

    An editable install writes its ``__pycache__`` on first import, unless ``PYTHONDONTWRITEBYTECODE``
    is set: then every ``mocanet-anim`` process compiles each module it imports from source again
    (0.1-0.2 CPU seconds of start-up that a user of the wheel does not pay).
    """
    import compileall
    import importlib

    dirs = [
        Path(importlib.import_module(m).__file__).parent
        for m in ("mocanet_anim", "mocanet_anim.formats", "mocanet_anim.rigs")
    ]
    ok = all(compileall.compile_dir(str(d), quiet=1) for d in dirs)
    env = " (PYTHONDONTWRITEBYTECODE is set here)" if os.environ.get("PYTHONDONTWRITEBYTECODE") else ""
    return f"bytecode: the package's modules compiled before the runs, as pip install does{env}" + (
        "" if ok else "; some failed to compile"
    )


def processes(args) -> None:
    """The whole-process table: 4 s and 60 s 720p 30 fps clips (and real footage), next to bare MediaPipe."""
    rows = []
    compiled = compile_package() if not args.no_bytecode else "bytecode: left as it is (--no-bytecode)"
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        c4 = make_clip(t / "walk4s_720p.mp4", (1280, 720), 120)
        clips = [("4 s 720p 30 fps (rendered)", c4)]
        if not args.short:
            clips.append(("60 s 720p 30 fps (rendered, looped)", loop_clip(c4, t / "walk60s_720p.mp4", 60.0)))
        real = SHARED / "video" / "mmhuman3d_single_person" / "single_person_demo.mp4"
        if args.real and real.is_file():
            secs = 60.0 if not args.short else 10.0
            clips.append(
                (
                    f"{secs:g} s 720x1280 30 fps (real footage, looped)",
                    loop_clip(real, t / "real.mp4", secs, (720, 1280)),
                )
            )
        installs: dict[str, tuple[list[str] | None, dict | None]] = {"checkout": (None, None)}
        wheel_line = None
        if "wheel" in args.install:
            exe, env, wheel_line = wheel_install(t)
            installs["wheel"] = (exe, env)
        load0 = os.getloadavg()[0]
        for name, clip in clips:
            n_bare, bare_loop, bare_cpu = run_bare(clip)  # the same frames, in the same run
            for _ in range(args.repeat):
                for inst in args.install:  # interleaved, so that both see the same load
                    exe, env = installs[inst]
                    for w in args.workers:
                        for lift in args.lifts:
                            extra = ([] if w == "default" else ["--workers", w]) + ["--lift", lift]
                            r = run_export(clip, t / "out.glb", extra, exe=exe, env=env)
                            label = name if args.install == ["checkout"] else f"{name}, {inst}"
                            rows.append((label, w, lift, r, n_bare, bare_loop, bare_cpu))
                            print(f"  done: {label}, --workers {w} --lift {lift}: {r['wall']:.2f} s", file=sys.stderr)
    print(machine_line())
    print(
        f"load average at the start {load0:.1f}, at the end {os.getloadavg()[0]:.1f} (other processes share the cores)"
    )
    print(compiled)
    if wheel_line:
        print(wheel_line)
    print(
        "command: mocanet-anim export CLIP --rig mixamo -o out.glb --json [--workers N] --lift L  (a new process each time; "
        "stages from its --json events)"
    )
    cw = max([44] + [len(row[0]) + 1 for row in rows])  # the clip column, wide enough for every label
    hdr = (
        f"{'clip':<{cw}}{'N':>3}{'lift':>8}{'wall s':>8}{'x rt':>6}{'fr/s':>7}{'1st fr':>7}{'pose':>7}{'model':>7}{'rest':>6}"
        f"{'start+after %':>14}{'RSS MB':>8}{'tree MB':>8}{'bare fr/s':>10}{'ours/bare':>10}"
        f"{'CPU s':>7}{'bare CPU s':>11}{'pose up':>8}{'fixed %':>8}  validator"
    )
    print(hdr)
    for name, w, lift, r, n_bare, bare_loop, bare_cpu in rows:
        st = r["stages"]
        pose = st.get("pose", 0.0)
        model = st.get("model", 0.0)
        rest = sum(v for k, v in st.items() if k not in ("pose", "model"))
        start_after = r["wall"] - pose  # start-up (imports, model load, probe, exit) + everything after pose
        n = r["frames"] or 0
        fps = n / r["wall"]
        bare_fps = n_bare / bare_loop
        dur = n / 30.0
        print(
            f"{name:<{cw}}{'def' if w == 'default' else w:>3}{lift:>8}{r['wall']:>8.2f}{dur / r['wall']:>6.2f}{fps:>7.1f}{r['first_frame'] or 0:>7.2f}"
            f"{pose:>7.2f}{model:>7.2f}{rest:>6.2f}{100 * start_after / r['wall']:>13.1f}%"
            f"{r['rss_main_mb']:>8.0f}{r['rss_tree_mb']:>8.0f}{bare_fps:>10.1f}{fps / bare_fps:>10.2f}"
            f"{r['cpu']:>7.1f}{bare_cpu:>11.1f}{_opt(r['pose_start']):>8}{_opt(fixed_share(r), '.1f'):>7}%"
            f"  {_short_verdict(r['validator'])}"
        )
    print(
        "N: --workers (def: left out, the usable cores); x rt: clip seconds / wall seconds; 1st fr: process start to the first posed frame; "
        "rest: world + feet + IK + write; start+after: wall - pose; RSS: peak of the main process, tree: peak PSS sum "
        f"of it, its pose workers and ffmpeg (sampled every {PSS_EVERY:g} s); bare: imageio decode + mp.solutions.pose on every frame, one process, loop only "
        "(no start-up); CPU s: user + sys of the whole process tree (this machine is shared: wall times "
        "grow with the load average, CPU seconds much less); pose up: process start to the first frame decoder "
        "of a pose loop (its detector is loaded: the first frame is posed next; sampled every 10 ms); "
        "fixed: start-up + after pose = wall - (end of the pose stage - pose up), the pose workers' own "
        "start counted as start-up, the model and rig loading while they pose not counted; validator: the "
        "glTF validator's verdict in the export's checks (not run: no node or no formats/conformance, as "
        "in a pip install); install: checkout = this checkout's package, wheel = a wheel of it installed by pip"
    )


def _short_verdict(v: str) -> str:
    return "not run" if v.startswith("not run") else v


def fixed_share(r: dict) -> float | None:
    """Start-up (to the first pose loop) + everything after the pose stage, as a percentage of wall time."""
    if r.get("pose_start") is None or r.get("pose_end") is None:
        return None
    return 100.0 * (r["wall"] - (r["pose_end"] - r["pose_start"])) / r["wall"]


def _opt(v: float | None, fmt: str = ".2f") -> str:
    return "-" if v is None else format(v, fmt)


def rss_flat(args) -> None:
    """Peak RSS of export (main + workers) on a short and a 4x longer 1080p clip: flat in length."""
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        c = make_clip(t / "w.mp4", (1920, 1080), 60)
        rows = []
        for secs in (args.rss_seconds, 4 * args.rss_seconds):
            clip = loop_clip(c, t / f"w{secs:g}.mp4", secs, (1920, 1080))
            r = run_export(clip, t / "o.glb")
            rows.append((secs, r))
    print(
        "peak memory of 'mocanet-anim export' on 1080p 30 fps clips (main process RSS / PSS sum of the process "
        "tree: main, pose workers, ffmpeg):"
    )
    for secs, r in rows:
        print(
            f"  {secs:>6g} s ({r['frames']} frames): {r['rss_main_mb']:7.0f} MB / {r['rss_tree_mb']:7.0f} MB, wall {r['wall']:.1f} s"
        )
    print(f"  ratio long/short (tree): {rows[1][1]['rss_tree_mb'] / rows[0][1]['rss_tree_mb']:.2f} (flat = about 1)")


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


def facing_errors(pred: np.ndarray, gt: np.ndarray, height: float) -> tuple[float, float, float]:
    """How much of :func:`mpjpe` is the body's facing: MPJPE / ``height`` of ``(T, 15, 3)`` joints after
    the one yaw (about the vertical) that brings ``pred`` closest to ``gt`` over the whole clip, after
    the best yaw of each frame (both least squares, closed form, hip-aligned), and the clip's yaw in
    degrees (the turn that brings ``pred`` onto ``gt``)."""
    from mocanet_anim import skeleton
    from mocanet_anim.motion.world import rot_y

    p = pred - pred[:, skeleton.ROOT : skeleton.ROOT + 1]
    g = gt - gt[:, skeleton.ROOT : skeleton.ROOT + 1]

    def yaws(axis: tuple[int, ...]) -> np.ndarray:
        a = (p[..., 0] * g[..., 0] + p[..., 2] * g[..., 2]).sum(axis=axis)
        b = (p[..., 2] * g[..., 0] - p[..., 0] * g[..., 2]).sum(axis=axis)
        return np.arctan2(b, a)

    th = float(yaws((0, 1)))
    clip = float(np.linalg.norm(p @ rot_y(th).T - g, axis=-1).mean() / height)
    each = np.stack([rot_y(t) for t in yaws((1,))])  # (T, 3, 3)
    frames = float(np.linalg.norm(np.einsum("tij,tkj->tki", each, p) - g, axis=-1).mean() / height)
    return clip, frames, float(np.degrees(th))


def bone_angles(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Angles in degrees between the 14 limb directions of ``(T, 15, 3)`` joints, ``(T, 14)``."""
    from mocanet_anim import skeleton

    a, b = skeleton.limb_vectors(pred), skeleton.limb_vectors(gt)
    cos = np.sum(a * b, -1) / np.maximum(np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1), 1e-12)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def accuracy(args) -> None:
    from mocanet_anim import formats, pipeline, render
    from mocanet_anim.mocap import load_mocap
    from mocanet_anim.model.lifter import load_for_export, resolve_lift
    from mocanet_anim.motion.world import camera_to_world, facing_yaw, rig_ankle_height, rot_y
    from mocanet_anim.pose.extract import extract_track
    from mocanet_anim.rigs import animation_joints, load_rig, solve_ik
    from mocanet_anim.types import Joints3D

    model = load_for_export(resolve_lift(None, args.model, False), args.model)  # export's default: the lifter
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
        f"MPJPE (hip-aligned, / rig height) over {len(rows)} test clips: export (default, --pose3d-weight "
        f"{res.world['pose3d_weight']:g}) {ours_m:.4f}; model alone (--pose3d-weight 0) {alone_m:.4f}; baseline MediaPipe world + IK {base_m:.4f}; "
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
    ap.add_argument("--frames", type=int, default=150, help="frames of the 720p in-process speed clip")
    ap.add_argument("--model", default=None, help="a .safetensors model (in-process speed: random-init when omitted)")
    ap.add_argument("--in-process", action="store_true", help="the old in-process per-stage timing")
    ap.add_argument("--short", action="store_true", help="whole processes: the 4 s clip only")
    ap.add_argument("--real", action="store_true", help="whole processes: also real footage (shared data), looped")
    ap.add_argument(
        "--workers",
        nargs="+",
        default=["default"],
        help="--workers values to run (e.g. 1 2; 'default': the option left out, as a user runs it)",
    )
    ap.add_argument(
        "--lifts", nargs="+", default=["lifter"], choices=["lifter", "mocanet"], help="--lift values to run"
    )
    ap.add_argument("--repeat", type=int, default=1, help="whole processes: runs of each clip and --workers value")
    ap.add_argument(
        "--install",
        nargs="+",
        default=["checkout"],
        choices=["checkout", "wheel"],
        help="whole processes: the package this checkout's install runs (checkout), and/or a wheel of it "
        "installed by pip into a folder of its own (wheel: no glTF validator, as a pip install), interleaved",
    )
    ap.add_argument(
        "--no-bytecode",
        action="store_true",
        help="whole processes: do not compile the package's bytecode first (measures an editable install "
        "that cannot write its __pycache__)",
    )
    ap.add_argument("--accuracy", action="store_true", help="measure MPJPE on rendered test-split mocap clips")
    ap.add_argument("--clips", type=int, default=6, help="test clips for --accuracy")
    ap.add_argument("--seconds", type=float, default=4.0, help="seconds of each accuracy clip")
    ap.add_argument("--rss", action="store_true", help="peak RSS on a 1080p clip and one 4x longer")
    ap.add_argument("--rss-seconds", type=float, default=10.0, help="seconds of the shorter --rss clip")
    ap.add_argument("--json", action="store_true", help="print the accuracy rows as JSON too")
    args = ap.parse_args()
    if args.accuracy:
        accuracy(args)
        return
    if args.rss:
        rss_flat(args)
        return
    if args.in_process:
        speed(args)
        return
    processes(args)


if __name__ == "__main__":
    main()
