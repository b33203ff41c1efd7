"""MediaPipe's 2D error against the truth on rendered clips: the numbers the detector-error model is fitted to.

The clips of ``bench_export.py --accuracy`` / ``bench_blend.py`` (motion capture of the test split
rendered from three views, posed by ``extract``; cached in ``--cache``, shared with
``bench_blend.py``) are compared with the render camera's projection of the mocap joints. Errors
are divided by the body height in pixels (the projected torso over 0.3). Printed per clip and pooled:

* ``median``: median joint error; ``p90`` / ``>0.2``: its 90th percentile and the share of
  joint-frames off by more than 0.2 of the height (gross errors);
* ``slow`` / ``fast``: median size of the error's slowly varying part (Gaussian-smoothed over 4
  frames, less the clip's per-joint median) and of the rest; ``corr``: frame-to-frame correlation
  of the error (less its per-joint mean);
* ``arms sw`` / ``legs sw``: share of frames whose left and right arms (legs) fit the truth better
  swapped.

``configs/lifter_det.toml`` and ``bench_lift.py``'s ``persp+mp`` input (``MP_ERROR``) use these
numbers. Usage::

    .venv/bin/python benchmarks/bench_detector.py --cache /tmp/bench_blend_cache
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

VIEWS = [(20.0, 8.0), (-60.0, 15.0), (120.0, 5.0)]  # yaw, pitch of bench_blend.py's clips
TORSO_SHARE = 0.3  # neck to mid-hip over the body height (the 2D height in pixels is the torso's / this)
PAIRS = [("shoulder", "elbow", "wrist"), ("hip", "knee", "ankle")]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clips", type=int, default=6)
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--cache", type=Path, default=Path("/tmp/bench_blend_cache"))
    args = ap.parse_args(argv)

    from scipy.ndimage import gaussian_filter1d

    from mocanet_anim import render, skeleton
    from mocanet_anim.mocap import load_mocap
    from mocanet_anim.pose.extract import extract_track
    from mocanet_anim.types import PoseTrack2D

    J = skeleton.JOINT_INDEX
    perm = list(range(skeleton.NUM_JOINTS))
    groups = []
    for names in PAIRS:
        r = [J["r_" + n] for n in names]
        left = [J["l_" + n] for n in names]
        for a, b in zip(r, left):
            perm[a], perm[b] = b, a
        groups.append(r + left)
    args.cache.mkdir(parents=True, exist_ok=True)
    rows, pooled = [], {"err": [], "slow": [], "fast": [], "corr": [], "sw": []}
    for i, bvh in enumerate(be.test_clips(args.clips)):
        gt3 = load_mocap(bvh, fps=30.0, end=args.seconds)
        if gt3.num_frames < 24:
            continue
        yaw, pitch = VIEWS[i % len(VIEWS)]
        cam = render.fit_camera(gt3.joints, 384, 384, yaw=yaw, pitch=pitch)
        key = args.cache / f"{i}_{bvh.stem}_{args.seconds:g}.track.npz"
        if not key.is_file():
            with tempfile.TemporaryDirectory() as tmp:
                clip = Path(tmp) / f"c{i}.mp4"
                render.render_video(gt3, clip, cam, 30.0)
                extract_track(clip)[0].save(key)
        track = PoseTrack2D.load(key)
        truth = render.project(gt3, cam)
        n = min(len(truth), len(track.keypoints))
        k, g = track.keypoints[:n].astype(np.float64), truth[:n].astype(np.float64)
        h = np.median(np.linalg.norm(g[:, J["neck"]] - g[:, J["mid_hip"]], axis=-1)) / TORSO_SHARE
        e = (k - g) / h
        mag = np.linalg.norm(e, axis=-1)
        low = gaussian_filter1d(e, 4.0, axis=0)
        slow = np.linalg.norm(low - np.median(e, axis=0), axis=-1)
        fast = np.linalg.norm(e - low, axis=-1)
        res = e - e.mean(axis=0)
        corr = float((res[1:] * res[:-1]).sum() / max((res**2).sum(), 1e-12))
        es = np.linalg.norm(k[:, perm] - g, axis=-1) / h
        sw = [float((es[:, grp].mean(1) < mag[:, grp].mean(1) - 0.02).mean()) for grp in groups]
        rows.append(
            (
                bvh.stem,
                yaw,
                np.median(mag),
                np.percentile(mag, 90),
                (mag > 0.2).mean(),
                np.median(slow),
                np.median(fast),
            )
            + (corr, *sw)
        )
        for name, val in (("err", mag), ("slow", slow), ("fast", fast)):
            pooled[name].append(val.ravel())
        pooled["corr"].append(corr)
        pooled["sw"].append(sw)
    head = "| clip | yaw | median | p90 | >0.2 | slow | fast | corr | arms sw | legs sw |"
    lines = [
        f"bench_detector: MediaPipe 2D against the truth on {len(rows)} rendered clips ({args.seconds:g} s), "
        "errors / body height",
        "",
        head,
        "|" + "---|" * (head.count("|") - 1),
    ]
    for r in rows:
        lines.append(
            f"| {r[0]} | {r[1]:.0f} | " + " | ".join(f"{v:.3f}" for v in r[2:8]) + f" | {r[8]:.2f} | {r[9]:.2f} |"
        )
    err = np.concatenate(pooled["err"])
    sw = np.mean(pooled["sw"], axis=0)
    lines.append(
        f"| **pooled** | | {np.median(err):.3f} | {np.percentile(err, 90):.3f} | {(err > 0.2).mean():.3f} | "
        f"{np.median(np.concatenate(pooled['slow'])):.3f} | {np.median(np.concatenate(pooled['fast'])):.3f} | "
        f"{np.mean(pooled['corr']):.3f} | {sw[0]:.2f} | {sw[1]:.2f} |"
    )
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
