"""Loss terms: zero for identical inputs, positive otherwise; the full loss on a batch."""

from __future__ import annotations

import pytest
import torch

from mocanet_anim.model import Discriminator, MoCaNet
from mocanet_anim.train.config import TrainConfig
from mocanet_anim.train.losses import (
    discriminator_loss,
    elbow_bend,
    elbow_prior,
    generator_losses,
    handedness,
    handedness_prior,
    knee_bend,
    knee_prior,
    l1,
    limb_length_variation,
    lsgan_d,
    lsgan_g,
    random_rotations,
    reconstruction_loss,
    triplet_structure,
)


def test_l1_is_zero_only_for_identical_inputs():
    a = torch.randn(4, 30, 64)
    assert l1(a, a.clone()) == 0
    assert l1(a, a + 1e-3 * torch.randn_like(a)) > 0


def test_lsgan_terms_are_zero_at_their_optimum_and_positive_otherwise():
    ones, zeros = torch.ones(4, 8), torch.zeros(4, 8)
    assert lsgan_d(ones, zeros) == 0  # D tells reals (1) from fakes (0)
    assert lsgan_d(ones, ones) > 0 and lsgan_d(zeros, zeros) > 0
    assert lsgan_g(ones) == 0  # fakes taken for real
    assert lsgan_g(zeros) > 0


def test_triplet_is_zero_for_separated_bodies_and_positive_for_identical_ones():
    torch.manual_seed(0)
    base = torch.randn(2, 256, 1)
    a = base + 0.01 * torch.randn(2, 256, 6)  # windows of one body: nearly identical codes
    b = -base + 0.01 * torch.randn(2, 256, 6)  # the other body: far away
    assert triplet_structure(a, b) == 0
    assert triplet_structure(a, a.clone()) == pytest.approx(0.2, abs=1e-5)  # the margin
    assert triplet_structure(a, a + 0.5 * torch.randn_like(a)) > 0


def test_random_rotations_are_smooth_yaw_trajectories():
    torch.manual_seed(0)
    R = random_rotations(5, 3, 64, knots=4, spread_deg=45.0)
    assert R.shape == (15, 64, 3, 3)
    up = torch.tensor([0.0, 1.0, 0.0])
    assert torch.allclose(R @ up, up.expand(15, 64, 3), atol=1e-6)  # about the vertical axis only
    step = torch.linalg.matrix_norm(R[:, 1:] - R[:, :-1])  # frame-to-frame change
    assert step.max() < 0.2
    assert not torch.allclose(R[0], R[1])  # K different trajectories per sample


@pytest.fixture(scope="module")
def nets():
    torch.manual_seed(0)
    model = MoCaNet().eval()  # eval: no dropout, so identical inputs give identical passes
    return model, Discriminator(model.cfg)


def test_generator_losses_give_every_term(nets):
    model, disc = nets
    cfg = TrainConfig()
    x, x_s = torch.randn(4, 30, 64), torch.randn(4, 30, 64)
    total, terms, fakes = generator_losses(model, disc, x, x_s, cfg)
    assert set(terms) == {"rec", "rec_aux", "adv", "trip", "vc_X", "vc_m", "vc_s", "sc_X", "sc_m", "sc_v"}
    assert all(torch.isfinite(t) and t > 0 for t in terms.values())
    assert fakes.shape == (4 * cfg.K, 30, 64)
    assert torch.isfinite(total) and total > 0
    assert discriminator_loss(disc, x, fakes) > 0
    assert reconstruction_loss(model, x) > 0


def test_structure_terms_vanish_when_the_limb_scaled_twin_is_identical(nets):
    model, disc = nets
    cfg = TrainConfig()
    x = torch.randn(4, 30, 64)
    _, same, _ = generator_losses(model, disc, x, x.clone(), cfg)
    _, diff, _ = generator_losses(model, disc, x, x + 0.3 * torch.randn_like(x), cfg)
    assert same["sc_X"] == 0 and diff["sc_X"] > 0
    assert same["trip"] == pytest.approx(cfg.triplet_margin, abs=1e-5)


def test_ablation_switches_drop_their_terms(nets):
    model, disc = nets
    cfg = TrainConfig(use_adv=False, use_vc=False, use_sc=False)
    x = torch.randn(2, 30, 64)
    _, terms, fakes = generator_losses(model, None, x, x + 0.1, cfg)
    assert set(terms) == {"rec", "rec_aux", "trip"} and fakes is None
    _, terms, fakes = generator_losses(model, disc, x, x + 0.1, TrainConfig(use_adv=False))
    assert "adv" not in terms and "vc_X" in terms and fakes is not None


def _standing_pose() -> torch.Tensor:
    """A body facing the camera (+z), y up, metres: the nose is in front of the face."""
    from mocanet_anim import skeleton

    at = {
        "nose": (0, 1.6, 0.1),
        "neck": (0, 1.5, 0),
        "r_shoulder": (-0.2, 1.45, 0),
        "r_elbow": (-0.25, 1.2, 0),
        "r_wrist": (-0.27, 0.95, 0),
        "l_shoulder": (0.2, 1.45, 0),
        "l_elbow": (0.25, 1.2, 0),
        "l_wrist": (0.27, 0.95, 0),
        "mid_hip": (0, 1.0, 0),
        "r_hip": (-0.1, 1.0, 0),
        "r_knee": (-0.1, 0.55, 0.03),
        "r_ankle": (-0.1, 0.1, 0),
        "l_hip": (0.1, 1.0, 0),
        "l_knee": (0.1, 0.55, 0.03),
        "l_ankle": (0.1, 0.1, 0),
    }
    return torch.tensor([at[n] for n in skeleton.JOINT_NAMES], dtype=torch.float32)


