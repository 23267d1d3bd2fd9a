"""Training stack: configuration presets, the step model, the training loop, validation and checkpoints."""

from r4dyn.train.checkpoint import load_checkpoint, save_checkpoint
from r4dyn.train.config import PRESETS, TrainConfig, load_preset
from r4dyn.train.loop import build_models, train
from r4dyn.train.model import R4DynModel, StepOutput, train_step

__all__ = ["PRESETS", "R4DynModel", "StepOutput", "TrainConfig", "build_models", "load_checkpoint", "load_preset",
           "save_checkpoint", "train", "train_step"]
