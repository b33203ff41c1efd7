"""Running a trained model on whole sequences of any length.

The networks are fully convolutional in time, so a whole clip is processed at once; it only has to
be a multiple of 8 frames and at least :data:`MIN_FRAMES` long (the structure encoder's receptive
field). Shorter or odd lengths are padded at the end by repeating the last frame (zero root
velocity there) and the output is cut back.

Inputs are camera-frame 2D joints ``(T, 15, 2)`` in metres, y up (for pose tracks from video use
:func:`mocanet_anim.train.data.track_to_metres`); outputs are camera-frame 3D joints ``(T, 15, 3)``
in metres, the root starting at ``start`` (default: the source's first root position, depth 0).
"""

from __future__ import annotations

import numpy as np
import torch

from mocanet_anim.errors import InputError
from mocanet_anim.model.net import MoCaNet

MIN_FRAMES = 24


def _pad(seq: np.ndarray) -> np.ndarray:
    T = seq.shape[0]
    if T < 2:
        raise InputError(f"a sequence of {T} frame(s) is too short to retarget; give at least 2 frames")
    n = max(MIN_FRAMES, -(-T // 8) * 8)
    return np.concatenate((seq, np.repeat(seq[-1:], n - T, axis=0))) if n > T else seq


@torch.no_grad()
def retarget(model: MoCaNet, source: np.ndarray, target: np.ndarray | None = None,
             canonical_view: bool = False, canonical_structure: bool = False) -> np.ndarray:  # fmt: skip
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
    model.eval()
    src = np.asarray(source, dtype=np.float32)
    if src.ndim != 3 or src.shape[1:] != (15, 2):
        raise InputError(f"source joints have shape {src.shape}, expected (T, 15, 2)")
    tgt = src if target is None else np.asarray(target, dtype=np.float32)
    if tgt.ndim != 3 or tgt.shape[1:] != (15, 2):
        raise InputError(f"target joints have shape {tgt.shape}, expected (T, 15, 2)")
    T = src.shape[0]
    xa = model.joints_to_input(torch.from_numpy(_pad(src))[None])
    xb = model.joints_to_input(torch.from_numpy(_pad(tgt))[None])
    m = model.encode_motion(xa)
    s = model.s_cano[None] if canonical_structure else model.encode_structure(xb)[0]
    X = model.decode(m, s)
    if not canonical_view:
        X = model.rotate(X, model.view_matrices(model.encode_view(xa)))
    start = torch.zeros(1, 3)
    start[0, :2] = torch.from_numpy(src[0, 8])  # the root (mid-hip) of frame 0
    return model.output_to_joints(X, start=start)[0, :T].numpy().astype(np.float32)
