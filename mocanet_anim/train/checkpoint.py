"""Atomic, resumable training checkpoints.

A run folder holds ``checkpoints/step_<N>.safetensors`` (autoencoder ``ae.*`` and discriminator
``disc.*`` weights and buffers), ``checkpoints/step_<N>.state.pt`` (optimizer states and loop state,
plain tensors and numbers: loadable with ``torch.load(weights_only=True)``; it records the SHA-256 of
its weights file) and ``checkpoints/latest.json`` naming the newest complete pair. Each file is
written to a temporary file and renamed into place, and ``latest.json`` is renamed last, so a kill at
any moment leaves the previous checkpoint usable. ``model.safetensors`` beside them is the newest
autoencoder alone, for inference (:func:`mocanet_anim.model.load_model`).
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import torch

from mocanet_anim._fsutil import atomic_path, file_sha256, write_text_atomic
from mocanet_anim.errors import ModelError

CKPT_DIR = "checkpoints"


def save_checkpoint(
    run_dir: Path, step: int, model: torch.nn.Module, disc: torch.nn.Module | None, state: dict[str, Any], keep: int = 2
) -> Path:
    """Write the checkpoint of ``step`` (weights, then state, then ``latest.json``) and prune old ones."""
    from safetensors.torch import save_file

    folder = Path(run_dir) / CKPT_DIR
    folder.mkdir(parents=True, exist_ok=True)
    name = f"step_{step:08d}"
    weights = folder / f"{name}.safetensors"
    tensors = {f"ae.{k}": v.detach().contiguous().clone() for k, v in model.state_dict().items()}
    if disc is not None:
        tensors.update({f"disc.{k}": v.detach().contiguous().clone() for k, v in disc.state_dict().items()})
    with atomic_path(weights, suffix=".safetensors") as tmp:
        save_file(tensors, str(tmp), metadata={"step": str(step)})
    state = dict(state, step=step, weights_sha256=file_sha256(weights))
    buf = io.BytesIO()
    torch.save(state, buf)
    with atomic_path(folder / f"{name}.state.pt", suffix=".pt") as tmp:
        tmp.write_bytes(buf.getvalue())
    write_text_atomic(folder / "latest.json", json.dumps({"step": step, "name": name}) + "\n")
    # prune: keep the newest `keep` complete checkpoints
    names = sorted({p.name.split(".")[0] for p in folder.glob("step_*.state.pt")})
    for old in names[:-keep]:
        for p in folder.glob(f"{old}.*"):
            p.unlink(missing_ok=True)
    return weights


def latest_step(run_dir: Path) -> int | None:
    """Step of the newest checkpoint of a run, or ``None``."""
    try:
        return int(json.loads((Path(run_dir) / CKPT_DIR / "latest.json").read_text())["step"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def load_checkpoint(run_dir: Path, model: torch.nn.Module, disc: torch.nn.Module | None) -> dict[str, Any]:
    """Load the newest checkpoint of ``run_dir`` into ``model``/``disc``; return its state dict.

    Raises:
        ModelError: no checkpoint, or a missing, truncated or inconsistent file (nothing is changed
            on disk).
    """
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    folder = Path(run_dir) / CKPT_DIR
    latest = folder / "latest.json"
    if not latest.is_file():
        raise ModelError(f"no checkpoint to resume in '{run_dir}' ({latest} missing); start a new run with -o")
    hint = "nothing was changed; restore the file or start a new run with -o"
    try:
        info = json.loads(latest.read_text(encoding="utf-8"))
        name = str(info["name"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ModelError(f"checkpoint index '{latest}' is corrupt ({type(exc).__name__}); {hint}") from None
    weights, state_path = folder / f"{name}.safetensors", folder / f"{name}.state.pt"
    try:
        state = torch.load(state_path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise ModelError(f"checkpoint state '{state_path}' is missing; {hint}") from None
    except Exception as exc:  # noqa: BLE001 - any unpickling failure means a corrupt file
        raise ModelError(f"checkpoint state '{state_path}' is corrupt ({type(exc).__name__}); {hint}") from None
    if not weights.is_file():
        raise ModelError(f"checkpoint weights '{weights}' are missing; {hint}")
    if not isinstance(state, dict) or state.get("weights_sha256") != file_sha256(weights):
        raise ModelError(f"checkpoint weights '{weights}' are corrupt (checksum mismatch); {hint}")
    try:
        tensors = load_file(str(weights))
        model.load_state_dict({k[3:]: v for k, v in tensors.items() if k.startswith("ae.")})
        if disc is not None:
            disc.load_state_dict({k[5:]: v for k, v in tensors.items() if k.startswith("disc.")})
    except (SafetensorError, RuntimeError, OSError) as exc:
        raise ModelError(f"checkpoint weights '{weights}' do not load ({str(exc).splitlines()[0]}); {hint}") from None
    return state
