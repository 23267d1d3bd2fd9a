"""Weak radar supervision ``L_r`` (R4Dyn, "Training Objective for Dynamic Objects")."""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

__all__ = ["radar_loss", "radar_term"]


def radar_loss(depth_pred: Tensor, radar_depth_target: Tensor, mask: Tensor, weight: Tensor | None = None,
               normalisation: str = "supervised", penalty: str = "l1") -> Tensor:
    """``L_r = 1/N sum_p |D_hat_p - D_p| W(p)``, N = number of pixels with ``W(p) = 1``.

    With ``weight`` (ablation L4, no binary map) the binary ``W`` is replaced by the association value
    ``w(p)``: ``L_r = 1/N sum_p w(p) |D_hat_p - D_p|`` over the N pixels of ``mask`` (those with ``w > 0``).

    The paper's sentence ("for each of the N image pixels p where W(p, r) is positive") is read as N
    counting the supervised pixels; the literal sum over all image pixels would instead scale the loss
    by the share of the image that W covers.

    The mean is pooled over all masked pixels of the batch. ``normalisation='image'`` divides by every pixel of the
    batch instead (the other reading of the paper's ``1/N sum_{p in I}``, weaker by the share of the image W covers).
    ``penalty='log_l1'`` compares log depths instead, ``|log D_hat_p - log D_p|`` (a relative error: a radar point
    at 60 m pulls no harder than one at 6 m with the same ratio; the paper's L_r is the metric ``l1``).
    The target is treated as a constant (detached):
    R4Dyn's gradient-preserving pseudo ground truth ``D = D_hat + Delta_j`` must be built by the caller from
    a detached prediction, so gradients flow only through ``depth_pred``.

    Args:
        depth_pred: ``(B, 1, H, W)`` predicted depth ``D_hat``, metres.
        radar_depth_target: ``(B, 1, H, W)`` expanded radar (pseudo ground truth) depth ``D``, metres; values
            outside the mask are ignored (may be 0, inf or NaN).
        mask: ``(B, 1, H, W)`` bool binary association map ``W``.
        weight: optional ``(B, 1, H, W)`` float per-pixel weight ``w(p)`` in [0, 1] (used only on ``mask``).

    Returns:
        Scalar L1 error in metres (``log_l1``: in log metres); exactly 0 with zero (not NaN) gradient when the mask
        is empty.
    """
    mask = mask.to(torch.bool)
    target = torch.where(mask, radar_depth_target.detach().to(depth_pred.dtype), depth_pred.detach())
    if penalty == "l1":
        err = (depth_pred - target).abs()
    elif penalty == "log_l1":  # depths are positive on the mask; the floor keeps a bad target from giving -inf
        err = (depth_pred.clamp(min=1e-3).log() - target.clamp(min=1e-3).log()).abs()
    else:
        raise ValueError(f"penalty must be 'l1' or 'log_l1', got {penalty!r}")
    diff = torch.where(mask, err, torch.zeros_like(depth_pred))
    if weight is not None:
        diff = diff * torch.where(mask, weight.detach().to(depth_pred.dtype), torch.zeros_like(depth_pred))
    if normalisation == "image":
        return diff.sum() / mask.numel()
    if normalisation != "supervised":
        raise ValueError(f"normalisation must be 'supervised' or 'image', got {normalisation!r}")
    return diff.sum() / mask.sum().clamp(min=1).to(depth_pred.dtype)


def radar_term(depth_pred: Tensor, radar_depth_target: Tensor, mask: Tensor, weight: Tensor | None,
               settings: Any = None) -> Tensor:
    """``L_r`` of one decoder scale under the settings of a training config's ``loss.radar`` section
    (:class:`r4dyn.train.config.RadarLossConfig`; None = its defaults): ``normalisation`` and ``penalty``. A
    variant of ``L_r`` is a value of that section read here, so the trainer passes the section through unchanged."""
    normalisation = getattr(settings, "normalisation", "supervised")
    return radar_loss(depth_pred, radar_depth_target, mask, weight, normalisation,
                      getattr(settings, "penalty", "l1"))
