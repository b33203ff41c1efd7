"""The MoCaNet networks, all of them in this file.

Follows Zhu et al., "MoCaNet: Motion Retargeting in-the-wild via Canonicalization Networks" (AAAI
2022), appendix table "Encoder Structure", and the official code where the paper is silent (reflection
padding, LeakyReLU(0.2), decoder dropout 0.2, Kaiming init). Departures are listed in ``docs/method.md``.

Shapes (B batch, T frames, a multiple of 8; all tensors channels-first):

* input 2D ``x``: ``(B, 30, T)`` normalised learning space (:mod:`mocanet_anim.model.space`);
* motion ``m = E_m(x)``: ``(B, 128, T/8)``;
* structure ``s = maxpool_t E_s(x)``: ``(B, 256)``, from the structure sequence ``(B, 256, L)``
  (L = 6 for T = 64: the official arithmetic, not T/8);
* view ``v = E_v(x)``: ``(B, 6, T)``, one 6D rotation per frame (first two columns of R);
* decoder ``X = G(m, s)``: ``(B, 45, T)`` normalised 3D in the canonical view;
* ``X_rec = r(X, g(v))``, ``x_rec = o(X_rec)``.

Camera frame: x to image right, y up, z toward the viewer; the canonical view is the identity.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch
import torch.nn as nn
import torch.nn.functional as F

from mocanet_anim import skeleton
from mocanet_anim.errors import ModelError
from mocanet_anim.model import space
from mocanet_anim.model.rotations import rotation_6d_to_matrix

MODEL_FORMAT_VERSION = 1


@dataclass
class ModelConfig:
    """Architecture of the autoencoder and the discriminator (paper appendix)."""

    motion_channels: list[int] = field(default_factory=lambda: [30, 64, 128, 128])  # E_m: in, 3 layers
    motion_kernel: int = 8  # E_m kernel; padding 3, stride 2
    structure_channels: list[int] = field(default_factory=lambda: [28, 64, 128, 256])  # E_s (no velocity)
    structure_kernel: int = 7  # E_s kernel; padding 2, stride 1, max-pool 2 after each layer
    view_channels: list[int] = field(default_factory=lambda: [28, 64, 32, 6])  # E_v, 6D per frame
    view_kernel: int = 7  # E_v kernel; padding 3, stride 1
    decoder_channels: list[int] = field(default_factory=lambda: [384, 256, 128, 45])  # G: C_m + C_s in
    decoder_kernel: int = 7  # G kernel; nearest upsample x2 before each layer
    decoder_dropout: float = 0.2  # after the first two decoder layers (official code)
    disc_channels: list[int] = field(default_factory=lambda: [30, 64, 96, 128])  # D, kernel 8, stride 2
    disc_kernel: int = 8
    s_cano_decay: float = 0.99  # running mean of the structure codes: s <- d*s + (1-d)*batch mean


class ConvEncoder(nn.Module):
    """Temporal 1D conv stack: [ReflectionPad, Conv1d, LeakyReLU(0.2), optional MaxPool(2)] per layer.

    Uses only the first ``channels[0]`` input channels (the structure and view encoders skip the
    root-velocity channels). ``last_activation=False`` leaves the last layer linear.
    """

    def __init__(
        self, channels: list[int], kernel: int, padding: int, stride: int, pool: bool, last_activation: bool = True
    ):
        super().__init__()
        self.in_channels = channels[0]
        layers: list[nn.Module] = []
        n = len(channels) - 1
        for i in range(n):
            layers += [nn.ReflectionPad1d(padding), nn.Conv1d(channels[i], channels[i + 1], kernel, stride)]
            if i < n - 1 or last_activation:
                layers.append(nn.LeakyReLU(0.2))
            if pool:
                layers.append(nn.MaxPool1d(2, 2))
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x[:, : self.in_channels])


class Decoder(nn.Module):
    """G: [Upsample x2 (nearest), ReflectionPad, Conv1d, Dropout, LeakyReLU] x 2, then a linear layer.

    The first layer's input is ``cat(m, s repeated over time)``. Its structure half is constant in
    time (reflection padding keeps it so), so that half of the convolution is computed once per
    sample as a matrix-vector product; the weights are still those of one ``Conv1d(384, 256, 7)``
    and the result is the same up to float rounding.
    """

    def __init__(self, channels: list[int], kernel: int, dropout: float, motion_channels: int = 128):
        super().__init__()
        self.motion_channels = motion_channels
        self.first = nn.Conv1d(channels[0], channels[1], kernel)
        self.pad = kernel // 2
        layers: list[nn.Module] = [nn.Dropout(dropout), nn.LeakyReLU(0.2)]
        n = len(channels) - 1
        for i in range(1, n):
            layers += [
                nn.Upsample(scale_factor=2, mode="nearest"),
                nn.ReflectionPad1d(kernel // 2),
                nn.Conv1d(channels[i], channels[i + 1], kernel),
            ]
            if i < n - 1:
                layers += [nn.Dropout(dropout), nn.LeakyReLU(0.2)]
        self.net = nn.Sequential(*layers)

    def forward(self, m: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        Cm = self.motion_channels
        W, b = self.first.weight, self.first.bias  # (256, C_m + C_s, k)
        m_up = F.pad(F.interpolate(m, scale_factor=2, mode="nearest"), (self.pad, self.pad), mode="reflect")
        h = F.conv1d(m_up, W[:, :Cm].contiguous(), b)  # (B, 256, T/4): the motion half
        h = h + (s @ W[:, Cm:].sum(-1).T)[:, :, None]  # the structure half, constant in time
        return self.net(h)  # (B, 45, T)


class Discriminator(nn.Module):
    """Temporal patch discriminator: conv stack to ``(B, 128, T/8)``, then one logit per time step."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.features = ConvEncoder(cfg.disc_channels, cfg.disc_kernel, 3, 2, pool=False)
        self.head = nn.Linear(cfg.disc_channels[-1], 1)
        for mod in self.modules():  # official init of D: N(0, 0.02), zero bias
            if isinstance(mod, (nn.Conv1d, nn.Linear)):
                nn.init.normal_(mod.weight, 0.0, 0.02)
                nn.init.zeros_(mod.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.features(x)  # (B, 128, T/8)
        return self.head(h.transpose(1, 2)).squeeze(-1)  # (B, T/8) logits


#: Frame rate of the training windows when a model file does not say (the paper's and ours).
DEFAULT_FPS = 30.0


class MoCaNet(nn.Module):
    """The 2D-to-3D autoencoder: E_m, E_s, E_v, G, plus the learning-space statistics and ``s_cano``.

    Buffers saved with the weights: ``mean``/``std`` ``(15, 3)`` (learning-space statistics, metres),
    ``s_cano`` ``(256,)`` (running mean of structure codes) and ``s_cano_count`` (updates so far).
    """

    def __init__(self, cfg: ModelConfig | None = None):
        super().__init__()
        self.cfg = cfg = cfg or ModelConfig()
        #: frame rate of the training windows; inputs at other rates are resampled to it
        self.fps = DEFAULT_FPS
        self.motion_encoder = ConvEncoder(cfg.motion_channels, cfg.motion_kernel, 3, 2, pool=False)
        self.structure_encoder = ConvEncoder(cfg.structure_channels, cfg.structure_kernel, 2, 1, pool=True)
        # the view code is a free 6D vector: its last layer is linear (departure: the official code
        # ends with a LeakyReLU here too)
        self.view_encoder = ConvEncoder(cfg.view_channels, cfg.view_kernel, 3, 1, pool=False, last_activation=False)
        self.decoder = Decoder(cfg.decoder_channels, cfg.decoder_kernel, cfg.decoder_dropout, cfg.motion_channels[-1])
        self.register_buffer("mean", torch.zeros(space.NUM_SLOTS, 3))
        self.register_buffer("std", torch.ones(space.NUM_SLOTS, 3))
        self.register_buffer("s_cano", torch.zeros(cfg.structure_channels[-1]))
        self.register_buffer("s_cano_count", torch.zeros((), dtype=torch.int64))
        for mod in self.modules():  # official init: Kaiming normal (fan_in), zero bias
            if isinstance(mod, (nn.Conv1d, nn.Linear)):
                nn.init.kaiming_normal_(mod.weight, a=0.0, mode="fan_in")
                nn.init.zeros_(mod.bias)

    # ---------------------------------------------------------------- learning space

    def set_stats(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        """Set the ``(15, 3)`` learning-space statistics (metres)."""
        self.mean.copy_(mean)
        self.std.copy_(std)

    def joints_to_input(self, joints: torch.Tensor) -> torch.Tensor:
        """Camera-frame joints ``(B, T, 15, D)`` in metres -> normalised ``(B, 15*D, T)``."""
        return space.to_channels(space.normalize(space.localize(joints), self.mean, self.std))

    def output_to_joints(self, x: torch.Tensor, dim: int = 3, start: torch.Tensor | None = None) -> torch.Tensor:
        """Normalised ``(B, 15*D, T)`` -> joints ``(B, T, 15, D)`` in metres (root from ``start``, default 0)."""
        slots = space.denormalize(space.from_channels(x, dim), self.mean, self.std)
        return space.globalize(slots, start)

    # ---------------------------------------------------------------- encoders / decoder

    def encode_motion(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, 30, T)`` -> ``(B, 128, T/8)``."""
        return self.motion_encoder(x)

    def encode_structure(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(B, 30, T)`` -> pooled ``(B, 256)`` and sequence ``(B, 256, L)``."""
        seq = self.structure_encoder(x)
        return seq.amax(dim=-1), seq

    def encode_view(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, 30, T)`` -> ``(B, 6, T)`` per-frame 6D view codes."""
        return self.view_encoder(x)

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """All three codes: ``m (B,128,T/8)``, ``s (B,256)``, ``s_seq (B,256,L)``, ``v (B,6,T)``."""
        s, s_seq = self.encode_structure(x)
        return self.encode_motion(x), s, s_seq, self.encode_view(x)

    def decode(self, m: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        """``G(m, s)``: ``(B,128,T/8)``, ``(B,256)`` -> canonical-view 3D ``(B, 45, T)``."""
        return self.decoder(m, s)

    # ---------------------------------------------------------------- rotation and projection

    @staticmethod
    def view_matrices(v: torch.Tensor) -> torch.Tensor:
        """``g(v)``: 6D codes ``(B, 6, T)`` -> rotation matrices ``(B, T, 3, 3)``."""
        return rotation_6d_to_matrix(v.transpose(1, 2))

    def rotate(self, X: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
        """``r(X, R)``: rotate each frame t of a normalised 3D sequence by ``R[:, t]`` about the origin.

        The sequence is put back in world units with its root starting at the origin, every joint
        of frame t becomes ``R_t @ p`` (the root path included), and the result is re-localised and
        re-normalised.

        Args:
            X: ``(B, 45, T)`` normalised 3D.
            R: ``(B, T, 3, 3)`` (or ``(B, 1, 3, 3)`` for a constant rotation).

        Returns:
            ``(B, 45, T)``.
        """
        slots = space.denormalize(space.from_channels(X, 3), self.mean, self.std)  # (B, T, 15, 3)
        rel = slots[:, :, : space.VELOCITY_SLOT]  # (B, T, 14, 3)
        root = torch.cumsum(slots[:, :, space.VELOCITY_SLOT :], dim=1)  # (B, T, 1, 3)
        rel = torch.einsum("btij,btkj->btki", R.expand(-1, X.shape[-1], -1, -1), rel)
        root = torch.einsum("btij,btkj->btki", R.expand(-1, X.shape[-1], -1, -1), root)
        vel = torch.cat((torch.zeros_like(root[:, :1]), root[:, 1:] - root[:, :-1]), dim=1)
        out = torch.cat((rel, vel), dim=2)  # (B, T, 15, 3)
        return space.to_channels(space.normalize(out, self.mean, self.std))

    @staticmethod
    def project(X: torch.Tensor) -> torch.Tensor:
        """``o(X)``: orthographic projection, normalised ``(B, 45, T)`` -> ``(B, 30, T)``."""
        return space.project_channels(X)

    # ---------------------------------------------------------------- composite operations

    def reconstruct(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Autoencode: ``x`` -> (``X_rec`` 3D in the input's view ``(B,45,T)``, ``x_rec`` ``(B,30,T)``)."""
        m, s, _, v = self.encode(x)
        X_rec = self.rotate(self.decode(m, s), self.view_matrices(v))
        return X_rec, self.project(X_rec)

    def cross(
        self,
        x_motion: torch.Tensor,
        x_structure: torch.Tensor,
        x_view: torch.Tensor | None = None,
        project: bool = False,
    ) -> torch.Tensor:
        """Cross-decoding: motion of ``x_motion``, structure of ``x_structure``, per-frame view of ``x_view``.

        Retargeting is ``cross(src, tgt, src)`` (the official ``cross3d``). ``x_view=None`` keeps the
        canonical view. Returns normalised 3D ``(B, 45, T)``, or 2D ``(B, 30, T)`` with ``project``.
        """
        m = self.encode_motion(x_motion)
        s, _ = self.encode_structure(x_structure)
        X = self.decode(m, s)
        if x_view is not None:
            X = self.rotate(X, self.view_matrices(self.encode_view(x_view)))
        return self.project(X) if project else X

    def view_canonical(self, x: torch.Tensor) -> torch.Tensor:
        """``phi_vc(x) = G(E_m(x), E_s(x))``: 3D in the canonical (identity) view, ``(B, 45, T)``."""
        return self.decode(self.encode_motion(x), self.encode_structure(x)[0])

    def structure_canonical(self, x: torch.Tensor) -> torch.Tensor:
        """``phi_sc(x) = r(G(E_m(x), s_cano), g(E_v(x)))``: the input's view, canonical body, ``(B, 45, T)``."""
        X = self.decode(self.encode_motion(x), self.s_cano.expand(x.shape[0], -1))
        return self.rotate(X, self.view_matrices(self.encode_view(x)))

    def dual_canonical(self, x: torch.Tensor) -> torch.Tensor:
        """``G(E_m(x), s_cano)``: canonical view and canonical body, ``(B, 45, T)``."""
        return self.decode(self.encode_motion(x), self.s_cano.expand(x.shape[0], -1))

    @torch.no_grad()
    def update_s_cano(self, s: torch.Tensor) -> None:
        """Fold a batch mean of structure codes ``(C_s,)`` into the running mean ``s_cano``."""
        if int(self.s_cano_count) == 0:
            self.s_cano.copy_(s)
        else:
            d = self.cfg.s_cano_decay
            self.s_cano.mul_(d).add_(s, alpha=1.0 - d)
        self.s_cano_count += 1


def check_length(T: int) -> None:
    """Raise :class:`ModelError` unless T is a positive multiple of 8 (three stride-2 layers)."""
    if T <= 0 or T % 8:
        raise ModelError(
            f"sequence length {T} is not a positive multiple of 8; cut or pad it to {max(8, 8 * (T // 8))}"
        )


def count_parameters(module: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in module.parameters() if p.requires_grad)


def model_metadata(model: MoCaNet, extra: dict[str, str] | None = None) -> dict[str, str]:
    """Safetensors metadata describing a model file (all values strings)."""
    meta = {
        "format": "mocanet-anim model",
        "format_version": str(MODEL_FORMAT_VERSION),
        "model_config": json.dumps(asdict(model.cfg)),
        "joint_names": json.dumps(list(skeleton.JOINT_NAMES)),
        "camera_frame": "x image right, y up, z toward the viewer; canonical view = identity",
        "rotation_repr": "6d_columns",
        "units": "m",
    }
    meta.update(extra or {})
    return meta


def save_model(path: str | Path, model: MoCaNet, extra: dict[str, str] | None = None) -> Path:
    """Write the autoencoder (weights, statistics, ``s_cano``) to a safetensors file, atomically."""
    from safetensors.torch import save_file

    from mocanet_anim._fsutil import atomic_path

    tensors = {k: v.detach().contiguous().clone() for k, v in model.state_dict().items()}
    with atomic_path(path, suffix=".safetensors") as tmp:
        save_file(tensors, str(tmp), metadata=model_metadata(model, extra))
    return Path(path)


def load_model(path: str | Path) -> MoCaNet:
    """Load a model written by :func:`save_model` (in eval mode).

    Raises:
        ModelError: the file is missing, not a mocanet-anim model, or corrupt.
    """
    from safetensors import SafetensorError, safe_open

    path = Path(path)
    if not path.is_file():
        raise ModelError(f"model file '{path}' not found: give the path of a .safetensors model")
    try:
        with safe_open(str(path), framework="pt") as fh:
            meta = fh.metadata() or {}
            tensors = {k: fh.get_tensor(k) for k in fh.keys()}
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise ModelError(
            f"model file '{path}' is corrupt or not a safetensors file ({exc}); retrain or re-download it"
        ) from None
    if meta.get("format") != "mocanet-anim model":
        raise ModelError(f"'{path}' is not a mocanet-anim model file (no model metadata)")
    if int(meta.get("format_version", "0")) > MODEL_FORMAT_VERSION:
        raise ModelError(f"'{path}' was written by a newer mocanet-anim (format {meta['format_version']}); upgrade")
    cfg = ModelConfig(**json.loads(meta["model_config"]))
    model = MoCaNet(cfg)
    model.fps = train_fps(meta)
    try:
        model.load_state_dict(tensors)
    except RuntimeError as exc:
        raise ModelError(f"'{path}' does not match its model config ({str(exc).splitlines()[0]})") from None
    return model.eval()


def train_fps(meta: dict[str, str]) -> float:
    """The frame rate a model was trained at, from its file's metadata (30 when not recorded)."""
    import re

    found = re.search(r"^fps = ([0-9.eE+-]+)$", meta.get("config", ""), re.MULTILINE)
    return float(found.group(1)) if found else DEFAULT_FPS


def yaw_pitch_roll(yaw: torch.Tensor, pitch: torch.Tensor, roll: torch.Tensor) -> torch.Tensor:
    """Camera rotation ``R = Rz(roll) @ Rx(pitch) @ Ry(yaw)`` (radians), ``(...)`` -> ``(..., 3, 3)``.

    Applied to world joints (Y up) it gives camera-frame joints: yaw turns the body about the
    vertical axis, pitch tilts the camera up or down, roll turns the image.
    """
    from mocanet_anim.model.rotations import axis_rotation

    return axis_rotation("z", roll) @ axis_rotation("x", pitch) @ axis_rotation("y", yaw)


__all__ = [
    "ModelConfig",
    "ConvEncoder",
    "Decoder",
    "Discriminator",
    "MoCaNet",
    "check_length",
    "count_parameters",
    "save_model",
    "load_model",
    "model_metadata",
    "yaw_pitch_roll",
]
