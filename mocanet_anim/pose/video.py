"""Streaming video decode through imageio-ffmpeg's bundled ffmpeg.

Frames are read one at a time from an ffmpeg pipe (``rgb24``, ``(H, W, 3)`` uint8, rows top to
bottom), so a video is never held in memory whatever its length or resolution. Rotation metadata
(the display matrix of phone videos) is honoured: frames come out the way a player shows them and
:attr:`VideoInfo.size` is the displayed (width, height). Every frame carries its presentation time
in seconds, measured from the first decoded frame of the requested range, so variable frame rate
videos are handled by timestamps rather than by frame counts.

A file that ends early (cut or damaged mid-stream) still yields the frames before the damage;
:attr:`DecodeStats.truncated` tells the caller, with the time where decoding stopped.
"""

from __future__ import annotations

import os
import queue
import re
import subprocess
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import imageio_ffmpeg
import numpy as np

from mocanet_anim.errors import InputError

PathLike = str | os.PathLike[str]

_DURATION = re.compile(r"Duration:\s*(\d+):(\d+):(\d+(?:\.\d+)?)")
_STREAM = re.compile(r"Stream #\d+:\d+.*?: Video: (.*)")
_SIZE = re.compile(r"(?:^|[\s,])(\d{1,6})x(\d{1,6})(?=[\s,\[]|$)")
#: Frames smaller than this on a side hold no detectable person; larger than MAX_SIDE are refused.
MIN_SIDE = 16
MAX_SIDE = 16384
_FPS = re.compile(r"([\d.]+)(k?) (fps|tbr)\b")
_ROTATION = re.compile(r"rotation of (-?[\d.]+) degrees")
_ROTATE_TAG = re.compile(r"^\s*rotate\s*:\s*(-?\d+)", re.MULTILINE)
_SHOWINFO = re.compile(r"\bn:\s*(\d+)\s+pts:\s*(-?\d+)\s+pts_time:\s*(-?[\d.e+-]+)")
_ERROR_HINTS = ("error", "invalid", "partial file", "corrupt", "truncat", "missing", "concealing")


@dataclass(frozen=True)
class VideoInfo:
    """What the container says about a video's first video stream.

    Attributes:
        path: the file.
        size: displayed ``(width, height)`` in pixels (after rotation).
        coded_size: ``(width, height)`` as stored in the stream (before rotation).
        fps: frame rate of the written track: the stream's average rate, or for variable frame rate
            video its base rate (ffmpeg's ``tbr``) when that is at most twice the average.
        duration: container duration in seconds (0 when unknown).
        rotation: display rotation in degrees, counter-clockwise (0, 90, 180 or 270).
        codec: the stream's codec description.
    """

    path: Path
    size: tuple[int, int]
    coded_size: tuple[int, int]
    fps: float
    duration: float
    rotation: int
    codec: str

    @property
    def expected_frames(self) -> int:
        """Frames the header promises (``duration * fps``), 0 when unknown."""
        return int(round(self.duration * self.fps)) if self.duration > 0 else 0


@dataclass
class DecodeStats:
    """Filled in while :func:`iter_frames` runs.

    Attributes:
        frames: frames decoded so far.
        last_time: presentation time (s, from the range start) of the last decoded frame.
        truncated: True when the file ended before its header said it would, or ffmpeg
            reported damaged data; the frames before that point were still delivered.
        problem: ffmpeg's first error line when ``truncated`` (empty otherwise).
    """

    frames: int = 0
    last_time: float = -1.0
    truncated: bool = False
    problem: str = ""
    log: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class Frame:
    """One decoded frame.

    Attributes:
        index: 0-based index among the decoded frames of the range.
        time: presentation time in seconds from the first frame of the range.
        image: ``(H, W, 3)`` uint8 RGB, rows top to bottom (``(H * 3 // 2, W)`` I420 when decoded
            with ``iter_frames(..., yuv420=True)``).
    """

    index: int
    time: float
    image: np.ndarray
    #: ffmpeg's own presentation time (s from the seek point ``start``, not from the first frame)
    pts: float = float("nan")


_FFMPEG: list[str] = []


