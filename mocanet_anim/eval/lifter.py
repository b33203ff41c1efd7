"""The supervised baseline: a VideoPose3D-style temporal-convolution 2D -> 3D lifter.

The conventional two-stage pipeline a user would otherwise pick: lift the 2D sequence to 3D with
a network trained on 3D labels, then fit the target rig with IK (the ``VideoPose3D-style lifter +
IK`` row of the retargeting suite).

Network (after Pavllo et al. 2019, "3D human pose estimation in video with temporal convolutions
and semi-supervised training", scaled down for CPU training):

* input: the ``(T, 15, 2)`` camera-frame 2D sequence made root-relative (mid-hip subtracted per
  frame) and divided by its scale (the mean joint-to-root distance over the window), as
  ``(B, 30, T)`` channels;
* an expanding 1D convolution (kernel 3), then ``blocks`` residual blocks, block ``i`` a dilated
  convolution (kernel 3, dilation ``3^(i+1)``) and a 1x1 convolution, each with batch norm, ReLU
  and dropout, added to the block's input (the receptive field is ``3^(blocks+1)`` frames);
  "same" (replicate) padding, so every frame gets an output, unlike the original's valid
  convolutions over a longer input;
* a 1x1 convolution to ``(B, 45, T)``: root-relative 3D per frame, times the input's scale. The
  projection of the suite is orthographic, so x and y are predicted as corrections to the input's
  own x and y, and z (depth) in full.

Training: windows of the training split's mocap from
:class:`mocanet_anim.train.data.BatchSource` (``x2d`` and its camera-frame 3D ``x3d``, the same
augmentation and video-like inputs as the model's training config), MPJPE loss on root-relative
joints, Adam, seed 123, one CPU thread. Saved as ``.safetensors`` with its architecture and
training record in the metadata. A resumable run on a training config's data, split and inputs::

    python -m mocanet_anim.eval.lifter --config configs/sup3d.toml --steps 12500 -o RUN --snapshots 1000
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from mocanet_anim import skeleton
from mocanet_anim.errors import InputError
from mocanet_anim.model.lifter import FORMAT, LifterConfig

J = skeleton.NUM_JOINTS


class TemporalLifter(nn.Module):
    """Dilated temporal convolutions over root-relative 2D: ``(B, T, 15, 2)`` -> ``(B, T, 15, 3)``."""

    def __init__(self, cfg: LifterConfig = LifterConfig()):
        super().__init__()
        self.cfg = cfg
        c, k = cfg.channels, cfg.kernel

        def conv(cin: int, cout: int, dilation: int = 1, kernel: int = k) -> nn.Conv1d:
            return nn.Conv1d(
                cin,
                cout,
                kernel,
                dilation=dilation,
                padding=dilation * (kernel - 1) // 2,
                padding_mode="replicate",
                bias=False,
            )

        self.expand = nn.Sequential(conv(2 * J, c), nn.BatchNorm1d(c), nn.ReLU(), nn.Dropout(cfg.dropout))
        self.blocks = nn.ModuleList(
            nn.Sequential(
                conv(c, c, k ** (i + 1)),
                nn.BatchNorm1d(c),
                nn.ReLU(),
                nn.Dropout(cfg.dropout),
                conv(c, c, 1, 1),
                nn.BatchNorm1d(c),
                nn.ReLU(),
                nn.Dropout(cfg.dropout),
            )
            for i in range(cfg.blocks)
        )
        self.shrink = nn.Conv1d(c, 3 * J, 1)

    @staticmethod
    def normalise(x2d: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Root-relative 2D ``(B, T, 15, 2)`` divided by its scale, and the scale ``(B, 1, 1, 1)``."""
        rel = x2d - x2d[:, :, skeleton.ROOT : skeleton.ROOT + 1]
        scale = rel.norm(dim=-1).mean(dim=(1, 2), keepdim=True)[..., None].clamp_min(1e-6)
        return rel / scale, scale

    def forward(self, x2d: torch.Tensor) -> torch.Tensor:
        """Root-relative 3D ``(B, T, 15, 3)`` (metres) of camera-frame 2D ``(B, T, 15, 2)``."""
        rel, scale = self.normalise(x2d)
        b, t = rel.shape[:2]
        h = self.expand(rel.reshape(b, t, 2 * J).transpose(1, 2))  # (B, C, T)
        for block in self.blocks:
            h = h + block(h)
        out = self.shrink(h).transpose(1, 2).reshape(b, t, J, 3)
        out = out + torch.cat([rel, torch.zeros_like(rel[..., :1])], dim=-1)
        out = out - out[:, :, skeleton.ROOT : skeleton.ROOT + 1]
        return out * scale


