"""The supervised 3D terms (w_sup3d, w_sup_cano, w_sup_view): zero for the truth, positive otherwise,
absent for pose-track samples (no 3D) and when their weights are 0 (the paper's objective)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from _helpers import mocap_clip
from mocanet_anim.model import MoCaNet
from mocanet_anim.model.space import compute_stats
from mocanet_anim.train import data as tdata
from mocanet_anim.train.config import TrainConfig, load_config
from mocanet_anim.train.losses import generator_losses, supervised_terms

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def _clip(seed: int, T: int = 80, yaw: float = 0.0) -> tdata.Clip:
    return mocap_clip(seed, T, yaw)


def _model(src: tdata.BatchSource) -> MoCaNet:
    torch.manual_seed(0)
    model = MoCaNet().eval()
    model.set_stats(*compute_stats(torch.from_numpy(src.stats_sample(32))))
    return model


def _known(b: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
    return {k: torch.from_numpy(b[k]) for k in ("x3d", "x3d_s", "R_view")}


def test_heading_is_the_facing_yaw():
    for yaw in (0.0, 0.7, -2.0, 3.0):
        h = tdata.heading(_clip(0, yaw=yaw).joints[None].astype(np.float64))[0]
        assert np.isclose(np.angle(np.exp(1j * (h - yaw))), 0.0, atol=0.1)


def test_true_view_maps_the_canonical_body_to_the_camera():
    cfg = TrainConfig(seq_len=64)
    src = tdata.BatchSource([_clip(0, yaw=1.0), _clip(1, yaw=-2.5)], cfg, seed=3)
    b = src.batch(0, 8)
    assert b["x3d_s"].shape == (8, 64, 15, 3) and b["R_view"].shape == (8, 3, 3)
    assert np.allclose(b["x2d_s"], b["x3d_s"][..., :2], atol=1e-5)  # x_s is the projection of x3d_s
    cano = np.einsum("nji,ntkj->ntki", b["R_view"], b["x3d"])  # R_view^T @ camera 3D
    # in the canonical view the body faces +Z, upright
    assert np.allclose(tdata.heading(cano.astype(np.float64)), 0.0, atol=1e-4)
    R = b["R_view"]
    assert np.allclose(R @ R.transpose(0, 2, 1), np.eye(3), atol=1e-5)


def test_supervised_terms_are_zero_for_the_truth_and_positive_otherwise():
    cfg = TrainConfig(seq_len=64)
    src = tdata.BatchSource([_clip(0, yaw=0.4), _clip(1, yaw=2.0)], cfg, seed=3)
    model = _model(src)
    kn = _known(src.batch(1, 4))
    x3d, R_view = kn["x3d"], kn["R_view"]
    target = model.joints_to_input(x3d)
    cano = model.joints_to_input(torch.einsum("nji,ntkj->ntki", R_view, x3d))
    R = R_view[:, None].expand(-1, 64, -1, -1)
    assert torch.allclose(model.rotate(cano, R), target, atol=1e-3)  # r(canonical, view) = camera 3D
    truth = supervised_terms(model, cano, target, R, x3d, R_view)
    assert set(truth) == {"sup3d", "sup_cano", "sup_view"}
    assert all(float(t) < 1e-6 for t in truth.values())
    # depth mirrored (z -> -z): the same 2D, so only the 3D term can see it
    flat = x3d.clone()
    flat[..., 2] *= -1
    wrong = supervised_terms(model, cano, model.joints_to_input(flat), R, x3d, R_view)
    assert wrong["sup3d"] > 0.05
    other = supervised_terms(model, cano + 0.3, target, R.transpose(-1, -2), x3d, R_view)
    assert other["sup_cano"] > 0.1 and other["sup_view"] > 0.01


def test_generator_losses_add_the_terms_only_when_weighted_and_known():
    cfg = TrainConfig(seq_len=64)
    src = tdata.BatchSource([_clip(0), _clip(1)], cfg, seed=3)
    model = _model(src)
    b = src.batch(0, 4)
    x, x_s = model.joints_to_input(torch.from_numpy(b["x2d"])), model.joints_to_input(torch.from_numpy(b["x2d_s"]))
    torch.manual_seed(0)
    total0, terms0, _ = generator_losses(model, None, x, x_s, cfg, known=_known(b))
    assert not any(k.startswith("sup") for k in terms0)  # weights 0: the paper's objective
    on = TrainConfig(seq_len=64, w_sup3d=10.0, w_sup_cano=5.0, w_sup_view=1.0)
    torch.manual_seed(0)
    total1, terms1, _ = generator_losses(model, None, x, x_s, on, known=_known(b))
    assert {"sup3d", "sup_cano", "sup_view"} <= set(terms1)
    assert all(terms1[k] > 0 for k in ("sup3d", "sup_cano", "sup_view"))
    extra = 10.0 * terms1["sup3d"] + 5.0 * terms1["sup_cano"] + 1.0 * terms1["sup_view"]
    assert float((total1 - total0).detach()) == pytest.approx(float(extra.detach()), rel=1e-4)


def test_a_pose_track_batch_without_3d_gives_no_supervised_term():
    cfg = TrainConfig(seq_len=64, w_sup3d=10.0, w_sup_cano=5.0, w_sup_view=1.0)
    track = tdata.Clip("t.npz", _clip(0).joints[..., :2].copy(), "t")
    src = tdata.BatchSource([track], cfg, seed=3)
    b = src.batch(0, 4)
    assert b["x3d"].shape[0] == 0 and b["R_view"].shape[0] == 0
    model = MoCaNet().eval()
    x, x_s = model.joints_to_input(torch.from_numpy(b["x2d"])), model.joints_to_input(torch.from_numpy(b["x2d_s"]))
    total, terms, _ = generator_losses(model, None, x, x_s, cfg, known=_known(b))
    assert not any(k.startswith("sup") for k in terms)
    assert torch.isfinite(total)
    # a mixed batch: the terms use only the mocap rows (the first n)
    mixed = tdata.BatchSource([track, _clip(1)], cfg, seed=3).batch(2, 16)
    n = mixed["x3d"].shape[0]
    assert 0 < n < 16 and mixed["x3d_s"].shape[0] == n and mixed["R_view"].shape[0] == n


def test_paper_config_keeps_the_paper_objective_and_sup3d_config_turns_the_terms_on():
    paper = load_config(CONFIGS / "paper.toml")
    assert paper.w_sup3d == paper.w_sup_cano == paper.w_sup_view == 0.0
    sup = load_config(CONFIGS / "sup3d.toml")
    assert sup.w_sup3d > 0