def ffmpeg_exe() -> str:
    """Path of the ffmpeg binary imageio-ffmpeg picks (its bundled one, or ``$IMAGEIO_FFMPEG_EXE``).

    imageio-ffmpeg checks its pick by running ``ffmpeg -version`` (20 ms) in every process; the
    checked path is kept in the cache (``<cache>/ffmpeg.json``) with the binary's size and
    modification time and the imageio-ffmpeg version, and used while they are unchanged.
    """
    if _FFMPEG:
        return _FFMPEG[0]
    if os.environ.get("IMAGEIO_FFMPEG_EXE"):  # imageio-ffmpeg does not check a path the user gave
        return imageio_ffmpeg.get_ffmpeg_exe()
    import json  # noqa: PLC0415

    from mocanet_anim._fsutil import cache_root, unstaged, write_text_atomic  # noqa: PLC0415

    def key(exe: str) -> dict | None:
        try:
            st = os.stat(exe)
        except OSError:
            return None
        return {
            "exe": exe,
            "size": st.st_size,
            "mtime_ns": st.st_mtime_ns,
            "imageio_ffmpeg": imageio_ffmpeg.__version__,
        }

    cache = cache_root() / "ffmpeg.json"
    try:
        known = json.loads(cache.read_text())
        if isinstance(known, dict) and isinstance(known.get("exe"), str) and key(known["exe"]) == known:
            _FFMPEG.append(known["exe"])
            return known["exe"]
    except (OSError, ValueError):
        pass
    exe = imageio_ffmpeg.get_ffmpeg_exe()
    k = key(exe)
    if k is not None and os.path.isabs(exe):
        try:
            cache.parent.mkdir(parents=True, exist_ok=True)
            with unstaged():  # the cache is not one of a command's outputs
                write_text_atomic(cache, json.dumps(k))
        except OSError:  # no writable cache: imageio-ffmpeg checks again next time
            pass
    _FFMPEG.append(exe)
    return exe


def _check_file(path: Path) -> None:
    if not path.exists():
        raise InputError(f"{path}: file not found; give the path of a video file (mp4, mov, mkv, webm, avi)")
    if path.is_dir():
        raise InputError(f"{path}: is a folder; give the path of a video file")
    if path.stat().st_size == 0:
        raise InputError(f"{path}: the file is empty (0 bytes); give a complete video file")
    if not os.access(path, os.R_OK):
        raise InputError(f"{path}: the file is not readable (permission denied)")


def _first_error(lines: list[str]) -> str:
    for line in lines:
        low = line.lower()
        if any(h in low for h in _ERROR_HINTS) and "showinfo" not in low:
            return line.strip()
    return ""


#: :func:`probe`'s answers, by (path, device, inode, size, modification time): a command probes
#: its video several times (the pose workers, the track, the preview), ffmpeg starts once
_PROBED: dict[tuple, VideoInfo] = {}


def probe(path: PathLike) -> VideoInfo:
    """Read a video's size, frame rate, duration and rotation without decoding it.

    The answer is kept for the same unchanged file (same path, inode, size and modification time).

    Raises:
        InputError: the file is missing, empty, not a video, or has no video stream.
    """
    path = Path(path)
    _check_file(path)
    st = path.stat()
    key = (str(path), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)
    known = _PROBED.get(key)
    if known is not None:
        return known
    info = _probe(path)
    if len(_PROBED) >= 64:
        _PROBED.clear()
    _PROBED[key] = info
    return info


