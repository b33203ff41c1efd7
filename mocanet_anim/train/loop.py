"""The MoCaNet training loop, top to bottom: setup, data, model, resume, loop, validation, checkpoints.

One iteration: a batch of 2D windows -> all autoencoder losses (:mod:`mocanet_anim.train.losses`)
-> Adam step of the autoencoder -> LSGAN step of the discriminator on the same (detached) fakes.
Randomness is reseeded from ``(seed, step, rank)`` at every step, so a resumed run repeats the
uninterrupted run's losses exactly (CPU, same thread count).

Data parallel: under ``torchrun`` (``WORLD_SIZE`` > 1) each process takes ``batch_size / world``
samples, gradients are averaged with ``all_reduce`` (gloo backend), and only rank 0 writes files.

Run folder: ``config.toml`` (resolved), ``split.json``, ``log.csv``, ``loss_curve.png``,
``model.safetensors`` and ``checkpoints/`` (:mod:`mocanet_anim.train.checkpoint`).
"""

from __future__ import annotations

import csv
import io
import math
import os
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist

from mocanet_anim._fsutil import atomic_path, write_text_atomic
from mocanet_anim.errors import ConfigError, InputError, ModelError
from mocanet_anim.model import space
from mocanet_anim.model.net import Discriminator, MoCaNet, load_model, save_model
from mocanet_anim.train import checkpoint as ckpt
from mocanet_anim.train import data as tdata
from mocanet_anim.train import evaluate
from mocanet_anim.train.config import TrainConfig, config_to_toml
from mocanet_anim.train.losses import discriminator_loss, generator_losses

TERMS = (
    "rec",
    "rec_aux",
    "adv",
    "trip",
    "vc_X",
    "vc_m",
    "vc_s",
    "sc_X",
    "sc_m",
    "sc_v",
    "hand",
    "limb",
    "knee",
    "elbow",
    "sup3d",
    "sup_cano",
    "sup_view",
)
COLUMNS = (
    ("step", "kind", "lr", "elapsed_s", "steps_per_s", "loss_g", "loss_d")
    + TERMS
    + ("mpjpe", "mse", "depth_corr", "z_err", "z_flat", "copy_mpjpe", "copy_ik_mpjpe")
)


def step_seed(seed: int, step: int, rank: int, stream: int = 0) -> int:
    """The torch seed of one step (a pure function, so resuming reproduces it)."""
    return int(np.random.SeedSequence([seed, stream, step, rank]).generate_state(1)[0])


class Progress:
    """A one-line progress bar on stderr: step, steps/s, ETA and the loss (a plain line when not a tty)."""

    def __init__(self, total: int, start: int, enabled: bool, every: int):
        self.total, self.start, self.enabled, self.every = total, start, enabled, every
        self.t0 = time.perf_counter()
        self.tty = sys.stderr.isatty()

    def rate(self, step: int) -> float:
        dt = time.perf_counter() - self.t0
        return (step - self.start) / dt if dt > 0 else 0.0

    def update(self, step: int, loss: float) -> None:
        if not self.enabled or (not self.tty and step % self.every and step != self.total):
            return
        rate = self.rate(step)
        eta = (self.total - step) / rate if rate > 0 else float("inf")
        eta_s = time.strftime("%H:%M:%S", time.gmtime(eta)) if math.isfinite(eta) and eta < 86400 * 30 else "--"
        width = 24
        done = int(width * step / self.total)
        line = f"[{'#' * done}{'.' * (width - done)}] {step}/{self.total} | {rate:.2f} steps/s | ETA {eta_s} | loss {loss:.4f}"
        sys.stderr.write(("\r" + line) if self.tty else (line + "\n"))
        if self.tty and step == self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()


class CsvLog:
    """``log.csv``: one row per logged training step and per validation (rank 0 only)."""

    def __init__(self, path: Path, resume_step: int | None):
        self.path = path
        rows: list[dict[str, str]] = []
        if resume_step is not None and path.is_file():
            with open(path, newline="") as fh:
                rows = [r for r in csv.DictReader(fh) if int(r["step"]) <= resume_step]
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
        write_text_atomic(path, buf.getvalue())
        self.rows = rows

    def write(self, row: dict[str, Any]) -> None:
        row = {
            k: ("" if row.get(k) is None else (f"{row[k]:.6g}" if isinstance(row[k], float) else row[k]))
            for k in COLUMNS
        }
        with open(self.path, "a", newline="") as fh:
            csv.DictWriter(fh, fieldnames=COLUMNS).writerow(row)
        self.rows.append({k: str(v) for k, v in row.items()})


