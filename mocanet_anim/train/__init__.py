"""MoCaNet training: configuration, data, losses, the training loop, checkpoints, evaluation.

Entry points: :func:`mocanet_anim.train.loop.train` and the ``mocanet-anim train`` command
(:mod:`mocanet_anim.cli.train`).
"""

from mocanet_anim.train.config import TrainConfig, load_config

__all__ = ["TrainConfig", "load_config"]
