"""Preview videos: the 2D skeleton and its confidences drawn over the frames.

Bones are drawn between :data:`mocanet_anim.skeleton.DRAW_BONES`; each joint is a dot coloured
from red (confidence 0) through yellow to green (confidence 1), and frames where nobody was
detected (filled by interpolation) are drawn dashed-grey with a "no detection" label. The mp4 is
written to a temporary file beside the target and renamed into place.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import tempfile
from collections.abc import Iterable
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np

from mocanet_anim import skeleton
from mocanet_anim._fsutil import atomic_path
from mocanet_anim.errors import FormatError, MocanetError
from mocanet_anim.pose.video import ffmpeg_exe


def confidence_colour(c: float) -> tuple[int, int, int]:
    """RGB colour for a confidence in [0, 1]: red, yellow, green."""
    c = float(np.clip(c, 0.0, 1.0))
    if c < 0.5:
        return (255, int(510 * c), 0)
    return (int(510 * (1.0 - c)), 255, 0)


def confidence_colours(conf: np.ndarray) -> list[tuple[int, int, int]]:
    """:func:`confidence_colour` of every entry of ``conf`` at once (vectorised)."""
    c = np.clip(np.asarray(conf, dtype=np.float64), 0.0, 1.0)
    low = c < 0.5
    r = np.where(low, 255, (510 * (1.0 - c)).astype(np.int64))
    g = np.where(low, (510 * c).astype(np.int64), 255)
    return [(int(a), int(b), 0) for a, b in zip(r, g)]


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
    draw_skeleton_into(out, points, conf, detected, label)
    return out


def draw_label(out: np.ndarray, text: str) -> None:
    """Draw ``text`` (white on a black outline) into the top-left corner of ``out``, in place."""
    h, w = out.shape[:2]
    scale = max(1, int(round(max(h, w) / 400)))
    at = (6, 14 * scale + 4)
    cv2.putText(out, text, at, cv2.FONT_HERSHEY_SIMPLEX, 0.45 * scale, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(out, text, at, cv2.FONT_HERSHEY_SIMPLEX, 0.45 * scale, (255, 255, 255), 1, cv2.LINE_AA)


def draw_skeleton_into(
    out: np.ndarray, points: np.ndarray, conf: np.ndarray, detected: bool = True, label: str = ""
) -> None:
    """:func:`draw_skeleton`, drawn in place into ``out`` (a uint8 RGB array or a view of one).

    The preview draws each panel straight into its part of the frame, with no copies.
    """
    h, w = out.shape[:2]
    scale = max(1, int(round(max(h, w) / 400)))
    pts = np.rint(points).astype(np.int32).tolist()
    colours = confidence_colours(conf)
    grey = (160, 160, 160)
    outline, inner = 3 * scale + 2, 2 * scale
    for a, b in skeleton.DRAW_BONES:
        colour = (colours[a] if conf[a] <= conf[b] else colours[b]) if detected else grey
        pa, pb = tuple(pts[a]), tuple(pts[b])
        cv2.line(out, pa, pb, (0, 0, 0), outline, cv2.LINE_AA)
        cv2.line(out, pa, pb, colour, inner, cv2.LINE_AA)
    for j in range(skeleton.NUM_JOINTS):
        colour = colours[j] if detected else grey
        centre = tuple(pts[j])
        cv2.circle(out, centre, 3 * scale + 1, (0, 0, 0), -1, cv2.LINE_AA)
        cv2.circle(out, centre, 3 * scale, colour, -1, cv2.LINE_AA)
    text = label if detected else (label + "  no detection").strip()
    if text:
        draw_label(out, text)


def even_size(width: int, height: int) -> tuple[int, int]:
    """The size rounded up to even numbers (H.264 with yuv420p needs them)."""
    return width + (width % 2), height + (height % 2)


def pad_even(image: np.ndarray) -> np.ndarray:
    """Pad an ``(H, W, 3)`` image with black to even width and height."""
    h, w = image.shape[:2]
    if h % 2 == 0 and w % 2 == 0:
        return image
    return np.pad(image, ((0, h % 2), (0, w % 2), (0, 0)))


MAX_PREVIEW_SIDE = 8192  # pixels: a wider or taller preview is refused before encoding


def _ffmpeg_reason(log: str) -> str:
    """The one line of ffmpeg's log that says what went wrong (the last meaningful one)."""
    lines = [ln.strip() for ln in log.splitlines() if ln.strip()]
    for ln in reversed(lines):
        low = ln.lower()
        if "no space left" in low:
            return "no space left on the device"
        if "file too large" in low:
            return "the file grew past the allowed size"
    return lines[-1][:200] if lines else "the encoder stopped"


def _signal_reason(signum: int) -> str:
    if signum == getattr(signal, "SIGXFSZ", -1):
        return "the file size limit was reached"
    try:
        name = signal.Signals(signum).name
    except ValueError:
        name = f"signal {signum}"
    return f"the encoder was stopped by {name}"


