"""Training checkpoints: models, optimizer, scheduler, counters, RNG states and the config in one file.

Layout under a run directory: ``checkpoints/step_XXXXXXX.ckpt`` (7-digit global step) and ``checkpoints/last.ckpt``
(a copy of the newest). Files are written to a temporary name first and renamed, so a crash never leaves a
truncated checkpoint behind. They hold numpy RNG state, so they are loaded with ``weights_only=False``: load only
checkpoints you wrote yourself.
"""

from __future__ import annotations

import os
import random
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch

__all__ = ["capture_rng_state", "checkpoint_path", "load_checkpoint", "restore_rng_state", "save_checkpoint"]

CHECKPOINT_DIR = "checkpoints"
LAST = "last.ckpt"


def checkpoint_path(out_dir: str | Path, step: int) -> Path:
    return Path(out_dir) / CHECKPOINT_DIR / f"step_{step:07d}.ckpt"


def capture_rng_state() -> dict[str, Any]:
    # the legacy global numpy RNG is saved on purpose: third-party code may draw from it
    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}  # noqa: NPY002


def restore_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])  # noqa: NPY002 (the legacy global state is what we save)
    random.setstate(state["python"])


def save_checkpoint(out_dir: str | Path, state: dict[str, Any]) -> Path:
    """Write ``state`` (must contain ``step``) as ``step_XXXXXXX.ckpt`` and refresh ``last.ckpt``; returns the path."""
    path = checkpoint_path(out_dir, int(state["step"]))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)
    last_tmp = path.parent / (LAST + ".tmp")
    shutil.copyfile(path, last_tmp)
    os.replace(last_tmp, path.parent / LAST)
    return path


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Load a checkpoint written by :func:`save_checkpoint` (a run directory means its ``last.ckpt``)."""
    p = Path(path)
    if p.is_dir():
        p = p / CHECKPOINT_DIR / LAST if (p / CHECKPOINT_DIR).is_dir() else p / LAST
    if not p.is_file():
        raise FileNotFoundError(f"no checkpoint at {p}")
    return torch.load(p, map_location="cpu", weights_only=False)
