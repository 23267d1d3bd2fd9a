"""Photometric reconstruction error (SSIM + L1) and the per-pixel minimum reprojection with automasking.

Equations (R4Dyn supplementary, after Godard et al.):

* ``pe(I_t, I_hat) = alpha / 2 * (1 - SSIM(I_t, I_hat)) + (1 - alpha) * |I_t - I_hat|_1`` with
  ``alpha = 0.85``; here ``(1 - SSIM) / 2`` is clamped to ``[0, 1]`` (SPEC section 5) and both terms are
  averaged over colour channels.
* ``L_p = min_s pe(I_t, I_hat_{s->t})``; automask ``M_a = min_s pe(I_t, I_s) > min_s pe(I_t, I_hat_{s->t})``.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor

__all__ = ["SSIM_C1", "SSIM_C2", "min_reprojection", "photometric_error", "ssim", "ssim_loss"]

SSIM_C1: float = 0.01**2
"""SSIM luminance stabiliser for images in [0, 1] (``(K1 L)^2`` with ``K1 = 0.01``, ``L = 1``)."""
SSIM_C2: float = 0.03**2
"""SSIM contrast/structure stabiliser (``(K2 L)^2`` with ``K2 = 0.03``)."""


def _local_mean(x: Tensor) -> Tensor:
    """3x3 box filter with reflection padding 1: ``(B, C, H, W) -> (B, C, H, W)`` (needs H, W >= 2)."""
    return F.avg_pool2d(F.pad(x, (1, 1, 1, 1), mode="reflect"), kernel_size=3, stride=1)


def ssim(x: Tensor, y: Tensor, c1: float = SSIM_C1, c2: float = SSIM_C2) -> Tensor:
    """Per-pixel SSIM index over 3x3 windows (uniform weights, reflection padding 1).

    ``SSIM = (2 mu_x mu_y + C1)(2 sigma_xy + C2) / ((mu_x^2 + mu_y^2 + C1)(sigma_x^2 + sigma_y^2 + C2))``
    with local means / (biased) variances / covariance from the 3x3 box filter.

    Args:
        x, y: ``(B, C, H, W)`` images, intensities in ``[0, 1]`` (the constants assume that range),
            ``H, W >= 2``.

    Returns:
        ``(B, C, H, W)`` SSIM index (1 for identical images; dimensionless).
    """
    mu_x = _local_mean(x)
    mu_y = _local_mean(y)
    sigma_x = _local_mean(x * x) - mu_x * mu_x
    sigma_y = _local_mean(y * y) - mu_y * mu_y
    sigma_xy = _local_mean(x * y) - mu_x * mu_y
    num = (2.0 * mu_x * mu_y + c1) * (2.0 * sigma_xy + c2)
    den = (mu_x * mu_x + mu_y * mu_y + c1) * (sigma_x + sigma_y + c2)
    return num / den


def ssim_loss(x: Tensor, y: Tensor) -> Tensor:
    """SSIM dissimilarity ``clamp((1 - SSIM(x, y)) / 2, 0, 1)``: ``(B, C, H, W)``, 0 for identical images."""
    return torch.clamp((1.0 - ssim(x, y)) / 2.0, 0.0, 1.0)


def photometric_error(pred: Tensor, target: Tensor, alpha: float = 0.85) -> Tensor:
    """Per-pixel photometric error ``pe``.

    Args:
        pred: ``(B, C, H, W)`` reconstructed (warped) image, intensities in ``[0, 1]``.
        target: ``(B, C, H, W)`` target image.
        alpha: SSIM weight (0.85 in the paper).

    Returns:
        ``(B, 1, H, W)``: ``alpha * mean_c clamp((1 - SSIM) / 2, 0, 1) + (1 - alpha) * mean_c |pred - target|``
        (intensity units).
    """
    l1 = (pred - target).abs().mean(dim=1, keepdim=True)
    s = ssim_loss(pred, target).mean(dim=1, keepdim=True)
    return alpha * s + (1.0 - alpha) * l1


def min_reprojection(
    errors: Sequence[Tensor],
    identity_errors: Sequence[Tensor] | None = None,
    automask: bool = True,
    rng_noise: float = 1e-5,
    generator: torch.Generator | None = None,
) -> tuple[Tensor, Tensor]:
    """Per-pixel minimum reprojection error with Monodepth2-style automasking.

    With ``automask`` and ``identity_errors`` given, the identity errors (un-warped sources vs target,
    plus ``rng_noise * N(0, 1)`` noise to break ties, e.g. in texture-less regions) join the per-pixel
    minimum. A pixel is kept (mask True) where a warped source wins, i.e. where
    ``min_s pe(I_t, I_s) > min_s pe(I_t, I_hat_{s->t})``. Where an identity error wins, the returned loss is
    that identity error, which carries no gradient to depth or pose, so the pixel is effectively masked
    out while the loss keeps Monodepth2's "mean over all pixels" normalisation.

    Args:
        errors: list over sources of ``(B, 1, H, W)`` photometric errors of the warped sources.
        identity_errors: list over sources of ``(B, 1, H, W)`` errors of the un-warped sources, or None.
        automask: whether to use the identity errors; if False (or they are None) the mask is all True.
        rng_noise: standard deviation of the tie-breaking noise added to the identity errors.
        generator: optional ``torch.Generator`` for that noise (deterministic tests). The noise is drawn
            on the generator's device and moved to the errors' device.

    Returns:
        ``loss_map``: ``(B, 1, H, W)`` per-pixel minimum;
        ``mask``: ``(B, 1, H, W)`` bool automask (True = pixel contributes through a warped source).
    """
    if len(errors) == 0:
        raise ValueError("min_reprojection needs at least one reprojection error map")
    reproj = torch.cat(list(errors), dim=1)  # (B, S, H, W)
    if not automask or identity_errors is None or len(identity_errors) == 0:
        loss_map = reproj.min(dim=1, keepdim=True).values
        return loss_map, torch.ones_like(loss_map, dtype=torch.bool)
    ident = torch.cat(list(identity_errors), dim=1)
    if rng_noise > 0:
        noise_device = generator.device if generator is not None else ident.device
        noise = torch.randn(ident.shape, generator=generator, dtype=ident.dtype, device=noise_device)
        ident = ident + rng_noise * noise.to(ident.device)
    combined = torch.cat([ident, reproj], dim=1)
    loss_map, idx = combined.min(dim=1, keepdim=True)
    return loss_map, idx >= ident.shape[1]
