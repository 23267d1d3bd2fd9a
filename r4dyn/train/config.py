"""Training configuration: a tree of frozen sections with a YAML round trip, the paper presets and its ablation rows.

``TrainConfig`` holds ``preset``, ``seed``, ``notes`` and the sections ``data`` (the
:class:`r4dyn.data.spec.DataSpec` the dataset is built with), ``optim``, ``schedule``, ``loss`` (with ``loss.radar``
for ``L_r``), ``model``, ``eval`` and ``run``. A key is addressed by its dotted path (``--set loss.radar.weight=0.02``);
the flat names of configs written before 2026-12-24 (``radar_loss_weight``) are read through :data:`LEGACY_KEYS`.
Which fields a fork or a resumed run may change is field metadata (:mod:`r4dyn.settings`), not a list.

Paper section 4.1: Adam (0.9, 0.999), batch 16, 40 epochs, lr 2e-4 halved every 10 epochs, 576x320 input,
neighbours t-1 / t+1, loss weights lambda_1 = 1e-3, lambda_2 = 0.02, lambda_3 = 0.2; radar supervision from
epoch 30 with lr 1e-5 halved after 8 epochs.

Radar (wired in :func:`r4dyn.train.loop.train`):

* ``data.radar_supervision``: weak radar loss ``L_r`` (weight ``loss.radar.weight``, paper lambda_3 = 0.2) from epoch
  ``schedule.radar_start_epoch`` (paper 30; 0 in tests) on; from then the lr is ``optim.radar_lr`` (1e-5) multiplied
  by ``schedule.lr_gamma`` every ``schedule.radar_lr_step_epochs`` (8) epochs. The dataset produces the association
  maps from the first epoch on.
* ``data.radar_input``: :class:`r4dyn.models.RadarDepthNet` (r4dyn-li) fed the sample's ``radar_image`` (sparse
  radar depth of 4 sweeps t-3..t0, metres, 0 = no radar point).

Ablations (paper tables 2-4; defaults are the full method): ``data.supervision_mode`` (table 2, L2-L6, the registry
:data:`r4dyn.radar.MODES`), ``data.box_source: detector`` + ``data.boxes_file`` (L7: detector boxes JSON instead of
the projected annotation boxes, layout in :func:`r4dyn.radar.parse_boxes_file`; the ``l7`` preset names no file:
pass one with ``--set data.boxes_file=PATH``), ``data.input_sweeps`` / ``input_doppler`` / ``input_minpool`` (table 3,
I2-I6), ``data.radar_supervision_channel`` / ``radar_input_channel`` (``RADAR_FRONT``, or ``RADAR_FRONT_SIM`` of a
``simradar nuscenes`` derived table set; ``r4dyn train --radar-channel`` sets both), ``data.radar_percentage``
(table 4, seeded by ``seed``; 0 = no radar), ``data.lidar_supervision`` (the paper's Lin et al. row: the L1 to the
projected LiDAR of key frames only, :func:`r4dyn.losses.lidar_l1_loss`; needs ``data.use_sweeps: false``).

Readings the paper leaves open (defaults: this implementation's first choice; the synthetic study reports both):
``loss.radar.normalisation`` (``supervised``: ``L_r`` is the mean over the supervised pixels W, as the text's "each of
the N image pixels p where W is positive" reads; ``image``: over every pixel, as the equation's sum over I reads),
``loss.radar.scales`` (``all`` decoder scales like ``L_p``, or the ``full``-resolution one only),
``loss.radar.penalty`` (``l1``, the paper's metric error, or ``log_l1``, the error of log depths) and
``optim.radar_reset`` (a fresh Adam at the
radar start instead of the moments of the earlier epochs).

Initialisation (``model``; :mod:`r4dyn.models.init`; defaults = Monodepth2's, the paper's setting): ``init_depth_m``
(the decoder's disparity biases start every scale near this depth, metres), ``init_forward_m`` (the pose head's
translation bias starts as this forward motion, metres per frame along the optical axis), ``init_from:
monodepth2:DIR`` (depth and pose networks from a Monodepth2 model folder, :mod:`r4dyn.models.monodepth2`; a radar
branch keeps its random start), ``pretrained: imagenet`` (torchvision's ImageNet ResNet-18 through ``torch.hub``, one
clear line when offline) or ``pretrained_path`` (a local copy). The paper's numbers assume ImageNet weights.
``model.min_depth`` / ``max_depth``: the disparity decoding range (metres).

Schedule: :func:`paper_schedule` gives the paper's epochs, lr steps and radar start in proportion to a shorter run
(radar from 75 %, lr halved at every 25 %); the radar lr stays the paper's 1e-5.

Evaluation and validation: ``eval.median_scaling`` (per-image median scaling, the paper's M*; true for monodepth2,
read by ``r4dyn eval --median-scaling auto``); ``run.val_every`` / ``run.val_samples`` (periodic validation,
:mod:`r4dyn.train.validate`; 0 = off).

Trainer (``run``, see :mod:`r4dyn.train.loop`): ``amp`` (autocast on CUDA with ``amp_dtype`` ``bf16`` or ``fp16``,
the latter with a GradScaler; a no-op with a warning on the CPU), ``tensorboard`` / ``log_every`` / ``image_every``
(TensorBoard scalars and images under ``<run>/tensorboard``), ``num_workers``, ``checkpoint_every``, ``keep_last``.
"""

