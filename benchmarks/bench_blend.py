"""The export's accuracy on rendered clips for several models and blend weights, MediaPipe run once.

The protocol of ``bench_export.py --accuracy`` (same test clips, views, rig, IK, facing
alignment and MPJPE / rig height, read back from the written GLB), but each rendered clip's pose
track (and MediaPipe's own 3D baseline) is computed once and cached in ``--cache``, then every
``--model NAME=PATH`` is run at every ``--weights`` value of ``--pose3d-weight`` (0 = the model
alone, 0.5 = today's default). Prints MPJPE and the median limb-direction error per row, and a
second table of the feet: in the frames where the motion capture has a foot planted, how fast the
exported foot (the rig's ankle) moves over the ground (median, cm/s), how far it is from its
planted height (median of the absolute difference from the rig's rest ankle height, cm), the share
of those foot-frames the export locked, and the share of the locked foot-frames that are planted.

``--others`` also renders every other test-split motion (the views cycle over them the same way)
and prints the MPJPE table for those clips and for all of them: the default blend weights
(``mocanet_anim.pipeline.POSE3D_WEIGHT``) are chosen on the others, so that the 6 clips stay a
check the choice never saw.

``--style outside`` renders the figure with colours and sizes outside the ranges the lifter's
real-detector training pairs are rendered with (``mocanet_anim.eval.detector_tracks``), into its
own cache entries: whether what the lifter learnt of MediaPipe's errors holds for a figure it never
saw drawn.

Usage::

    .venv/bin/python benchmarks/bench_blend.py --clips 6 --model shipped=builtin \\
        --model new=/work/runs/sup3d/model.safetensors --weights 0,0.25,0.5,0.75
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

import bench_export as be  # noqa: E402

#: ``--style``: the renderer's figure. "outside" puts every size and every colour but the hair's
#: beyond the ranges (-15..+25 %, +-60 per channel) of the pairs ``mocanet_anim.eval.detector_tracks``
#: renders for the lifter's fine-tune: dark clothes on a dark wall, thinner limbs, a wider torso, a
#: larger head.
STYLES: dict[str, dict] = {
    "default": {},
    "outside": {
        "skin": (120, 80, 60),
        "hair": (20, 20, 20),
        "shirt": (30, 110, 40),
        "trousers": (20, 20, 25),
        "shoes": (230, 230, 230),
        "wall": (90, 85, 80),
        "floor": (60, 70, 90),
        "head_radius": 0.15,
        "torso_radius": 0.17,
        "upper_arm_radius": 0.036,
        "forearm_radius": 0.028,
        "thigh_radius": 0.055,
        "shin_radius": 0.04,
    },
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clips", type=int, default=6)
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--model", action="append", default=[], metavar="NAME=PATH")
    ap.add_argument("--weights", default="0,0.5")
    ap.add_argument("--cache", type=Path, default=Path("/tmp/bench_blend_cache"))
    ap.add_argument("--others", action="store_true", help="also score every other test clip")
    ap.add_argument(
        "--style",
        choices=sorted(STYLES),
        default="default",
        help="the rendered figure: the renderer's default, or 'outside' (colours and sizes outside the range the"
        " lifter's real-detector pairs were rendered with: a transfer check)",
    )
    ap.add_argument(
        "--exact",
        action="store_true",
        help="also each row from the render camera's exact 2D projection of the motion capture instead of "
        "MediaPipe's track (lifted as a detector's track): how much of the error is MediaPipe's 2D",
    )
    ap.add_argument(
        "--facing",
        action="store_true",
        help="also how much of the MPJPE is the body's facing: after the best yaw of each clip and of each frame",
    )
    args = ap.parse_args(argv)

    from mocanet_anim import formats, pipeline, render, skeleton
    from mocanet_anim.mocap import load_mocap
    from mocanet_anim.motion.feet import detect_contacts
    from mocanet_anim.motion.world import facing_yaw, rot_y
    from mocanet_anim.pose.extract import extract_track
    from mocanet_anim.rigs import animation_joints, load_rig, solve_ik
    from mocanet_anim.types import Joints3D, PoseTrack2D

    rig = load_rig("mixamo")
    views = [(20.0, 8.0), (-60.0, 15.0), (120.0, 5.0)]
    args.cache.mkdir(parents=True, exist_ok=True)
    protocol = be.test_clips(args.clips)
    entries = [(f"{i}_", i, bvh) for i, bvh in enumerate(protocol)]
    if args.others:
        names = {p.name for p in protocol}
        others = [p for p in be.test_clips(10**6) if p.name not in names]  # every test clip, less the 6
        entries += [(f"other{j}_", j, bvh) for j, bvh in enumerate(others)]
    clips = []  # (name, track, gt_rig, baseline, planted)
    in_protocol = []
    for prefix, i, bvh in entries:
        gt3 = load_mocap(bvh, fps=30.0, end=args.seconds)
        if gt3.num_frames < 24:
            continue
        yaw, pitch = views[i % len(views)]
        key = args.cache / f"{'' if args.style == 'default' else args.style + '_'}{prefix}{bvh.stem}_{args.seconds:g}"
        cam = render.fit_camera(gt3.joints, 384, 384, yaw=yaw, pitch=pitch)
        if not (key.with_suffix(".track.npz").is_file() and key.with_suffix(".base.npy").is_file()):
            with tempfile.TemporaryDirectory() as tmp:
                clip = Path(tmp) / f"c{i}.mp4"
                render.render_video(gt3, clip, cam, 30.0, style=render.Style(**STYLES[args.style]))
                track, _ = extract_track(clip)
                track.save(key.with_suffix(".track.npz"))
                mpw = be.mediapipe_world(clip)[: gt3.num_frames]
                mpw_world, _ = pipeline.camera_to_world(mpw, 30.0, pipeline.rig_ankle_height(rig))
                base = animation_joints(solve_ik(Joints3D(mpw_world.astype(np.float32), 30.0), rig), rig)
                np.save(key.with_suffix(".base.npy"), base)
        track = PoseTrack2D.load(key.with_suffix(".track.npz"))
        base = np.load(key.with_suffix(".base.npy"))
        gtj = gt3.joints.astype(np.float64)
        gtj = gtj @ rot_y(facing_yaw(gtj, 15)).T
        gt_rig = animation_joints(solve_ik(Joints3D(gtj.astype(np.float32), 30.0), rig), rig)
        exact = render.project(gt3.joints, cam).astype(np.float32)  # what the render drew, without MediaPipe
        # confidence under 1: export lifts it as a detector's track (the default lifter), not as exact 2D
        exact_track = PoseTrack2D(exact, np.full(exact.shape[:2], 0.99, np.float32), 30.0, (384, 384))
        clips.append((bvh.name, track, gt_rig, base, detect_contacts(gt_rig, 30.0), exact_track))
        in_protocol.append(not prefix.startswith("other"))
        print(f"  clip {bvh.name} yaw {yaw:.0f}: {gt3.num_frames} frames", flush=True)

    extra = [c for c, p in zip(clips, in_protocol) if not p]  # --others
    clips = [c for c, p in zip(clips, in_protocol) if p]
    weights = [float(w) for w in args.weights.split(",")]
    h = rig.height

    def table(caption: str, rows: list[str], columns: list[str] | None = None) -> list[str]:
        """A captioned Markdown table, one column per ``--weights`` value unless ``columns`` says otherwise."""
        cols = columns if columns is not None else [f"--pose3d-weight {w:g}" for w in weights]
        return ["", caption, "", "| row | " + " | ".join(cols) + " |", "|" + "---|" * (len(cols) + 1), *rows]

    def exported(model, w: float, group: list):
        """Each clip of ``group`` exported at weight ``w`` and read back from the GLB: (clip, result, rig joints)."""
        with tempfile.TemporaryDirectory() as tmp:
            for c in group:
                res = pipeline.run_pipeline(c[1], model, rig, pipeline.PipelineOptions(pose3d_weight=w))
                out = Path(tmp) / "c.glb"
                formats.write(res.animation, out, rig=rig)
                yield c, res, animation_joints(formats.read(out), rig)

    def export_errors(model, w: float, group: list) -> tuple[list[float], list[np.ndarray]]:
        """MPJPE / height per clip and the limb-direction errors of ``group`` exported at weight ``w``."""
        errs, angs = [], []
        for c, _res, pred in exported(model, w, group):
            n = min(len(pred), len(c[2]))
            errs.append(be.mpjpe(pred[:n], c[2][:n], h))
            angs.append(be.bone_angles(pred[:n], c[2][:n]).ravel())
        return errs, angs

    def cell(errs: list[float], angs: list[np.ndarray]) -> str:
        return f"{np.mean(errs):.4f} ({np.median(np.concatenate(angs)):.1f})"

    other_lines: dict[str, list[str]] = {"others": [], "all": []}
    ankles = [skeleton.R_ANKLE, skeleton.L_ANKLE]

    def feet(pred: np.ndarray, planted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ground speed (cm/s) and |height - rest ankle height| (cm) of the ankles where ``planted``."""
        n = min(len(pred), len(planted))
        a, c = pred[:n, ankles], planted[:n]
        speed = np.linalg.norm(np.diff(a[..., [0, 2]], axis=0), axis=-1) * 30.0 * 100.0  # (n-1, 2)
        off = np.abs(a[..., 1] - rig.rest_ankle_height()) * 100.0
        return speed[c[1:] & c[:-1]], off[c]

    foot_lines: list[str] = []
    facing_lines: list[str] = []
    exact_lines: list[str] = []
    lines = [
        f"bench_blend: {len(clips)} rendered test clips ({args.seconds:g} s each), rig mixamo, MPJPE / rig height "
        "(median limb-direction error, degrees)",
        "",
        "| row | " + " | ".join(f"--pose3d-weight {w:g}" for w in weights) + " |",
        "|" + "---|" * (len(weights) + 1),
    ]
    base_m = np.mean([be.mpjpe(c[3][: len(c[2])], c[2][: len(c[3])], h) for c in clips])
    base_a = np.median(
        np.concatenate(
            [
                be.bone_angles(c[3][: min(len(c[2]), len(c[3]))], c[2][: min(len(c[2]), len(c[3]))]).ravel()
                for c in clips
            ]
        )
    )
    for spec in args.model or ["shipped=builtin"]:
        name, _, path = spec.partition("=")
        from mocanet_anim.model.infer import load_export_model
        from mocanet_anim.model.lifter import is_lifter_file, load_export_lifter

        if path == "lifter" or (path and Path(path).is_file() and is_lifter_file(path)):
            model = load_export_lifter(None if path == "lifter" else path)
        else:
            model = load_export_model(None if path in ("", "builtin") else path)
        cells, foot_cells, other_cells, all_cells, facing_cells = [], [], [], [], []
        for w in weights:
            errs, angs, slide, off, hit, found, truth, facing = [], [], [], [], 0, 0, 0, []
            for (_cname, _track, gt_rig, _base, planted, _exact), res, pred in exported(model, w, clips):
                n = min(len(pred), len(gt_rig))
                errs.append(be.mpjpe(pred[:n], gt_rig[:n], h))
                if args.facing:
                    facing.append(be.facing_errors(pred[:n], gt_rig[:n], h))
                angs.append(be.bone_angles(pred[:n], gt_rig[:n]).ravel())
                sp, of = feet(pred, planted)
                m = min(len(res.contacts), len(planted))
                hit += int((res.contacts[:m] & planted[:m]).sum())
                found += int(res.contacts[:m].sum())
                truth += int(planted[:m].sum())
                slide.append(sp)
                off.append(of)
            cells.append(cell(errs, angs))
            foot_cells.append(
                f"{np.median(np.concatenate(slide)):.1f} / {np.median(np.concatenate(off)):.1f}"
                f" / {100 * hit / max(truth, 1):.0f} % / {100 * hit / max(found, 1):.0f} %"
            )
            if facing:
                f = np.array(facing)
                facing_cells.append(
                    f"{np.mean(errs):.4f} / {f[:, 0].mean():.4f} / {f[:, 1].mean():.4f} ({np.median(np.abs(f[:, 2])):.1f})"
                )
            print(f"  {name} weight {w:g}: {cells[-1]}", flush=True)
            if extra:
                e_errs, e_angs = export_errors(model, w, extra)
                other_cells.append(cell(e_errs, e_angs))
                all_cells.append(cell(errs + e_errs, angs + e_angs))
                print(f"  {name} weight {w:g}: others {other_cells[-1]}, all {all_cells[-1]}", flush=True)
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
        if args.exact:  # no MediaPipe 3D to blend with: one figure whatever the weight
            ex = [(c[0], c[5], *c[2:]) for c in clips]  # the exact track in the track's place
            e_errs, e_faces = [], []
            for (_cname, _track, gt_rig, *_), _res, pred in exported(model, 0.0, ex):
                n = min(len(pred), len(gt_rig))
                e_errs.append(be.mpjpe(pred[:n], gt_rig[:n], h))
                e_faces.append(be.facing_errors(pred[:n], gt_rig[:n], h))
            f = np.array(e_faces)
            exact_lines.append(
                f"| {name} | {np.mean(e_errs):.4f} / {f[:, 0].mean():.4f} / {f[:, 1].mean():.4f} "
                f"({np.median(np.abs(f[:, 2])):.1f}) |"
            )
        if extra:
            other_lines["others"].append(f"| {name} | " + " | ".join(other_cells) + " |")
            other_lines["all"].append(f"| {name} | " + " | ".join(all_cells) + " |")
        foot_lines.append(f"| {name} | " + " | ".join(foot_cells) + " |")
        if facing_cells:
            facing_lines.append(f"| {name} | " + " | ".join(facing_cells) + " |")
    lines.append(f"| MediaPipe world + IK (baseline) | {base_m:.4f} ({base_a:.1f}) |" + " |" * (len(weights) - 1))
    for label, rows in (
        ("MediaPipe world + IK (baseline)", [c[3] for c in clips]),
        ("motion capture + IK", [c[2] for c in clips]),
    ):
        sp, of = zip(*(feet(r, c[4]) for r, c in zip(rows, clips)))
        foot_lines.append(
            f"| {label} | {np.median(np.concatenate(sp)):.1f} / {np.median(np.concatenate(of)):.1f} |"
            + " |" * (len(weights) - 1)
        )
    lines += table(
        "Planted feet (the frames where the motion capture has a foot planted): ground speed cm/s / "
        "distance from the planted height cm, medians / share of those foot-frames the export locked "
        "(recall) / share of the locked foot-frames that are planted (precision)",
        foot_lines,
    )
    if facing_lines:
        bf = np.array([be.facing_errors(c[3][: len(c[2])], c[2][: len(c[3])], h) for c in clips])
        facing_lines.append(
            f"| MediaPipe world + IK (baseline) | {base_m:.4f} / {bf[:, 0].mean():.4f} / {bf[:, 1].mean():.4f} "
            f"({np.median(np.abs(bf[:, 2])):.1f}) |" + " |" * (len(weights) - 1)
        )
        lines += table(
            "The body's facing: MPJPE / rig height as exported / after the one yaw (about the vertical) that "
            "fits each clip best / after the best yaw of each frame (median |best clip yaw|, degrees)",
            facing_lines,
        )
    if exact_lines:
        lines += table(
            "From exact 2D (the render camera's projection of the motion capture, lifted as a detector's track; "
            "no MediaPipe): MPJPE / rig height as exported / after the best yaw of each clip / of each frame "
            "(median |best clip yaw|, degrees)",
            exact_lines,
            ["exact 2D"],
        )
    for label, group, rows in (
        (f"the {len(extra)} other test clips", extra, other_lines["others"]),
        (f"all {len(clips) + len(extra)} test clips", clips + extra, other_lines["all"]),
    )[: 2 if extra else 0]:
        b_m = np.mean([be.mpjpe(c[3][: len(c[2])], c[2][: len(c[3])], h) for c in group])
        lines += table(
            f"MPJPE / rig height (median limb-direction error, degrees) on {label}:",
            [*rows, f"| MediaPipe world + IK (baseline) | {b_m:.4f} |" + " |" * (len(weights) - 1)],
        )
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
