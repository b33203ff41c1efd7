"""The preview video of ``export --preview``: the input with its 2D skeleton beside the 3D result.

Three panels per frame: the input video (or a blank panel for a pose-track input) with the track's
skeleton, the 3D joints seen from the camera, and seen from the side (along -X).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim.pose.video import iter_frames, output_size, probe
from mocanet_anim.types import PoseTrack2D

if TYPE_CHECKING:  # pragma: no cover
    from mocanet_anim.pipeline import PipelineResult

PathLike = str | os.PathLike[str]


def _view_points(joints: np.ndarray, size: int, axes: tuple[int, int], flip_x: bool = False) -> np.ndarray:
    """Orthographic drawing coordinates ``(T, 15, 2)`` of ``joints`` on a ``size`` square panel."""
    p = np.asarray(joints, dtype=np.float64)[..., list(axes)]
    if flip_x:
        p[..., 0] = -p[..., 0]
    lo, hi = p.reshape(-1, 2).min(axis=0), p.reshape(-1, 2).max(axis=0)
    span = max(float((hi - lo).max()), 1e-6)
    centre = 0.5 * (lo + hi)
    q = (p - centre) / span * (0.85 * size)
    return np.stack([0.5 * size + q[..., 0], 0.5 * size - q[..., 1]], axis=-1)


def preview_source_frames(frames: int, video_fps: float, track_fps: float) -> np.ndarray:
    """The video frame shown with each of a track's ``frames``: the last one at or before its time.

    A track resampled to another rate (``export --fps``, or a slow video animated at the model's
    rate) has more or fewer frames than the video; each keeps the picture of its own moment.
    """
    ratio = float(video_fps) / float(track_fps) if video_fps > 0 and track_fps > 0 else 1.0
    return np.floor(np.arange(frames) * ratio + 1e-6).astype(np.int64)


def write_preview(
    path: PathLike,
    source: PathLike,
    track: PoseTrack2D,
    result: PipelineResult,
    start: float | None = None,
    panel: int = 320,
) -> Path:
    """An mp4 of three panels: the input with its 2D skeleton, the 3D result seen from the camera, and from the side.

    Args:
        path: the ``.mp4`` to write (atomically).
        source: the input video (a pose-track input gets a blank first panel).
        track: the pose track the result was made from (pixels).
        result: :func:`run_pipeline`'s result (world joints; the side view looks along -X).
        start: the ``--start`` the track was extracted with.
        panel: panel height in pixels.
    """
    from mocanet_anim.pose.preview import draw_label, draw_skeleton_into, write_mp4  # noqa: PLC0415 - imports cv2

    T = result.joints.shape[0]
    w_img, h_img = track.image_size
    k = panel / max(h_img, 1)
    pw = max(2, int(round(w_img * k)))
    cam_view = _view_points(result.camera_joints, panel, (0, 1))  # x right, y up
    side_view = _view_points(result.joints, panel, (2, 1))  # world Z to the right: the character's right side
    ones = np.ones(skeleton.NUM_JOINTS)
    src = Path(source)
    is_video = src.suffix.lower() != ".npz"
    info = probe(src) if is_video else None
    if info is not None:
        # decode straight at the panel's size (ffmpeg scales in its own process)
        dec_w, dec_h = output_size(info, max(pw, panel, 64))
        if dec_h == panel:
            pw = dec_w

    def inputs():
        if is_video:
            import cv2  # noqa: PLC0415

            assert info is not None
            # ffmpeg scales to the panel while it decodes (in its own process, cheaply: the picture
            # is only shown) and sends YUV, which OpenCV turns into RGB several times faster than
            # ffmpeg would: no full-size frames here
            decoded = iter_frames(info, start, None, max(pw, panel, 64), yuv420=True, for_display=True)
            img, raw, index = np.full((panel, pw, 3), 40, np.uint8), None, -1
            for want in preview_source_frames(T, info.fps, track.fps):
                while index < want:
                    fr = next(decoded, None)
                    if fr is None:
                        break
                    raw, index = fr.image, index + 1
                if raw is not None:  # the newest decoded frame, converted once
                    img = cv2.cvtColor(raw, cv2.COLOR_YUV2RGB_I420)
                    if img.shape[:2] != (panel, pw):
                        img = cv2.resize(img, (pw, panel), interpolation=cv2.INTER_LINEAR)
                    raw = None
                yield img
        else:
            while True:
                yield np.full((panel, pw, 3), 40, np.uint8)

    # the 3D panels' backgrounds and labels never change: drawn once
    mid_bg = np.full((panel, panel, 3), 235, np.uint8)
    draw_label(mid_bg, "3D, camera view")
    side_bg = np.full((panel, panel, 3), 215, np.uint8)
    draw_label(side_bg, "3D, side view")

    def frames():
        # every panel is drawn straight into its part of one frame buffer, which is reused:
        # write_mp4 sends each frame to the encoder before asking for the next
        # (sides rounded up to even numbers, as the encoder needs: the extra column stays black)
        frame = np.zeros((panel + panel % 2, pw + pw % 2 + 2 * panel, 3), np.uint8)
        left, mid, side = frame[:panel, :pw], frame[:panel, pw : pw + panel], frame[:panel, pw + panel : pw + 2 * panel]
        for t, img in zip(range(T), inputs()):
            i = min(t, track.num_frames - 1)
            np.copyto(left, img)
            draw_skeleton_into(left, track.keypoints[i] * k, track.confidence[i], True, f"input  frame {t}")
            np.copyto(mid, mid_bg)
            draw_skeleton_into(mid, cam_view[t], ones, True)
            np.copyto(side, side_bg)
            draw_skeleton_into(side, side_view[t], ones, True)
            yield frame

    # decoder, drawing and encoder each run on one thread, in three processes: on a machine with
    # few cores, more threads each only add the cost of handing work between them
    import cv2  # noqa: PLC0415

    cv_threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        return write_mp4(
            path, frames(), (pw + 2 * panel, panel), result.fps, preset="ultrafast", convert_here=True, threads=1
        )
    finally:
        cv2.setNumThreads(cv_threads)
