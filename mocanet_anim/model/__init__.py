"""MoCaNet: the 2D-to-3D canonicalization autoencoder (torch).

``net`` holds the networks, ``rotations`` the torch rotation conversions, ``space`` the
learning-space representation (root-relative joints + root velocity, z-scored) and ``infer``
model loading for ``export`` and inference on whole clips of any length (windowed).

``onnx`` is the same model without torch: its ONNX export (made at packaging time,
``python -m mocanet_anim.model.onnx MODEL.safetensors``) run by onnxruntime, which is what
``export``, ``extract``, ``retarget`` and ``canonicalize`` use
(:func:`~mocanet_anim.model.infer.load_export_model`).

The names below are loaded on first use (PEP 562), so ``import mocanet_anim.model.infer`` does not
import torch; ``from mocanet_anim.model import MoCaNet`` does.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from mocanet_anim.model.net import Discriminator, MoCaNet, ModelConfig, check_length, load_model, save_model
    from mocanet_anim.model.rotations import (
        matrix_to_quaternion,
        matrix_to_rotation_6d,
        quaternion_to_matrix,
        rotation_6d_to_matrix,
    )

_HOME = {
    "Discriminator": "net",
    "ModelConfig": "net",
    "MoCaNet": "net",
    "check_length": "net",
    "load_model": "net",
    "save_model": "net",
    "matrix_to_quaternion": "rotations",
    "matrix_to_rotation_6d": "rotations",
    "quaternion_to_matrix": "rotations",
    "rotation_6d_to_matrix": "rotations",
}

__all__ = [
    "Discriminator",
    "ModelConfig",
    "MoCaNet",
    "check_length",
    "load_model",
    "save_model",
    "matrix_to_quaternion",
    "matrix_to_rotation_6d",
    "quaternion_to_matrix",
    "rotation_6d_to_matrix",
]


def __getattr__(name: str) -> Any:
    home = _HOME.get(name)
    if home is None:
        raise AttributeError(f"module 'mocanet_anim.model' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"mocanet_anim.model.{home}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_HOME))
