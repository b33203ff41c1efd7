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

Every function that runs the networks takes a torch :class:`~mocanet_anim.model.MoCaNet` or an
:class:`~mocanet_anim.model.onnx.OnnxModel` (onnxruntime, no torch; what :func:`load_export_model`
gives by default). Importing this module is light (numpy); torch is imported only for a torch model.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim.errors import InputError, ModelError
from mocanet_anim.model.onnx import OnnxModel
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


def load_export_model(path: PathLike | None, backend: str | None = None) -> MoCaNet | OnnxModel:
    """Load the model for ``export``: ``path``, or the packaged default when ``path`` is None.

    With ``backend="auto"`` (the default; the environment variable ``MOCANET_MODEL_BACKEND``
    overrides it) the model runs through onnxruntime, without torch: the ``.onnx`` beside the file
    (made at packaging time, :mod:`mocanet_anim.model.onnx`) or in the cache folder, converted once
    with torch when missing or stale; where that is impossible (no onnxruntime, or no ONNX and no
    way to convert) the torch model is loaded. ``"onnx"`` insists on onnxruntime, ``"torch"`` loads
    the :class:`~mocanet_anim.model.MoCaNet`.

    Pickle-based files (``torch.save`` zip archives, raw pickles) are refused by their first bytes,
    before anything is parsed, and everything else goes through safetensors, which cannot execute
    code.

    Raises:
        ModelError: no default model is installed, or the file is missing, pickle-based or corrupt.
    """
    backend = (backend or os.environ.get("MOCANET_MODEL_BACKEND") or "auto").lower()
    if backend not in ("auto", "onnx", "torch"):
        raise ModelError(f"unknown model backend {backend!r}: use auto, onnx or torch")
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
    if backend != "torch":
        from mocanet_anim.model.onnx import load_onnx_for, safetensors_metadata  # noqa: PLC0415

        meta = safetensors_metadata(path)  # a corrupt file fails here, as it would in torch
        if meta.get("format") != "mocanet-anim model":
            raise ModelError(f"'{path}' is not a mocanet-anim model file (no model metadata)")
        onnx_model = load_onnx_for(path)
        if onnx_model is not None:
            return onnx_model
        if backend == "onnx":
            raise ModelError(
                f"'{path}' cannot run without torch: install onnxruntime, and torch once to convert it "
                "(python -m mocanet_anim.model.onnx MODEL.safetensors)"
            )
    try:
        from mocanet_anim.model.net import load_model  # noqa: PLC0415 - torch is imported only here
    except ImportError:
        raise ModelError(
            f"'{path}' has no ONNX version and torch is not installed to run or convert it: "
            "install onnxruntime and torch (pip install 'mocanet-anim[train]')"
        ) from None
    return load_model(path)


def is_onnx(model: object) -> bool:
    """True for a model run by onnxruntime (:class:`~mocanet_anim.model.onnx.OnnxModel`)."""
    return isinstance(model, OnnxModel)


def _globalize(slots: np.ndarray, start_xy: np.ndarray) -> np.ndarray:
    """Slots ``(T, 15, 3)`` -> joints ``(T, 15, 3)`` (numpy :func:`mocanet_anim.model.space.globalize`)."""
    vel = skeleton.NUM_JOINTS - 1
    root = np.cumsum(slots[:, vel : vel + 1], axis=0)  # (T, 1, 3)
    start = np.zeros(3, slots.dtype)
    start[:2] = start_xy
    root = root + start
    rel = slots[:, :vel] + root
    return np.concatenate((rel[:, : skeleton.ROOT], root, rel[:, skeleton.ROOT :]), axis=1)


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