def _probe(path: Path) -> VideoInfo:
    proc = subprocess.run(
        [ffmpeg_exe(), "-hide_banner", "-nostdin", "-i", str(path)],
        capture_output=True,
        text=True,
        errors="replace",
        check=False,
    )
    text = proc.stderr
    stream = None
    for line in text.splitlines():
        m = _STREAM.search(line)
        if m and "attached pic" not in line:
            stream = m.group(1)
            break
    if stream is None:
        if "Invalid data found" in text or "could not find codec" in text.lower():
            raise InputError(
                f"{path}: not a video file ffmpeg can read (invalid data); give an mp4, mov, mkv, webm or avi"
            )
        if "moov atom not found" in text:
            raise InputError(
                f"{path}: the video is incomplete (no index/moov atom: cut before it was finished); re-export or re-copy it"
            )
        if "Error opening input" in text or "Input #" not in text:
            reason = _first_error(text.splitlines()) or "unreadable"
            raise InputError(f"{path}: cannot open the video ({reason})")
        raise InputError(f"{path}: has no video stream (audio only?); give a video file")
    size_m = _SIZE.search(stream)
    if size_m is None:
        raise InputError(f"{path}: the video stream has no frame size; the file is damaged")
    coded = (int(size_m.group(1)), int(size_m.group(2)))
    if min(coded) < MIN_SIDE:
        raise InputError(
            f"{path}: the video is {coded[0]}x{coded[1]} pixels, too small to find a person in "
            f"(at least {MIN_SIDE}x{MIN_SIDE})"
        )
    if max(coded) > MAX_SIDE:
        raise InputError(
            f"{path}: the video is {coded[0]}x{coded[1]} pixels, larger than the {MAX_SIDE} supported a side"
        )
    rates = {m.group(3): float(m.group(1)) * (1000.0 if m.group(2) else 1.0) for m in _FPS.finditer(stream)}
    avg, tbr = rates.get("fps", 0.0), rates.get("tbr", 0.0)
    # variable frame rate: the average rate is below the base rate the timestamps are on; the track
    # uses the base rate (ffmpeg's tbr) when it is at most twice the average, else the average
    fps = tbr if (avg > 0 and avg < tbr <= 2.0 * avg) or avg <= 0 else avg
    if not (0 < fps < 1000):
        fps = 30.0
    dm = _DURATION.search(text)
    duration = 0.0
    if dm:
        duration = int(dm.group(1)) * 3600 + int(dm.group(2)) * 60 + float(dm.group(3))
    rotation = 0
    rm = _ROTATION.search(text)
    if rm:
        rotation = int(round(float(rm.group(1)))) % 360
    else:
        tm = _ROTATE_TAG.search(text)
        if tm:
            rotation = (-int(tm.group(1))) % 360
    rotation = int(round(rotation / 90.0) * 90) % 360
    size = (coded[1], coded[0]) if rotation in (90, 270) else coded
    return VideoInfo(
        path=path,
        size=size,
        coded_size=coded,
        fps=fps,
        duration=duration,
        rotation=rotation,
        codec=stream.split(",")[0],
    )


def output_size(info: VideoInfo, max_side: int | None) -> tuple[int, int]:
    """Frame size after optional downscaling so that the longer side is at most ``max_side`` (even)."""
    w, h = info.size
    if max_side is None or max(w, h) <= max_side:
        return w, h
    s = max_side / float(max(w, h))
    return max(2, int(round(w * s / 2)) * 2), max(2, int(round(h * s / 2)) * 2)