from __future__ import annotations

import copy
import dataclasses
import importlib.resources
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from r4dyn.data.spec import DataSpec
from r4dyn.settings import FORK, RESUME, build, changeable, check_section, flatten, merged, to_plain, updated

__all__ = ["LEGACY_KEYS", "PRESET_DIR", "PRESETS", "EvalConfig", "LossConfig", "ModelConfig", "OptimConfig",
           "RadarLossConfig", "RunConfig", "ScheduleConfig", "TrainConfig", "canonical_key", "load_preset",
           "note_overrides", "paper_schedule", "preset_names"]

#: The preset YAML files, package data of r4dyn (``r4dyn/presets/``); the presets are the files found there.
PRESET_DIR = importlib.resources.files("r4dyn") / "presets"
PRESETS = tuple(sorted(p.name.removesuffix(".yaml") for p in PRESET_DIR.iterdir() if p.name.endswith(".yaml")))
AMP_DTYPES = ("bf16", "fp16")
#: ``model.pretrained`` values: None (random init, or ``pretrained_path``) or the torchvision ImageNet weights.
PRETRAINED = (None, "imagenet")
RADAR_NORMALISATIONS = ("supervised", "image")
RADAR_SCALES = ("all", "full")
RADAR_PENALTIES = ("l1", "log_l1")


def _at_least(section, minimum: int, *names: str) -> None:
    for name in names:
        if getattr(section, name) < minimum:
            raise ValueError(f"{name} must be >= {minimum}, got {getattr(section, name)}")


def _one_of(section, name: str, choices: tuple) -> None:
    if getattr(section, name) not in choices:
        raise ValueError(f"{name} must be one of {', '.join(map(str, choices))}, got {getattr(section, name)!r}")


@dataclass(frozen=True)
class OptimConfig:
    """Adam (paper 4.1): ``lr`` 2e-4, ``betas`` (0.9, 0.999), ``batch_size`` 16 per process; ``radar_lr`` 1e-5 from
    the radar start, with a fresh Adam there when ``radar_reset``."""

    lr: float = 2e-4
    betas: tuple[float, float] = (0.9, 0.999)
    batch_size: int = 16
    radar_lr: float = field(default=1e-5, metadata=FORK)
    radar_reset: bool = field(default=False, metadata=FORK)

    def __post_init__(self) -> None:
        v = self.betas
        if not isinstance(v, list | tuple) or len(v) != 2 or not all(
                isinstance(x, int | float) and not isinstance(x, bool) for x in v):
            raise ValueError(f"betas must be two numbers, e.g. betas=[0.9,0.999], got {v!r}")
        object.__setattr__(self, "betas", tuple(float(b) for b in v))
        if not all(math.isfinite(b) and 0.0 <= b < 1.0 for b in self.betas):
            raise ValueError(f"betas must be two numbers in [0, 1) (Adam's moment decays), got {list(self.betas)}")
        check_section(self)
        _at_least(self, 1, "batch_size")
        if self.lr <= 0 or self.radar_lr <= 0:
            raise ValueError(f"lr and radar_lr must be positive, got {self.lr}, {self.radar_lr}")


