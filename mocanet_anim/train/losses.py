"""MoCaNet losses: reconstruction, adversarial (LSGAN), view and structure canonicalization, triplet.

Notation follows the paper: ``x`` the input 2D, ``x_s`` its limb-scaled twin, ``m, s, v`` the codes
of ``x``, ``X = G(m, s)`` the canonical-view 3D, ``X_rec = r(X, g(v))``, ``x_r^(k) = o(r(X_rec,
Omega_k))`` the K randomly rotated reprojections. All "L1" terms are means over elements, so the
paper's sums over k become means over the K-expanded batch (as in the official code).
Every term and its weight is listed in ``docs/method.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from mocanet_anim import skeleton
from mocanet_anim.model import space
from mocanet_anim.model.net import Discriminator, MoCaNet
from mocanet_anim.model.rotations import axis_rotation

_J = {name: i for i, name in enumerate(skeleton.JOINT_NAMES)}


def l1(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Mean absolute difference."""
    return (a - b).abs().mean()


def lsgan_d(real_logits: torch.Tensor, fake_logits: torch.Tensor) -> torch.Tensor:
    """Discriminator LSGAN loss ``mean((D(real) - 1)^2) + mean(D(fake)^2)``; zero when D is perfect."""
    return ((real_logits - 1.0) ** 2).mean() + (fake_logits**2).mean()


def lsgan_g(fake_logits: torch.Tensor) -> torch.Tensor:
    """Generator LSGAN loss ``mean((D(fake) - 1)^2)``; zero when D takes every fake for real."""
    return ((fake_logits - 1.0) ** 2).mean()


def triplet_structure(a: torch.Tensor, b: torch.Tensor, margin: float = 0.2, keep: float = 0.5) -> torch.Tensor:
    """Triplet loss on structure sequences (official ``triplet_margin_loss``).

    Windows of one sequence should be more similar (cosine) to each other than to the windows of
    its limb-scaled twin: for anchors in ``a``, ``relu(cos(a_i, b_j) - cos(a_i, a_j) + margin)``,
    and symmetrically with ``b`` as anchor; per sample the hardest ``keep`` share is averaged.
    It is zero when the two bodies are far apart in structure space (all margins met) and at its
    largest, ``margin``, for identical sequences.

    Args:
        a, b: ``(B, C, L)`` structure sequences of ``x`` and ``x_s``.
    """
    a_n = F.normalize(a, dim=1)
    b_n = F.normalize(b, dim=1)
    aa = torch.einsum("bci,bcj->bij", a_n, a_n)  # (B, L, L)
    bb = torch.einsum("bci,bcj->bij", b_n, b_n)
    ab = torch.einsum("bci,bcj->bij", a_n, b_n)
    terms = torch.cat((F.relu(ab - aa + margin).flatten(1), F.relu(ab.transpose(1, 2) - bb + margin).flatten(1)), dim=1)
    n_keep = max(1, round(keep * terms.shape[1]))
    return terms.topk(n_keep, dim=1).values.mean()


