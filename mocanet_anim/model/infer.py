"""Running a trained model on whole clips: loading it for ``export``, the model's 2D input, windowed inference.

The networks are fully convolutional in time, so a sequence only has to be a multiple of 8 frames
and at least :data:`MIN_FRAMES` long (the structure encoder's receptive field): shorter or odd
lengths are padded at the end by repeating the last frame (zero root velocity there) and the
output is cut back (:func:`pad_to_model_length`).

* :func:`load_export_model` -- a ``.safetensors`` model (pickle files refused unopened), or the
  packaged :data:`DEFAULT_MODEL`.
* :func:`track_to_model_space` -- pose track ``(T, 15, 2)`` pixels (x right, y down) -> model 2D
  ``(T, 15, 2)`` (y up, body height :data:`~mocanet_anim.timeseries.REFERENCE_HEIGHT`, the root of
  frame 0 at the origin).
* :func:`rig_structure_sequence` / :func:`structure_code` -- the target body: the rig's proportions
  drawn into a 2D sequence with the source's motion (or another person's track) and encoded,
  ``(256,)``.
* :func:`retarget_windows` -- motion and per-frame view from the source, structure from the target:
  ``(T, 15, 3)`` joints in the source camera frame (x image right, y up, z toward the viewer), model
  units. Any length works: the clip is cut into overlapping windows (:func:`window_layout`) that are
  decoded in one batch and blended back (:func:`blend_weights`) in the learning space
  (root-relative joints + root velocity).
* :func:`at_model_rate` / :func:`from_model_rate` -- a clip to the model's frame rate and back.
* :func:`retarget` -- one whole sequence at once (camera-frame 2D joints ``(T, 15, 2)`` in metres,
  y up -> ``(T, 15, 3)``), with canonical view or structure if asked.

Importing this module is light (numpy); torch is imported by the functions that run the networks.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim.errors import InputError, ModelError
from mocanet_anim.timeseries import REFERENCE_HEIGHT, resample, sample_frames

if TYPE_CHECKING:  # pragma: no cover
    from mocanet_anim.model.net import MoCaNet

PathLike = str | os.PathLike[str]

MIN_FRAMES = 24
#: Where the packaged default model lives once it ships.
DEFAULT_MODEL = Path(__file__).resolve().parents[1] / "data" / "mocanet_default.safetensors"
_PICKLE_MAGIC = (b"PK\x03\x04", b"\x80\x02", b"\x80\x03", b"\x80\x04", b"\x80\x05")


def padded_length(T: int) -> int:
    """Frames a ``T``-frame sequence is padded to: a multiple of 8, at least :data:`MIN_FRAMES`."""
    return max(MIN_FRAMES, -(-T // 8) * 8)


def pad_to_model_length(seq: np.ndarray) -> np.ndarray:
    """``(T, ...)`` padded to :func:`padded_length` frames by repeating the last frame."""
    T = seq.shape[0]
    if T < 2:
        raise InputError(f"a sequence of {T} frame(s) is too short to retarget; give at least 2 frames")
    n = padded_length(T)
    return np.concatenate((seq, np.repeat(seq[-1:], n - T, axis=0))) if n > T else seq


def load_export_model(path: PathLike | None) -> MoCaNet:
    """Load the model for ``export``: ``path``, or the packaged default when ``path`` is None.

    Pickle-based files (``torch.save`` zip archives, raw pickles) are refused by their first bytes,
    before anything is parsed, and everything else goes through safetensors, which cannot execute
    code.

    Raises:
        ModelError: no default model is installed, or the file is missing, pickle-based or corrupt.
    """
    if path is None:
        if not DEFAULT_MODEL.is_file():
            raise ModelError(
                "no default model is installed in this copy of mocanet-anim: pass --model PATH "
                "(a .safetensors model made by 'mocanet-anim train')"
            )
        path = DEFAULT_MODEL
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"model file '{path}' not found: give the path of a .safetensors model")
    with open(path, "rb") as fh:
        head = fh.read(8)
    if any(head.startswith(m) for m in _PICKLE_MAGIC):
        raise ModelError(
            f"'{path}' is a pickle/torch.save file; mocanet-anim loads only .safetensors models "
            "(pickle can run code), so it was not opened: use a model saved by 'mocanet-anim train'"
        )
    from mocanet_anim.model.net import load_model  # noqa: PLC0415 - torch is imported only here

    return load_model(path)


def track_to_model_space(keypoints: np.ndarray) -> tuple[np.ndarray, float]:
    """Pixels ``(T, 15, 2)`` (y down) -> model 2D ``(T, 15, 2)`` (y up, height :data:`REFERENCE_HEIGHT`).

    Same normalisation as the training data (neck and mid-hip recomputed, root of frame 0 at 0).

    Returns:
        The model-space sequence (float32) and the factor ``k`` (model units per pixel).
    """
    xy = np.asarray(keypoints, dtype=np.float64) * np.array([1.0, -1.0])
    if xy.ndim != 3 or xy.shape[1:] != (skeleton.NUM_JOINTS, 2) or xy.shape[0] < 1:
        raise InputError(f"pose track has shape {xy.shape}, expected (T, 15, 2)")
    if not np.all(np.isfinite(xy)):
        raise InputError("pose track has NaN or infinite keypoints; re-extract it")
    xy = skeleton.recompute_neck_and_hip(xy)
    h = skeleton.height(xy)
    if not np.isfinite(h) or h <= 1e-6:
        raise InputError("pose track has no body extent (all joints at one point); check the track")
    k = REFERENCE_HEIGHT / h
    return ((xy - xy[0, skeleton.ROOT]) * k).astype(np.float32), float(k)


def rig_structure_sequence(source2d: np.ndarray, rest_joints: np.ndarray) -> np.ndarray:
    """The source's 2D motion redrawn with the proportions of a rig.

    Each limb group of the source (its longest 2D extent, as the training code measures it) is
    scaled to the rig's rest length, both relative to the body height, and the result is brought
    back to :data:`REFERENCE_HEIGHT`.

    Args:
        source2d: ``(T, 15, 2)`` model 2D.
        rest_joints: ``(15, 3)`` the rig's canonical rest joints, metres.

    Returns:
        ``(T, 15, 2)`` float32.
    """
    src = np.asarray(source2d, dtype=np.float64)
    rig_g = skeleton.group_lengths(np.asarray(rest_joints, dtype=np.float64)[None])
    rig_g = rig_g / max(skeleton.height(np.asarray(rest_joints)[None]), 1e-9)
    src_g = skeleton.group_lengths(src) / max(skeleton.height(src), 1e-9)
    factors = np.where(src_g > 1e-6, rig_g / np.maximum(src_g, 1e-6), 1.0)
    out = skeleton.scale_limbs(src, skeleton.group_scales_to_limb_scales(np.clip(factors, 0.5, 2.0)))
    out = skeleton.recompute_neck_and_hip(out)
    out = (out - out[0, skeleton.ROOT]) * (REFERENCE_HEIGHT / max(skeleton.height(out), 1e-9))
    return out.astype(np.float32)


def window_layout(T: int, window: int, overlap: int) -> tuple[int, list[int]]:
    """Window length and start frames covering ``T`` frames (the last window ends at T)."""
    if T < 2:
        raise InputError(f"a clip of {T} frame(s) is too short to animate; give at least 2 frames")
    if T <= window:
        return padded_length(T), [0]
    hop = window - overlap
    starts = list(range(0, T - window + 1, hop))
    if starts[-1] != T - window:
        starts.append(T - window)
    return window, starts


def windows(seq: np.ndarray, W: int, starts: list[int]) -> np.ndarray:
    """``(T, 15, D)`` -> ``(N, W, 15, D)``; a window running past the end repeats the last frame."""
    T = seq.shape[0]
    if T < W:
        seq = np.concatenate((seq, np.repeat(seq[-1:], W - T, axis=0)))
    return np.stack([seq[s : s + W] for s in starts])


def blend_weights(W: int, overlap: int) -> np.ndarray:
    """Cross-fade weights ``(W,)`` of a window: raised-cosine ramps of ``overlap`` frames at both ends."""
    w = np.ones(W)
    if overlap > 0:
        ramp = 0.5 - 0.5 * np.cos(np.pi * (np.arange(overlap) + 0.5) / overlap)
        w[:overlap] = ramp
        w[W - overlap :] = np.minimum(w[W - overlap :], ramp[::-1])
    return np.maximum(w, 1e-3)


class _OneThread:
    """Run torch on one thread: the networks are small, and thread hand-offs cost more than they
    save (with another busy process on the machine, 2 threads made the model stage 50x slower)."""

    def __enter__(self) -> _OneThread:
        import torch  # noqa: PLC0415

        self._n = torch.get_num_threads()
        torch.set_num_threads(1)
        return self

    def __exit__(self, *exc: object) -> None:
        import torch  # noqa: PLC0415

        torch.set_num_threads(self._n)


def structure_code(model: MoCaNet, target2d: np.ndarray, window: int = 64, batch: int = 32):
    """Pooled structure code ``(256,)`` of a target 2D sequence ``(T, 15, 2)``, averaged over windows."""
    import torch  # noqa: PLC0415

    W, starts = window_layout(target2d.shape[0], window, window // 2)
    wins = windows(np.asarray(target2d, dtype=np.float32), W, starts)
    codes = []
    with torch.no_grad(), _OneThread():
        for i in range(0, len(wins), batch):
            x = model.joints_to_input(torch.from_numpy(wins[i : i + batch]))
            codes.append(model.encode_structure(x)[0])
    return torch.cat(codes).mean(dim=0)


def at_model_rate(seq: np.ndarray, fps: float, model_fps: float) -> np.ndarray:
    """``(T, ...)`` resampled in time (linearly) to the rate the model was trained at.

    The model learned motion at ``model_fps``: a 5 fps clip fed as it is looks six times too fast.
    """
    return resample(seq, fps, model_fps)


def from_model_rate(seq: np.ndarray, model_fps: float, fps: float, frames: int) -> np.ndarray:
    """The inverse of :func:`at_model_rate`: ``frames`` samples at ``fps`` (linear interpolation)."""
    if abs(fps - model_fps) < 1e-6:
        return seq[:frames]
    return sample_frames(seq, np.arange(frames) / fps * model_fps, clamp=True)  # positions on the model-rate grid


def retarget_windows(
    model: MoCaNet, source2d: np.ndarray, s_target, window: int = 64, overlap: int = 32, batch: int = 16
) -> np.ndarray:
    """``cross3d(src, tgt, src)`` over a clip of any length, in overlapping windows.

    Every window is decoded with the source's motion and per-frame view and the target structure
    ``s_target``; the learning-space slots (root-relative joints and root velocity) of the windows
    are blended with :func:`blend_weights` and the root path is integrated once at the end.

    Args:
        model: a :class:`~mocanet_anim.model.MoCaNet`.
        source2d: ``(T, 15, 2)`` model 2D (y up).
        s_target: ``(256,)`` torch structure code.
        window: window length (multiple of 8, >= 24). overlap: frames shared by neighbours.

    Returns:
        ``(T, 15, 3)`` float64 camera-frame joints, model units; the root starts at the source's
        frame-0 root (depth 0).
    """
    import torch  # noqa: PLC0415

    from mocanet_anim.model import space  # noqa: PLC0415 - imports torch

    src = np.asarray(source2d, dtype=np.float32)
    T = src.shape[0]
    W, starts = window_layout(T, window, overlap)
    wins = windows(src, W, starts)
    w = blend_weights(W, overlap if len(starts) > 1 else 0)
    acc = np.zeros((T, skeleton.NUM_JOINTS, 3))
    wsum = np.zeros(T)
    model.eval()
    with torch.no_grad(), _OneThread():
        for i in range(0, len(wins), batch):
            xa = model.joints_to_input(torch.from_numpy(wins[i : i + batch]))  # (B, 30, W)
            m = model.encode_motion(xa)
            X = model.decode(m, s_target[None].expand(xa.shape[0], -1))
            X = model.rotate(X, model.view_matrices(model.encode_view(xa)))  # (B, 45, W)
            slots = space.denormalize(space.from_channels(X, 3), model.mean, model.std).double().numpy()
            for b, s in enumerate(starts[i : i + batch]):
                n = min(W, T - s)
                sl = slots[b, :n]  # (n, 15, 3)
                ww = w[:n].copy()
                if s > 0:
                    ww[0] = 1e-6  # a window's first velocity has no previous frame: trust its neighbour
                acc[s : s + n] += sl * ww[:, None, None]
                wsum[s : s + n] += ww
    slots = acc / wsum[:, None, None]
    vel = slots[:, space.VELOCITY_SLOT].copy()
    vel[0] = 0.0
    root = np.cumsum(vel, axis=0)
    root[:, :2] += src[0, skeleton.ROOT]
    rel = slots[:, : space.VELOCITY_SLOT] + root[:, None]
    out = np.concatenate((rel[:, : skeleton.ROOT], root[:, None], rel[:, skeleton.ROOT :]), axis=1)
    if not np.all(np.isfinite(out)):
        raise ModelError("the model produced NaN or infinite joints; the model file is damaged or untrained")
    return out


def retarget(
    model: MoCaNet,
    source: np.ndarray,
    target: np.ndarray | None = None,
    canonical_view: bool = False,
    canonical_structure: bool = False,
) -> np.ndarray:
    """Motion of ``source`` on the body of ``target``, seen from the source's camera.

    Args:
        model: a trained model (put in eval mode here).
        source: ``(T, 15, 2)`` 2D joints, metres, y up.
        target: ``(T', 15, 2)``: whose structure (body) to use; the source's own when ``None``.
        canonical_view: decode in the canonical view instead of the source's per-frame view.
        canonical_structure: use the canonical body ``s_cano`` (``target`` is then ignored).

    Returns:
        ``(T, 15, 3)`` float32 joints in metres, camera frame (x right, y up, z toward the viewer).
    """
    import torch  # noqa: PLC0415

    model.eval()
    src = np.asarray(source, dtype=np.float32)
    if src.ndim != 3 or src.shape[1:] != (15, 2):
        raise InputError(f"source joints have shape {src.shape}, expected (T, 15, 2)")
    tgt = src if target is None else np.asarray(target, dtype=np.float32)
    if tgt.ndim != 3 or tgt.shape[1:] != (15, 2):
        raise InputError(f"target joints have shape {tgt.shape}, expected (T, 15, 2)")
    T = src.shape[0]
    with torch.no_grad():
        xa = model.joints_to_input(torch.from_numpy(pad_to_model_length(src))[None])
        xb = model.joints_to_input(torch.from_numpy(pad_to_model_length(tgt))[None])
        m = model.encode_motion(xa)
        s = model.s_cano[None] if canonical_structure else model.encode_structure(xb)[0]
        X = model.decode(m, s)
        if not canonical_view:
            X = model.rotate(X, model.view_matrices(model.encode_view(xa)))
        start = torch.zeros(1, 3)
        start[0, :2] = torch.from_numpy(src[0, 8])  # the root (mid-hip) of frame 0
        return model.output_to_joints(X, start=start)[0, :T].numpy().astype(np.float32)