@dataclass(frozen=True)
class ScheduleConfig:
    """Epochs and the per-epoch learning-rate schedule (:func:`r4dyn.train.loop.lr_factor`): the lr times ``lr_gamma``
    every ``lr_step_epochs``; from ``radar_start_epoch`` (with radar supervision) ``optim.radar_lr`` times
    ``lr_gamma`` every ``radar_lr_step_epochs``."""

    epochs: int = field(default=40, metadata=RESUME)
    lr_step_epochs: int = 10
    lr_gamma: float = 0.5
    radar_start_epoch: int = 30
    radar_lr_step_epochs: int = field(default=8, metadata=FORK)

    def __post_init__(self) -> None:
        check_section(self)
        _at_least(self, 1, "epochs", "lr_step_epochs", "radar_lr_step_epochs")
        _at_least(self, 0, "radar_start_epoch")
        if not 0.0 < self.lr_gamma <= 1.0:  # the lr is multiplied by it every lr_step_epochs: a decay
            raise ValueError(f"lr_gamma must be in (0, 1] (the lr decay factor of each step), got {self.lr_gamma}")


@dataclass(frozen=True)
class RadarLossConfig:
    """``L_r`` (paper Eq. radar_loss, :func:`r4dyn.losses.radar_loss`): ``weight`` lambda_3 (0.2), and the readings
    the paper leaves open (module docstring): ``normalisation``, ``scales``, ``penalty``. A fork may change all."""

    weight: float = field(default=0.2, metadata=FORK)
    normalisation: str = field(default="supervised", metadata=FORK)
    scales: str = field(default="all", metadata=FORK)
    penalty: str = field(default="l1", metadata=FORK)

    def __post_init__(self) -> None:
        check_section(self)
        if self.weight < 0:
            raise ValueError(f"weight must be >= 0 (a loss weight), got {self.weight}")
        _one_of(self, "normalisation", RADAR_NORMALISATIONS)
        _one_of(self, "scales", RADAR_SCALES)
        _one_of(self, "penalty", RADAR_PENALTIES)


