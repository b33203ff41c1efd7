"""The "learning space" of MoCaNet: root-relative joints plus root velocity, z-scored.

A sequence of joints ``(B, T, 15, D)`` (D = 2 or 3, camera frame, metres) becomes 15 *slots* per
frame: the 14 non-root joints relative to the root (mid-hip, joint 8), in joint order without the
root, then one slot holding the root velocity (the root's displacement since the previous frame,
zero at frame 0). Each slot and coordinate is then z-scored with ``(15, 3)`` statistics computed on
training data (the first D columns are used for D-dimensional data). Model tensors are
channels-first, ``(B, 15*D, T)``, with channel ``slot*D + coordinate``.

Because the statistics are per coordinate, the orthographic projection of a normalised 3D tensor
is the selection of its x and y channels (:func:`project_channels`).
"""

from __future__ import annotations

import torch

from mocanet_anim import skeleton

NUM_SLOTS = skeleton.NUM_JOINTS
ROOT = skeleton.ROOT
#: joint index held by each of the first 14 slots (all joints but the root, in order)
SLOT_JOINTS: tuple[int, ...] = tuple(j for j in range(skeleton.NUM_JOINTS) if j != ROOT)
VELOCITY_SLOT = NUM_SLOTS - 1


def localize(joints: torch.Tensor) -> torch.Tensor:
    """Joints ``(..., T, 15, D)`` -> slots ``(..., T, 15, D)`` (root-relative joints + root velocity)."""
    root = joints[..., ROOT : ROOT + 1, :]  # (..., T, 1, D)
    rel = joints[..., list(SLOT_JOINTS), :] - root  # (..., T, 14, D)
    vel = torch.zeros_like(root)
    vel[..., 1:, :, :] = root[..., 1:, :, :] - root[..., :-1, :, :]
    return torch.cat((rel, vel), dim=-2)


def globalize(slots: torch.Tensor, start: torch.Tensor | None = None) -> torch.Tensor:
    """Slots ``(..., T, 15, D)`` -> joints ``(..., T, 15, D)``; the root is ``start`` + running sum of velocity.

    Args:
        slots: root-relative joints and root velocity.
        start: ``(..., D)`` root position at frame 0 (zero if omitted).
    """
    root = torch.cumsum(slots[..., VELOCITY_SLOT : VELOCITY_SLOT + 1, :], dim=-3)  # (..., T, 1, D)
    if start is not None:
        root = root + start[..., None, None, :]
    rel = slots[..., :VELOCITY_SLOT, :] + root  # (..., T, 14, D)
    return torch.cat((rel[..., :ROOT, :], root, rel[..., ROOT:, :]), dim=-2)


def to_channels(slots: torch.Tensor) -> torch.Tensor:
    """``(B, T, 15, D)`` -> channels-first ``(B, 15*D, T)``."""
    B, T, S, D = slots.shape
    return slots.reshape(B, T, S * D).transpose(1, 2)


def from_channels(x: torch.Tensor, dim: int) -> torch.Tensor:
    """Channels-first ``(B, 15*D, T)`` -> ``(B, T, 15, D)``."""
    B, C, T = x.shape
    return x.transpose(1, 2).reshape(B, T, C // dim, dim)


def normalize(slots: torch.Tensor, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """Z-score slots ``(..., 15, D)`` with ``(15, 3)`` statistics (the first D columns)."""
    D = slots.shape[-1]
    return (slots - mean[:, :D]) / std[:, :D]


def denormalize(slots: torch.Tensor, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`normalize`."""
    D = slots.shape[-1]
    return slots * std[:, :D] + mean[:, :D]


def project_channels(x3: torch.Tensor) -> torch.Tensor:
    """Orthographic projection of a normalised 3D tensor: ``(B, 45, T)`` -> ``(B, 30, T)`` (keep x, y)."""
    B, C, T = x3.shape
    return x3.reshape(B, C // 3, 3, T)[:, :, :2, :].reshape(B, (C // 3) * 2, T)


def compute_stats(joints3d: torch.Tensor, min_std: float = 1e-3) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-slot, per-coordinate mean and std of localised 3D sequences.

    Args:
        joints3d: ``(N, T, 15, 3)`` camera-frame joints in metres (random views already applied).
        min_std: floor of the std, so constant channels do not blow up.

    Returns:
        ``mean`` and ``std``, each ``(15, 3)`` float32.
    """
    slots = localize(joints3d.double()).reshape(-1, NUM_SLOTS, 3)
    mean = slots.mean(dim=0)
    std = slots.std(dim=0).clamp(min=min_std)
    return mean.float(), std.float()
