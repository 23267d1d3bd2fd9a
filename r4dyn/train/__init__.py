"""Training stack: configuration presets, the training loop and checkpoints."""

from r4dyn.train.checkpoint import load_checkpoint, save_checkpoint
from r4dyn.train.config import PRESETS, TrainConfig, load_preset
from r4dyn.train.loop import build_models, train, train_step

__all__ = ["PRESETS", "TrainConfig", "build_models", "load_checkpoint", "load_preset", "save_checkpoint", "train",
           "train_step"]
