"""Training configuration: a frozen dataclass with a YAML round trip, the paper presets and its ablation rows.

Paper section 4.1: Adam (0.9, 0.999), batch 16, 40 epochs, lr 2e-4 halved every 10 epochs, 576x320 input,
neighbours t-1 / t+1, loss weights lambda_1 = 1e-3, lambda_2 = 0.02, lambda_3 = 0.2; radar supervision from
epoch 30 with lr 1e-5 halved after 8 epochs.

Radar (wired in :func:`r4dyn.train.loop.train`, see :mod:`r4dyn.train.loop`):

* ``radar_supervision``: weak radar loss ``L_r`` (weight ``radar_loss_weight``, paper lambda_3 = 0.2) from epoch
  ``radar_start_epoch`` (paper 30; 0 in tests) on; from then the lr is ``radar_lr`` (1e-5) multiplied by
  ``lr_gamma`` every ``radar_lr_step_epochs`` (8) epochs. The dataset produces the association maps
  (``NuScenesDepth(radar_supervision=True)``, switched on by ``train``).
* ``radar_input``: :class:`r4dyn.models.RadarDepthNet` (r4dyn-li) fed the sample's ``radar_image`` (sparse radar
  depth of 4 sweeps t-3..t0, metres, 0 = no radar point).

Ablations (paper tables 2-4; defaults are the full method, so the four main presets are unaffected):

* ``radar_supervision_mode`` (table 2, L2-L6), one of :data:`r4dyn.radar.SUPERVISION_MODES`: ``raw`` (L2,
  every projected point of the 7 accumulated sweeps supervises its own pixel), ``box`` (L3, only the
  box-filtered points), ``bilateral`` (L4, + duplication and bilateral expansion, ``L_r`` weighted by the
  association value), ``binary`` (L5, + binary map W), ``gradient`` (L6 = R4Dyn-L, + depth-gradient
  preservation). The target is the radar depth itself in every mode but ``gradient``.
* ``box_source: detector`` + ``boxes_file`` (L7): detector boxes JSON read instead of the projected annotation
  boxes (layout in :func:`r4dyn.radar.parse_boxes_file`; boxes below ``boxes_min_score`` are dropped). The
  ``l7`` preset names no file: pass one with ``--set boxes_file=PATH``.
* ``radar_input_sweeps`` / ``radar_input_doppler`` / ``radar_input_minpool`` (table 3, I2-I6): sweeps
  t-(n-1)..t0 of the input (I2, I3: 1), Doppler compensation of the accumulation (I4: off), sliding-window
  min-pooling (I2-I5: off).
* ``radar_supervision_channel`` / ``radar_input_channel``: the nuScenes sample_data channel the radar supervision
  and the radar input are read from (default ``RADAR_FRONT``; ``RADAR_FRONT_SIM`` is the simulated radar of a
  ``simradar nuscenes`` derived table set, ``--version V-simradar``); ``r4dyn train --radar-channel`` sets both.
* ``radar_percentage`` (table 4): percentage of the radar detections kept in the dataset, both for the input
  and the supervision (:func:`r4dyn.radar.detection_keep_mask`, seeded by ``seed``; 0 = no radar at all).
* ``lidar_supervision`` (the paper's Lin et al. row, preset ``lidar-supervised``): the network is trained
  with the L1 loss :func:`r4dyn.losses.lidar_l1_loss` on the projected LiDAR sweep of the key frame only
  (no photometric, smoothness, velocity or radar term; needs ``use_sweeps: false``).

Readings the paper leaves open (defaults: this implementation's first choice; the synthetic study reports both):
``radar_loss_normalisation`` (``supervised``: ``L_r`` is the mean over the supervised pixels W, as the text's "each
of the N image pixels p where W is positive" reads; ``image``: over every pixel, as the equation's sum over I
reads), ``radar_loss_scales`` (``all`` decoder scales like ``L_p``, or the ``full``-resolution one only) and
``radar_reset_optimizer`` (a fresh Adam at the radar start instead of the moments of the earlier epochs).

Initialisation (:mod:`r4dyn.models.init`; defaults = Monodepth2's, the paper's setting):

* ``init_depth_m``: the depth decoder's disparity biases start every scale near this depth (metres);
* ``init_forward_m``: the pose head's translation bias starts as this forward motion (metres per frame at the
  camera rate, along the optical axis);
* ``init_from: monodepth2:DIR`` starts the depth and pose networks from a Monodepth2 model folder
  (:mod:`r4dyn.models.monodepth2`; a radar branch keeps its random start; the bias options above still apply after);
* ``pretrained: imagenet`` loads torchvision's ImageNet ResNet-18 into the encoders through ``torch.hub`` (one
  clear line when offline); ``pretrained_path`` loads a local copy. The paper's numbers assume ImageNet weights.

Schedule: :func:`paper_schedule` gives the paper's epochs, lr steps and radar start in proportion to a shorter
run (radar from 75 %, lr halved at every 25 %); the radar lr stays the paper's 1e-5.

Evaluation and validation: ``median_scaling`` (per-image median scaling, the paper's M*; true for monodepth2,
read by ``r4dyn eval --median-scaling auto``); ``val_every`` / ``val_samples`` (periodic validation,
:mod:`r4dyn.train.validate`; 0 = off).

Trainer (see :mod:`r4dyn.train.loop`): ``amp`` (autocast on CUDA with ``amp_dtype`` ``bf16`` or ``fp16``, the
latter with a GradScaler; a no-op with a warning on the CPU), ``tensorboard`` / ``log_every`` / ``image_every``
(TensorBoard scalars and images under ``<run>/tensorboard``).
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import math
import typing
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import yaml

from simradar.typed import checked_value

__all__ = ["PRESET_DIR", "PRESETS", "TrainConfig", "load_preset", "note_overrides", "paper_schedule", "preset_names"]

#: The preset YAML files, package data of r4dyn (``r4dyn/presets/``).
PRESET_DIR = importlib.resources.files("r4dyn") / "presets"
PRESETS = ("monodepth2", "baseline", "r4dyn-l", "r4dyn-li", "lidar-supervised",
           "l1", "l2", "l3", "l4", "l5", "l6", "l7", "i1", "i2", "i3", "i4", "i5", "i6")
#: Mirrors r4dyn.radar.SUPERVISION_MODES (kept here so the config does not import the radar stack).
SUPERVISION_MODES = ("raw", "box", "bilateral", "binary", "gradient")
AMP_DTYPES = ("bf16", "fp16")
BOX_SOURCES = ("annotations", "detector")
#: ``pretrained`` values: None (random init, or ``pretrained_path``) or the torchvision ImageNet weights.
PRETRAINED = (None, "imagenet")


@dataclass(frozen=True)
class TrainConfig:
    """All settings of one training run (stored as ``config.yaml`` and inside every checkpoint)."""

    preset: str = "baseline"
    # optimisation (paper 4.1)
    lr: float = 2e-4
    betas: tuple[float, float] = (0.9, 0.999)
    batch_size: int = 16
    epochs: int = 40
    lr_step_epochs: int = 10
    lr_gamma: float = 0.5
    # losses
    velocity_loss: bool = True
    smoothness_weight: float = 1e-3
    velocity_weight: float = 0.02
    min_depth: float = 0.1
    max_depth: float = 100.0
    automask: bool = True
    # radar (see module docstring)
    radar_input: bool = False
    radar_supervision: bool = False
    radar_loss_weight: float = 0.2
    radar_start_epoch: int = 30
    radar_lr: float = 1e-5
    radar_lr_step_epochs: int = 8
    # readings of the paper's text it leaves open (defaults: the ones this implementation chose first)
    radar_loss_normalisation: str = "supervised"
    radar_loss_scales: str = "all"
    radar_reset_optimizer: bool = False
    # ablations (module docstring; defaults = the full method)
    radar_supervision_mode: str = "gradient"
    box_source: str = "annotations"
    boxes_file: str | None = None
    boxes_min_score: float = 0.0
    radar_input_sweeps: int = 4
    radar_input_doppler: bool = True
    radar_input_minpool: bool = True
    radar_percentage: float = 100.0
    lidar_supervision: bool = False
    # radar channels (e.g. RADAR_FRONT_SIM of a `simradar nuscenes` derived table set)
    radar_supervision_channel: str = "RADAR_FRONT"
    radar_input_channel: str = "RADAR_FRONT"
    # data
    size_wh: tuple[int, int] = (576, 320)
    augment: bool = True
    day_clear_only: bool = True
    use_sweeps: bool = False
    target_stride: int = 1
    # initialisation (module docstring): None = Monodepth2's (random heads; the paper's setting)
    init_depth_m: float | None = None
    init_forward_m: float | None = None
    pretrained: str | None = None
    init_from: str | None = None
    # evaluation: median scaling of predictions (the paper's M* rows, e.g. monodepth2)
    median_scaling: bool = False
    # run
    seed: int = 0
    num_workers: int = 0
    checkpoint_every: int = 1000
    keep_last: int = 3
    pretrained_path: str | None = None
    amp: bool = False
    amp_dtype: str = "bf16"
    tensorboard: bool = True
    val_every: int = 0
    val_samples: int = 16
    log_every: int = 10
    image_every: int = 200
    notes: dict[str, str] = field(default_factory=dict)

    def _coerce_scalars(self) -> None:
        """Numbers given as strings become numbers of the field's type: YAML 1.1 reads ``5e-05`` (no dot) as a
        string, and ``--set radar_lr=5e-05`` must still mean 5e-5. Anything else raises a one-line ValueError."""
        for f in fields(self):
            optional = str(f.type).endswith(" | None")
            kind = {"float": float, "int": int}.get(str(f.type).removesuffix(" | None"))
            v = getattr(self, f.name)
            if optional and v is None:
                continue
            if kind is None or isinstance(v, bool):
                if kind is not None:
                    raise ValueError(f"{f.name} must be a number, got {v!r}")
                continue
            if isinstance(v, str) or (kind is float and isinstance(v, int)):
                try:
                    object.__setattr__(self, f.name, kind(float(v)) if kind is float else int(v))
                except ValueError:
                    raise ValueError(f"{f.name} must be a number, got {v!r}") from None
            elif kind is int and isinstance(v, float):
                if not v.is_integer():
                    raise ValueError(f"{f.name} must be an integer, got {v!r}")
                object.__setattr__(self, f.name, int(v))

    def _check_types(self) -> None:
        """Every field against its annotation (:func:`simradar.typed.checked_value`, SimConfig's check): bool fields
        take only YAML true/false (a string such as "maybe" would read as true), every float is finite (NaN passes
        every ``<`` check below and would reach the optimiser)."""
        hints = typing.get_type_hints(type(self))
        for f in fields(self):
            if f.name in ("betas", "size_wh", "notes"):  # checked with their own messages
                continue
            v = getattr(self, f.name)
            try:
                checked_value(v, hints[f.name])
            except ValueError as e:
                raise ValueError(f"{f.name} must be {e}, got {v!r}") from None
        if not all(math.isfinite(b) and 0.0 <= b < 1.0 for b in self.betas):
            raise ValueError(f"betas must be two numbers in [0, 1) (Adam's moment decays), got {list(self.betas)}")

    def __post_init__(self) -> None:
        self._coerce_scalars()
        for name in ("betas", "size_wh"):
            v = getattr(self, name)
            if not isinstance(v, list | tuple) or len(v) != 2 or not all(
                    isinstance(x, int | float) and not isinstance(x, bool) for x in v):
                raise ValueError(f"{name} must be two numbers, e.g. {name}=[576,320], got {v!r}")
        object.__setattr__(self, "betas", tuple(float(b) for b in self.betas))
        self._check_types()
        if any(float(x) != int(x) for x in self.size_wh):
            raise ValueError(f"size_wh must be whole pixels, got {self.size_wh!r}")
        object.__setattr__(self, "size_wh", tuple(int(s) for s in self.size_wh))
        if not isinstance(self.notes, dict):
            raise ValueError(f"notes must be a mapping, got {self.notes!r}")
        object.__setattr__(self, "notes", dict(self.notes))
        w, h = self.size_wh
        if w % 32 or h % 32 or min(w, h) < 64 or max(w, h) > 4096:
            raise ValueError(f"size_wh must be multiples of 32 between 64 and 4096 (the 1/32 encoder map needs two "
                             f"pixels a side), got {self.size_wh}")
        for name in ("batch_size", "epochs", "lr_step_epochs", "checkpoint_every", "radar_input_sweeps", "log_every",
                     "image_every", "target_stride"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.keep_last < 0:
            raise ValueError(f"keep_last must be >= 0 (0 keeps every step checkpoint), got {self.keep_last}")
        if self.num_workers < 0:
            raise ValueError("num_workers must be >= 0")
        if not 0.0 < self.min_depth < self.max_depth:
            raise ValueError(f"need 0 < min_depth < max_depth, got {self.min_depth}, {self.max_depth}")
        if self.lr <= 0:
            raise ValueError(f"lr must be positive, got {self.lr}")
        if self.radar_lr <= 0 or self.radar_lr_step_epochs < 1 or self.radar_start_epoch < 0:
            raise ValueError("need radar_lr > 0, radar_lr_step_epochs >= 1 and radar_start_epoch >= 0")
        if not 0.0 < self.lr_gamma <= 1.0:  # the lr is multiplied by it every lr_step_epochs: a decay
            raise ValueError(f"lr_gamma must be in (0, 1] (the lr decay factor of each step), got {self.lr_gamma}")
        for name in ("radar_loss_weight", "smoothness_weight", "velocity_weight"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0 (a loss weight), got {getattr(self, name)}")
        if (self.radar_loss_normalisation not in ("supervised", "image")
                or self.radar_loss_scales not in ("all", "full")):
            raise ValueError(f"radar_loss_normalisation must be supervised|image and radar_loss_scales all|full, got "
                             f"{self.radar_loss_normalisation!r}, {self.radar_loss_scales!r}")
        if self.radar_supervision_mode not in SUPERVISION_MODES:
            raise ValueError(f"radar_supervision_mode must be one of {', '.join(SUPERVISION_MODES)}, "
                             f"got {self.radar_supervision_mode!r}")
        if not 0.0 <= self.radar_percentage <= 100.0:
            raise ValueError(f"radar_percentage must be in [0, 100], got {self.radar_percentage}")
        if self.box_source not in BOX_SOURCES:
            raise ValueError(f"box_source must be one of {', '.join(BOX_SOURCES)}, got {self.box_source!r}")
        if self.amp_dtype not in AMP_DTYPES:
            raise ValueError(f"amp_dtype must be one of {', '.join(AMP_DTYPES)}, got {self.amp_dtype!r}")
        if self.init_depth_m is not None and not self.min_depth < self.init_depth_m < self.max_depth:
            raise ValueError(f"init_depth_m must lie in (min_depth, max_depth) = ({self.min_depth}, "
                             f"{self.max_depth}) m, got {self.init_depth_m}")
        if self.init_forward_m is not None and not 0.0 <= self.init_forward_m < 1e3:
            raise ValueError(f"init_forward_m must be a translation in [0, 1000) m per frame, got "
                             f"{self.init_forward_m}")
        if self.pretrained not in PRETRAINED:
            raise ValueError(f"pretrained must be one of {', '.join(map(str, PRETRAINED))}, got {self.pretrained!r}")
        if self.pretrained is not None and self.pretrained_path is not None:
            raise ValueError("set pretrained or pretrained_path, not both")
        if self.init_from is not None and not (isinstance(self.init_from, str) and self.init_from.startswith(
                "monodepth2:") and len(self.init_from) > len("monodepth2:")):
            raise ValueError(f"init_from must be monodepth2:DIR (a Monodepth2 model folder), got {self.init_from!r}")
        if self.val_every < 0 or self.val_samples < 1:
            raise ValueError(f"need val_every >= 0 and val_samples >= 1, got {self.val_every}, {self.val_samples}")
        if self.lidar_supervision and (self.radar_supervision or self.use_sweeps):
            raise ValueError("lidar_supervision excludes radar_supervision and use_sweeps (LiDAR only on key frames)")

    def check_runnable(self) -> None:
        """ValueError for settings that load but cannot train (e.g. ``box_source: detector`` without a file)."""
        if self.box_source == "detector" and not self.boxes_file:
            raise ValueError(f"preset {self.preset}: box_source 'detector' needs a detector boxes file "
                             "(--set boxes_file=PATH)")

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["betas"] = list(self.betas)
        d["size_wh"] = list(self.size_wh)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown config keys: {', '.join(unknown)}")
        if "median_scaling" not in data and data.get("preset") == "monodepth2":
            data = {**data, "median_scaling": True}  # configs written before the field existed
        return cls(**data)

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

    def replace(self, **changes: Any) -> TrainConfig:
        unknown = sorted(set(changes) - {f.name for f in fields(self)})
        if unknown:
            raise ValueError(f"unknown config keys: {', '.join(unknown)}")
        return dataclasses.replace(self, **changes)


#: The paper's schedule (section 4.1): 40 epochs, lr halved every 10, radar supervision from epoch 30 with its own
#: lr halved after 8 more epochs.
PAPER_EPOCHS, PAPER_LR_STEP, PAPER_RADAR_START, PAPER_RADAR_LR_STEP = 40, 10, 30, 8


def paper_schedule(epochs: int) -> dict[str, int]:
    """The paper's schedule in proportion to a run of ``epochs`` epochs (a multiple of 4), as config fields.

    ``lr_step_epochs = epochs / 4`` (halving at 25 %, 50 %, 75 % of the run), ``radar_start_epoch = 3 epochs / 4``,
    ``radar_lr_step_epochs = max(1, round(epochs / 5))`` (8 of 40); ``epochs = 40`` gives the paper's numbers. The
    radar learning rate itself (``radar_lr`` 1e-5) is not a proportion and stays the paper's.
    """
    if epochs < 4 or epochs % 4:
        raise ValueError(f"the paper's schedule in proportion needs a multiple of 4 epochs, got {epochs}")
    return {"epochs": epochs, "lr_step_epochs": epochs * PAPER_LR_STEP // PAPER_EPOCHS,
            "radar_start_epoch": epochs * PAPER_RADAR_START // PAPER_EPOCHS,
            "radar_lr_step_epochs": max(1, round(epochs * PAPER_RADAR_LR_STEP / PAPER_EPOCHS))}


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
        raise ValueError(f"preset {ref!r}: its base chain loops ({' -> '.join((*chain, str(ref)))})")
    try:
        data = yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        raise ValueError(f"preset {ref}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise ValueError(f"preset {ref}: the YAML must be a mapping")
    base = data.pop("base", None)
    fields_ = {}
    if base is not None:
        try:
            fields_ = _preset_fields(_base_ref(str(base), folder), (*chain, str(ref)))
        except ValueError as exc:
            if folder is None or str(exc).startswith(f"preset {ref}"):
                raise
            raise ValueError(f"preset {ref}: base {base}: {exc}") from None
    fields_.update(data)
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
    base, mine = preset.to_dict(), cfg.to_dict()
    diff = [f"{k}: {base[k]} -> {v}" for k, v in mine.items() if k not in ("notes", "preset") and base.get(k) != v]
    notes = {k: v for k, v in cfg.notes.items() if k != "overrides"}
    if diff:
        notes["overrides"] = "; ".join(diff) + " (the summary describes the preset without these)"
    return cfg.replace(notes=notes)

