"""Training and inference speed of MoCaNet on this CPU.

Measures, each in its own process (so peak RSS is per measurement), with random inputs of the
training shapes (batch 64, T = 64, 15 joints):

* ``full``: one full training iteration (all autoencoder losses with K = 3, Adam step, then the
  discriminator's LSGAN step), in iterations/s;
* ``recon``: the baseline, a plain reconstruction-only step (encode, decode, rotate, project, L1,
  Adam step), in iterations/s: the ratio is the cost of the canonicalization and GAN branches;
* ``infer``: inference (retargeting ``cross(src, tgt, src)``, eval mode, no grad) at batch 256,
  T = 64, in frames/s.

Usage: ``.venv/bin/python benchmarks/bench_train.py [--threads 2] [--iters 20]``. The issue's target
is >= 1.7 full iterations/s at batch 64 with peak RSS <= 0.8 GB on 2 threads (the official
implementation does about 1.1 on this machine type).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

from _common import cpu_model as _cpu_model

TARGET_IT_S = 1.7
TARGET_RSS_GB = 0.8
OFFICIAL_IT_S = 1.1  # the figure for the official code on this machine type (not measured here)


def _measure(mode: str, threads: int, iters: int, warmup: int) -> dict:
    import torch

    from mocanet_anim.model import Discriminator, MoCaNet
    from mocanet_anim.train.config import TrainConfig
    from mocanet_anim.train.losses import discriminator_loss, generator_losses, reconstruction_loss

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    cfg = TrainConfig()
    model = MoCaNet()
    B, T = (256, 64) if mode == "infer" else (64, 64)
    x, x_s = torch.randn(B, 30, T), torch.randn(B, 30, T)
    if mode == "infer":
        model.eval()

        def step() -> None:
            with torch.no_grad():
                model.cross(x, x_s, x)
    else:
        disc = Discriminator(model.cfg)
        opt_g = torch.optim.Adam(model.parameters(), lr=1e-4, betas=(0.5, 0.999), weight_decay=1e-4)
        opt_d = torch.optim.Adam(disc.parameters(), lr=1e-4, betas=(0.5, 0.999), weight_decay=1e-4)

        def step() -> None:
            if mode == "recon":
                loss = reconstruction_loss(model, x)
                opt_g.zero_grad()
                loss.backward()
                opt_g.step()
                return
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

    for _ in range(warmup):
        step()
    times = []
    for _ in range(iters):
        t0 = time.perf_counter()
        step()
        times.append(time.perf_counter() - t0)
    rss_gb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2
    med, best = sorted(times)[len(times) // 2], min(times)
    return {
        "mode": mode,
        "per_s": 1.0 / med,
        "best_per_s": 1.0 / best,
        "frames_per_s": B * T / med,
        "best_frames_per_s": B * T / best,
        "rss_gb": rss_gb,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--iters", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--child", choices=("full", "recon", "infer"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(_measure(args.child, args.threads, args.iters, args.warmup)))
        return

    import torch

    load_before = os.getloadavg()
    results = {}
    for mode in ("recon", "full", "infer"):
        out = subprocess.run(
            [
                sys.executable,
                __file__,
                "--child",
                mode,
                "--threads",
                str(args.threads),
                "--iters",
                str(args.iters),
                "--warmup",
                str(args.warmup),
            ],
            check=True,
            capture_output=True,
            text=True,
        )
        results[mode] = json.loads(out.stdout.strip().splitlines()[-1])
    load_after = os.getloadavg()

    full, recon, infer = results["full"], results["recon"], results["infer"]
    print(f"machine: {_cpu_model()}, {os.cpu_count()} cores; torch {torch.__version__}, {args.threads} threads")
    print(
        f"load average (1 min) before / after: {load_before[0]:.2f} / {load_after[0]:.2f} "
        f"(the machine is shared: a load above {args.threads} means other jobs took CPU time)"
    )
    print(
        f"{args.iters} timed iterations after {args.warmup} warm-up, batch 64, T = 64 (inference: batch 256), "
        "each measurement in its own process"
    )
    print()
    print(f"{'measurement (median of the timed iterations; best)':<52} {'median':>14} {'best':>14} {'peak RSS':>9}")
    print(
        f"{'baseline: reconstruction-only step':<52} {recon['per_s']:>9.2f} it/s {recon['best_per_s']:>9.2f} it/s {recon['rss_gb']:>6.2f} GB"
    )
    print(
        f"{'full training iteration (G + D, K = 3)':<52} {full['per_s']:>9.2f} it/s {full['best_per_s']:>9.2f} it/s {full['rss_gb']:>6.2f} GB"
    )
    print(
        f"{'  ratio full / reconstruction-only':<52} {full['per_s'] / recon['per_s']:>14.2f} {full['best_per_s'] / recon['best_per_s']:>14.2f}"
    )
    print(
        f"{'  ratio full / official (1.1 it/s, from the issue)':<52} {full['per_s'] / OFFICIAL_IT_S:>14.2f} {full['best_per_s'] / OFFICIAL_IT_S:>14.2f}"
    )
    print(
        f"{'inference cross(src, tgt, src), batch 256, T = 64':<52} {infer['frames_per_s']:>7.0f} frames/s {infer['best_frames_per_s']:>7.0f} frames/s {infer['rss_gb']:>4.2f} GB"
    )
    ok = full["per_s"] >= TARGET_IT_S and full["rss_gb"] <= TARGET_RSS_GB
    print()
    print(f"target >= {TARGET_IT_S} it/s and <= {TARGET_RSS_GB} GB: {'met' if ok else 'NOT met'}")


if __name__ == "__main__":
    main()
