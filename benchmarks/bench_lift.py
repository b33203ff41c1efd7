"""Benchmark of the 2D -> 3D lift on motion held out **by performer**, per view bucket.

Motion: the CMU subjects of the shared mocap that no model here trained on. The built-in split
(the shipped model's) trains on CMU subjects 07, 13, 60 (salsa) and the martial-arts clips; it
holds out 03, 05 (val) and 06, 10 (test); subject 09 (short runs, 32-41 frames at 30 fps) is in
no split file and too short for the 64-frame training windows, so no model ever saw it
(``configs/sup3d_split.json`` lists it as test). The benchmark uses all five unseen subjects,
03 05 06 09 10 (``--subjects``); Bandai Namco's three actors appear in every split, so it is not
performer-disjoint and is left out.

Windows: 64 frames (stride 64, at most ``--windows`` per clip); clips shorter than 64 frames give
one 32-frame window. Views: the camera's yaw relative to the body's mean heading in the window
(0 = front, 90 = the body's left side, 180 = back), every 45 degrees, and its elevation 0, 15, 30
degrees (looking down). Inputs, each view:

* ``ortho``: clean orthographic 2D (x, y of the camera-frame 3D);
* ``persp``: clean pinhole 2D, camera 2.5-6 m away, centre up to 0.3 m off the hips
  (:func:`mocanet_anim.train.data.perspective`);
* ``ortho+det`` / ``persp+det``: the same with detector-like errors
  (:func:`mocanet_anim.train.data.corrupt_2d`: noise with a per-window std ~ U(0, 0.03 m), filled
  gaps in 30 % of windows, left/right swaps in 10 %). These rates are set by hand.
* ``persp+mp``: pinhole 2D with errors shaped like MediaPipe's on rendered clips, as
  ``benchmarks/bench_detector.py`` measures them (:data:`MP_ERROR`): slowly varying error (std
  ~ U(0, 0.06 m), smoothed over 2 frames: frame-to-frame correlation 0.93), frame noise ~ U(0,
  0.02 m), gaps in 30 % of windows, left/right swaps of up to 32 frames in 30 %.

Rows: ``zero depth`` (the 2D with z = 0), each supervised lifter (``--lifter [NAME=]PATH``, run as
``export`` runs it, in numpy; ``--mirror on``: averaged with the lift of the mirror image instead,
``both``: a row of each; ``NAME=packaged``: what ``export`` lifts with by default, the packaged
exact-2D lifter on the clean inputs and the packaged default lifter on the others), and each
``--model NAME=PATH`` (raw model output, :func:`mocanet_anim.model.infer.retarget` batched: the
input's own view and body). With ``--chain``, every row but zero depth again ``+ export chain``:
the 2D as a pose track (200 pixels per metre) through :func:`mocanet_anim.pipeline.run_pipeline` as
``export`` runs it (the lifter or the ONNX model, root path, world frame, foot lock, smoothing; no
IK, no MediaPipe 3D; the clean inputs' confidences 1, the others' 0.99), scored in the world frame
(the best yaw fitted for MPJPE too, and the prediction scaled to the true height), for the inputs
in ``--chain-inputs``. Metrics, per window then averaged:

* ``limb``: mean angle (degrees) between predicted and true directions of 8 limbs (upper arms,
  forearms, thighs, shins) and the spine (hips -> neck), after the one rotation about the true
  vertical that fits the window best (1-degree grid);
* ``mpjpe``: mean joint error, hip-aligned per frame, divided by the true height (neck + spine +
  thigh + shin), no rotation fitted;
* chain rows also: the limb-direction error in the export's world frame with nothing fitted (the
  truth turned by its first half second's facing, as ``export`` turns its result), where the up
  axis and the facing the chain recovers count, as they do for a character driven by the file.

Usage::

    .venv/bin/python benchmarks/bench_lift.py --quick
    .venv/bin/python benchmarks/bench_lift.py --model shipped=builtin --model new=/work/runs/sup3d/model.safetensors
    .venv/bin/python benchmarks/bench_lift.py --model shipped=builtin --lifter "lifter 1k=/path/lifter_step_1000.safetensors"
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mocanet_anim import skeleton  # noqa: E402
from mocanet_anim.model.lifter import lift_mirrored  # noqa: E402

J = skeleton.JOINT_INDEX
LIMBS = [
    ("r_shoulder", "r_elbow"),
    ("r_elbow", "r_wrist"),
    ("l_shoulder", "l_elbow"),
    ("l_elbow", "l_wrist"),
    ("r_hip", "r_knee"),
    ("r_knee", "r_ankle"),
    ("l_hip", "l_knee"),
    ("l_knee", "l_ankle"),
    ("mid_hip", "neck"),
]
YAWS = list(range(0, 360, 45))
ELEVATIONS = [0, 15, 30]
#: corrupt_2d arguments (noise_std, gap_prob, swap_prob, swap_frames, drift_std, drift_frames) of ``+mp``
MP_ERROR = (0.02, 0.3, 0.3, 32, 0.06, 2.0)
INPUTS = ["ortho", "persp", "ortho+det", "persp+det", "persp+mp"]
DEFAULT_DATA = ROOT.parent / "shared" / "data" / "mocap"
if not DEFAULT_DATA.is_dir():
    DEFAULT_DATA = Path("/work/shared/data/mocap")


def load_windows(data: Path, subjects: list[str], max_windows: int) -> list[tuple[str, np.ndarray]]:
    """``(name, (T, 15, 3) world joints)`` windows of the held-out subjects' clips."""
    from mocanet_anim.mocap import load_mocap

    out = []
    for sub in subjects:
        for path in sorted((data / "cmu" / "przestr_motion-capture" / sub).glob("*.bvh")):
            j = skeleton.recompute_neck_and_hip(load_mocap(path, fps=30.0).joints.astype(np.float64))
            T = j.shape[0]
            if T >= 64:
                starts = list(range(0, T - 63, 64))[:max_windows]
                out += [(f"{path.stem}@{s}", j[s : s + 64]) for s in starts]
            elif T >= 32:
                out.append((f"{path.stem}@0", j[:32]))
    return out


