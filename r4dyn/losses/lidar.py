"""LiDAR-supervised depth loss (the paper's Lin et al. row: the late-fusion network trained on projected LiDAR)."""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["lidar_l1_loss"]


def lidar_l1_loss(depth_pred: Tensor, lidar_depth: Tensor) -> Tensor:
    """Mean absolute depth error on the pixels that hold a LiDAR point.

    ``L = 1/N sum_p |D_hat_p - D_lidar_p|`` over the N pixels with ``D_lidar_p > 0`` (pooled over the batch).

    Args:
        depth_pred: ``(B, 1, H, W)`` predicted depth, metres.
        lidar_depth: ``(B, 1, H, W)`` (or ``(B, H, W)``) projected LiDAR depth of the key frame, camera z in
            metres, 0 = no point; treated as a constant.

    Returns:
        Scalar L1 error in metres; exactly 0 with zero (not NaN) gradient when no pixel has a point.
    """
    gt = lidar_depth.detach().to(depth_pred.dtype)
    if gt.dim() == 3:
        gt = gt.unsqueeze(1)
    if gt.shape != depth_pred.shape:
        raise ValueError(f"lidar depth {tuple(gt.shape)} does not match the prediction {tuple(depth_pred.shape)}")
    valid = gt > 0
    diff = torch.where(valid, (depth_pred - gt).abs(), torch.zeros_like(depth_pred))
    return diff.sum() / valid.sum().clamp(min=1).to(depth_pred.dtype)
