"""Scoring one predicted depth map against its LiDAR ground truth, the one rule of ``r4dyn eval`` and of the
periodic validation: the prediction upsampled to the GT's size (:func:`r4dyn.eval.upsample.upsample_depth`), read
at the GT pixels, accumulated per class group and subset."""

from __future__ import annotations

import numpy as np

from r4dyn.eval.classes import group_masks
from r4dyn.eval.groundtruth import GroundTruth
from r4dyn.eval.metrics import MetricAccumulator
from r4dyn.eval.structure import StructureTally
from r4dyn.eval.upsample import upsample_depth

__all__ = ["add_prediction"]


def add_prediction(acc: MetricAccumulator, gt: GroundTruth, depth: np.ndarray, subsets=("all",),
                   structure: StructureTally | None = None) -> None:
    """Score one predicted depth map ``(H, W)`` metres (any size; upsampled to ``gt.size_wh`` by
    :func:`upsample_depth`) at its GT pixels, with the class-group masks of the GT points, into ``acc`` under
    ``subsets``; ``structure`` (optional) tallies the map at its own size."""
    depth = np.asarray(depth, dtype=np.float64)
    if depth.ndim != 2:
        raise ValueError(f"prediction must be an (H, W) depth map, got shape {depth.shape}")
    if structure is not None:
        structure.add(depth)
    full = upsample_depth(depth, gt.size_wh)
    acc.add(gt.depth, full[gt.uv[:, 1], gt.uv[:, 0]], group_masks(gt.categories, gt.attributes), subsets=subsets)
