"""Validation retargeting error, following the paper's protocol (reference §5.3) on held-out mocap.

Mocap has no second character performing the same motion, so the target character is made: a
held-out clip's 3D is limb-scaled (root fixed, one global and 8 group factors in
``target_scale``), which gives exactly "the same motion on another body". One pair:

* source ``x_a``: a window of a held-out clip seen from a random camera;
* target ``x_b``: another held-out window (another motion), limb-scaled with the target's factors,
  seen from another random camera (only its structure is used);
* ground truth: the source window limb-scaled with the target's factors, in the source camera;
* prediction: ``cross(x_a, x_b, x_a)`` (motion of a, structure of b, view of a), back in metres.

Both are hip-aligned per frame; errors are divided by the target's height ``h`` (neck + spine +
thigh + shin, :func:`mocanet_anim.skeleton.height` of the ground truth). ``MPJPE = mean ||e|| / h``
over 15 joints x T; ``MSE = mean e^2 / h^2`` over 15 x 3 x T. Baselines on the same pairs:
``copy`` (the source's own 3D, its own proportions: what copying the source's 3D joints gives) and
``copy_ik`` (the source's 3D with each limb set to the target's length, root fixed: copying the
source's 3D through an ideal IK onto the target; zero here up to frame-to-frame length jitter, so
it is the lower bound, as "3DGT+IK" in the paper).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from mocanet_anim import skeleton
from mocanet_anim.model.net import MoCaNet
from mocanet_anim.train import data as tdata


@dataclass
class RetargetPairs:
    src2d: np.ndarray  # (N, T, 15, 2)
    tgt2d: np.ndarray  # (N, T, 15, 2)
    gt3d: np.ndarray  # (N, T, 15, 3) target body doing the source motion, source camera
    src3d: np.ndarray  # (N, T, 15, 3) the source's own 3D, source camera
    height: np.ndarray  # (N,) target heights


def make_pairs(
    clips: list[tdata.Clip], cfg, n: int, seed: int = 0, target_scale: tuple[float, float] = (0.75, 1.33)
) -> RetargetPairs:
    """Build ``n`` fixed retarget pairs from held-out mocap clips (deterministic for a seed)."""
    rng = np.random.default_rng([seed, 7])
    sampler = tdata.WindowSampler([c for c in clips if c.joints.shape[-1] == 3], cfg.seq_len)
    src_w = sampler.windows(rng, n)
    tgt_w = sampler.windows(rng, n)
    g = rng.uniform(0.8, 1.25, size=(n, 1))
    groups = rng.uniform(*target_scale, size=(n, skeleton.NUM_SCALE_GROUPS))
    limb = skeleton.group_scales_to_limb_scales(groups) * g  # (n, 14)
    R_src = tdata.random_cameras(rng, n, cfg.pitch_deg, cfg.roll_deg)
    R_tgt = tdata.random_cameras(rng, n, cfg.pitch_deg, cfg.roll_deg)
    src3d = tdata.to_camera(src_w, R_src)
    gt3d = skeleton.scale_limbs(src3d, limb[:, None, :])
    tgt3d = skeleton.scale_limbs(tdata.to_camera(tgt_w, R_tgt), limb[:, None, :])
    height = np.array([skeleton.height(j) for j in gt3d])
    return RetargetPairs(src3d[..., :2].astype(np.float32), tgt3d[..., :2].astype(np.float32), gt3d, src3d, height)


def retarget_errors(pred: np.ndarray, gt: np.ndarray, height: np.ndarray) -> dict[str, float]:
    """Hip-aligned, height-normalised MPJPE and MSE of ``(N, T, 15, 3)`` predictions."""
    e = (pred - pred[..., skeleton.ROOT : skeleton.ROOT + 1, :]) - (gt - gt[..., skeleton.ROOT : skeleton.ROOT + 1, :])
    e = e / height[:, None, None, None]
    return {"mpjpe": float(np.linalg.norm(e, axis=-1).mean()), "mse": float((e**2).mean())}


def ik_copy(src3d: np.ndarray, gt3d: np.ndarray) -> np.ndarray:
    """The source's 3D with each limb rescaled to the target's mean limb length (root fixed)."""
    src_len = skeleton.limb_lengths(src3d)  # (N, T, 14)
    tgt_len = skeleton.limb_lengths(gt3d).mean(axis=1, keepdims=True)  # (N, 1, 14)
    return skeleton.scale_limbs(src3d, tgt_len / np.maximum(src_len, 1e-9))


@torch.no_grad()
def predict(model: MoCaNet, src2d: np.ndarray, tgt2d: np.ndarray, batch: int = 256) -> np.ndarray:
    """Retarget in metres: ``cross(src, tgt, src)``, ``(N, T, 15, 2)`` x 2 -> ``(N, T, 15, 3)``."""
    was_training = model.training
    model.eval()
    out = []
    for i in range(0, len(src2d), batch):
        xa = model.joints_to_input(torch.from_numpy(src2d[i : i + batch]))
        xb = model.joints_to_input(torch.from_numpy(tgt2d[i : i + batch]))
        out.append(model.output_to_joints(model.cross(xa, xb, xa)).numpy())
    model.train(was_training)
    return np.concatenate(out).astype(np.float64)


def depth_errors(pred: np.ndarray, gt: np.ndarray, height: np.ndarray) -> dict[str, float]:
    """How much of the depth a prediction recovers, ``(N, T, 15, 3)`` each.

    ``depth_corr``: correlation of the hip-relative depths (z) with the truth, over every joint and
    frame (0 for flat or unrelated depth, 1 for depth right up to scale); ``z_err``: mean absolute
    hip-relative depth error / height; ``z_flat``: the same for a flat prediction (z = 0), the
    error a model that learned no depth at all would have.
    """
    pz = (pred[..., 2] - pred[..., skeleton.ROOT : skeleton.ROOT + 1, 2]).ravel()
    gz = gt[..., 2] - gt[..., skeleton.ROOT : skeleton.ROOT + 1, 2]
    h = height[:, None, None]
    corr = float(np.corrcoef(pz, gz.ravel())[0, 1]) if pz.std() > 0 and gz.std() > 0 else 0.0
    return {
        "depth_corr": corr,
        "z_err": float((np.abs(pz.reshape(gz.shape) - gz) / h).mean()),
        "z_flat": float((np.abs(gz) / h).mean()),
    }


def evaluate_retarget(model: MoCaNet, pairs: RetargetPairs) -> dict[str, float]:
    """The model's validation errors (``mpjpe``, ``mse``) and depth figures (:func:`depth_errors`)."""
    pred = predict(model, pairs.src2d, pairs.tgt2d)
    return {**retarget_errors(pred, pairs.gt3d, pairs.height), **depth_errors(pred, pairs.gt3d, pairs.height)}


def baseline_errors(pairs: RetargetPairs) -> dict[str, float]:
    """``copy_mpjpe`` / ``copy_ik_mpjpe`` (and MSE) of the two 3D-copy baselines."""
    copy = retarget_errors(pairs.src3d, pairs.gt3d, pairs.height)
    ik = retarget_errors(ik_copy(pairs.src3d, pairs.gt3d), pairs.gt3d, pairs.height)
    return {
        "copy_mpjpe": copy["mpjpe"],
        "copy_mse": copy["mse"],
        "copy_ik_mpjpe": ik["mpjpe"],
        "copy_ik_mse": ik["mse"],
    }
