"""Weak velocity supervision on the predicted camera translation (Guizilini et al., PackNet-SfM)."""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["velocity_loss"]


def velocity_loss(t_pred: Tensor, t_gt: Tensor) -> Tensor:
    """``mean_b | ||t_pred||_2 - ||t_gt||_2 |``.

    Only the translation magnitude is supervised (it fixes the metric scale, not the direction). The norm is
    the same for ``T_{t->s}`` and its inverse, so either direction may be passed as long as both arguments
    describe the same frame pair.

    Args:
        t_pred: ``(B, 3)`` predicted translation, metres.
        t_gt: ``(B, 3)`` odometry translation, metres (no gradient is taken through it).

    Returns:
        Scalar loss in metres. The gradient at ``t_pred == 0`` is finite (zero).
    """
    norm_pred = torch.linalg.vector_norm(t_pred, dim=-1)
    norm_gt = torch.linalg.vector_norm(t_gt.detach().to(t_pred.dtype), dim=-1)
    return (norm_pred - norm_gt).abs().mean()
