"""Training configuration: one typed dataclass, read from TOML and ``key=value`` overrides.

An unknown key or a value of the wrong type is a :class:`~mocanet_anim.errors.ConfigError` with a
one-line message. The model architecture lives in a ``[model]`` table (fields of
:class:`~mocanet_anim.model.net.ModelConfig`); overrides address it as ``model.<field>``.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from mocanet_anim.errors import ConfigError
from mocanet_anim.model.net import ModelConfig

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


@dataclass
class TrainConfig:
    """Everything one training run needs; the defaults follow the paper and the official code."""

    # ---- data
    data: list[str] = field(default_factory=lambda: ["../shared/data/mocap"])  # BVH folders (searched recursively)
    pose_tracks: list[str] = field(default_factory=list)  # folders of pose-track .npz files (own videos)
    split: str = "auto"  # "auto" (by subject/performer and take, written to the run), "builtin" or a split .json
    val_fraction: float = 0.1  # share of frames per corpus held out for validation (whole groups)
    test_fraction: float = 0.1  # share of frames per corpus held out for testing (whole groups)
    fps: float = 30.0  # every sequence is resampled to this rate
    seq_len: int = 64  # window length T (a multiple of 8)
    # ---- augmentation and views
    aug_scale: list[float] = field(default_factory=lambda: [0.8, 1.2])  # whole-body scale range
    mirror_prob: float = 0.5  # probability of a left/right mirror
    pitch_deg: float = 20.0  # camera pitch ~ U(-pitch, pitch); yaw is uniform over the full circle
    roll_deg: float = 5.0  # camera roll ~ U(-roll, roll)
    limb_scale: list[float] = field(default_factory=lambda: [0.5, 2.0])  # global and 8 group factors ~ U(range)
    stats_windows: int = 4096  # random windows used for the learning-space statistics
    # ---- inputs that look like video (mocap samples only; all off = the paper's orthographic 2D)
    persp_prob: float = 0.0  # share of windows projected through a pinhole camera instead of orthographically
    persp_dist: list[float] = field(
        default_factory=lambda: [2.5, 8.0]
    )  # camera distance to the body, metres ~ U(range)
    persp_offset: float = 0.5  # camera centre off the hips (x, y), metres ~ U(+-offset): camera height, framing
    noise_std: float = 0.0  # 2D detector noise: per window std ~ U(0, noise_std) metres, per joint and frame
    gap_prob: float = 0.0  # per window: probability of missed detections (1-3 spans of 2-12 frames, joint or whole
    #                        frame) filled by linear interpolation, as the pose cleaner fills them
    swap_prob: float = (
        0.0  # per window: probability of a left/right swap (arms, legs or both) over 1-swap_frames frames
    )
    swap_frames: int = 8  # longest swap, frames
    drift_std: float = 0.0  # slowly varying detector error: per window std ~ U(0, drift_std) metres, per joint
    drift_frames: float = 2.0  # ... white noise smoothed by a Gaussian of this many frames (time correlation)
    corrupt_prob: float = 1.0  # share of the mocap windows that get the detector errors above (the rest stay clean)
    speed: list[float] = field(default_factory=lambda: [1.0, 1.0])  # playback speed factor ~ U(range) (log-uniform)
    sample_by: str = (
        "window"  # "window": every window start equally likely; "clip": every clip (short takes count as much)
    )
    # real detector 2D paired with true 3D (the lifter's fine-tune only; mocanet_anim.eval.detector_tracks)
    detector_tracks: list[str] = field(default_factory=list)  # folders of rendered-and-posed training pairs
    detector_share: float = 0.0  # share of each lifter batch drawn from detector_tracks (the rest as above)
    # ---- losses (paper weights; rec_aux: the official code's extra reconstructions of x_s and x_r)
    K: int = 3  # random smooth rotations per sample
    rot_knots: int = 4  # knots of each rotation trajectory (linear interpolation between them)
    rot_spread_deg: float = 45.0  # knot yaw = base yaw (uniform) + U(-spread, spread)
    w_rec: float = 15.0
    w_rec_aux: float = 15.0
    w_adv: float = 2.0
    w_trip: float = 10.0
    w_vc_X: float = 5.0
    w_vc_m: float = 2.0
    w_vc_s: float = 2.0
    w_sc_X: float = 5.0
    w_sc_m: float = 2.0
    w_sc_v: float = 2.0
    w_hand: float = 0.0  # handedness prior (not in the paper; docs/method.md): 0 = off
    hand_margin: float = 0.1  # the prior is zero once handedness >= this
    w_limb: float = 0.0  # limb-length constancy over time (official stable_w, off there): 0 = off
    w_knee: float = 0.0  # knee-bend prior (not in the paper; docs/method.md): 0 = off
    knee_margin: float = 0.05  # the prior is zero once knee_bend >= this
    w_elbow: float = 0.0  # elbow-bend prior (not in the paper; docs/method.md): 0 = off
    elbow_margin: float = -0.2  # the prior is zero once an elbow's bend cosine to the arm's front >= this
    # supervised 3D for samples whose 3D is known (mocap; not in the paper, docs/method.md §4b): 0 = off
    w_sup3d: float = 0.0  # L1 of r(X, g(v)) against the true camera-frame 3D (learning space)
    w_sup_cano: float = 0.0  # L1 of X = G(m, s) against the true 3D in the canonical view (body facing +Z)
    w_sup_view: float = 0.0  # L1 of g(v) against the true view rotation
    triplet_margin: float = 0.2
    triplet_keep: float = 0.5  # share of the hardest triplet terms kept per sample
    use_adv: bool = True  # ablation switch: adversarial loss
    use_vc: bool = True  # ablation switch: view canonicalization
    use_sc: bool = True  # ablation switch: structure canonicalization
    # ---- optimisation
    batch_size: int = 64  # global batch (split across data-parallel processes)
    max_steps: int = 30000
    lr: float = 1e-4
    betas: list[float] = field(default_factory=lambda: [0.5, 0.999])
    weight_decay: float = 1e-4  # L2 inside Adam, as the official code
    lr_step: int = 10000  # lr *= lr_gamma every lr_step steps
    lr_gamma: float = 0.5
    seed: int = 123
    init_model: str = (
        ""  # fine-tune: start from this model file's weights and statistics ("builtin" = the shipped model)
    )
    num_threads: int = 0  # torch CPU threads (0: torch's default)
    # ---- logging, validation, checkpoints
    log_every: int = 20  # CSV row every N steps
    val_every: int = 500  # validation losses + retarget MPJPE every N steps
    val_batches: int = 2  # validation loss batches
    val_pairs: int = 128  # retarget pairs for the validation MPJPE
    ckpt_every: int = 250  # checkpoint every N steps
    keep_checkpoints: int = 2  # older checkpoints are deleted
    progress: bool = True  # progress bar on stderr
    model: ModelConfig = field(default_factory=ModelConfig)


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _coerce(key: str, value: Any, default: Any, where: str) -> Any:
    """Check ``value`` against the type of ``default``; ints are accepted for floats."""
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: '{key}' must be true or false, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: '{key}' must be an integer, got {value!r}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"{where}: '{key}' must be a number, got {value!r}")
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(f"{where}: '{key}' must be a string, got {value!r}")
        return value
    if isinstance(default, list):
        if not isinstance(value, list):
            raise ConfigError(f"{where}: '{key}' must be a list, got {value!r}")
        if default:
            proto = default[0]
            return [_coerce(f"{key}[{i}]", v, proto, where) for i, v in enumerate(value)]
        return [_coerce(f"{key}[{i}]", v, "", where) for i, v in enumerate(value)]
    raise ConfigError(f"{where}: '{key}' cannot be set")  # pragma: no cover


def _apply(obj: Any, table: dict[str, Any], where: str, prefix: str = "") -> None:
    known = {f.name: f for f in fields(obj)}
    for key, value in table.items():
        name = prefix + key
        if key not in known:
            raise ConfigError(f"{where}: unknown config key '{name}' (known: {', '.join(sorted(known))})")
        current = getattr(obj, key)
        if dataclasses.is_dataclass(current):
            if not isinstance(value, dict):
                raise ConfigError(f"{where}: '{name}' must be a table")
            _apply(current, value, where, prefix=name + ".")
        else:
            setattr(obj, key, _coerce(name, value, current, where))


def _parse_value(text: str) -> Any:
    """A ``--set`` value: TOML syntax (``3``, ``1e-4``, ``true``, ``[1, 2]``, ``"x"``), else a bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def load_config(path: str | Path | None = None, overrides: list[str] | tuple[str, ...] = ()) -> TrainConfig:
    """Build a :class:`TrainConfig` from an optional TOML file and ``key=value`` overrides.

    Raises:
        ConfigError: the file cannot be read, or a key is unknown or has the wrong type.
    """
    cfg = TrainConfig()
    if path is not None:
        path = Path(path)
        try:
            table = tomllib.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ConfigError(f"config file '{path}' not found") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"config file '{path}' cannot be read ({exc})") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"config file '{path}' is not valid TOML ({exc})") from None
        _apply(cfg, table, str(path))
    apply_overrides(cfg, overrides)
    validate(cfg)
    return cfg


