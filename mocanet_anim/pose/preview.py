"""Preview videos: the 2D skeleton and its confidences drawn over the frames.

Bones are drawn between :data:`mocanet_anim.skeleton.DRAW_BONES`; each joint is a dot coloured
from red (confidence 0) through yellow to green (confidence 1), and frames where nobody was
detected (filled by interpolation) are drawn dashed-grey with a "no detection" label. The mp4 is
written to a temporary file beside the target and renamed into place.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import cv2
import imageio_ffmpeg
import numpy as np

from mocanet_anim import skeleton
from mocanet_anim._fsutil import atomic_path


def confidence_colour(c: float) -> tuple[int, int, int]:
    """RGB colour for a confidence in [0, 1]: red, yellow, green."""
    c = float(np.clip(c, 0.0, 1.0))
    if c < 0.5:
        return (255, int(510 * c), 0)
    return (int(510 * (1.0 - c)), 255, 0)


def draw_skeleton(
    image: np.ndarray, points: np.ndarray, conf: np.ndarray, detected: bool = True, label: str = ""
) -> np.ndarray:
    """Draw one frame's skeleton onto a copy of ``image``.

    Args:
        image: ``(H, W, 3)`` uint8 RGB.
        points: ``(15, 2)`` pixels in this image's coordinates.
        conf: ``(15,)`` confidences in [0, 1].
        detected: False draws the (interpolated) pose in grey.
        label: text drawn in the top-left corner.

    Returns:
        The drawn ``(H, W, 3)`` uint8 image.
    """
    out = np.ascontiguousarray(image.copy())
    h, w = out.shape[:2]
    scale = max(1, int(round(max(h, w) / 400)))
    pts = np.rint(points).astype(np.int32)
    for a, b in skeleton.DRAW_BONES:
        colour = confidence_colour(min(conf[a], conf[b])) if detected else (160, 160, 160)
        cv2.line(
            out, tuple(int(v) for v in pts[a]), tuple(int(v) for v in pts[b]), (0, 0, 0), 3 * scale + 2, cv2.LINE_AA
        )
        cv2.line(out, tuple(int(v) for v in pts[a]), tuple(int(v) for v in pts[b]), colour, 2 * scale, cv2.LINE_AA)
    for j in range(skeleton.NUM_JOINTS):
        colour = confidence_colour(conf[j]) if detected else (160, 160, 160)
        centre = tuple(int(v) for v in pts[j])
        cv2.circle(out, centre, 3 * scale + 1, (0, 0, 0), -1, cv2.LINE_AA)
        cv2.circle(out, centre, 3 * scale, colour, -1, cv2.LINE_AA)
    text = label if detected else (label + "  no detection").strip()
    if text:
        cv2.putText(out, text, (6, 14 * scale + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.45 * scale, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(
            out, text, (6, 14 * scale + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.45 * scale, (255, 255, 255), 1, cv2.LINE_AA
        )
    return out


def even_size(width: int, height: int) -> tuple[int, int]:
    """The size rounded up to even numbers (H.264 with yuv420p needs them)."""
    return width + (width % 2), height + (height % 2)


def pad_even(image: np.ndarray) -> np.ndarray:
    """Pad an ``(H, W, 3)`` image with black to even width and height."""
    h, w = image.shape[:2]
    if h % 2 == 0 and w % 2 == 0:
        return image
    return np.pad(image, ((0, h % 2), (0, w % 2), (0, 0)))


def write_mp4(
    path: str | os.PathLike[str], frames: Iterable[np.ndarray], size: tuple[int, int], fps: float, quality: int = 6
) -> Path:
    """Stream RGB frames into an H.264 mp4, atomically (nothing is left behind on failure).

    Args:
        path: target ``.mp4``.
        frames: ``(H, W, 3)`` uint8 RGB frames of ``size = (W, H)``.
        size: frame size in pixels (padded to even numbers when odd).
        fps: frames per second written into the file.
        quality: imageio-ffmpeg quality 0–10 (higher is better, bigger).

    Returns:
        The written path.
    """
    w, h = even_size(*size)
    with atomic_path(path, suffix=".mp4") as tmp:
        writer = imageio_ffmpeg.write_frames(
            str(tmp),
            (w, h),
            fps=float(fps),
            codec="libx264",
            quality=quality,
            macro_block_size=1,
            ffmpeg_log_level="error",
            output_params=["-movflags", "+faststart"],
        )
        writer.send(None)
        try:
            for frame in frames:
                writer.send(np.ascontiguousarray(pad_even(frame)))
        finally:
            writer.close()
    return Path(path)
