"""MoCaNet: the 2D-to-3D canonicalization autoencoder (torch).

``net`` holds the networks, ``rotations`` the torch rotation conversions, ``space`` the
learning-space representation (root-relative joints + root velocity, z-scored) and ``infer``
retargeting of whole sequences of any length.
"""

from mocanet_anim.model.net import (
    Discriminator,
    ModelConfig,
    MoCaNet,
    check_length,
    load_model,
    save_model,
)
from mocanet_anim.model.rotations import (
    matrix_to_quaternion,
    matrix_to_rotation_6d,
    quaternion_to_matrix,
    rotation_6d_to_matrix,
)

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
