"""Training: the loop, EMA, checkpoints (safetensors + JSON) and resume."""

from manidp.train.trainer import TrainConfig, train

__all__ = ["TrainConfig", "train"]
