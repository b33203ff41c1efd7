"""The full training step can overfit one small batch, and it is deterministic."""

from __future__ import annotations

import warnings

import torch

from mocanet_anim.model import Discriminator, MoCaNet, space
from mocanet_anim.train import data as tdata
from mocanet_anim.train.config import TrainConfig
from mocanet_anim.train.losses import discriminator_loss, generator_losses, reconstruction_loss


def _setup(synth_mocap, batch: int):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        clips = tdata.load_mocap_clips([str(synth_mocap)], 30.0, 64)
    cfg = TrainConfig()
    src = tdata.BatchSource(clips, cfg, seed=0)
    torch.manual_seed(0)
    model, disc = MoCaNet(), Discriminator(MoCaNet().cfg)
    model.set_stats(*space.compute_stats(torch.from_numpy(src.stats_sample(256))))
    b = src.batch(0, batch)
    x, x_s = model.joints_to_input(torch.from_numpy(b["x2d"])), model.joints_to_input(torch.from_numpy(b["x2d_s"]))
    return cfg, model, disc, x, x_s


def _steps(cfg, model, disc, x, x_s, n: int, lr: float) -> list[float]:
    opt_g = torch.optim.Adam(model.parameters(), lr=lr, betas=(0.5, 0.999))
    opt_d = torch.optim.Adam(disc.parameters(), lr=lr, betas=(0.5, 0.999))
    losses = []
    for _ in range(n):
        disc.requires_grad_(False)
        loss, _, fakes = generator_losses(model, disc, x, x_s, cfg)
        opt_g.zero_grad()
        loss.backward()
        opt_g.step()
        disc.requires_grad_(True)
        loss_d = discriminator_loss(disc, x, fakes)
        opt_d.zero_grad()
        loss_d.backward()
        opt_d.step()
        losses.append(loss.item())
    return losses


def test_one_batch_is_overfitted_with_the_full_loss(synth_mocap):
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        _overfit(synth_mocap)
    finally:
        torch.set_num_threads(threads)


def _overfit(synth_mocap):
    cfg, model, disc, x, x_s = _setup(synth_mocap, batch=4)
    with torch.no_grad():
        before = reconstruction_loss(model.eval(), x).item()
    model.train()
    _steps(cfg, model, disc, x, x_s, 300, lr=1e-3)
    with torch.no_grad():
        after = reconstruction_loss(model.eval(), x).item()
    assert after <= 0.1 * before, f"reconstruction loss {before:.4f} -> {after:.4f}"


def test_same_seed_gives_identical_losses(synth_mocap):
    runs = []
    for _ in range(2):
        cfg, model, disc, x, x_s = _setup(synth_mocap, batch=2)
        torch.manual_seed(1)
        runs.append(_steps(cfg, model, disc, x, x_s, 3, lr=1e-4))
    assert runs[0] == runs[1]