@dataclass(frozen=True)
class LossConfig:
    """The self-supervised objective: ``smoothness_weight`` lambda_1 (1e-3, times 1/2^s per scale), ``velocity``
    (the weak velocity loss on) with ``velocity_weight`` lambda_2 (0.02), Monodepth2's ``automask``, and ``radar``."""

    smoothness_weight: float = 1e-3
    velocity: bool = True
    velocity_weight: float = 0.02
    automask: bool = True
    radar: RadarLossConfig = field(default_factory=RadarLossConfig)

    def __post_init__(self) -> None:
        check_section(self)
        for name in ("smoothness_weight", "velocity_weight"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0 (a loss weight), got {getattr(self, name)}")


@dataclass(frozen=True)
class ModelConfig:
    """The networks: the disparity decoding range ``min_depth`` / ``max_depth`` (metres) and the initialisation
    (module docstring; None = Monodepth2's random heads, the paper's setting)."""

    min_depth: float = 0.1
    max_depth: float = 100.0
    init_depth_m: float | None = None
    init_forward_m: float | None = None
    pretrained: str | None = None
    pretrained_path: str | None = None
    init_from: str | None = None

    def __post_init__(self) -> None:
        check_section(self)
        if not 0.0 < self.min_depth < self.max_depth:
            raise ValueError(f"need 0 < min_depth < max_depth, got {self.min_depth}, {self.max_depth}")
        if self.init_depth_m is not None and not self.min_depth < self.init_depth_m < self.max_depth:
            raise ValueError(f"init_depth_m must lie in (min_depth, max_depth) = ({self.min_depth}, "
                             f"{self.max_depth}) m, got {self.init_depth_m}")
        if self.init_forward_m is not None and not 0.0 <= self.init_forward_m < 1e3:
            raise ValueError(f"init_forward_m must be a translation in [0, 1000) m per frame, got "
                             f"{self.init_forward_m}")
        _one_of(self, "pretrained", PRETRAINED)
        if self.pretrained is not None and self.pretrained_path is not None:
            raise ValueError("set pretrained or pretrained_path, not both")
        if self.init_from is not None and not (self.init_from.startswith("monodepth2:")
                                               and len(self.init_from) > len("monodepth2:")):
            raise ValueError(f"init_from must be monodepth2:DIR (a Monodepth2 model folder), got {self.init_from!r}")


@dataclass(frozen=True)
class EvalConfig:
    """How the run's predictions are scored: ``median_scaling`` (per-image median scaling, the paper's M* rows)."""

    median_scaling: bool = False

    def __post_init__(self) -> None:
        check_section(self)


@dataclass(frozen=True)
class RunConfig:
    """The trainer: workers, checkpoints, logging, validation, mixed precision; none changes what is trained except
    ``amp``, so a resumed run may change the others."""

    num_workers: int = field(default=0, metadata=RESUME)
    checkpoint_every: int = field(default=1000, metadata=RESUME)
    #: also a checkpoint when this many minutes passed since the last (0: off): a run killed after the scheduler's
    #: grace period, or on a node failure, loses at most this much work
    checkpoint_minutes: float = field(default=30.0, metadata=RESUME)
    keep_last: int = field(default=3, metadata=RESUME)
    amp: bool = False
    amp_dtype: str = "bf16"
    tensorboard: bool = field(default=True, metadata=RESUME)
    val_every: int = field(default=0, metadata=RESUME)
    val_samples: int = field(default=16, metadata=RESUME)
    log_every: int = field(default=10, metadata=RESUME)
    image_every: int = field(default=200, metadata=RESUME)

    def __post_init__(self) -> None:
        check_section(self)
        _at_least(self, 1, "checkpoint_every", "log_every", "image_every", "val_samples")
        if self.keep_last < 0:
            raise ValueError(f"keep_last must be >= 0 (0 keeps every step checkpoint), got {self.keep_last}")
        if not self.checkpoint_minutes >= 0:
            raise ValueError(f"checkpoint_minutes must be >= 0 (0: off), got {self.checkpoint_minutes}")
        _at_least(self, 0, "num_workers", "val_every")
        _one_of(self, "amp_dtype", AMP_DTYPES)


@dataclass(frozen=True)
class TrainConfig:
    """All settings of one training run (stored as ``config.yaml`` and inside every checkpoint)."""

    preset: str = field(default="baseline", metadata=FORK)
    seed: int = 0
    data: DataSpec = field(default_factory=lambda: DataSpec(augment=True))
    optim: OptimConfig = field(default_factory=OptimConfig)
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    run: RunConfig = field(default_factory=RunConfig)
    notes: dict[str, str] = field(default_factory=dict, metadata=RESUME)

    def __post_init__(self) -> None:
        check_section(self)
        if self.seed < 0:  # numpy's SeedSequence takes only non-negative integers: refuse here, not mid-run
            raise ValueError(f"seed must be an integer >= 0, got {self.seed}")
        # the dataset's augmentation and radar-percentage draws are the run's seed (not keys of the data section)
        object.__setattr__(self, "data", self.data.replace(seed=self.seed, radar_seed=None))
        w, h = self.data.size_wh
        if w % 32 or h % 32 or min(w, h) < 64 or max(w, h) > 4096:
            raise ValueError(f"data.size_wh must be multiples of 32 between 64 and 4096 (the 1/32 encoder map needs "
                             f"two pixels a side), got {self.data.size_wh}")
        if self.data.lidar_supervision and (self.data.radar_supervision or self.data.use_sweeps):
            raise ValueError("data.lidar_supervision excludes data.radar_supervision and data.use_sweeps (LiDAR only "
                             "on key frames)")

    def check_runnable(self) -> None:
        """ValueError for settings that load but cannot train (e.g. ``box_source: detector`` without a file)."""
        if self.data.box_source == "detector" and not self.data.boxes_file:
            raise ValueError(f"preset {self.preset}: data.box_source 'detector' needs a detector boxes file "
                             "(--set data.boxes_file=PATH)")

    def to_dict(self) -> dict[str, Any]:
        """The nested mapping stored in ``config.yaml`` and in checkpoints."""
        return to_plain(self)

    def flat(self) -> dict[str, Any]:
        """``{dotted key: value}`` of every field (``notes`` whole)."""
        return flatten(self.to_dict())

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        """A config from its nested mapping, or from the flat mapping of a config written before the tree
        (:data:`LEGACY_KEYS`). ValueError (one line, the dotted key) for an unknown key or a bad value."""
        return build(cls, _nested(data))

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    @classmethod
    def from_yaml(cls, text: str) -> TrainConfig:
        data = yaml.safe_load(text) or {}
        if not isinstance(data, dict):
            raise ValueError("config YAML must be a mapping")
        return cls.from_dict(data)

    def save(self, path: str | Path) -> None:
        Path(path).write_text(self.to_yaml())

    @classmethod
    def load(cls, path: str | Path) -> TrainConfig:
        return cls.from_yaml(Path(path).read_text())

    def replace(self, changes: dict[str, Any] | None = None, **fields_: Any) -> TrainConfig:
        """This config with ``changes`` (``{dotted key: value}``, as ``--set`` gives them: ``{"loss.radar.weight":
        0.02}``) and keyword fields applied: a top-level field or a whole section (``replace(seed=1)``,
        ``replace(loss=LossConfig(...))``), or a legacy flat key (``replace(radar_loss_weight=0.02)``). Every
        section is checked again; ValueError (one line) for an unknown key."""
        top = {f.name for f in dataclasses.fields(self)}
        whole = {k: v for k, v in fields_.items() if k in top and not isinstance(v, dict | list) or k == "notes"}
        paths = {canonical_key(k): v for k, v in {**(changes or {}), **{k: v for k, v in fields_.items()
                                                                          if k not in whole}}.items()}
        out = dataclasses.replace(self, **whole) if whole else self
        return updated(out, paths) if paths else out


#: Fields a fork (``train(fork_from=...)``) may change: the radar supervision and the trainer switches (metadata).
FORK_FIELDS: frozenset[str] = changeable(TrainConfig, "fork")
#: Fields a resumed run may change: how long and how it logs, not what it trains (metadata).
RESUME_FIELDS: frozenset[str] = changeable(TrainConfig, "resume")

#: The flat key of every field in configs written before the tree (2026-12-24) -> its dotted key now.
LEGACY_KEYS: dict[str, str] = {
    "lr": "optim.lr", "betas": "optim.betas", "batch_size": "optim.batch_size", "radar_lr": "optim.radar_lr",
    "radar_reset_optimizer": "optim.radar_reset",
    "epochs": "schedule.epochs", "lr_step_epochs": "schedule.lr_step_epochs", "lr_gamma": "schedule.lr_gamma",
    "radar_start_epoch": "schedule.radar_start_epoch", "radar_lr_step_epochs": "schedule.radar_lr_step_epochs",
    "velocity_loss": "loss.velocity", "smoothness_weight": "loss.smoothness_weight",
    "velocity_weight": "loss.velocity_weight", "automask": "loss.automask", "radar_loss_weight": "loss.radar.weight",
    "radar_loss_normalisation": "loss.radar.normalisation", "radar_loss_scales": "loss.radar.scales",
    "min_depth": "model.min_depth", "max_depth": "model.max_depth", "init_depth_m": "model.init_depth_m",
    "init_forward_m": "model.init_forward_m", "pretrained": "model.pretrained",
    "pretrained_path": "model.pretrained_path", "init_from": "model.init_from",
    "radar_input": "data.radar_input", "radar_supervision": "data.radar_supervision",
    "radar_supervision_mode": "data.supervision_mode", "box_source": "data.box_source",
    "boxes_file": "data.boxes_file", "boxes_min_score": "data.boxes_min_score",
    "radar_input_sweeps": "data.input_sweeps", "radar_input_doppler": "data.input_doppler",
    "radar_input_minpool": "data.input_minpool", "radar_percentage": "data.radar_percentage",
    "lidar_supervision": "data.lidar_supervision", "radar_supervision_channel": "data.radar_supervision_channel",
    "radar_input_channel": "data.radar_input_channel", "size_wh": "data.size_wh", "augment": "data.augment",
    "day_clear_only": "data.day_clear_only", "use_sweeps": "data.use_sweeps", "target_stride": "data.target_stride",
    "median_scaling": "eval.median_scaling",
    "num_workers": "run.num_workers", "checkpoint_every": "run.checkpoint_every", "keep_last": "run.keep_last",
    "checkpoint_minutes": "run.checkpoint_minutes",
    "amp": "run.amp", "amp_dtype": "run.amp_dtype", "tensorboard": "run.tensorboard", "val_every": "run.val_every",
    "val_samples": "run.val_samples", "log_every": "run.log_every", "image_every": "run.image_every",
}


def canonical_key(key: str) -> str:
    """The dotted key of ``key`` (a dotted key, or a flat one of :data:`LEGACY_KEYS`)."""
    return LEGACY_KEYS.get(key, key)


def _put(tree: dict[str, Any], path: str, value: Any) -> None:
    *heads, leaf = path.split(".")
    node = tree
    for h in heads:
        node = node.setdefault(h, {})
        if not isinstance(node, dict):
            raise ValueError(f"{h} must be a mapping of config keys, got {node!r}")
    node[leaf] = value


def _nested(data: dict[str, Any]) -> dict[str, Any]:
    """A config mapping in the tree's shape: flat legacy keys moved to their sections (a mapping may mix both, as a
    preset written before the tree with a base written after it does); a monodepth2 config written before
    ``median_scaling`` existed scores with median scaling."""
    if not isinstance(data, dict):
        raise ValueError(f"a config must be a mapping, got {data!r}")
    legacy = [k for k in data if k in LEGACY_KEYS]
    out = copy.deepcopy({k: v for k, v in data.items() if k not in LEGACY_KEYS})  # the caller's mapping untouched
    for k in legacy:
        _put(out, LEGACY_KEYS[k], data[k])
    if legacy and data.get("preset") == "monodepth2" and "median_scaling" not in data \
            and "median_scaling" not in out.get("eval", {}):
        _put(out, "eval.median_scaling", True)  # configs written before the field existed
    return out


#: The paper's schedule (section 4.1): 40 epochs, lr halved every 10, radar supervision from epoch 30 with its own
#: lr halved after 8 more epochs.
PAPER_EPOCHS, PAPER_LR_STEP, PAPER_RADAR_START, PAPER_RADAR_LR_STEP = 40, 10, 30, 8


def paper_schedule(epochs: int) -> dict[str, int]:
    """The paper's schedule in proportion to a run of ``epochs`` epochs (a multiple of 4), as dotted config keys
    (``cfg.replace(paper_schedule(8))``).

    ``lr_step_epochs = epochs / 4`` (halving at 25 %, 50 %, 75 % of the run), ``radar_start_epoch = 3 epochs / 4``,
    ``radar_lr_step_epochs = max(1, round(epochs / 5))`` (8 of 40); ``epochs = 40`` gives the paper's numbers. The
    radar learning rate itself (``radar_lr`` 1e-5) is not a proportion and stays the paper's.
    """
    if epochs < 4 or epochs % 4:
        raise ValueError(f"the paper's schedule in proportion needs a multiple of 4 epochs, got {epochs}")
    return {"schedule.epochs": epochs, "schedule.lr_step_epochs": epochs * PAPER_LR_STEP // PAPER_EPOCHS,
            "schedule.radar_start_epoch": epochs * PAPER_RADAR_START // PAPER_EPOCHS,
            "schedule.radar_lr_step_epochs": max(1, round(epochs * PAPER_RADAR_LR_STEP / PAPER_EPOCHS))}


def preset_names() -> tuple[str, ...]:
    return PRESETS


def _preset_text(ref: str | Path) -> tuple[str, str, Path | None]:
    """(YAML text, default preset name, folder of the file for relative bases) of a preset name or YAML path."""
    p = Path(ref)
    if str(ref).endswith((".yaml", ".yml")) or p.is_file():
        if not p.is_file():
            raise ValueError(f"preset file not found: {p}")
        return p.read_text(), p.stem, p.parent
    if ref not in PRESETS:
        raise ValueError(f"unknown preset {ref!r} (choose from {', '.join(PRESETS)}, or give a YAML file)")
    return (PRESET_DIR / f"{ref}.yaml").read_text(), str(ref), None


def _base_ref(base: str, folder: Path | None) -> str | Path:
    """A ``base`` entry: a YAML file next to the preset file (with or without ``.yaml``), else a packaged name."""
    if folder is not None:
        for cand in (folder / base, folder / f"{base}.yaml"):
            if cand.is_file():
                return cand
    return base


def _preset_fields(ref: str | Path, chain: tuple[str, ...] = ()) -> dict[str, Any]:
    """The fields of a preset with its ``base`` chain resolved (the child's fields win; ``preset`` defaults to the
    file's name)."""
    text, name, folder = _preset_text(ref)
    if str(ref) in chain:
        raise ValueError(f"preset {chain[0]}: its base chain loops ({' -> '.join((*chain, str(ref)))})")
    try:
        data = yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        raise ValueError(f"preset {ref}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise ValueError(f"preset {ref}: the YAML must be a mapping")
    base = data.pop("base", None)
    try:
        data = _nested(data)
    except ValueError as exc:
        raise ValueError(f"preset {ref}: {exc}") from None
    fields_: dict[str, Any] = {}
    if base is not None:
        try:
            fields_ = _preset_fields(_base_ref(str(base), folder), (*chain, str(ref)))
        except ValueError as exc:
            if folder is None or str(exc).startswith(f"preset {ref}") or "base chain loops" in str(exc):
                raise
            raise ValueError(f"preset {ref}: base {base}: {exc}") from None
    fields_ = merged(fields_, data)
    if "preset" not in data:
        fields_["preset"] = name
    return fields_


def load_preset(ref: str | Path) -> TrainConfig:
    """The :class:`TrainConfig` of a preset name (``r4dyn/presets/<name>.yaml``, package data) or of a YAML file.

    A preset gives only the fields that differ from its ``base`` (another preset name, or a YAML file next to it);
    the chain ends at :class:`TrainConfig`'s defaults, which are the paper's. ValueError (one line) for an unknown
    name, a missing or malformed file, a base loop or an unknown field.
    """
    fields_ = _preset_fields(ref)
    try:
        return TrainConfig.from_dict(fields_)
    except (ValueError, TypeError) as exc:  # name the file the bad field came from (its base chain included)
        if _preset_text(ref)[2] is None:
            raise
        raise ValueError(f"preset {ref}: {exc}") from None


def note_overrides(cfg: TrainConfig, preset: TrainConfig) -> TrainConfig:
    """``cfg`` with ``notes["overrides"]`` listing every field that differs from its ``preset`` (``key: preset value
    -> value``), so that the preset's prose ``summary`` in the notes does not go stale after ``--set``; no key when
    nothing differs. Recomputed from the preset each time, so a resumed run's notes stay exact."""
    base, mine = preset.flat(), cfg.flat()
    diff = [f"{k}: {base[k]} -> {v}" for k, v in mine.items() if k not in ("notes", "preset") and base.get(k) != v]
    notes = {k: v for k, v in cfg.notes.items() if k != "overrides"}
    if diff:
        notes["overrides"] = "; ".join(diff) + " (the summary describes the preset without these)"
    return cfg.replace(notes=notes)