def test_handedness_is_kept_by_rotations_and_flipped_by_a_mirror():
    from mocanet_anim.model.rotations import axis_rotation

    pose = _standing_pose()
    h = handedness(pose)
    assert h > 0.5
    for axis, angle in (("y", 2.0), ("x", 0.4), ("z", -0.3)):
        R = axis_rotation(axis, torch.tensor(angle))
        assert handedness(pose @ R.T) == pytest.approx(float(h), abs=1e-5)
    mirrored = pose * torch.tensor([1.0, 1.0, -1.0])  # the depth mirror orthographic projection cannot see
    assert handedness(mirrored) == pytest.approx(-float(h), abs=1e-5)


def test_handedness_prior_is_zero_for_a_correct_body_and_positive_for_its_mirror(nets):
    model, _ = nets
    pose = _standing_pose()
    seq = pose.expand(2, 64, 15, 3)
    good = model.joints_to_input(seq)
    bad = model.joints_to_input(seq * torch.tensor([1.0, 1.0, -1.0]))
    assert handedness_prior(model, good, 0.1) == 0
    assert handedness_prior(model, bad, 0.1) > 0.5
    x = torch.zeros(2, 30, 64)
    _, terms, _ = generator_losses(model, None, x, x, TrainConfig(use_adv=False, w_hand=1.0))
    assert "hand" in terms


def test_limb_length_variation_is_zero_for_rigid_limbs_and_positive_for_stretching_ones(nets):
    from mocanet_anim.model.rotations import axis_rotation

    model, _ = nets
    pose = _standing_pose()
    turning = torch.stack([pose @ axis_rotation("y", torch.tensor(0.05 * t)).T for t in range(64)])[None]
    assert limb_length_variation(model, model.joints_to_input(turning)) < 1e-5  # rigid motion
    flat = turning * torch.tensor([1.0, 1.0, 0.0])  # the same motion with depth dropped: limbs shrink
    assert limb_length_variation(model, model.joints_to_input(flat)) > 0.05


def test_knee_prior_is_zero_for_bent_knees_and_positive_for_hyperextended_ones(nets):
    model, _ = nets
    pose = _standing_pose()  # knees slightly forward of the hip-ankle line
    assert (knee_bend(pose) > 0.05).all()
    mirrored = pose * torch.tensor([1.0, 1.0, -1.0])
    assert (knee_bend(mirrored) < -0.05).all()
    seq = pose.expand(2, 64, 15, 3)
    assert knee_prior(model, model.joints_to_input(seq), 0.05) == 0
    assert knee_prior(model, model.joints_to_input(seq * torch.tensor([1.0, 1.0, -1.0])), 0.05) > 0


def _arms(pose: torch.Tensor, right_wrist, left_wrist) -> torch.Tensor:
    from mocanet_anim import skeleton

    out = pose.clone()
    out[skeleton.R_WRIST] = torch.tensor(right_wrist)
    out[skeleton.L_WRIST] = torch.tensor(left_wrist)
    return out


def test_elbow_prior_is_zero_for_forward_bends_and_positive_for_backward_ones(nets):
    from mocanet_anim.model.rotations import axis_rotation

    model, _ = nets
    # arms hanging, forearms bent 90 degrees forward (+z: the body faces the camera)
    bent = _arms(_standing_pose(), (-0.25, 1.2, 0.25), (0.25, 1.2, 0.25))
    cos, bend = elbow_bend(bent)
    assert (bend > 0.9).all() and (cos > 0.9).all()
    backwards = _arms(bent, (-0.25, 1.2, -0.25), (0.25, 1.2, -0.25))  # the forearms mirrored in depth
    cos_b, _ = elbow_bend(backwards)
    assert (cos_b < -0.9).all()
    for axis, angle in (("y", 2.0), ("x", 0.4)):  # a property of the body: rotations keep it
        R = axis_rotation(axis, torch.tensor(angle))
        assert torch.allclose(elbow_bend(bent @ R.T)[0], cos, atol=1e-4)
    # the upper arm raised forward: its front is up, so a forearm bent up is fine, one bent down is not
    raised = _arms(_standing_pose(), (-0.25, 1.2, 0.25), (0.25, 1.2, 0.25))
    from mocanet_anim import skeleton

    raised[skeleton.R_ELBOW] = torch.tensor([-0.2, 1.45, 0.28])
    raised[skeleton.L_ELBOW] = torch.tensor([0.2, 1.45, 0.28])
    raised[skeleton.R_WRIST] = torch.tensor([-0.2, 1.7, 0.3])
    raised[skeleton.L_WRIST] = torch.tensor([0.2, 1.2, 0.3])
    cos_r, _ = elbow_bend(raised)
    assert cos_r[0] > 0.9 and cos_r[1] < -0.9
    seq = bent.expand(2, 64, 15, 3)
    assert elbow_prior(model, model.joints_to_input(seq), -0.2) == 0
    assert elbow_prior(model, model.joints_to_input(backwards.expand(2, 64, 15, 3)), -0.2) > 0
    straight = _standing_pose().expand(2, 64, 15, 3)  # nearly straight arms: bend direction is noise, no cost
    assert elbow_prior(model, model.joints_to_input(straight * torch.tensor([1.0, 1.0, -1.0])), -0.2) == 0
    x = torch.zeros(2, 30, 64)
    _, terms, _ = generator_losses(model, None, x, x, TrainConfig(use_adv=False, w_elbow=1.0))
    assert "elbow" in terms and "hand" not in terms