def iter_frames(
    info: VideoInfo,
    start: float | None = None,
    end: float | None = None,
    max_side: int | None = None,
    stats: DecodeStats | None = None,
    fps: float | None = None,
    yuv420: bool = False,
    for_display: bool = False,
) -> Iterator[Frame]:
    """Decode frames one at a time.

    Args:
        info: from :func:`probe`.
        start: first second to decode (None: from the beginning).
        end: second to stop at (None: to the end).
        max_side: downscale (aspect kept) so the longer side is at most this many pixels.
        stats: filled in as frames are decoded (count, last time, truncation).
        fps: keep only the frames nearest a regular grid at this rate (ffmpeg's ``fps`` filter):
            a 60 fps video is decoded at 30 when that is all the caller needs.
        yuv420: frames as planar YUV 4:2:0 (``(H * 3 // 2, W)`` uint8, OpenCV's I420 layout) instead of
            RGB: ffmpeg skips its colour conversion, and a caller that only shows the picture converts
            with ``cv2.cvtColor(..., cv2.COLOR_YUV2RGB_I420)``, several times faster (the preview).
        for_display: frames that are only shown (a preview), decoded cheaply: one decoding
            thread, no deblocking filter, a bilinear scaler, and frame times from the frame rate
            (``index / fps``) instead of ffmpeg's own (its ``showinfo`` filter and the parsing of
            its log cost about 0.6 ms of CPU per frame); about half the CPU. The pose model is given
            the area-scaled, deblocked picture and the true times.

    Yields:
        :class:`Frame` objects in presentation order.
    """
    stats = stats if stats is not None else DecodeStats()
    width, height = output_size(info, max_side)
    if yuv420:  # I420 needs even sides: an odd one loses its last pixel
        width, height = max(2, width - width % 2), max(2, height - height % 2)
    cmd = [ffmpeg_exe(), "-hide_banner", "-nostdin", "-loglevel", "info"]
    if start:
        cmd += ["-ss", f"{start:.6f}"]
    if for_display:
        cmd += ["-threads", "1", "-filter_threads", "1", "-skip_loop_filter", "all"]
    cmd += ["-i", str(info.path)]
    if end is not None:
        cmd += ["-t", f"{max(end - (start or 0.0), 0.0):.6f}"]
    stamped = not for_display  # ffmpeg's presentation times, from its showinfo filter
    vf = ["showinfo=checksum=0"] if stamped else []
    if (width, height) != info.size:
        vf.insert(0, f"scale={width}:{height}:flags={'fast_bilinear' if for_display else 'area'}")
    if fps is not None:
        vf.insert(0, f"fps={fps:.6f}")
    cmd += ["-map", "0:v:0", "-an", "-sn", *(["-vf", ",".join(vf)] if vf else []), "-fps_mode", "passthrough"]
    cmd += ["-f", "rawvideo", "-pix_fmt", "yuv420p" if yuv420 else "rgb24", "-"]
    shape = (height * 3 // 2, width) if yuv420 else (height, width, 3)  # output_size's sizes are even
    nbytes = int(np.prod(shape))
    times: queue.Queue[float] = queue.Queue()
    log: list[str] = stats.log

    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, bufsize=0)

    def read_stderr() -> None:
        assert proc.stderr is not None
        for raw in iter(proc.stderr.readline, b""):
            line = raw.decode("utf-8", "replace").rstrip()
            m = _SHOWINFO.search(line) if "showinfo" in line else None
            if m:
                times.put(float(m.group(3)))
            elif len(log) < 200:
                log.append(line)
        times.put(float("nan"))

    buffers: queue.Queue[bytes | None] = queue.Queue(maxsize=3)  # a few frames ahead, bounded memory
    stop = threading.Event()

    def put(item: bytes | None) -> None:
        while not stop.is_set():
            try:
                buffers.put(item, timeout=0.1)
                return
            except queue.Full:
                continue

    def read_stdout() -> None:
        # reading the pipe here lets decoding overlap with the caller's work on the previous frame
        try:
            while True:  # until EOF, so ffmpeg never blocks on a full pipe (once stopped, frames are dropped)
                buf = _read_exact(proc.stdout, nbytes)
                if len(buf) < nbytes:
                    break
                put(buf)
        except (OSError, ValueError):
            pass
        finally:
            put(None)

    reader = threading.Thread(target=read_stderr, daemon=True)
    reader.start()
    pump = threading.Thread(target=read_stdout, daemon=True)
    pump.start()
    t0: float | None = None
    index = 0
    exhausted = False
    assert proc.stdout is not None
    try:
        while True:
            buf = buffers.get()
            if buf is None:
                exhausted = True
                break
            try:
                ts = times.get(timeout=5.0) if stamped else float("nan")
            except queue.Empty:
                ts = float("nan")
            if not np.isfinite(ts):
                ts = (index / info.fps) + (t0 or 0.0)
            if t0 is None:
                t0 = ts
            image = np.frombuffer(buf, dtype=np.uint8).reshape(shape)
            stats.frames = index + 1
            stats.last_time = ts - t0
            yield Frame(index=index, time=ts - t0, image=image, pts=ts)
            index += 1
    finally:
        stop.set()
        if not exhausted and proc.poll() is None:
            proc.terminate()
        try:
            rc = proc.wait(timeout=10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            rc = proc.wait()
        pump.join(timeout=5.0)
        reader.join(timeout=5.0)
        proc.stdout.close()
        if exhausted:
            _finish(info, start, end, stats, rc, index)


def _finish(info: VideoInfo, start: float | None, end: float | None, stats: DecodeStats, rc: int, count: int) -> None:
    """Decide, after ffmpeg exited on its own, whether the file ended early."""
    problem = _first_error(stats.log)
    stats.problem = problem
    if count == 0:
        if rc != 0:
            raise InputError(f"{info.path}: no frame could be decoded ({problem or f'ffmpeg exit status {rc}'})")
        return
    if info.duration > 0:
        covered = (start or 0.0) + stats.last_time + 1.0 / info.fps
        wanted = min(info.duration, end) if end is not None else info.duration
        if covered < wanted - max(3.0 / info.fps, 0.25):
            stats.truncated = True
    if rc != 0 or (
        problem and any(k in problem.lower() for k in ("partial file", "invalid data", "truncat", "corrupt"))
    ):
        stats.truncated = True


def _read_exact(stream, n: int) -> bytes:
    chunks = []
    got = 0
    while got < n:
        chunk = stream.read(n - got)
        if not chunk:
            break
        chunks.append(chunk)
        got += len(chunk)
    return b"".join(chunks)