def handedness(joints: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    """Signed handedness of each pose: ``a . (b x u) / (|a| |b| |u|)`` in [-1, 1].

    ``a`` = nose - neck, ``b`` = left hip - right hip, ``u`` = neck - mid-hip. A rotation keeps it,
    a mirror image flips its sign; every frame of the shared mocap has it positive (the nose is in
    front of the face). ``joints``: ``(..., 15, 3)`` -> ``(...)``.
    """
    a = joints[..., _J["nose"], :] - joints[..., _J["neck"], :]
    b = joints[..., _J["l_hip"], :] - joints[..., _J["r_hip"], :]
    u = joints[..., _J["neck"], :] - joints[..., _J["mid_hip"], :]
    det = (a * torch.linalg.cross(b, u)).sum(-1)
    return det / (a.norm(dim=-1) * b.norm(dim=-1) * u.norm(dim=-1) + eps)


def knee_bend(joints: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    """How each knee bends, ``(..., 15, 3)`` -> ``(..., 2)`` (right, left), in [-1, 1].

    ``(thigh x shin) . lateral / (|thigh| |shin| |lateral|)`` with lateral = left hip - right hip:
    positive when the knee bends the anatomical way (the ankle behind the knee), negative when it
    hyperextends. Every frame of the shared mocap has it above 0.1; a mirror image flips its sign.
    """
    lat = joints[..., _J["l_hip"], :] - joints[..., _J["r_hip"], :]
    out = []
    for side in ("r", "l"):
        thigh = joints[..., _J[f"{side}_knee"], :] - joints[..., _J[f"{side}_hip"], :]
        shin = joints[..., _J[f"{side}_ankle"], :] - joints[..., _J[f"{side}_knee"], :]
        n = torch.linalg.cross(thigh, shin)
        out.append((n * lat).sum(-1) / (thigh.norm(dim=-1) * shin.norm(dim=-1) * lat.norm(dim=-1) + eps))
    return torch.stack(out, dim=-1)


def elbow_bend(joints: torch.Tensor, eps: float = 1e-6) -> tuple[torch.Tensor, torch.Tensor]:
    """Which way each elbow bends, ``(..., 15, 3)`` -> ``(cos, bend)``, each ``(..., 2)`` (right, left).

    ``bend`` is the sine of the elbow angle; ``cos`` the cosine between the forearm's bend (its part
    across the upper arm) and the upper arm's *front*: the body's forward direction carried along
    by the smallest rotation that takes "hanging down" to the upper arm's direction (arm down: the
    front is forward; raised forward: up; raised sideways: still forward; overhead: backward). An
    elbow flexes towards that front, give or take the upper arm's own rotation (about ±90°): on the
    shared mocap, of the frames bent over 17° (``bend`` > 0.3), 99.9 % have ``cos`` above −0.14; a
    forearm mirrored in depth bends backwards instead.
    """
    up = joints[..., _J["neck"], :] - joints[..., _J["mid_hip"], :]
    up = up / (up.norm(dim=-1, keepdim=True) + eps)
    lat = joints[..., _J["l_hip"], :] - joints[..., _J["r_hip"], :]
    lat = lat - (lat * up).sum(-1, keepdim=True) * up
    lat = lat / (lat.norm(dim=-1, keepdim=True) + eps)
    fwd = torch.linalg.cross(lat, up)
    cos_out, bend_out = [], []
    for side in ("r", "l"):
        u = joints[..., _J[f"{side}_elbow"], :] - joints[..., _J[f"{side}_shoulder"], :]
        u = u / (u.norm(dim=-1, keepdim=True) + eps)
        f = joints[..., _J[f"{side}_wrist"], :] - joints[..., _J[f"{side}_elbow"], :]
        f = f / (f.norm(dim=-1, keepdim=True) + eps)
        b = f - (f * u).sum(-1, keepdim=True) * u
        bend = b.norm(dim=-1)
        # the front of the upper arm: rotate fwd by the shortest arc from -up to u (about lat when opposite)
        c = (-up * u).sum(-1, keepdim=True)
        k = torch.linalg.cross(-up, u)
        sk = k.norm(dim=-1, keepdim=True)
        k = torch.where(sk > 1e-4, k / (sk + eps), lat)
        sn = torch.sqrt(torch.clamp(1.0 - c * c, min=0.0))
        front = fwd * c + torch.linalg.cross(k, fwd) * sn + k * (k * fwd).sum(-1, keepdim=True) * (1.0 - c)
        cos_out.append((b * front).sum(-1) / (bend + eps))
        bend_out.append(bend)
    return torch.stack(cos_out, dim=-1), torch.stack(bend_out, dim=-1)


def elbow_prior(model: MoCaNet, X: torch.Tensor, margin: float) -> torch.Tensor:
    """``mean(relu(margin - cos) * ramp(bend))`` of normalised 3D ``(B, 45, T)`` (:func:`elbow_bend`).

    ``ramp`` rises from 0 at a bend sine of 0.2 to 1 at 0.4, so a nearly straight arm, whose bend
    direction is noise, is left alone. Zero when no elbow bends backwards.
    """
    cos, bend = elbow_bend(_joints(model, X))
    return (F.relu(margin - cos) * torch.clamp((bend - 0.2) / 0.2, 0.0, 1.0)).mean()


def _joints(model: MoCaNet, X: torch.Tensor) -> torch.Tensor:
    """Normalised 3D ``(B, 45, T)`` -> root-relative joints ``(B, T, 15, 3)`` in metres."""
    slots = space.denormalize(space.from_channels(X, 3), model.mean, model.std)
    return torch.cat(
        (
            slots[..., : skeleton.ROOT, :],
            torch.zeros_like(slots[..., :1, :]),
            slots[..., skeleton.ROOT : space.VELOCITY_SLOT, :],
        ),
        dim=-2,
    )


def knee_prior(model: MoCaNet, X: torch.Tensor, margin: float) -> torch.Tensor:
    """``mean(relu(margin - knee_bend))`` of normalised 3D ``(B, 45, T)``: zero when no knee hyperextends."""
    return F.relu(margin - knee_bend(_joints(model, X))).mean()


def handedness_prior(model: MoCaNet, X: torch.Tensor, margin: float) -> torch.Tensor:
    """``mean(relu(margin - handedness))`` of normalised 3D ``(B, 45, T)``: zero for a correctly handed body.

    Orthographic projection cannot tell a 3D pose from its mirror image in depth, and the rotated
    projections the discriminator sees have the same distribution for both, so without a prior the
    reconstruction, adversarial and canonicalization losses are all symmetric under that mirror
    and depth grows only slowly out of the flat solution (see ``docs/method.md``). This anatomical
    prior (no 3D labels) picks the handedness.
    """
    return F.relu(margin - handedness(_joints(model, X))).mean()


def limb_length_variation(model: MoCaNet, X: torch.Tensor, eps: float = 1e-4) -> torch.Tensor:
    """Mean relative deviation of each 3D limb's length from its mean over time, ``(B, 45, T)`` -> scalar.

    Bones are rigid: a limb whose 2D projection shortens must turn in depth. Zero for a sequence
    whose limbs keep their lengths (the official code has this term as ``stable_w``, switched off).
    """
    joints = _joints(model, X)
    child = [j for j in range(skeleton.NUM_JOINTS) if skeleton.PARENTS[j] >= 0]
    parent = [skeleton.PARENTS[j] for j in child]
    length = (joints[..., child, :] - joints[..., parent, :]).norm(dim=-1)  # (B, T, 14)
    mean = length.mean(dim=1, keepdim=True)
    return ((length - mean).abs() / (mean + eps)).mean()


def random_rotations(B: int, K: int, T: int, knots: int, spread_deg: float, device=None) -> torch.Tensor:
    """K smooth random rotations per sample about the camera's vertical axis: ``(B*K, T, 3, 3)``.

    Each trajectory draws a base yaw uniformly over the full circle and ``knots`` knot yaws within
    ``spread_deg`` of it, linearly interpolated over the T frames (``align_corners``, in time, not
    the official batch-size factor). Order is sample-major: row ``b*K + k``. Uses torch's global RNG.
    """
    base = torch.rand(B * K, 1, device=device) * (2 * math.pi)
    offsets = (torch.rand(B * K, knots, device=device) * 2 - 1) * math.radians(spread_deg)
    yaw = F.interpolate((base + offsets)[:, None, :], size=T, mode="linear", align_corners=True)[:, 0]  # (B*K, T)
    return axis_rotation("y", yaw)


@dataclass
class LossWeights:
    rec: float = 15.0
    rec_aux: float = 15.0
    adv: float = 2.0
    trip: float = 10.0
    vc_X: float = 5.0
    vc_m: float = 2.0
    vc_s: float = 2.0
    sc_X: float = 5.0
    sc_m: float = 2.0
    sc_v: float = 2.0
    hand: float = 0.0
    limb: float = 0.0
    knee: float = 0.0
    elbow: float = 0.0
    sup3d: float = 0.0
    sup_cano: float = 0.0
    sup_view: float = 0.0


def weights_from_config(cfg) -> LossWeights:
    return LossWeights(
        cfg.w_rec,
        cfg.w_rec_aux,
        cfg.w_adv,
        cfg.w_trip,
        cfg.w_vc_X,
        cfg.w_vc_m,
        cfg.w_vc_s,
        cfg.w_sc_X,
        cfg.w_sc_m,
        cfg.w_sc_v,
        cfg.w_hand,
        cfg.w_limb,
        cfg.w_knee,
        cfg.w_elbow,
        getattr(cfg, "w_sup3d", 0.0),
        getattr(cfg, "w_sup_cano", 0.0),
        getattr(cfg, "w_sup_view", 0.0),
    )


def supervised_terms(
    model: MoCaNet, X: torch.Tensor, X_rec: torch.Tensor, R: torch.Tensor, x3d: torch.Tensor, R_view: torch.Tensor
) -> dict[str, torch.Tensor]:
    """Supervised 3D terms for the first ``n`` samples of a batch, whose 3D is known (mocap).

    Not in the paper (docs/method.md §4b): every mocap training sample is a projection of known 3D,
    so its depth need not be guessed.

    Args:
        X: ``(>=n, 45, T)`` the canonical-view decodes ``G(m, s)``.
        X_rec: ``(>=n, 45, T)`` the same in the input's view, ``r(X, g(v))``.
        R: ``(>=n, T, 3, 3)`` the predicted views ``g(v)``.
        x3d: ``(n, T, 15, 3)`` the true camera-frame 3D (metres) of the samples' 2D.
        R_view: ``(n, 3, 3)`` the true view: camera-frame = ``R_view @`` canonical, where the
            canonical view is the body facing the camera (+Z), Y up (the window's mean heading).

    Returns:
        ``sup3d``: L1 of ``X_rec`` against the true 3D in the learning space (depth included);
        ``sup_cano``: L1 of ``X`` against the true canonical-view 3D ``R_view^T x3d``;
        ``sup_view``: mean absolute difference of ``g(v)`` and ``R_view`` (every frame).
        All zero for the true 3D and views; an empty dict when ``n == 0``.
    """
    n = x3d.shape[0]
    if n == 0:
        return {}
    target = model.joints_to_input(x3d)  # (n, 45, T)
    cano = model.joints_to_input(torch.einsum("nji,ntkj->ntki", R_view, x3d))  # R_view^T @ p
    return {
        "sup3d": l1(X_rec[:n], target),
        "sup_cano": l1(X[:n], cano),
        "sup_view": l1(R[:n], R_view[:, None].expand(-1, R.shape[1], -1, -1)),
    }


def generator_losses(
    model: MoCaNet,
    disc: Discriminator | None,
    x: torch.Tensor,
    x_s: torch.Tensor,
    cfg,
    s_mean_fn=None,
    known: dict[str, torch.Tensor] | None = None,
) -> tuple[torch.Tensor, dict[str, torch.Tensor], torch.Tensor | None]:
    """All autoencoder loss terms for one batch.

    Args:
        model: the autoencoder (its ``s_cano`` is updated with this batch's mean structure code).
        disc: the discriminator, or ``None`` when the adversarial loss is off.
        x, x_s: ``(B, 30, T)`` normalised inputs and their limb-scaled twins.
        cfg: the training config (weights, K, switches).
        s_mean_fn: maps the batch mean structure code to the one folded into ``s_cano`` (the
            data-parallel loop averages it over processes).
        known: the 3D of the first ``n`` samples, where it is known (mocap; pose tracks have none):
            ``x3d``, ``x3d_s`` ``(n, T, 15, 3)`` camera-frame metres of ``x`` and ``x_s``, and
            ``R_view`` ``(n, 3, 3)``. Used only when a ``w_sup*`` weight is on
            (:func:`supervised_terms`); the terms of ``x`` and ``x_s`` are averaged.

    Returns:
        ``(total, terms, fakes)``: the weighted total, the unweighted terms (detached), and the
        rotated reprojections ``x_r`` ``(B*K, 30, T)`` for the discriminator step (``None`` when
        neither the adversarial loss nor view canonicalization is on).
    """
    w = weights_from_config(cfg)
    K = cfg.K
    B, _, T = x.shape
    terms: dict[str, torch.Tensor] = {}
    # independent passes are batched together (one call per network and stage) for speed

    # encode x and x_s
    m_all, s_all, s_seq_all, v_all = model.encode(torch.cat((x, x_s)))
    m, m_s = m_all.split(B)
    s, s_s = s_all.split(B)
    v, v_s = v_all.split(B)
    s_seq, s_seq_s = s_seq_all.split(B)
    terms["trip"] = triplet_structure(s_seq, s_seq_s, cfg.triplet_margin, cfg.triplet_keep)

    # decode: X = G(m, s), X_s = G(m_s, s_s), and with s_cano for structure canonicalization
    if cfg.use_sc:
        s_batch = s.detach().mean(dim=0)
        model.update_s_cano(s_mean_fn(s_batch) if s_mean_fn else s_batch)
        s_c = model.s_cano.expand(B, -1)
        dec = model.decode(torch.cat((m, m_s, m, m_s)), torch.cat((s, s_s, s_c, s_c)))
    else:
        dec = model.decode(torch.cat((m, m_s)), torch.cat((s, s_s)))
    R, R_s = model.view_matrices(v), model.view_matrices(v_s)  # (B, T, 3, 3)
    n_dec = dec.shape[0] // B
    rot = model.rotate(dec, torch.cat((R, R_s) * (n_dec // 2)))  # each decode in its own input's view
    X = dec[:B]  # canonical view
    if cfg.w_hand > 0:
        terms["hand"] = handedness_prior(model, dec[: 2 * B], cfg.hand_margin)
    if cfg.w_knee > 0:
        terms["knee"] = knee_prior(model, dec[: 2 * B], cfg.knee_margin)
    if cfg.w_elbow > 0:
        terms["elbow"] = elbow_prior(model, dec[: 2 * B], cfg.elbow_margin)
    if cfg.w_limb > 0:
        terms["limb"] = limb_length_variation(model, dec[: 2 * B])
    X_rec, X_s_rec = rot[:B], rot[B : 2 * B]
    w_sup = (getattr(cfg, "w_sup3d", 0.0), getattr(cfg, "w_sup_cano", 0.0), getattr(cfg, "w_sup_view", 0.0))
    if known is not None and any(w > 0 for w in w_sup) and known["x3d"].shape[0] > 0:
        a = supervised_terms(model, X, X_rec, R, known["x3d"], known["R_view"])
        b = supervised_terms(model, dec[B : 2 * B], X_s_rec, R_s, known["x3d_s"], known["R_view"])
        for (k, va), wk in zip(a.items(), w_sup):
            if wk > 0:
                terms[k] = 0.5 * (va + b[k])
    terms["rec"] = l1(model.project(X_rec), x)
    rec_aux = [l1(model.project(X_s_rec), x_s)]

    x_r = None
    if cfg.use_adv or cfg.use_vc:
        # x_r^(k) = o(r(X_rec, Omega_k)), the same fakes for D and G (paper; see docs/method.md)
        Omega = random_rotations(B, K, T, cfg.rot_knots, cfg.rot_spread_deg, x.device)
        x_r = model.project(model.rotate(X_rec.repeat_interleave(K, 0), Omega))  # (B*K, 30, T)
        if cfg.use_adv and disc is not None:
            terms["adv"] = lsgan_g(disc(x_r))

    # re-encode: x_r (view canonicalization), x_vc = o(X), x_sc = o(phi_sc(x))
    to_motion, to_structure, to_view = [], [], []
    if cfg.use_vc:
        assert x_r is not None
        x_vc = model.project(X)
        to_motion += [x_r, x_vc]
        to_structure += [x_r, x_vc]
        to_view += [x_r]
    if cfg.use_sc:
        X_sc, X_sc_s = rot[2 * B : 3 * B], rot[3 * B :]  # phi_sc(x), phi_sc(x_s), in their own views
        terms["sc_X"] = l1(X_sc, X_sc_s)
        x_sc = model.project(X_sc)
        to_motion += [x_sc]
        to_view += [x_sc]
    if to_motion:
        m_re = model.encode_motion(torch.cat(to_motion))
        v_re = model.encode_view(torch.cat(to_view))
    if cfg.use_vc:
        s_re, _ = model.encode_structure(torch.cat(to_structure))
        BK = B * K
        m_r, m_vc = m_re[:BK], m_re[BK : BK + B]
        s_r, s_vc = s_re[:BK], s_re[BK:]
        v_r = v_re[:BK]
        X_vc_r = model.decode(m_r, s_r)  # phi_vc(x_r)
        terms["vc_X"] = l1(X_vc_r, X.repeat_interleave(K, 0))
        rec_aux.append(l1(model.project(model.rotate(X_vc_r, model.view_matrices(v_r))), x_r))
        terms["vc_m"] = l1(m_vc, m) + l1(m_r, m.repeat_interleave(K, 0))
        terms["vc_s"] = l1(s_vc, s) + l1(s_r, s.repeat_interleave(K, 0))
    if cfg.use_sc:
        m_sc, v_sc = m_re[-B:], v_re[-B:]
        terms["sc_m"] = l1(m_sc, m) + l1(m_s, m)
        terms["sc_v"] = l1(v_sc, v) + l1(v_s, v)
    terms["rec_aux"] = sum(rec_aux) / len(rec_aux)

    total = sum(getattr(w, k) * t for k, t in terms.items())
    return total, {k: t.detach() for k, t in terms.items()}, x_r


def discriminator_loss(disc: Discriminator, x: torch.Tensor, fakes: torch.Tensor) -> torch.Tensor:
    """LSGAN loss of D on reals ``x`` ``(B, 30, T)`` and detached fakes ``(B*K, 30, T)``."""
    return lsgan_d(disc(x), disc(fakes.detach()))


def reconstruction_loss(model: MoCaNet, x: torch.Tensor) -> torch.Tensor:
    """The plain autoencoder loss ``L1(o(r(G(m, s), g(v))), x)`` (the benchmark's baseline step)."""
    return l1(model.reconstruct(x)[1], x)