def mpjpe_loss(pred: torch.Tensor, x3d: torch.Tensor) -> torch.Tensor:
    """Mean per-joint error (metres) of root-relative predictions against camera-frame 3D ``(B, T, 15, 3)``."""
    gt = x3d - x3d[:, :, skeleton.ROOT : skeleton.ROOT + 1]
    return (pred - gt).norm(dim=-1).mean()


PLANTED_MOVE = 0.03
"""A true ankle that moves less than this (metres, camera frame) over a stride counts as planted."""
FEET_STRIDE = 8
"""Frames over which the planted ankles' motion is compared (slow depth drift, not only jitter)."""


def motion_error(pred: torch.Tensor, x3d: torch.Tensor, stride: int = 1) -> torch.Tensor:
    """``(B, T - stride, 15)`` error (metres) of each root-relative joint's move over ``stride`` frames."""
    gt = x3d - x3d[:, :, skeleton.ROOT : skeleton.ROOT + 1]
    return ((pred[:, stride:] - pred[:, :-stride]) - (gt[:, stride:] - gt[:, :-stride])).norm(dim=-1)


def velocity_losses(pred: torch.Tensor, x3d: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Motion errors of root-relative predictions ``(B, T, 15, 3)`` against camera-frame truth.

    Returns ``(all joints, planted ankles)``: the mean :func:`motion_error` of every joint from frame
    to frame, and that of the ankles over :data:`FEET_STRIDE` frames where the true ankle (not
    root-relative) stays within :data:`PLANTED_MOVE`. A planted ankle's root-relative move is what
    the export's foot lock has to hide: error there is foot slide.
    """
    ankles = [skeleton.R_ANKLE, skeleton.L_ANKLE]
    k = min(FEET_STRIDE, pred.shape[1] - 1)
    planted = ((x3d[:, k:, ankles] - x3d[:, :-k, ankles]).norm(dim=-1) < PLANTED_MOVE).to(pred.dtype)
    feet = (motion_error(pred, x3d, k)[:, :, ankles] * planted).sum() / planted.sum().clamp_min(1.0)
    return motion_error(pred, x3d).mean(), feet


@dataclass(frozen=True)
class TrainRecord:
    """How a lifter was trained (kept in the file's metadata)."""

    steps: int
    batch_size: int
    lr: float
    seed: int
    train_clips: int
    final_loss: float
    seconds: float


CKPT = "lifter_ckpt.pt"


def training_clips(train_cfg) -> list:
    """The mocap training clips of a :class:`~mocanet_anim.train.config.TrainConfig`: ``data`` split by
    ``split`` the way ``mocanet-anim train`` splits it (a file the split does not list goes with its
    group, else to train).

    Raises:
        InputError: no mocap clip, or the split leaves none for training.
    """
    from mocanet_anim.train import data as tdata

    clips = tdata.load_mocap_clips(list(train_cfg.data), train_cfg.fps, train_cfg.seq_len)
    if train_cfg.split == "auto":
        table = tdata.make_split(
            {c.name: c.joints.shape[0] for c in clips}, train_cfg.val_fraction, train_cfg.test_fraction
        )
    else:
        table = tdata.read_split(tdata.BUILTIN_SPLIT if train_cfg.split == "builtin" else train_cfg.split)
    where = {rel: name for name, files in table["files"].items() for rel in files}
    groups = table.get("groups", {})
    train = [c for c in clips if where.get(c.name, groups.get(c.group, "train")) == "train"]
    if not train:
        raise InputError("no mocap training clip in the config's data and split; check 'data' and 'split'")
    return train


def train_lifter(
    clips,
    train_cfg,
    steps: int = 1500,
    batch_size: int = 64,
    lr: float = 1e-3,
    seed: int = 123,
    cfg: LifterConfig = LifterConfig(),
    log=None,
    run_dir: str | os.PathLike[str] | None = None,
    ckpt_every: int = 250,
    snapshots: tuple[int, ...] = (),
    schedule_steps: int | None = None,
    init: str | os.PathLike[str] | None = None,
    w_vel: float = 0.0,
    w_feet: float = 0.0,
) -> tuple[TemporalLifter, TrainRecord, list[float]]:
    """Train a lifter on mocap clips (deterministic for a seed on one thread).

    The 2D inputs are :class:`mocanet_anim.train.data.BatchSource` batches of ``train_cfg``: its
    window length, augmentation, views, and its video-like options (``persp_prob``, ``noise_std``,
    ``gap_prob``, ``swap_prob``, ``speed``), the same distribution the model trains on. With
    ``detector_share`` > 0, that share of each batch is windows of ``detector_tracks``: real detector
    2D of rendered training motion and its true 3D (:class:`mocanet_anim.eval.detector_tracks.DetectorWindows`).

    Args:
        clips: training clips (:class:`mocanet_anim.train.data.Clip`, 3D).
        train_cfg: a :class:`mocanet_anim.train.config.TrainConfig` (window length, augmentation, views).
        log: ``log(step, loss)`` called every 50 steps.
        run_dir: when given, a resumable run: ``lifter_ckpt.pt`` (weights, optimizer, schedule, RNG,
            losses) and ``lifter.safetensors`` are written there every ``ckpt_every`` steps and at the
            end, and training resumes from ``lifter_ckpt.pt`` when it exists (the same result as an
            uninterrupted run).
        snapshots: steps at which ``lifter_step_<N>.safetensors`` is also kept in ``run_dir``.
        schedule_steps: length of the cosine learning-rate schedule (default ``steps``); a longer one
            lets a run stop early and resume to the full schedule.
        init: a lifter file to start from (a fine-tune; its architecture replaces ``cfg``).
        w_vel, w_feet: weights of :func:`velocity_losses` beside the MPJPE (0: MPJPE alone). The
            logged loss stays the MPJPE.

    Returns:
        ``(lifter in eval mode, record, losses per step)``.
    """
    from mocanet_anim.train.data import BatchSource

    clips = [c for c in clips if c.joints.shape[-1] == 3]
    if not clips:
        raise InputError("the lifter needs mocap (3D) training clips")
    torch.manual_seed(seed)
    source = BatchSource(clips, train_cfg, seed)
    share = float(getattr(train_cfg, "detector_share", 0.0))
    detector = None
    if share > 0:
        from mocanet_anim.eval.detector_tracks import DetectorWindows

        detector = DetectorWindows(list(train_cfg.detector_tracks), train_cfg.seq_len, train_cfg.mirror_prob)
    if init is not None:
        net = load_lifter(init)[0]
    else:
        net = TemporalLifter(cfg)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, max(schedule_steps or steps, 1))
    losses: list[float] = []
    start, spent = 0, 0.0
    run = Path(run_dir) if run_dir is not None else None
    if run is not None and (run / CKPT).is_file():
        state = torch.load(run / CKPT, weights_only=True)
        net.load_state_dict(state["net"])
        opt.load_state_dict(state["opt"])
        sched.load_state_dict(state["sched"])
        torch.set_rng_state(state["rng"])
        losses, start, spent = list(state["losses"]), int(state["step"]), float(state["seconds"])
    t0 = time.perf_counter()

    def record(done: int) -> TrainRecord:
        last = float(np.mean(losses[-50:])) if losses else float("nan")
        return TrainRecord(done, batch_size, lr, seed, len(clips), last, spent + time.perf_counter() - t0)

    def checkpoint(done: int) -> None:
        assert run is not None
        import io

        from mocanet_anim._fsutil import write_bytes_atomic

        run.mkdir(parents=True, exist_ok=True)
        rec = record(done)
        net.eval()
        save_lifter(run / "lifter.safetensors", net, rec, train_cfg.fps)
        if done in snapshots:
            save_lifter(run / f"lifter_step_{done}.safetensors", net, rec, train_cfg.fps)
        net.train()
        buf = io.BytesIO()
        state = {"net": net.state_dict(), "opt": opt.state_dict(), "sched": sched.state_dict()}
        state.update(rng=torch.get_rng_state(), losses=losses, step=done, seconds=rec.seconds)
        torch.save(state, buf)
        write_bytes_atomic(run / CKPT, buf.getvalue())

    net.train()
    for step in range(start, steps):
        b = source.batch(step, batch_size, stream=5)
        if detector is not None:  # the batch's last windows: real detector 2D and its true 3D
            m = int(round(share * batch_size))
            if m:
                x2d_d, x3d_d = detector.windows(source.rng(step, stream=6), m)
                b["x2d"][batch_size - m :] = x2d_d
                b["x3d"][batch_size - m :] = x3d_d
        x3d = torch.from_numpy(b["x3d"])
        pred = net(torch.from_numpy(b["x2d"]))
        loss = mpjpe_loss(pred, x3d)
        total = loss
        if w_vel or w_feet:
            vel, feet = velocity_losses(pred, x3d)
            total = loss + w_vel * vel + w_feet * feet
        opt.zero_grad()
        total.backward()
        opt.step()
        sched.step()
        losses.append(loss.item())
        if log is not None and (step + 1) % 50 == 0:
            log(step + 1, float(np.mean(losses[-50:])))
        if run is not None and ((step + 1) % ckpt_every == 0 or step + 1 in snapshots):
            checkpoint(step + 1)
    if run is not None and steps > start and not (steps % ckpt_every == 0 or steps in snapshots):
        checkpoint(steps)
    net.eval()
    return net, record(steps), losses


def save_lifter(
    path: str | os.PathLike[str], net: TemporalLifter, record: TrainRecord | None = None, fps: float = 30.0
) -> Path:
    """Write the lifter as ``.safetensors`` (atomic), its architecture, training rate and record in the metadata."""
    from safetensors.torch import save as st_save

    from mocanet_anim._fsutil import write_bytes_atomic

    meta = {"format": FORMAT, "config": json.dumps(asdict(net.cfg)), "fps": repr(float(fps))}
    if record is not None:
        meta["train"] = json.dumps(asdict(record))
    tensors = {k: v.detach().contiguous() for k, v in net.state_dict().items()}
    return write_bytes_atomic(Path(path), st_save(tensors, metadata=meta))


def load_lifter(path: str | os.PathLike[str]) -> tuple[TemporalLifter, dict]:
    """Read a lifter written by :func:`save_lifter`; returns it in eval mode and its metadata.

    Raises:
        InputError: missing file, or not a lifter file.
    """
    from safetensors import SafetensorError, safe_open

    path = Path(path)
    if not path.is_file():
        raise InputError(f"lifter file '{path}' not found")
    try:
        with safe_open(str(path), framework="pt") as fh:
            meta = dict(fh.metadata() or {})
            tensors = {k: fh.get_tensor(k) for k in fh.keys()}
    except (SafetensorError, OSError, ValueError) as exc:
        raise InputError(f"'{path}' is not a readable .safetensors file ({exc})") from None
    if meta.get("format") != FORMAT:
        raise InputError(f"'{path}' is not a lifter file (format '{meta.get('format', 'none')}')")
    net = TemporalLifter(LifterConfig(**json.loads(meta["config"])))
    # the up head (mocanet_anim.eval.lifter_up) is not part of the torch module
    net.load_state_dict({k: v for k, v in tensors.items() if not k.startswith("up.")})
    net.eval()
    return net, meta


def lift_fn(net: TemporalLifter, batch: int = 256):
    """A :data:`mocanet_anim.eval.retarget.Lift` of the lifter: ``(N, T, 15, 2)`` -> ``(N, T, 15, 3)`` float64."""

    @torch.no_grad()
    def lift(x2d: np.ndarray) -> np.ndarray:
        net.eval()
        out = [
            net(torch.from_numpy(np.ascontiguousarray(x2d[i : i + batch], dtype=np.float32))).numpy()
            for i in range(0, len(x2d), batch)
        ]
        return np.concatenate(out).astype(np.float64)

    return lift


def main(argv: list[str] | None = None) -> int:
    """Train a lifter on a training config's data, split and inputs into a resumable run folder."""
    import argparse

    from mocanet_anim.train.config import load_config

    ap = argparse.ArgumentParser(prog="python -m mocanet_anim.eval.lifter", description=main.__doc__)
    ap.add_argument("--config", required=True, help="training config (data, split, inputs, batch size, seed)")
    ap.add_argument("--steps", type=int, required=True)
    ap.add_argument("-o", "--run-dir", required=True, help="run folder (resumed when it holds a checkpoint)")
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--snapshots", default="", help="comma-separated steps whose lifter is kept")
    ap.add_argument("--ckpt-every", type=int, default=250)
    ap.add_argument("--init", default=None, help="a lifter file to fine-tune (keeps its architecture)")
    ap.add_argument("--channels", type=int, default=LifterConfig.channels, help="convolution channels")
    ap.add_argument(
        "--blocks", type=int, default=LifterConfig.blocks, help="residual blocks (receptive field 3^(blocks+1) frames)"
    )
    ap.add_argument("--w-vel", type=float, default=0.0, help="weight of the joints' frame-to-frame motion error")
    ap.add_argument(
        "--w-feet", type=float, default=0.0, help="weight of the planted ankles' motion error over 8 frames"
    )
    args = ap.parse_args(argv)
    tcfg = load_config(args.config)
    torch.set_num_threads(1)
    clips = training_clips(tcfg)
    print(f"lifter: {len(clips)} training clips, batch {tcfg.batch_size}, seed {tcfg.seed}", flush=True)
    _, rec, _ = train_lifter(
        clips,
        tcfg,
        steps=args.steps,
        batch_size=tcfg.batch_size,
        lr=args.lr,
        seed=tcfg.seed,
        log=lambda s, loss: print(f"step {s} mpjpe {loss:.4f} t {time.strftime('%H:%M:%S')}", flush=True),
        run_dir=args.run_dir,
        ckpt_every=args.ckpt_every,
        snapshots=tuple(int(x) for x in args.snapshots.split(",") if x),
        cfg=LifterConfig(channels=args.channels, blocks=args.blocks),
        init=args.init,
        w_vel=args.w_vel,
        w_feet=args.w_feet,
    )
    print(f"done: {rec}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