def structure_code(model: MoCaNet | OnnxModel, target2d: np.ndarray, window: int = 64, batch: int = 32):
    """Pooled structure code ``(256,)`` of a target 2D sequence ``(T, 15, 2)``, averaged over windows.

    A numpy array for an ONNX model, a torch tensor for a torch one.
    """
    W, starts = window_layout(target2d.shape[0], window, window // 2)
    wins = windows(np.asarray(target2d, dtype=np.float32), W, starts)
    if is_onnx(model):
        codes = [model.structure_codes(wins[i : i + batch]) for i in range(0, len(wins), batch)]
        return np.concatenate(codes).mean(axis=0, dtype=np.float32)
    import torch  # noqa: PLC0415

    tcodes = []
    with torch.no_grad(), _OneThread():
        for i in range(0, len(wins), batch):
            x = model.joints_to_input(torch.from_numpy(wins[i : i + batch]))
            tcodes.append(model.encode_structure(x)[0])
    return torch.cat(tcodes).mean(dim=0)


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


_VELOCITY_SLOT = skeleton.NUM_JOINTS - 1


def _window_slots(model: MoCaNet | OnnxModel, wins: np.ndarray, s_target, batch: int):
    """``(start index, (B, W, 15, 3) float64 slots)`` per batch of windows: cross-decoded, the source's view."""
    if is_onnx(model):
        s = np.asarray(s_target, dtype=np.float32)[None]
        for i in range(0, len(wins), batch):
            yield i, model.slots(wins[i : i + batch], s).astype(np.float64)
        return
    import torch  # noqa: PLC0415

    from mocanet_anim.model import space  # noqa: PLC0415 - imports torch

    s_t = torch.as_tensor(s_target)
    model.eval()
    with torch.no_grad(), _OneThread():
        for i in range(0, len(wins), batch):
            xa = model.joints_to_input(torch.from_numpy(wins[i : i + batch]))  # (B, 30, W)
            m = model.encode_motion(xa)
            X = model.decode(m, s_t[None].expand(xa.shape[0], -1))
            X = model.rotate(X, model.view_matrices(model.encode_view(xa)))  # (B, 45, W)
            yield i, space.denormalize(space.from_channels(X, 3), model.mean, model.std).double().numpy()


def retarget_windows(
    model: MoCaNet | OnnxModel, source2d: np.ndarray, s_target, window: int = 64, overlap: int = 32, batch: int = 16
) -> np.ndarray:
    """``cross3d(src, tgt, src)`` over a clip of any length, in overlapping windows.

    Every window is decoded with the source's motion and per-frame view and the target structure
    ``s_target``; the learning-space slots (root-relative joints and root velocity) of the windows
    are blended with :func:`blend_weights` and the root path is integrated once at the end.

    Args:
        model: a :class:`~mocanet_anim.model.MoCaNet` or an :class:`~mocanet_anim.model.onnx.OnnxModel`.
        source2d: ``(T, 15, 2)`` model 2D (y up).
        s_target: ``(256,)`` structure code (:func:`structure_code`).
        window: window length (multiple of 8, >= 24). overlap: frames shared by neighbours.

    Returns:
        ``(T, 15, 3)`` float64 camera-frame joints, model units; the root starts at the source's
        frame-0 root (depth 0).
    """
    src = np.asarray(source2d, dtype=np.float32)
    T = src.shape[0]
    W, starts = window_layout(T, window, overlap)
    wins = windows(src, W, starts)
    w = blend_weights(W, overlap if len(starts) > 1 else 0)
    acc = np.zeros((T, skeleton.NUM_JOINTS, 3))
    wsum = np.zeros(T)
    for i, slots in _window_slots(model, wins, s_target, batch):
        for b, s in enumerate(starts[i : i + batch]):
            n = min(W, T - s)
            sl = slots[b, :n]  # (n, 15, 3)
            ww = w[:n].copy()
            if s > 0:
                ww[0] = 1e-6  # a window's first velocity has no previous frame: trust its neighbour
            acc[s : s + n] += sl * ww[:, None, None]
            wsum[s : s + n] += ww
    slots = acc / wsum[:, None, None]
    vel = slots[:, _VELOCITY_SLOT].copy()
    vel[0] = 0.0
    root = np.cumsum(vel, axis=0)
    root[:, :2] += src[0, skeleton.ROOT]
    rel = slots[:, :_VELOCITY_SLOT] + root[:, None]
    out = np.concatenate((rel[:, : skeleton.ROOT], root[:, None], rel[:, skeleton.ROOT :]), axis=1)
    if not np.all(np.isfinite(out)):
        raise ModelError("the model produced NaN or infinite joints; the model file is damaged or untrained")
    return out


def retarget(
    model: MoCaNet | OnnxModel,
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
    src = np.asarray(source, dtype=np.float32)
    if src.ndim != 3 or src.shape[1:] != (15, 2):
        raise InputError(f"source joints have shape {src.shape}, expected (T, 15, 2)")
    tgt = src if target is None else np.asarray(target, dtype=np.float32)
    if tgt.ndim != 3 or tgt.shape[1:] != (15, 2):
        raise InputError(f"target joints have shape {tgt.shape}, expected (T, 15, 2)")
    T = src.shape[0]
    if is_onnx(model):
        xa = pad_to_model_length(src)[None]
        s = model.s_cano[None] if canonical_structure else model.structure_codes(pad_to_model_length(tgt)[None])
        slots = model.slots(xa, s, view=not canonical_view)[0]
        return _globalize(slots, src[0, skeleton.ROOT])[:T].astype(np.float32)
    import torch  # noqa: PLC0415

    model.eval()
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


def canonical_form(model: MoCaNet | OnnxModel, source: np.ndarray, mode: str) -> np.ndarray:
    """A canonical 3D form of ``source`` ``(T, 15, 2)`` (model units, y up) -> ``(T, 15, 3)`` float32.

    ``view``: ``G(E_m(x), E_s(x))``; ``structure``: ``r(G(E_m(x), s_cano), g(E_v(x)))``; ``dual``:
    ``G(E_m(x), s_cano)``. The root starts at the source's frame-0 root (depth 0).
    """
    src = np.asarray(source, dtype=np.float32)
    T = src.shape[0]
    seq = pad_to_model_length(src)
    if is_onnx(model):
        x = seq[None]
        s = model.structure_codes(x) if mode == "view" else model.s_cano[None]
        slots = model.slots(x, s, view=mode == "structure")[0]
        return _globalize(slots, src[0, skeleton.ROOT])[:T].astype(np.float32)
    import torch  # noqa: PLC0415

    model.eval()
    with torch.no_grad():
        x = model.joints_to_input(torch.from_numpy(seq)[None])
        form = {"view": model.view_canonical, "structure": model.structure_canonical, "dual": model.dual_canonical}
        out = form[mode](x)
        start = torch.zeros(1, 3)
        start[0, :2] = torch.from_numpy(src[0, skeleton.ROOT])
        joints = model.output_to_joints(out, start=start)[0, :T]
    return np.asarray(joints.numpy(), dtype=np.float32)
