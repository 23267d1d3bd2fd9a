"""Evaluation of depth predictions against projected LiDAR (SPEC section 5), class-wise and per condition.

- `metrics`: the 7 Monodepth2 metrics for one image, `MetricAccumulator` (per-image averages per
  (subset, group)), `eigen_crop_mask`.
- `classes`: nuScenes lidarseg point classes -> the R4Dyn groups (Cars, NP-Cars, ..., Other).
- `conditions`: scene description -> 'day-clear' | 'rain' | 'night'.
- `results`: the one results type (JSON documents, tables, relative improvement); `report`: the class chart.
"""

from r4dyn.eval.classes import GROUPS, LIDARSEG_NAMES, group_masks
from r4dyn.eval.conditions import CONDITIONS, condition_of
from r4dyn.eval.metrics import METRICS, MetricAccumulator, depth_metrics, eigen_crop_mask, scale_and_clip
from r4dyn.eval.report import class_bar_chart
from r4dyn.eval.results import Results, class_table, condition_table, headline_table, relative_improvement

__all__ = [
    "CONDITIONS",
    "Results",
    "GROUPS",
    "LIDARSEG_NAMES",
    "METRICS",
    "MetricAccumulator",
    "class_bar_chart",
    "condition_of",
    "depth_metrics",
    "eigen_crop_mask",
    "group_masks",
    "class_table",
    "condition_table",
    "headline_table",
    "relative_improvement",
    "scale_and_clip",
]