def _encode_failed(path: Path, why: str) -> MocanetError:
    return FormatError(f"--preview {path}: the preview could not be written ({why}); nothing was written")


def check_mp4(path: str | os.PathLike[str], frames: int, shown_as: Path | None = None) -> None:
    """Check that the mp4 at ``path`` opens and holds ``frames`` frames.

    Raises:
        FormatError: it does not open, or it holds another number of frames.
    """
    shown = shown_as or Path(path)
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise _encode_failed(shown, "the written video does not open")
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        ok, _ = cap.read()
    finally:
        cap.release()
    if not ok or n != frames:
        raise _encode_failed(shown, f"the written video holds {n} of its {frames} frames")


def write_mp4(
    path: str | os.PathLike[str],
    frames: Iterable[np.ndarray],
    size: tuple[int, int],
    fps: float,
    quality: int = 6,
    preset: str = "medium",
    convert_here: bool = False,
    threads: int | None = None,
) -> Path:
    """Stream RGB frames into an H.264 mp4, atomically (nothing is left behind on failure).

    The encoder (ffmpeg) runs in its own process group, its log is kept out of the terminal, and
    the written file is opened and its frames counted before it is renamed into place.

    Args:
        path: target ``.mp4``.
        frames: ``(H, W, 3)`` uint8 RGB frames of ``size = (W, H)``.
        size: frame size in pixels (padded to even numbers when odd).
        fps: frames per second written into the file.
        quality: quality 0–10 (higher is better, bigger), as imageio-ffmpeg's.
        preset: the x264 speed preset: ``"ultrafast"`` for previews (several times less encoder
            time, a bigger file), the default ``"medium"`` for clips that are analysed again
            (the test renderer's: its frames must stay close to what a camera gives).
        convert_here: convert each frame to YUV 4:2:0 here with OpenCV and send that (half the
            bytes; OpenCV's converter is several times cheaper than ffmpeg's). Colours may differ
            from ffmpeg's conversion by a level or two; previews use it, test clips do not.
        threads: the encoder's threads (None: x264's own choice, about 1.5 per core). One costs
            the least CPU when the caller's work already keeps the other cores busy.

    Returns:
        The written path.

    Raises:
        FormatError: the encoder failed (disk full, unwritable file, killed...) or the written
            video does not open or lacks frames; one line, ffmpeg's own words reduced to its cause.
    """
    w, h = even_size(*size)
    if max(w, h) > MAX_PREVIEW_SIDE or min(w, h) < 2:
        raise FormatError(f"--preview {path}: a {w}x{h} preview is outside 2..{MAX_PREVIEW_SIDE} pixels a side")
    target = Path(path)
    crf = int((1 - quality / 10.0) * 51)
    rate = Fraction(float(fps)).limit_denominator(100000)
    with atomic_path(path, suffix=".mp4") as tmp:
        cmd = [
            ffmpeg_exe(),
            "-y",
            "-nostdin",
            "-v",
            "error",
            "-f",
            "rawvideo",
            "-vcodec",
            "rawvideo",
            "-s",
            f"{w}x{h}",
            "-pix_fmt",
            "yuv420p" if convert_here else "rgb24",
            "-r",
            str(rate),
            "-i",
            "-",
            "-vcodec",
            "libx264",
            "-preset",
            preset,
            *(["-threads", str(int(threads))] if threads is not None else []),
            "-pix_fmt",
            "yuv420p",
            "-crf",
            str(crf),
            "-movflags",
            "+faststart",
            "-f",
            "mp4",
            str(tmp),
        ]
        with tempfile.TemporaryFile() as log:
            proc = subprocess.Popen(
                cmd,
                stdin=subprocess.PIPE,
                stdout=subprocess.DEVNULL,
                stderr=log,
                start_new_session=True,  # a terminal's Ctrl-C reaches us, and we stop the encoder
            )
            sent = 0
            try:
                assert proc.stdin is not None
                for frame in frames:
                    data = np.ascontiguousarray(pad_even(frame), dtype=np.uint8)
                    if convert_here:
                        data = cv2.cvtColor(data, cv2.COLOR_RGB2YUV_I420)
                    try:
                        proc.stdin.write(data.data)
                    except (BrokenPipeError, OSError):
                        break  # the encoder died: its log says why
                    sent += 1
                with contextlib.suppress(OSError):
                    proc.stdin.close()
                rc = proc.wait()
            except BaseException:
                proc.kill()
                proc.wait()
                raise
            if rc != 0:
                log.seek(0)
                why = _ffmpeg_reason(log.read().decode("utf-8", "replace"))
                raise _encode_failed(target, why if rc > 0 else _signal_reason(-rc))
        if sent == 0:
            raise _encode_failed(target, "no frames to write")
        check_mp4(tmp, sent, target)
    return target