def camera(heading: float, yaw_deg: float, elev_deg: float) -> np.ndarray:
    """World -> camera rotation: the body's heading turned to face the camera, then the view's yaw and elevation."""
    from mocanet_anim.train.data import yaw_pitch_roll_np

    z = np.zeros(1)
    face = yaw_pitch_roll_np(np.array([-heading]), z, z)[0]  # body facing +Z (the camera)
    view = yaw_pitch_roll_np(np.array([math.radians(yaw_deg)]), np.array([math.radians(elev_deg)]), z)[0]
    return view @ face


def limb_dirs(joints: np.ndarray) -> np.ndarray:
    """Unit directions ``(T, 9, 3)`` of the :data:`LIMBS` of ``(T, 15, 3)`` joints."""
    d = np.stack([joints[:, J[c]] - joints[:, J[p]] for p, c in LIMBS], axis=1)
    return d / (np.linalg.norm(d, axis=-1, keepdims=True) + 1e-9)


def limb_error(pred: np.ndarray, true: np.ndarray, up: np.ndarray) -> float:
    """Mean limb-direction angle (degrees) of ``(T, 15, 3)`` after the best rotation about ``up``."""
    a, b = limb_dirs(pred), limb_dirs(true)
    k = up / np.linalg.norm(up)
    kxa = np.cross(k, a)
    ka = (a @ k)[..., None]

    def errors(deg: np.ndarray) -> np.ndarray:  # rotations about up (Rodrigues), mean angle per rotation
        th = np.radians(deg)[:, None, None, None]
        rot = a[None] * np.cos(th) + kxa[None] * np.sin(th) + k * ka[None] * (1 - np.cos(th))  # (N, T, 9, 3)
        return np.degrees(np.arccos(np.clip((rot * b[None]).sum(-1), -1.0, 1.0))).mean(axis=(1, 2))

    coarse = np.arange(0.0, 360.0, 5.0)
    best = coarse[int(np.argmin(errors(coarse)))]
    return float(errors(best + np.arange(-5.0, 5.5, 1.0)).min())  # then a 1-degree grid around the best


