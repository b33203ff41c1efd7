"""The supervised 2D -> 3D lifter without torch: its file format and a numpy forward pass.

``export`` lifts the 2D track to 3D with this network by default (``--lift lifter``): on motion of
performers no model trained on it is about 2.5x more accurate than the MoCaNet decoder, in every
view (docs/RESULTS_lift.md). MoCaNet stays for what only it does: a body swapped for another
(``--target-video``, ``retarget``), the canonical view (``canonicalize``), and motion codes.

Two lifter files ship (``docs/lifter_card.md``): :data:`DEFAULT_LIFTER`, fine-tuned on 2D with
errors shaped like MediaPipe's, lifts tracks from a pose detector; :data:`EXACT_LIFTER`, trained on
lightly noised 2D, lifts tracks whose 2D is exact (:func:`is_exact_2d`: every confidence 1, no detector 3D
landmarks). The packaged lifter picks per track (:meth:`NumpyLifter.for_track`); a lifter file
given by path lifts every track.

Network (after Pavllo et al. 2019, "3D human pose estimation in video with temporal convolutions
and semi-supervised training", scaled down for CPU training; trained by
:mod:`mocanet_anim.eval.lifter`):

* input: a ``(T, 15, 2)`` camera-frame 2D window (y up), made root-relative (mid-hip subtracted
  per frame) and divided by its scale (the mean joint-to-root distance over the window), as 30
  channels;
* an expanding 1D convolution (kernel 3), then ``blocks`` residual blocks, block ``i`` a dilated
  convolution (kernel 3, dilation ``3^(i+1)``) and a 1x1 convolution, each followed by batch
  norm and ReLU (dropout in training), added to the block's input; "same" padding that repeats
  the edge frames (the receptive field is ``3^(blocks+1)`` frames);
* a 1x1 convolution to 45 channels: root-relative 3D per frame, times the input's scale, x and y
  predicted as corrections to the input's own x and y, z (depth, toward the viewer) in full.

An optional **up head** (``up.weight`` ``(3, channels)``, ``up.bias`` ``(3,)``; fitted by
:mod:`mocanet_anim.eval.lifter_up`) reads the last block's features, averaged over the window, and
gives the world's up direction in the camera frame: the camera's tilt and roll, learned from the
training views instead of guessed from the body's lean (:func:`lift_windows` ``with_up``; the export
chain uses it for the world frame, :func:`mocanet_anim.motion.world.camera_to_world`).

The file is a ``.safetensors`` with the torch module's state dict (and the up head's two tensors)
and metadata ``format = mocanet-anim-lifter``, ``config`` (:class:`LifterConfig` as JSON), ``fps``
(the training frame rate), ``train`` (how it was trained) and ``up_head`` (how the head was
fitted). :class:`NumpyLifter` reads it with safetensors' numpy loader (no pickle, no torch), folds
each batch norm into its convolution and runs in float64, so the same input gives the same output
bytes.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mocanet_anim import skeleton
from mocanet_anim.errors import InputError, ModelError

PathLike = str | os.PathLike[str]

J = skeleton.NUM_JOINTS
FORMAT = "mocanet-anim-lifter"
DEFAULT_FPS = 30.0
BN_EPS = 1e-5
#: The packaged lifter ``export`` uses by default (2D from a pose detector).
DEFAULT_LIFTER = Path(__file__).resolve().parents[1] / "data" / "lifter_default.safetensors"
#: The packaged lifter for exact 2D (:func:`is_exact_2d`), which the default lifter hands such tracks to.
EXACT_LIFTER = Path(__file__).resolve().parents[1] / "data" / "lifter_exact.safetensors"


@dataclass(frozen=True)
class LifterConfig:
    """Architecture of the lifter (``mocanet_anim.eval.lifter.TemporalLifter``)."""

    channels: int = 128
    blocks: int = 2
    kernel: int = 3
    dropout: float = 0.1

    @property
    def receptive_field(self) -> int:
        """Frames one output frame sees."""
        return self.kernel ** (self.blocks + 1)


def read_metadata(path: PathLike) -> dict[str, str]:
    """The safetensors metadata of a file (its JSON header; nothing is executed)."""
    from mocanet_anim.model.onnx import safetensors_metadata  # noqa: PLC0415

    return safetensors_metadata(path)


def is_lifter_file(path: PathLike) -> bool:
    """Whether a ``.safetensors`` file is a lifter (not a MoCaNet model)."""
    try:
        return read_metadata(path).get("format") == FORMAT
    except ModelError:
        return False


def _conv(x: np.ndarray, w: np.ndarray, b: np.ndarray | None, dilation: int = 1) -> np.ndarray:
    """1D convolution ``(B, T, C)`` -> ``(B, T, O)`` with weights ``(O, C, k)``, "same" edge-repeat padding.

    Channels last, and one matrix product for the whole batch (the ``k`` shifted copies side by side).
    """
    k = w.shape[-1]
    n, T, C = x.shape
    if k == 1:
        out = x.reshape(n * T, C) @ w[:, :, 0].T
    else:
        pad = dilation * (k - 1) // 2
        xp = np.pad(x, ((0, 0), (pad, pad), (0, 0)), mode="edge")
        cols = np.concatenate([xp[:, j * dilation : j * dilation + T] for j in range(k)], axis=-1)
        out = cols.reshape(n * T, k * C) @ w.transpose(2, 1, 0).reshape(k * C, -1)
    if b is not None:
        out += b
    return out.reshape(n, T, -1)


def is_exact_2d(track: Any) -> bool:
    """Whether a pose track's 2D is exact rather than a detector's: every confidence exactly 1 and
    no detector 3D landmarks (2D projected from motion capture or a 3D scene, keyed by hand,
    synthetic). MediaPipe's confidences are never exactly 1 and ``extract`` stores its 3D landmarks."""
    conf = np.asarray(track.confidence)
    return getattr(track, "landmarks_3d", None) is None and conf.size > 0 and bool(np.all(conf == 1.0))


