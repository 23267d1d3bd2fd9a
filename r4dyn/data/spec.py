"""What a dataset yields, fixed when it is built: :class:`DataSpec`, made from a training config by :func:`data_spec`.

A dataset never changes its keys or its radar preparation during training: everything a run needs (radar
supervision keys from the first epoch, even when the loss starts later; the radar input; the ablation switches of
the paper's tables 2-4; LiDAR supervision) is in the spec it was built with. Only the epoch (augmentation draw)
changes, through ``set_epoch``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

__all__ = ["DataSpec", "data_spec"]


@dataclass(frozen=True)
class DataSpec:
    """Dataset settings (see :class:`r4dyn.data.NuScenesDepth` and :class:`r4dyn.data.KittiDepth`).

    ``size_wh``: network resolution (W, H); ``augment``: flip + colour jitter from ``(seed, epoch, index)``;
    ``day_clear_only`` / ``use_sweeps`` / ``target_stride``: which camera records are targets; radar:
    ``radar_supervision`` (the association maps and boxes), ``radar_input`` (the radar image) and the ablation
    switches ``supervision_mode``, ``input_sweeps``, ``input_doppler``, ``input_minpool``, ``radar_percentage``
    (seeded by ``radar_seed``, default ``seed``), ``boxes_file`` / ``boxes_min_score`` (detector boxes);
    ``lidar_supervision`` (the projected LiDAR of key frames); ``half_pixel``: the intrinsics resize convention.
    """

    size_wh: tuple[int, int] = (576, 320)
    augment: bool = False
    seed: int = 0
    day_clear_only: bool = True
    use_sweeps: bool = False
    target_stride: int = 1
    radar_supervision: bool = False
    radar_input: bool = False
    supervision_mode: str = "gradient"
    input_sweeps: int = 4
    input_doppler: bool = True
    input_minpool: bool = True
    radar_percentage: float = 100.0
    radar_seed: int | None = None
    boxes_file: str | None = None
    boxes_min_score: float = 0.0
    lidar_supervision: bool = False
    radar_supervision_channel: str = "RADAR_FRONT"
    radar_input_channel: str = "RADAR_FRONT"
    half_pixel: bool = True
    max_boxes: int = 32

    def __post_init__(self) -> None:
        object.__setattr__(self, "size_wh", (int(self.size_wh[0]), int(self.size_wh[1])))
        if len(self.size_wh) != 2 or min(self.size_wh) <= 0:
            raise ValueError(f"size_wh must be (W, H) > 0, got {self.size_wh}")
        if int(self.target_stride) < 1 or int(self.input_sweeps) < 1:
            raise ValueError("target_stride and input_sweeps must be >= 1")
        if not 0.0 <= float(self.radar_percentage) <= 100.0:
            raise ValueError(f"radar_percentage must be in [0, 100], got {self.radar_percentage}")

    @property
    def effective_radar_seed(self) -> int:
        return int(self.seed if self.radar_seed is None else self.radar_seed)

    def replace(self, **changes: Any) -> DataSpec:
        return replace(self, **changes)


def data_spec(cfg, augment: bool | None = None) -> DataSpec:
    """The spec a training config needs (``augment`` None = the config's), radar keys from the first epoch on."""
    return DataSpec(size_wh=tuple(cfg.size_wh), augment=cfg.augment if augment is None else augment, seed=cfg.seed,
                    day_clear_only=cfg.day_clear_only, use_sweeps=cfg.use_sweeps, target_stride=cfg.target_stride,
                    radar_supervision=cfg.radar_supervision, radar_input=cfg.radar_input,
                    supervision_mode=cfg.radar_supervision_mode, input_sweeps=cfg.radar_input_sweeps,
                    input_doppler=cfg.radar_input_doppler, input_minpool=cfg.radar_input_minpool,
                    radar_percentage=cfg.radar_percentage, radar_seed=cfg.seed,
                    boxes_file=cfg.boxes_file if cfg.box_source == "detector" else None,
                    boxes_min_score=cfg.boxes_min_score, lidar_supervision=cfg.lidar_supervision,
                    radar_supervision_channel=cfg.radar_supervision_channel,
                    radar_input_channel=cfg.radar_input_channel)


def eval_spec(cfg, radar_input_channel: str | None = None, radar_supervision: bool = False) -> DataSpec:
    """The spec of evaluation and visualisation items for a checkpoint's config: its network size and radar input
    settings (sweeps, Doppler, min-pooling, percentage, channel; ``radar_input_channel`` overrides the channel),
    every condition, key frames only, no augmentation, no LiDAR or box keys; ``radar_supervision`` adds the
    supervision maps (for the panels of ``r4dyn viz``)."""
    spec = data_spec(cfg, augment=False).replace(day_clear_only=False, use_sweeps=False, target_stride=1,
                                                 radar_supervision=radar_supervision, lidar_supervision=False)
    if not radar_supervision:
        spec = spec.replace(boxes_file=None)
    return spec.replace(radar_input_channel=radar_input_channel or cfg.radar_input_channel)