def mpjpe(pred: np.ndarray, true: np.ndarray) -> float:
    p = pred - pred[:, J["mid_hip"] : J["mid_hip"] + 1]
    t = true - true[:, J["mid_hip"] : J["mid_hip"] + 1]
    return float(np.linalg.norm(p - t, axis=-1).mean() / skeleton.height(true))


def model_lift(path: str):
    """A batched lift ``(N, T, 15, 2)`` -> ``(N, T, 15, 3)`` of a MoCaNet model (raw output, own view and body)."""
    import torch

    from mocanet_anim.model.net import load_model

    if path == "builtin":
        path = str(ROOT / "mocanet_anim" / "data" / "mocanet_default.safetensors")
    model = load_model(path).eval()

    @torch.no_grad()
    def lift(x2d: np.ndarray) -> np.ndarray:
        out = []
        for i in range(0, len(x2d), 256):
            xa = model.joints_to_input(torch.from_numpy(np.ascontiguousarray(x2d[i : i + 256], dtype=np.float32)))
            X = model.decode(model.encode_motion(xa), model.encode_structure(xa)[0])
            X = model.rotate(X, model.view_matrices(model.encode_view(xa)))
            out.append(model.output_to_joints(X).numpy())
        return np.concatenate(out).astype(np.float64)

    return lift


#: The inputs whose 2D is exact: as pose tracks their confidences are all 1 (the others carry a
#: detector's, below 1), so the packaged lifter hands them to its exact-2D lifter.
EXACT_INPUTS = ("ortho", "persp")


class PackagedLift:
    """The lift ``export`` runs with the packaged lifter (``--lifter NAME=packaged``): the exact-2D
    lifter on exact 2D (:data:`EXACT_INPUTS`; averaged with the mirror image's lift, as export does),
    the default lifter on detector-like 2D."""

    def __init__(self) -> None:
        from mocanet_anim.model.lifter import EXACT_LIFTER, NumpyLifter, load_export_lifter

        self.net = load_export_lifter()
        self.exact = NumpyLifter(EXACT_LIFTER, mirror=True)  # as NumpyLifter.for_track gives it


def through_chain(net, x2d: np.ndarray, exact: bool = True) -> np.ndarray:
    """World-frame joints ``(T, 15, 3)`` of 2D ``(T, 15, 2)`` (metres, y up) through ``export``'s chain
    (no IK); ``exact``: the track's confidences are 1, else 0.99 (as a detector's)."""
    from mocanet_anim.pipeline import PipelineOptions, run_pipeline
    from mocanet_anim.rigs import load_rig
    from mocanet_anim.types import PoseTrack2D

    px = np.stack((256.0 + 200.0 * x2d[..., 0], 256.0 - 200.0 * x2d[..., 1]), axis=-1)
    conf = np.full(px.shape[:2], 1.0 if exact else 0.99, np.float32)
    track = PoseTrack2D(px.astype(np.float32), conf, 30.0, (512, 512))
    rig = _CANONICAL.setdefault("rig", load_rig("canonical"))
    return run_pipeline(track, net, rig, PipelineOptions(pose3d_weight=0.0), ik=False).joints


_CANONICAL: dict[str, object] = {}


