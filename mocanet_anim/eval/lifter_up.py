"""Fit a lifter's up head: the camera-frame up direction from the network's own features.

The export chain needs the world's up direction in the camera frame (the camera's tilt and roll).
Guessed from the lifted body (the mean ankles-to-neck axis, :func:`mocanet_anim.motion.world.estimate_up`)
it carries the body's lean: about 10 degrees on a run, where the body leans into the motion. The
training views know the true up, so it is learned instead: the lifter's last-block features,
averaged over a window, are regressed onto the true up vector of the window's camera by ridge
regression (features standardised, closed form, deterministic), and the result is folded into one
linear layer, ``up.weight`` ``(3, channels)`` and ``up.bias`` ``(3,)``, written into a copy of the
lifter file (the network's own tensors unchanged). :class:`mocanet_anim.model.lifter.NumpyLifter`
runs it (:meth:`~mocanet_anim.model.lifter.NumpyLifter.lift_up`).

The windows are :class:`mocanet_anim.train.data.BatchSource` batches of a training config (its
data, split, views, perspective and 2D errors): use the config the lifter was trained with.

Usage::

    python -m mocanet_anim.eval.lifter_up --config configs/lifter_clip.toml \\
        --lifter mocanet_anim/data/lifter_exact.safetensors -o lifter_exact_up.safetensors
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from mocanet_anim.errors import InputError

PathLike = str | os.PathLike[str]

#: The random stream of the fitting windows (the lifter's training used stream 5).
STREAM = 11


def window_samples(lifter, clips, train_cfg, batches: int, batch_size: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Features ``(n, channels)`` (averaged over each window) and true camera-frame up vectors ``(n, 3)``
    of ``batches`` batches of ``train_cfg``'s windows of the mocap ``clips``."""
    from mocanet_anim.train.data import BatchSource

    source = BatchSource(clips, train_cfg, seed)
    feats, ups = [], []
    for step in range(batches):
        b = source.batch(step, batch_size, stream=STREAM)
        if len(b["R_view"]) == 0:
            continue
        _, f = lifter.lift_features(b["x2d"][: len(b["R_view"])])
        feats.append(f)
        ups.append(b["R_view"][:, :, 1].astype(np.float64))  # the view maps Y up to the camera frame
    if not feats:
        raise InputError("the config's data gave no mocap window; the up head needs mocap (3D) clips")
    return np.concatenate(feats), np.concatenate(ups)


def fit_up_head(features: np.ndarray, ups: np.ndarray, ridge: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """Ridge regression of ``ups`` on standardised ``features``, folded into ``(weight (3, C), bias (3,))``."""
    mu = features.mean(axis=0)
    sd = features.std(axis=0) + 1e-6
    X = np.concatenate(((features - mu) / sd, np.ones((len(features), 1))), axis=1)
    reg = ridge * np.eye(X.shape[1])
    reg[-1, -1] = 0.0  # the intercept is not shrunk
    W = np.linalg.solve(X.T @ X + reg, X.T @ ups)  # (C + 1, 3)
    weight = (W[:-1] / sd[:, None]).T
    bias = W[-1] - (mu / sd) @ W[:-1]
    return weight, bias


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angles (degrees) between the rows of ``a`` and ``b``."""
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.degrees(np.arccos(np.clip((a * b).sum(axis=-1), -1.0, 1.0)))


def write_with_up(src: PathLike, out: PathLike, weight: np.ndarray, bias: np.ndarray, info: dict) -> Path:
    """A copy of the lifter file ``src`` with the up head's tensors and ``up_head`` metadata (atomic)."""
    from safetensors import safe_open
    from safetensors.numpy import save

    from mocanet_anim._fsutil import write_bytes_atomic

    with safe_open(str(src), framework="np") as fh:
        meta = dict(fh.metadata() or {})
        tensors = {k: fh.get_tensor(k) for k in fh.keys() if not k.startswith("up.")}
    tensors["up.weight"] = np.ascontiguousarray(weight, dtype=np.float32)  # (a transposed view otherwise)
    tensors["up.bias"] = np.ascontiguousarray(bias, dtype=np.float32)
    meta["up_head"] = json.dumps(info)
    return write_bytes_atomic(Path(out), save(tensors, metadata=meta))


def main(argv: list[str] | None = None) -> int:
    """Fit the up head of a lifter file on a training config's windows and write the lifter with it."""
    import argparse

    from mocanet_anim.eval.lifter import training_clips
    from mocanet_anim.model.lifter import NumpyLifter
    from mocanet_anim.train.config import load_config

    ap = argparse.ArgumentParser(prog="python -m mocanet_anim.eval.lifter_up", description=main.__doc__)
    ap.add_argument("--config", required=True, help="the training config the lifter was trained with")
    ap.add_argument("--lifter", required=True, help="the lifter file (.safetensors)")
    ap.add_argument("-o", "--out", required=True, help="the lifter file with the up head (not the input)")
    ap.add_argument("--batches", type=int, default=200, help="training batches of windows to fit on")
    ap.add_argument("--ridge", type=float, default=10.0, help="ridge penalty on the standardised features")
    ap.add_argument("--seed", type=int, default=7, help="seed of the fitting windows")
    args = ap.parse_args(argv)
    if Path(args.out).resolve() == Path(args.lifter).resolve():
        raise SystemExit("error: -o must not be the input lifter file; write a new file and move it")
    tcfg = load_config(args.config)
    lifter = NumpyLifter(args.lifter)
    feats, ups = window_samples(lifter, training_clips(tcfg), tcfg, args.batches, tcfg.batch_size, args.seed)
    weight, bias = fit_up_head(feats, ups, args.ridge)
    err = angle_deg(feats @ weight.T + bias, ups)
    info = {
        "config": Path(args.config).name,
        "windows": int(len(feats)),
        "batches": args.batches,
        "seed": args.seed,
        "stream": STREAM,
        "ridge": args.ridge,
        "train_angle_deg_mean": round(float(err.mean()), 3),
        "method": "last-block features averaged over the window, standardised; ridge regression onto the true up",
    }
    write_with_up(args.lifter, args.out, weight, bias, info)
    print(f"up head: {len(feats)} windows, mean angle {err.mean():.2f} deg on them; wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