def apply_overrides(cfg: TrainConfig, overrides: list[str] | tuple[str, ...]) -> None:
    """Apply ``key=value`` (or ``model.key=value``) overrides in place."""
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"--set '{item}': expected key=value")
        key, text = item.split("=", 1)
        key = key.strip()
        table: dict[str, Any] = {}
        node = table
        parts = key.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = _parse_value(text.strip())
        _apply(cfg, table, "--set")


def validate(cfg: TrainConfig) -> None:
    """Range checks that types alone cannot express."""

    def bad(msg: str) -> None:
        raise ConfigError(f"config: {msg}")

    if cfg.seq_len <= 0 or cfg.seq_len % 8:
        bad(f"seq_len must be a positive multiple of 8, got {cfg.seq_len}")
    for key in (
        "batch_size",
        "max_steps",
        "K",
        "log_every",
        "val_every",
        "ckpt_every",
        "keep_checkpoints",
        "lr_step",
        "rot_knots",
        "swap_frames",
    ):
        if getattr(cfg, key) < (2 if key == "rot_knots" else 1):
            bad(f"{key} must be at least {2 if key == 'rot_knots' else 1}, got {getattr(cfg, key)}")
    for key in ("persp_prob", "gap_prob", "swap_prob", "corrupt_prob", "detector_share"):
        if not 0.0 <= getattr(cfg, key) <= 1.0:
            bad(f"{key} must be in [0, 1], got {getattr(cfg, key)}")
    if cfg.noise_std < 0 or cfg.persp_offset < 0 or cfg.drift_std < 0 or cfg.drift_frames <= 0:
        bad("noise_std, drift_std and persp_offset must be >= 0, drift_frames > 0")
    for key in ("aug_scale", "limb_scale", "betas", "persp_dist", "speed"):
        val = getattr(cfg, key)
        if len(val) != 2 or (key != "betas" and not 0 < val[0] <= val[1]):
            bad(f"{key} must be two numbers [low, high] with 0 < low <= high, got {val}")
    if cfg.fps <= 0 or cfg.lr <= 0:
        bad("fps and lr must be positive")
    if not 0 <= cfg.val_fraction + cfg.test_fraction < 1:
        bad("val_fraction + test_fraction must be in [0, 1)")
    if cfg.num_threads < 0:
        bad(f"num_threads must be >= 0, got {cfg.num_threads}")
    if cfg.detector_share > 0 and not cfg.detector_tracks:
        bad("detector_share > 0 needs detector_tracks (folders of mocanet_anim.eval.detector_tracks pairs)")
    if cfg.sample_by not in ("window", "clip"):
        bad(f"sample_by must be 'window' or 'clip', got {cfg.sample_by!r}")


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")


def config_to_toml(cfg: TrainConfig) -> str:
    """The resolved configuration as TOML text (loadable by :func:`load_config`)."""
    lines, model_lines = [], ["", "[model]"]
    for f in fields(cfg):
        v = getattr(cfg, f.name)
        if dataclasses.is_dataclass(v):
            for g in fields(v):
                model_lines.append(f"{g.name} = {_toml_value(getattr(v, g.name))}")
        else:
            lines.append(f"{f.name} = {_toml_value(v)}")
    return "\n".join(lines + model_lines) + "\n"