def world_mpjpe(pred: np.ndarray, true: np.ndarray) -> float:
    """:func:`mpjpe` after scaling ``pred`` to the true height and the best rotation about the vertical."""
    p = pred - pred[:, J["mid_hip"] : J["mid_hip"] + 1]
    p = p * (skeleton.height(true) / max(skeleton.height(pred), 1e-9))
    t = true - true[:, J["mid_hip"] : J["mid_hip"] + 1]
    best = np.inf
    for deg in np.arange(0.0, 360.0, 2.0):
        c, s_ = math.cos(math.radians(deg)), math.sin(math.radians(deg))
        R = np.array([[c, 0.0, s_], [0.0, 1.0, 0.0], [-s_, 0.0, c]])
        best = min(best, float(np.linalg.norm(p @ R.T - t, axis=-1).mean()))
    return best / skeleton.height(true)


def world_frame_limb_error(pred: np.ndarray, true: np.ndarray) -> float:
    """Mean limb-direction angle (degrees) of the export chain's world-frame ``pred`` against ``true``
    turned the way ``export`` turns its result (the first half second's facing to +Z), nothing fitted:
    the up axis and the facing the chain recovers count."""
    from mocanet_anim.motion.world import facing_yaw, rot_y

    a, b = limb_dirs(pred), limb_dirs(true @ rot_y(facing_yaw(true, 15)).T)
    return float(np.degrees(np.arccos(np.clip((a * b).sum(-1), -1.0, 1.0))).mean())


def lifter_spec(spec: str) -> tuple[str, Path]:
    """``(row name, path)`` of a ``--lifter`` value: ``NAME=PATH``, or a bare ``PATH`` (row ``lifter``)."""
    name, eq, path = spec.partition("=")
    if not eq or Path(spec).is_file():
        return "lifter", Path(spec)
    return name, Path(path)