class NumpyLifter:
    """A lifter file run in numpy: ``(N, T, 15, 2)`` camera-frame 2D -> ``(N, T, 15, 3)`` root-relative 3D.

    Attributes:
        path: the ``.safetensors`` file. cfg: its :class:`LifterConfig`. fps: the rate it was trained at.
        meta: the file's metadata.
        exact_path: a lifter file for exact 2D (:func:`is_exact_2d`) that :meth:`for_track` hands such
            tracks to, or None (this network lifts every track). The packaged lifter has one.
        mirror: whether the export chain averages this network's lift with its mirror image's
            (:func:`lift_windows` ``mirror``). True for the packaged exact-2D lifter that
            :meth:`for_track` gives (on exact 2D the average is more accurate; on a detector's 2D
            it is not, docs/RESULTS_lift.md), False otherwise.
        up_head: the up head's ``(weight, bias)``, or None (:attr:`has_up`).
    """

    def __init__(self, path: PathLike, exact: PathLike | None = None, mirror: bool = False) -> None:
        from safetensors import SafetensorError  # noqa: PLC0415
        from safetensors.numpy import load_file  # noqa: PLC0415

        self.path = Path(path)
        if not self.path.is_file():
            raise InputError(f"lifter file '{self.path}' not found; check the path")
        meta = read_metadata(self.path)
        if meta.get("format") != FORMAT:
            raise ModelError(f"'{self.path}' is not a lifter file (format '{meta.get('format', 'none')}')")
        try:
            t = {k: v.astype(np.float64) for k, v in load_file(str(self.path)).items()}
            self.cfg = LifterConfig(**json.loads(meta["config"]))
            self.meta = meta
            self.fps = float(meta.get("fps", DEFAULT_FPS))
            self.expand = self._folded(t, "expand.0", "expand.1")
            self.blocks = [
                (self._folded(t, f"blocks.{i}.0", f"blocks.{i}.1"), self._folded(t, f"blocks.{i}.4", f"blocks.{i}.5"))
                for i in range(self.cfg.blocks)
            ]
            self.shrink = (t["shrink.weight"], t["shrink.bias"])
            self.up_head = (t["up.weight"], t["up.bias"]) if "up.weight" in t else None
        except (SafetensorError, KeyError, TypeError, ValueError) as exc:
            raise ModelError(f"lifter file '{self.path}' is damaged or incomplete ({exc})") from None
        self.exact_path = None if exact is None else Path(exact)
        self.mirror = bool(mirror)
        self._exact: NumpyLifter | None = None

    def __repr__(self) -> str:
        extra = "" if self.exact_path is None else f", exact={str(self.exact_path)!r}"
        extra += ", mirror=True" if self.mirror else ""
        return f"NumpyLifter({str(self.path)!r}{extra})"

    def for_track(self, track: Any) -> NumpyLifter:
        """The network that lifts ``track``: the exact-2D lifter (loaded on first use) when the
        track's 2D is exact (:func:`is_exact_2d`) and this lifter has one, else this one.

        Raises:
            ModelError: the exact-2D lifter file is missing or damaged (a broken install).
        """
        if self.exact_path is None or not is_exact_2d(track):
            return self
        if self._exact is None:
            if not self.exact_path.is_file():
                raise ModelError(
                    f"the packaged exact-2D lifter is missing ({self.exact_path}); reinstall mocanet-anim, "
                    f"or pass --model {self.path} to lift every track with the default lifter"
                )
            self._exact = NumpyLifter(self.exact_path, mirror=True)
        return self._exact

    @staticmethod
    def _folded(t: dict[str, np.ndarray], conv: str, bn: str) -> tuple[np.ndarray, np.ndarray]:
        """A bias-free convolution followed by batch norm (eval) as one convolution's weights and bias."""
        g = t[f"{bn}.weight"] / np.sqrt(t[f"{bn}.running_var"] + BN_EPS)
        return t[f"{conv}.weight"] * g[:, None, None], t[f"{bn}.bias"] - t[f"{bn}.running_mean"] * g

    @property
    def has_up(self) -> bool:
        """Whether the file has an up head (:meth:`lift_up`)."""
        return self.up_head is not None

    def __call__(self, x2d: np.ndarray) -> np.ndarray:
        """``(N, T, 15, 2)`` -> ``(N, T, 15, 3)`` float64, root-relative, in the input's units."""
        return self.lift_features(x2d)[0]

    def lift_up(self, x2d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The lift (as :meth:`__call__`) and each window's up direction ``(N, 3)`` (not normalised).

        Raises:
            ModelError: the file has no up head.
        """
        if self.up_head is None:
            raise ModelError(f"lifter file '{self.path}' has no up head")
        out, feat = self.lift_features(x2d)
        w, b = self.up_head
        return out, feat @ w.T + b

    def lift_features(self, x2d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The lift ``(N, T, 15, 3)`` and the last block's features averaged over each window ``(N, channels)``."""
        x = np.asarray(x2d, dtype=np.float64)
        rel = x - x[:, :, skeleton.ROOT : skeleton.ROOT + 1]
        scale = np.maximum(np.linalg.norm(rel, axis=-1).mean(axis=(1, 2)), 1e-6)[:, None, None, None]
        rel = rel / scale
        n, T = rel.shape[:2]
        h = np.maximum(_conv(rel.reshape(n, T, 2 * J), *self.expand), 0.0)
        for i, (a, b) in enumerate(self.blocks):
            y = np.maximum(_conv(h, *a, dilation=self.cfg.kernel ** (i + 1)), 0.0)
            h = h + np.maximum(_conv(y, *b), 0.0)
        out = _conv(h, *self.shrink).reshape(n, T, J, 3)
        out[..., :2] += rel
        out = out - out[:, :, skeleton.ROOT : skeleton.ROOT + 1]
        return out * scale, h.mean(axis=1)


def load_export_lifter(path: PathLike | None = None) -> NumpyLifter:
    """The lifter ``export`` runs: ``path`` (it lifts every track), or the packaged
    :data:`DEFAULT_LIFTER`, trained on detector-like 2D, which hands exact 2D (:func:`is_exact_2d`)
    to the packaged :data:`EXACT_LIFTER` (:meth:`NumpyLifter.for_track`).

    Raises:
        ModelError: the packaged lifter is missing (a broken install) or a file is not a lifter.
        InputError: ``path`` does not exist.
    """
    if path is None:
        if not DEFAULT_LIFTER.is_file():
            raise ModelError(
                f"the packaged lifter is missing ({DEFAULT_LIFTER}); reinstall mocanet-anim, or pass --lift mocanet"
            )
        return NumpyLifter(DEFAULT_LIFTER, exact=EXACT_LIFTER)
    return NumpyLifter(path)


def mirror_2d(x: np.ndarray) -> np.ndarray:
    """The left/right mirror image of 2D or 3D joints ``(..., 15, D)``: x negated, left and right swapped."""
    out = np.asarray(x)[..., list(skeleton.MIRROR), :].copy()
    out[..., 0] *= -1.0
    return out


def lift_mirrored(lifter: NumpyLifter, x2d: np.ndarray) -> np.ndarray:
    """``lifter(x2d)`` averaged with the lift of the mirror-image input, mirrored back.

    Test-time flip augmentation (Pavllo et al. 2019): a person and their mirror image are equally
    likely, so the two lifts err differently. The mean is exactly mirror-symmetric (the mirrored
    input gives the mirrored output). Both halves run as one batch. ``export`` uses it for exact 2D
    (:attr:`NumpyLifter.mirror`): on held-out mocap it lowers the limb-direction error by 0.1-0.4
    degrees, but on rendered clips through MediaPipe the MPJPE rises by 1 % (docs/RESULTS_lift.md,
    "Mirror average").
    """
    return _lift(lifter, np.asarray(x2d, dtype=np.float64), mirror=True, with_up=False)[0]


def _lift(lifter: NumpyLifter, x: np.ndarray, mirror: bool, with_up: bool) -> tuple[np.ndarray, np.ndarray | None]:
    """The lift of windows ``x`` and, ``with_up``, each window's up direction from the up head
    (None otherwise); ``mirror``: both averaged with the mirror image's (each up made unit first)."""
    n = len(x)
    if mirror:
        x = np.concatenate((x, mirror_2d(x)))
    out, up = lifter.lift_up(x) if with_up else (lifter(x), None)
    if not mirror:
        return out, up
    out = 0.5 * (out[:n] + mirror_2d(out[n:]))
    if up is not None:
        up = up / np.maximum(np.linalg.norm(up, axis=-1, keepdims=True), 1e-12)
        up = 0.5 * (up[:n] + up[n:] * np.array([-1.0, 1.0, 1.0]))  # the mirror negates x
    return out, up


def lift_windows(
    lifter: NumpyLifter,
    source2d: np.ndarray,
    window: int = 64,
    overlap: int = 32,
    mirror: bool = False,
    with_up: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Lift a clip of any length in overlapping windows (the length the lifter trained on), cross-faded.

    Args:
        lifter: a :class:`NumpyLifter`.
        source2d: ``(T, 15, 2)`` camera-frame 2D (y up), at the lifter's frame rate.
        mirror: average each window's lift with its mirror image's (:func:`lift_mirrored`; what
            ``export`` does for exact 2D, :attr:`NumpyLifter.mirror`); False: the network's output alone.
        with_up: also return the up direction from the lifter's up head (:meth:`NumpyLifter.lift_up`):
            each window's, made unit length, averaged with the frames it covers as weights.

    Returns:
        ``(T, 15, 3)`` float64 camera-frame joints: the root at the input's 2D root, depth 0;
        the other joints around it. With ``with_up``: ``(joints, up)``, ``up`` a ``(3,)`` unit
        vector in the same frame.

    Raises:
        ModelError: ``with_up`` and the file has no up head; the lift is not finite.
    """
    from mocanet_anim.model.infer import blend_weights, window_layout, windows  # noqa: PLC0415

    src = np.asarray(source2d, dtype=np.float64)
    T = src.shape[0]
    W, starts = window_layout(T, window, overlap)
    wins = windows(src, W, starts)
    rel, ups = _lift(lifter, wins, mirror, with_up)
    w = blend_weights(W, overlap if len(starts) > 1 else 0)
    acc = np.zeros((T, J, 3))
    wsum = np.zeros(T)
    for b, s in enumerate(starts):
        n = min(W, T - s)
        acc[s : s + n] += rel[b, :n] * w[:n, None, None]
        wsum[s : s + n] += w[:n]
    out = acc / wsum[:, None, None]
    out[..., :2] += src[:, skeleton.ROOT : skeleton.ROOT + 1]
    if not np.all(np.isfinite(out)):
        raise ModelError("the lifter produced NaN or infinite joints; the lifter file is damaged")
    if ups is None:
        return out
    ups = ups / np.maximum(np.linalg.norm(ups, axis=-1, keepdims=True), 1e-12)
    covered = np.array([min(W, T - s) for s in starts], dtype=np.float64)
    up = (ups * covered[:, None]).sum(axis=0)
    norm = float(np.linalg.norm(up))
    if not np.isfinite(norm) or norm < 1e-9:
        raise ModelError("the lifter's up head gave no direction; the lifter file is damaged")
    return out, up / norm


#: The lifting stages ``export --lift`` chooses between.
LIFTS = ("lifter", "mocanet")


def resolve_lift(lift: str | None, model_path: PathLike | None, target: bool) -> str:
    """Which network lifts: ``--lift`` if given, else the kind of ``--model``'s file, else the
    lifter (MoCaNet when the body comes from another video, which only MoCaNet can swap).

    Raises:
        InputError: ``--lift`` contradicts ``--model``'s file, or the lifter with another video's body.
    """
    if lift is not None and lift not in LIFTS:
        raise InputError(f"--lift must be one of {', '.join(LIFTS)}, got {lift!r}")
    if model_path is not None and Path(model_path).is_file():
        kind = "lifter" if is_lifter_file(model_path) else "mocanet"
        if lift is not None and lift != kind:
            raise InputError(
                f"--model '{model_path}' is a {'lifter' if kind == 'lifter' else 'MoCaNet model'} file but "
                f"--lift is {lift}; drop --lift or give a {lift} file"
            )
        lift = kind
    if lift is None:
        lift = "mocanet" if target else "lifter"
    if lift == "lifter" and target:
        raise InputError("a body from another video (--target-video) needs the MoCaNet model; add --lift mocanet")
    return lift


def load_for_export(lift: str, path: PathLike | None = None, backend: str | None = None) -> Any:
    """The network ``export`` lifts with: a :class:`NumpyLifter` (``lift="lifter"``) or the MoCaNet
    model of :func:`mocanet_anim.model.infer.load_export_model` (onnxruntime when possible)."""
    if lift == "lifter":
        return load_export_lifter(path)
    from mocanet_anim.model.infer import load_export_model  # noqa: PLC0415

    return load_export_model(path, backend=backend)