def plot_curves(rows: list[dict[str, str]], path: Path) -> None:
    """Loss curves (training total and reconstruction, validation MPJPE) to a PNG, atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def series(kind: str, key: str) -> tuple[list[int], list[float]]:
        pts = [(int(r["step"]), float(r[key])) for r in rows if r["kind"] == kind and r.get(key)]
        return [p[0] for p in pts], [p[1] for p in pts]

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    for kind, key, style in (
        ("train", "loss_g", "-"),
        ("train", "rec", "-"),
        ("val", "loss_g", "o-"),
        ("val", "rec", "o-"),
    ):
        xs, ys = series(kind, key)
        if xs:
            ax1.plot(xs, ys, style, label=f"{kind} {key}", markersize=3)
    ax1.set_yscale("log")
    ax1.set_xlabel("step")
    ax1.set_title("losses")
    ax1.legend(fontsize=8)
    xs, ys = series("val", "mpjpe")
    if xs:
        ax2.plot(xs, ys, "o-", label="model", markersize=3)
        for key, label in (("copy_mpjpe", "copy source 3D"), ("copy_ik_mpjpe", "source 3D through IK")):
            _, b = series("val", key)
            if b:
                ax2.axhline(b[-1], linestyle="--", color="gray" if "ik" in key else "red", label=label)
    ax2.set_xlabel("step")
    ax2.set_title("validation retarget MPJPE (/ height)")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png", dpi=90)
    plt.close(fig)


def _dist_info() -> tuple[int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    return rank, world


def _average_gradients(params: list[torch.nn.Parameter], world: int) -> None:
    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return
    flat = torch.cat([g.reshape(-1) for g in grads])
    dist.all_reduce(flat)
    flat /= world
    offset = 0
    for g in grads:
        g.copy_(flat[offset : offset + g.numel()].view_as(g))
        offset += g.numel()


def _load_clips(cfg: TrainConfig) -> list[tdata.Clip]:
    clips: list[tdata.Clip] = []
    if cfg.data:
        clips += tdata.load_mocap_clips(cfg.data, cfg.fps, cfg.seq_len)
    if cfg.pose_tracks:
        clips += tdata.load_track_clips(cfg.pose_tracks, cfg.fps, cfg.seq_len)
    if not clips:
        raise ConfigError("config: no training data; set 'data' (BVH folders) and/or 'pose_tracks' (.npz folders)")
    return clips


def _split_clips(
    cfg: TrainConfig, clips: list[tdata.Clip], run_dir: Path, resume: bool, rank: int
) -> dict[str, list[tdata.Clip]]:
    split_path = run_dir / "split.json"
    if resume and split_path.is_file():
        split = tdata.read_split(split_path)
    elif cfg.split == "builtin":
        split = tdata.read_split(tdata.BUILTIN_SPLIT)
    elif cfg.split != "auto":
        split = tdata.read_split(cfg.split)
    else:
        split = tdata.make_split({c.name: c.joints.shape[0] for c in clips}, cfg.val_fraction, cfg.test_fraction)
    if rank == 0 and not (resume and split_path.is_file()):
        tdata.write_split(split_path, split)
    where = {rel: name for name, files in split["files"].items() for rel in files}
    groups = split.get("groups", {})
    out: dict[str, list[tdata.Clip]] = {"train": [], "val": [], "test": []}
    for c in clips:  # a file the split does not list goes with its group, else to train
        out[where.get(c.name, groups.get(c.group, "train"))].append(c)
    if not out["train"]:
        raise InputError("the split leaves no training clip; lower val_fraction/test_fraction or add data")
    return out


def train(
    cfg: TrainConfig, run_dir: str | Path, resume: bool = False, echo: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """Train (or resume) a MoCaNet model into ``run_dir``.

    Returns:
        A summary: final step, last logged losses, last validation errors, steps/s.

    Raises:
        ModelError: a corrupt checkpoint on resume, or a non-finite loss (training stops; the last
            good checkpoint is kept).
        InputError / ConfigError: unusable data or configuration.
    """
    rank, world = _dist_info()
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("gloo")
    say = (echo or (lambda s: print(s, file=sys.stderr, flush=True))) if rank == 0 else (lambda s: None)
    threads_before = torch.get_num_threads()
    if cfg.num_threads:
        torch.set_num_threads(cfg.num_threads)
    try:
        return _train(cfg, Path(run_dir), resume, rank, world, say)
    finally:
        torch.set_num_threads(threads_before)


def _train(
    cfg: TrainConfig, run_dir: Path, resume: bool, rank: int, world: int, say: Callable[[str], None]
) -> dict[str, Any]:
    if cfg.batch_size % world:
        raise ConfigError(f"config: batch_size {cfg.batch_size} is not divisible by the {world} processes")
    local_batch = cfg.batch_size // world

    # ---- model (a resumed run checks its checkpoint before anything else)
    torch.manual_seed(cfg.seed)
    model = MoCaNet(cfg.model)
    disc = Discriminator(cfg.model) if cfg.use_adv else None
    opt_g = torch.optim.Adam(model.parameters(), lr=cfg.lr, betas=tuple(cfg.betas), weight_decay=cfg.weight_decay)
    opt_d = (
        torch.optim.Adam(disc.parameters(), lr=cfg.lr, betas=tuple(cfg.betas), weight_decay=cfg.weight_decay)
        if disc is not None
        else None
    )
    start = 0
    if resume:
        state = ckpt.load_checkpoint(run_dir, model, disc)  # includes the learning-space statistics
        opt_g.load_state_dict(state["opt_g"])
        if opt_d is not None:
            if "opt_d" not in state:
                raise ModelError(
                    "the checkpoint has no discriminator state (trained with use_adv = false); keep use_adv = false"
                )
            opt_d.load_state_dict(state["opt_d"])
        start = int(state["step"])

    # ---- data
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        clips = _load_clips(cfg)
    for w in caught:
        say(f"warning: {w.message}")
    if rank == 0:
        run_dir.mkdir(parents=True, exist_ok=True)  # only once the data is usable
        _take_lock(run_dir)
    try:
        return _run(cfg, run_dir, resume, rank, world, say, clips, model, disc, opt_g, opt_d, start, local_batch)
    finally:
        if rank == 0:
            (run_dir / LOCK).unlink(missing_ok=True)


LOCK = "train.lock"


def _take_lock(run_dir: Path) -> None:
    """Refuse to train into a folder another live process is training into; then claim it."""
    lock = run_dir / LOCK
    try:
        pid = int(lock.read_text().strip())
    except (OSError, ValueError):
        pid = None
    if pid is not None and pid != os.getpid():
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            pid = None  # a stale lock of a killed run
        except PermissionError:
            pass
        if pid is not None:
            raise InputError(
                f"run folder '{run_dir}' is in use by training process {pid}; wait for it or stop it first"
            )
    write_text_atomic(lock, f"{os.getpid()}\n")


def _run(
    cfg: TrainConfig,
    run_dir: Path,
    resume: bool,
    rank: int,
    world: int,
    say: Callable[[str], None],
    clips: list[tdata.Clip],
    model: MoCaNet,
    disc: Discriminator | None,
    opt_g: torch.optim.Optimizer,
    opt_d: torch.optim.Optimizer | None,
    start: int,
    local_batch: int,
) -> dict[str, Any]:
    parts = _split_clips(cfg, clips, run_dir, resume, rank)
    source = tdata.BatchSource(parts["train"], cfg, cfg.seed)
    val_mocap = [c for c in parts["val"] if c.joints.shape[-1] == 3]
    val_source = tdata.BatchSource(parts["val"], cfg, cfg.seed + 1) if parts["val"] else None
    say(
        f"data: {len(parts['train'])} train / {len(parts['val'])} val / {len(parts['test'])} test clips; "
        f"{source.mocap.num_windows if source.mocap else 0} mocap + {source.tracks.num_windows if source.tracks else 0} "
        f"track training windows of {cfg.seq_len} frames at {cfg.fps:g} fps"
    )
    if resume:
        say(f"resumed from step {start} in {run_dir}")
        saved = run_dir / "config.toml"
        new_text = config_to_toml(cfg)
        if rank == 0 and saved.is_file() and saved.read_text() != new_text:
            # the run continues with changed settings: keep them for the next --resume, and the history
            old = dict(line.split(" = ", 1) for line in saved.read_text().splitlines() if " = " in line)
            new = dict(line.split(" = ", 1) for line in new_text.splitlines() if " = " in line)
            changed = [f"{k}={new[k]}" for k in new if old.get(k) != new[k]]
            was = [f"{k}={old[k]}" for k in new if old.get(k) != new[k] and k in old]
            with open(run_dir / "config_history.txt", "a") as fh:
                fh.write(
                    f"step {start}: resumed with {' '.join(changed)}"
                    + (f" (was {' '.join(was)})" if was else "")
                    + "\n"
                )
            write_text_atomic(saved, new_text)
            say(f"config changed from step {start} on: {' '.join(changed)} (see config_history.txt)")
    elif cfg.init_model:
        # fine-tuning: the starting model's weights, learning-space statistics and s_cano (the
        # discriminator and the optimiser start fresh)
        path = Path(cfg.init_model)
        if cfg.init_model == "builtin":
            path = Path(__file__).resolve().parents[1] / "data" / "mocanet_default.safetensors"
        start_model = load_model(path)
        if asdict(start_model.cfg) != asdict(model.cfg):
            raise ConfigError(f"config: init_model '{path}' has another architecture than [model]")
        model.load_state_dict(start_model.state_dict())
        say(f"fine-tuning from {path}")
        if rank == 0:
            write_text_atomic(run_dir / "config.toml", config_to_toml(cfg))
    else:
        model.set_stats(*space.compute_stats(torch.from_numpy(source.stats_sample(cfg.stats_windows))))
        if rank == 0:
            write_text_atomic(run_dir / "config.toml", config_to_toml(cfg))

    if world > 1:  # identical starting weights on every process
        for t in list(model.state_dict().values()) + (list(disc.state_dict().values()) if disc else []):
            dist.broadcast(t, 0)
    model.train()
    log = CsvLog(run_dir / "log.csv", start if resume else None) if rank == 0 else None
    pairs = evaluate.make_pairs(val_mocap, cfg, cfg.val_pairs) if (val_mocap and rank == 0) else None
    baselines = evaluate.baseline_errors(pairs) if pairs is not None else {}

    def s_mean(s: torch.Tensor) -> torch.Tensor:
        if world > 1:
            s = s.clone()
            dist.all_reduce(s)
            s /= world
        return s

    def to_inputs(b: dict[str, np.ndarray]) -> tuple[torch.Tensor, torch.Tensor]:
        return model.joints_to_input(torch.from_numpy(b["x2d"])), model.joints_to_input(torch.from_numpy(b["x2d_s"]))

    def known(b: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
        return {k: torch.from_numpy(b[k]) for k in ("x3d", "x3d_s", "R_view")}

    def validate(step: int) -> dict[str, float]:
        out: dict[str, float] = {}
        if val_source is not None:
            model.eval()
            if disc is not None:
                disc.eval()
            sums: dict[str, float] = {}
            with torch.no_grad():
                s_cano = model.s_cano.clone(), model.s_cano_count.clone()
                for i in range(cfg.val_batches):
                    torch.manual_seed(step_seed(cfg.seed, i, 0, stream=5))
                    vb = val_source.batch(i, local_batch, 0, stream=5)
                    x, x_s = to_inputs(vb)
                    total, terms, fakes = generator_losses(model, disc, x, x_s, cfg, known=known(vb))
                    terms = dict(terms, loss_g=total)
                    if disc is not None and fakes is not None:
                        terms["loss_d"] = discriminator_loss(disc, x, fakes)
                    for k, v in terms.items():
                        sums[k] = sums.get(k, 0.0) + float(v) / cfg.val_batches
                model.s_cano.copy_(s_cano[0])  # validation never moves s_cano
                model.s_cano_count.copy_(s_cano[1])
            out.update(sums)
            model.train()
            if disc is not None:
                disc.train()
        if pairs is not None:
            out.update(evaluate.evaluate_retarget(model, pairs))
            out.update(baselines)
        return out

    def checkpoint(step: int) -> None:
        if rank != 0:
            return
        state = {"opt_g": opt_g.state_dict(), "seed": cfg.seed}
        if opt_d is not None:
            state["opt_d"] = opt_d.state_dict()
        ckpt.save_checkpoint(run_dir, step, model, disc, state, keep=cfg.keep_checkpoints)
        save_model(
            run_dir / "model.safetensors",
            model,
            {"step": str(step), "seed": str(cfg.seed), "config": config_to_toml(cfg)},
        )

    def log_val(step: int, elapsed: float) -> dict[str, float]:
        val = validate(step)
        if log is not None and val:
            log.write(dict(val, step=step, kind="val", elapsed_s=elapsed))
            plot_curves(log.rows, run_dir / "loss_curve.png")
            say(
                f"step {step}: val loss {val.get('loss_g', float('nan')):.4f}, retarget MPJPE {val.get('mpjpe', float('nan')):.4f}, "
                f"depth corr {val.get('depth_corr', float('nan')):.3f} "
                f"(copy source 3D {val.get('copy_mpjpe', float('nan')):.4f}, through IK {val.get('copy_ik_mpjpe', float('nan')):.4f})"
            )
        return val

    # ---- loop
    t0 = time.perf_counter()
    last_val: dict[str, float] = log_val(0, 0.0) if (start == 0 and rank == 0) else {}
    progress = Progress(cfg.max_steps, start, cfg.progress and rank == 0, cfg.log_every)
    g_params = list(model.parameters())
    last_row: dict[str, Any] = {}
    last_ckpt = ckpt.latest_step(run_dir) if resume else None
    step = start
    try:
        while step < cfg.max_steps:
            lr = cfg.lr * cfg.lr_gamma ** (step // cfg.lr_step)
            for opt in (opt_g, opt_d):
                if opt is not None:
                    for group in opt.param_groups:
                        group["lr"] = lr
            torch.manual_seed(step_seed(cfg.seed, step, rank))
            b = source.batch(step, local_batch, rank)
            x, x_s = to_inputs(b)

            # autoencoder step (D frozen: its gradients are not needed here)
            if disc is not None:
                disc.requires_grad_(False)
            loss_g, terms, fakes = generator_losses(model, disc, x, x_s, cfg, s_mean_fn=s_mean, known=known(b))
            if not torch.isfinite(loss_g):
                raise ModelError(_nan_message(step + 1, "autoencoder", last_ckpt, run_dir))
            opt_g.zero_grad(set_to_none=True)
            loss_g.backward()
            if world > 1:
                _average_gradients(g_params, world)
            opt_g.step()

            # discriminator step on the same fakes
            loss_d = torch.zeros(())
            if disc is not None and opt_d is not None and fakes is not None:
                disc.requires_grad_(True)
                loss_d = discriminator_loss(disc, x, fakes)
                if not torch.isfinite(loss_d):
                    raise ModelError(_nan_message(step + 1, "discriminator", last_ckpt, run_dir))
                opt_d.zero_grad(set_to_none=True)
                loss_d.backward()
                if world > 1:
                    _average_gradients(list(disc.parameters()), world)
                opt_d.step()
            step += 1

            progress.update(step, loss_g.item())
            if log is not None and (step % cfg.log_every == 0 or step == cfg.max_steps):
                last_row = dict(
                    {k: float(v) for k, v in terms.items()},
                    step=step,
                    kind="train",
                    lr=lr,
                    elapsed_s=time.perf_counter() - t0,
                    steps_per_s=progress.rate(step),
                    loss_g=loss_g.item(),
                    loss_d=loss_d.item(),
                )
                log.write(last_row)
            if step % cfg.val_every == 0 or step == cfg.max_steps:
                if rank == 0:
                    last_val = log_val(step, time.perf_counter() - t0)
            if step % cfg.ckpt_every == 0 or step == cfg.max_steps:
                checkpoint(step)
                last_ckpt = step
        if world > 1:  # every process must end with the same weights
            check = torch.cat([p.detach().reshape(-1) for p in model.parameters()])
            gathered = [torch.zeros_like(check) for _ in range(world)]
            dist.all_gather(gathered, check)
            if any(not torch.equal(g, gathered[0]) for g in gathered):
                raise ModelError("data-parallel processes ended with different weights (a bug); do not use this run")
            say(f"data-parallel: {world} processes, weights identical on every process")
    except KeyboardInterrupt:
        if last_ckpt != step:
            checkpoint(step)
        say(f"interrupted: checkpoint at step {step} in {run_dir}; continue with --resume {run_dir}")
        raise
    finally:
        if world > 1 and dist.is_initialized():
            dist.destroy_process_group()
    return {
        "step": step,
        "train": last_row,
        "val": last_val,
        "steps_per_s": progress.rate(step),
        "run_dir": str(run_dir),
    }


def _nan_message(step: int, which: str, last_ckpt: int | None, run_dir: Path) -> str:
    kept = (
        f"the last good checkpoint (step {last_ckpt}) is kept in {run_dir}; lower lr and --resume"
        if last_ckpt is not None
        else "no checkpoint had been written yet; lower lr and start again"
    )
    return f"the {which} loss became NaN or infinite at step {step}, training stopped; {kept}"