def zero_depth(x2d: np.ndarray) -> np.ndarray:
    return np.concatenate((x2d, np.zeros_like(x2d[..., :1])), axis=-1)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--subjects", default="03,05,06,09,10", help="CMU subjects (none trained on)")
    ap.add_argument(
        "--model",
        action="append",
        default=[],
        metavar="NAME=PATH",
        help="a model row ('builtin' = the shipped model); repeatable [default: shipped=builtin]",
    )
    ap.add_argument(
        "--lifter",
        action="append",
        default=[],
        metavar="[NAME=]PATH",
        help="a supervised lifter (.safetensors) as a row (named 'lifter' without NAME=); repeatable",
    )
    ap.add_argument("--windows", type=int, default=4, help="at most this many 64-frame windows per clip")
    ap.add_argument("--quick", action="store_true", help="1 window per clip, elevations 0 and 30, 2 inputs")
    ap.add_argument("--inputs", default=None, help=f"comma-separated inputs of {','.join(INPUTS)} [default: all]")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--md", type=Path, default=None, help="also write the tables as Markdown here")
    ap.add_argument("--chain", action="store_true", help="also score each row after the export chain")
    ap.add_argument("--chain-inputs", default="persp,persp+mp", help="inputs of the export-chain rows")
    ap.add_argument(
        "--mirror",
        choices=("on", "off", "both"),
        default="off",
        help="lifter rows: the network alone as export runs it (off), averaged with the mirror image's lift (on), or both",
    )
    args = ap.parse_args(argv)

    import torch

    torch.set_num_threads(int(os.environ.get("BENCH_THREADS", "1")))
    from mocanet_anim.train.data import corrupt_2d, heading, perspective

    t0 = time.perf_counter()
    windows = load_windows(args.data, args.subjects.split(","), 1 if args.quick else args.windows)
    elevs = [0, 30] if args.quick else ELEVATIONS
    inputs = ["ortho", "persp+det"] if args.quick else INPUTS
    if args.inputs:
        inputs = [i for i in args.inputs.split(",") if i]
        if not set(inputs) <= set(INPUTS):
            raise SystemExit(f"--inputs: unknown input(s) {sorted(set(inputs) - set(INPUTS))}; choose from {INPUTS}")
    rows: dict[str, object] = {"zero depth": zero_depth}
    chained: dict[str, object] = {}  # row -> the network export runs
    for spec in args.lifter:
        from mocanet_anim.model.lifter import load_export_lifter

        name, path = lifter_spec(spec)
        if str(path) == "packaged":  # export's lift: the packaged pair (the chain picks by the track)
            rows[name] = packaged = PackagedLift()
            chained[name] = packaged.net
            continue
        net = load_export_lifter(path)
        if args.mirror in ("off", "both"):
            rows[name] = net
            chained[name] = net
        if args.mirror in ("on", "both"):  # (export's chain runs the network alone: no chain row)
            rows[name if args.mirror == "on" else f"{name} + mirror average"] = lambda x, net=net: lift_mirrored(net, x)
    for spec in args.model or ["shipped=builtin"]:
        from mocanet_anim.model.infer import load_export_model

        name, _, path = spec.partition("=")
        rows[name] = model_lift(path or name)
        chained[name] = load_export_model(None if (path or name) == "builtin" else path)
    rng = np.random.default_rng(args.seed)

    # cases: (window index, yaw, elevation, input) -> 2D, true camera 3D, up
    by_len: dict[int, list[tuple]] = {}
    for wi, (_, world) in enumerate(windows):
        h = float(heading(world[None])[0])
        for yaw in YAWS:
            for el in elevs:
                R = camera(h, yaw, el)
                cam = world @ R.T
                cam = cam - cam[:1, J["mid_hip"] : J["mid_hip"] + 1]  # hips of frame 0 at 0
                up = R @ np.array([0.0, 1.0, 0.0])
                dist = rng.uniform(2.5, 6.0, size=1)
                off = rng.uniform(-0.3, 0.3, size=(1, 2))
                det_rng = np.random.default_rng([args.seed, wi, yaw, el])
                for inp in inputs:
                    x2d = perspective(cam[None], dist, off)[0] if inp.startswith("persp") else cam[..., :2].copy()
                    if inp.endswith("+det"):
                        x2d = corrupt_2d(det_rng, x2d[None, None], 0.03, 0.3, 0.1)[0, 0]
                    elif inp.endswith("+mp"):  # MediaPipe's error as measured (benchmarks/bench_detector.py)
                        x2d = corrupt_2d(det_rng, x2d[None, None], *MP_ERROR)[0, 0]
                    by_len.setdefault(cam.shape[0], []).append((wi, yaw, el, inp, x2d, cam, up))
    # results[row][(yaw, el, inp)] -> list of (limb, mpjpe)
    results: dict[str, dict[tuple, list[tuple[float, float]]]] = {r: {} for r in rows}
    for cases in by_len.values():
        x2d = np.stack([c[4] for c in cases])
        for rname, fn in rows.items():
            if isinstance(fn, PackagedLift):
                pred = np.empty(x2d.shape[:-1] + (3,))
                sel = np.array([c[3] in EXACT_INPUTS for c in cases])
                for mask, net in ((sel, fn.exact), (~sel, fn.net)):
                    if mask.any():
                        pred[mask] = lift_mirrored(net, x2d[mask]) if net.mirror else net(x2d[mask])
            else:
                pred = fn(x2d)
            for c, p in zip(cases, pred):
                results[rname].setdefault((c[1], c[2], c[3]), []).append((limb_error(p, c[5], c[6]), mpjpe(p, c[5])))
    unaligned: dict[str, dict[tuple, list[float]]] = {}  # chain rows: world-frame limb error, no alignment
    if args.chain:
        chain_inputs = [i for i in args.chain_inputs.split(",") if i in inputs]
        for rname, net in chained.items():
            key = f"{rname} + export chain"
            results[key] = {}
            for cases in by_len.values():
                for c in cases:
                    if c[3] in chain_inputs:
                        world = windows[c[0]][1]
                        pred = through_chain(net, c[4], exact=c[3] in EXACT_INPUTS)
                        up = np.array([0.0, 1.0, 0.0])
                        results[key].setdefault((c[1], c[2], c[3]), []).append(
                            (limb_error(pred, world, up), world_mpjpe(pred, world))
                        )
                        unaligned.setdefault(key, {}).setdefault((c[1], c[2], c[3]), []).append(
                            world_frame_limb_error(pred, world)
                        )
        rows.update({f"{r} + export chain": None for r in chained})
    elapsed = time.perf_counter() - t0

    lines = [
        f"bench_lift: {len(windows)} windows of CMU subjects {args.subjects} (held out by performer), "
        f"{len(YAWS)} yaws x elevations {elevs}; {elapsed:.0f} s",
        "",
    ]

    def agg(rname: str, pred) -> tuple[float, float]:
        vals = [v for key, vs in results[rname].items() if pred(key) for v in vs]
        if not vals:
            return float("nan"), float("nan")
        return float(np.mean([v[0] for v in vals])), float(np.mean([v[1] for v in vals]))

    for inp in inputs:
        for metric, idx, fmt in (
            ("limb-direction error after best yaw, degrees", 0, "{:.1f}"),
            ("MPJPE / height", 1, "{:.3f}"),
        ):
            lines.append(f"### input {inp}: {metric}")
            lines.append("")
            head = ["row"] + [f"yaw {y}" for y in YAWS] + [f"elev {e}" for e in elevs] + ["**overall**"]
            lines.append("| " + " | ".join(head) + " |")
            lines.append("|" + "---|" * len(head))
            for rname in rows:
                if not any(k[2] == inp for k in results[rname]):
                    continue
                cells = [fmt.format(agg(rname, lambda k, y=y, inp=inp: k[0] == y and k[2] == inp)[idx]) for y in YAWS]
                cells += [fmt.format(agg(rname, lambda k, e=e, inp=inp: k[1] == e and k[2] == inp)[idx]) for e in elevs]
                cells.append("**" + fmt.format(agg(rname, lambda k, inp=inp: k[2] == inp)[idx]) + "**")
                lines.append("| " + " | ".join([rname] + cells) + " |")
            lines.append("")
    for inp in [i for i in inputs if any(k[2] == i for r in unaligned.values() for k in r)]:
        lines.append(f"### input {inp}, export chain: limb-direction error in the world frame, no alignment, degrees")
        lines.append("")
        head = ["row"] + [f"yaw {y}" for y in YAWS] + [f"elev {e}" for e in elevs] + ["**overall**"]
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "---|" * len(head))
        for rname, res in unaligned.items():

            def mean(pred, res=res) -> str:
                vals = [v for k, vs in res.items() if pred(k) for v in vs]
                return f"{np.mean(vals):.1f}" if vals else "-"

            cells = [mean(lambda k, y=y, inp=inp: k[0] == y and k[2] == inp) for y in YAWS]
            cells += [mean(lambda k, e=e, inp=inp: k[1] == e and k[2] == inp) for e in elevs]
            cells.append("**" + mean(lambda k, inp=inp: k[2] == inp) + "**")
            lines.append("| " + " | ".join([rname] + cells) + " |")
        lines.append("")
    lines.append("### overall (all inputs and views)")
    lines.append("")
    lines.append("| row | " + " | ".join(f"{i}: limb deg / MPJPE" for i in inputs) + " |")
    lines.append("|" + "---|" * (len(inputs) + 1))
    for rname in rows:
        cells = []
        for inp in inputs:
            a, b = agg(rname, lambda k, i=inp: k[2] == i)
            cells.append("-" if math.isnan(a) else f"{a:.1f} / {b:.3f}")
        lines.append("| " + " | ".join([rname] + cells) + " |")
    text = "\n".join(lines)
    print(text)
    if args.md is not None:
        args.md.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
