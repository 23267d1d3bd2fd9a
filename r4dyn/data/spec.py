"""What a dataset yields, fixed when it is built: :class:`DataSpec`, the ``data`` section of a training config.

A dataset never changes its keys or its radar preparation during training: everything a run needs (radar
supervision keys from the first epoch, even when the loss starts later; the radar input; the ablation switches of
the paper's tables 2-4; LiDAR supervision) is in the spec it was built with. Only the epoch (augmentation draw)
changes, through ``set_epoch``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, fields, replace
from typing import Any

from r4dyn.radar.modes import SUPERVISION_MODES
from r4dyn.settings import DERIVED, FORK, check_section

__all__ = ["BOX_SOURCES", "DataSpec", "eval_spec"]

BOX_SOURCES = ("annotations", "detector")
#: Metadata of the fields a dataset must match only when the config uses that part (see :meth:`DataSpec.mismatches`).
_SUP = {"for": ("radar_supervision",)}
_INP = {"for": ("radar_input",)}
_RADAR = {"for": ("radar_supervision", "radar_input")}


@dataclass(frozen=True)
class DataSpec:
    """Dataset settings (see :class:`r4dyn.data.NuScenesDepth` and :class:`r4dyn.data.KittiDepth`); the ``data``
    section of a training config.

    ``size_wh``: network resolution (W, H); ``augment``: flip + colour jitter from ``(seed, epoch, index)``;
    ``day_clear_only`` / ``use_sweeps`` / ``target_stride``: which camera records are targets; radar:
    ``radar_supervision`` (the association maps and boxes of the weak radar loss, paper 3.2), ``radar_input`` (the
    radar image, paper 3.3) and the ablation switches ``supervision_mode`` (table 2, :data:`r4dyn.radar.MODES`),
    ``input_sweeps``, ``input_doppler``, ``input_minpool`` (table 3), ``radar_percentage`` (table 4; seeded by
    ``radar_seed``, default ``seed``), ``box_source`` (``detector``: the boxes of ``boxes_file`` with a score of at
    least ``boxes_min_score``, row L7); ``lidar_supervision`` (the projected LiDAR of key frames);
    ``half_pixel``: the intrinsics resize convention; ``max_boxes``: the boxes kept per sample;
    ``reduced_decode``: JPEGs decoded at 1/2, 1/4 or 1/8 size when that still leaves the network size in real pixels
    (:func:`r4dyn.data.transforms.load_image`; nuScenes 1600x900 at 576x320: 1/2, about 3x faster, pixel values
    0.3 grey levels apart on average; KITTI's PNGs are decoded in full either way).
    In a training config ``seed`` and ``radar_seed`` are the run's seed (not keys of the section).
    """

    size_wh: tuple[int, int] = (576, 320)
    augment: bool = False
    seed: int = field(default=0, metadata=DERIVED)
    day_clear_only: bool = True
    use_sweeps: bool = False
    target_stride: int = 1
    radar_supervision: bool = field(default=False, metadata={**FORK, **_SUP})
    radar_input: bool = field(default=False, metadata=_INP)
    supervision_mode: str = field(default="gradient", metadata={**FORK, **_SUP})
    input_sweeps: int = field(default=4, metadata=_INP)
    input_doppler: bool = field(default=True, metadata=_INP)
    input_minpool: bool = field(default=True, metadata=_INP)
    radar_percentage: float = field(default=100.0, metadata=_RADAR)
    radar_seed: int | None = field(default=None, metadata=DERIVED)
    box_source: str = field(default="annotations", metadata={**FORK, **_SUP})
    boxes_file: str | None = field(default=None, metadata={**FORK, **_SUP})
    boxes_min_score: float = field(default=0.0, metadata={**FORK, **_SUP})
    lidar_supervision: bool = field(default=False, metadata={"for": ("lidar_supervision",)})
    radar_supervision_channel: str = field(default="RADAR_FRONT", metadata={**FORK, **_SUP})
    radar_input_channel: str = field(default="RADAR_FRONT", metadata=_INP)
    half_pixel: bool = True
    reduced_decode: bool = False
    max_boxes: int = field(default=32, metadata={**FORK, **_SUP})

    def __post_init__(self) -> None:
        v = self.size_wh
        if not isinstance(v, list | tuple) or len(v) != 2 or not all(
                isinstance(x, int | float) and not isinstance(x, bool) and float(x) == int(x) for x in v):
            raise ValueError(f"size_wh must be two numbers (whole pixels), e.g. size_wh=[576,320], got {v!r}")
        object.__setattr__(self, "size_wh", (int(v[0]), int(v[1])))
        if isinstance(self.boxes_file, os.PathLike):
            object.__setattr__(self, "boxes_file", os.fspath(self.boxes_file))
        check_section(self)
        if min(self.size_wh) <= 0:
            raise ValueError(f"size_wh must be (W, H) > 0, got {self.size_wh}")
        for name in ("target_stride", "input_sweeps", "max_boxes"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0.0 <= self.radar_percentage <= 100.0:
            raise ValueError(f"radar_percentage must be in [0, 100], got {self.radar_percentage}")
        if self.supervision_mode not in SUPERVISION_MODES:
            raise ValueError(f"supervision_mode must be one of {', '.join(SUPERVISION_MODES)}, "
                             f"got {self.supervision_mode!r}")
        if self.box_source not in BOX_SOURCES:
            raise ValueError(f"box_source must be one of {', '.join(BOX_SOURCES)}, got {self.box_source!r}")
        if self.boxes_file is not None and self.box_source != "detector":
            raise ValueError("boxes_file is read only with box_source: detector (set both)")

    @property
    def effective_radar_seed(self) -> int:
        return int(self.seed if self.radar_seed is None else self.radar_seed)

    def replace(self, **changes: Any) -> DataSpec:
        return replace(self, **changes)

    def mismatches(self, want: DataSpec) -> list[str]:
        """The fields in which this (a dataset's) spec cannot serve a run that wants ``want``: the network size,
        and the fields of each part ``want`` switches on (radar supervision, radar input, LiDAR supervision; field
        metadata ``for``). A spec may carry more than ``want`` uses (e.g. a cache shared by several presets)."""
        parts = {p for p in ("radar_supervision", "radar_input", "lidar_supervision") if getattr(want, p)}
        out = ["size_wh"] if self.size_wh != want.size_wh else []
        out += [f.name for f in fields(self) if parts & set(f.metadata.get("for", ()))
                and getattr(self, f.name) != getattr(want, f.name)]
        if parts & {"radar_supervision", "radar_input"} and self.radar_percentage < 100.0 \
                and self.effective_radar_seed != want.effective_radar_seed:
            out.append("radar_seed")
        return sorted(set(out))


def eval_spec(cfg, radar_input_channel: str | None = None, radar_supervision: bool = False) -> DataSpec:
    """The spec of evaluation and visualisation items for a checkpoint's config: its network size and radar input
    settings (sweeps, Doppler, min-pooling, percentage, channel; ``radar_input_channel`` overrides the channel),
    every condition, key frames only, no augmentation, no LiDAR or box keys; ``radar_supervision`` adds the
    supervision maps (for the panels of ``r4dyn viz``)."""
    spec = cfg.data.replace(augment=False, day_clear_only=False, use_sweeps=False, target_stride=1,
                            radar_supervision=radar_supervision, lidar_supervision=False)
    if not radar_supervision:
        spec = spec.replace(box_source="annotations", boxes_file=None)
    return spec.replace(radar_input_channel=radar_input_channel or cfg.data.radar_input_channel)
