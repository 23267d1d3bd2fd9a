"""The wiring of one training run, shared by ``r4dyn train`` and the studies: the run's config (a preset's or a
checkpoint's, with overrides), its training dataset checked against that config, and its periodic validator.

Errors are one-line ``ValueError`` (``UserError`` for data that is not there); the caller prints them.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from torch.utils.data import Dataset

from r4dyn.data import KittiDepth, NuScenesDepth
from r4dyn.train.config import PRESETS, RESUME_FIELDS, TrainConfig, canonical_key, load_preset, note_overrides
from r4dyn.train.loop import check_dataset
from r4dyn.train.validate import Validator
from simradar.errors import UserError

__all__ = ["run_config", "run_validator", "training_data"]


def run_config(preset: str | Path | None = None, checkpoint_config: Mapping[str, Any] | None = None,
               changes: Mapping[str, Any] | None = None) -> TrainConfig:
    """The config of a run: ``preset``'s (default ``baseline``) or, resuming, ``checkpoint_config`` (a stored config,
    flat or tree; ``preset`` must then name its preset or be None), with ``changes`` (dotted or flat keys) applied
    and ``notes["overrides"]`` listing what differs from the preset. A resumed run may change only
    :data:`r4dyn.train.config.RESUME_FIELDS` (how long and how it logs). ValueError (one line) otherwise."""
    changes = {canonical_key(k): v for k, v in (changes or {}).items()}
    if checkpoint_config is not None:
        cfg = TrainConfig.from_dict(dict(checkpoint_config))
        if preset is not None and str(preset) != cfg.preset:
            raise ValueError(f"--preset {preset} does not match the checkpoint's preset {cfg.preset}")
        stored = cfg.flat()
        fixed = sorted(k for k in changes if k not in RESUME_FIELDS and changes[k] != stored.get(k))
        if fixed:
            raise ValueError(f"--resume continues the checkpoint's run: {', '.join(fixed)} cannot change (the "
                             f"networks and the data were built for the stored values); start a new run, or fork "
                             f"with --fork-from")
    else:
        cfg = load_preset(preset or "baseline")
    cfg = cfg.replace(changes)
    if preset is not None or checkpoint_config is None:  # a file preset's base chain is read again from the file
        return note_overrides(cfg, load_preset(preset or "baseline"))
    return note_overrides(cfg, load_preset(cfg.preset)) if cfg.preset in PRESETS else cfg


def training_data(kind: str, root: str | Path, version: str | None, cfg: TrainConfig, split: str = "train",
                  nusc=None) -> Dataset:
    """The training items of ``cfg`` (its ``data`` section) under ``root``: ``kind`` ``nuscenes`` (table set
    ``version``, ``split``; ``nusc`` reuses loaded tables) or ``kitti`` (KITTI raw, no radar or LiDAR supervision).
    UserError when there is no item; ValueError when the config cannot train on it."""
    cfg.check_runnable()
    if kind == "kitti":
        if cfg.data.radar_supervision or cfg.data.lidar_supervision:
            raise UserError("KITTI has no radar or LiDAR supervision: those presets need nuscenes data")
        dataset = KittiDepth(root, cfg.data)
    elif kind == "nuscenes":
        dataset = NuScenesDepth(root, version, split=split, spec=cfg.data, nusc=nusc)
    else:
        raise ValueError(f"unknown data kind {kind!r} (nuscenes or kitti)")
    if len(dataset) == 0:
        raise UserError(f"no training items in {root} ({version or kind}, split {split}: {dataset.summary()})")
    check_dataset(dataset, cfg)
    return dataset


def run_validator(kind: str, root: str | Path, version: str | None, cfg: TrainConfig, split: str = "val",
                  nusc=None) -> tuple[Validator | None, str]:
    """``(validator, what it does)`` of a run with ``cfg.run.val_every > 0``: ``cfg.run.val_samples`` key frames of
    ``split`` against LiDAR; ``(None, why not)`` without validation, KITTI data or a split without LiDAR."""
    if cfg.run.val_every <= 0:
        return None, "no validation"
    if kind != "nuscenes":
        return None, "--val-every needs nuscenes data (LiDAR ground truth); no validation"
    val = Validator.from_nuscenes(root, version, cfg, nusc=nusc, split=split)
    if val is None:
        return None, f"split {split} has no key frame with LiDAR: no validation"
    return val, f"validation every {cfg.run.val_every} steps on {len(val)} {split} key frames"
