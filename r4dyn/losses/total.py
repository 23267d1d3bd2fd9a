"""R4Dyn training objective ``L = L_p + lambda_1 L_s + lambda_2 L_v + lambda_3 L_r`` (paper Eq. final_loss).

Multi-scale scheme (Monodepth2 convention, paper section 3.1 "computed at each scale of the depth decoder,
after upsampling to full resolution"):

* For every decoder scale ``s`` (disparity at ``H / 2^s x W / 2^s``) the disparity is upsampled bilinearly to
  full resolution, converted to depth, and each source frame is warped into the target with the
  full-resolution intrinsics. ``L_p^(s)`` is the mean of the per-pixel minimum reprojection (automasked).
* ``L_s^(s)`` is the edge-aware smoothness of the scale's own (not upsampled) inverse depth against the target
  image downsampled to that scale (area interpolation), weighted by ``1 / 2^s``.
* ``L_r^(s)`` is the radar L1 on the upsampled full-resolution depth of scale ``s``.
* Every per-scale term is averaged over the scales; ``L_v`` does not depend on the scale.

Smoothness weight: the paper gives ``lambda_1 = 1e-3`` and does not mention a per-scale factor; the extra
``1 / 2^s`` comes from Monodepth2 (which R4Dyn builds on) and SPEC section 5 ("weight 1e-3 / 2^scale"). Here
``LossWeights.smoothness`` is the paper's ``lambda_1`` *without* that factor, and ``1 / 2^s`` is applied inside
``total_loss``: the reported ``smoothness`` component is ``mean_s L_s^(s) / 2^s``, so the effective weight of
scale ``s`` is ``1e-3 / 2^s``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor

from r4dyn.geometry import warp
from r4dyn.losses.photometric import min_reprojection, photometric_error
from r4dyn.losses.radar import radar_term
from r4dyn.losses.smoothness import smoothness
from r4dyn.losses.velocity import velocity_loss
from r4dyn.models.depth_decoder import disp_to_depth

# disp_to_depth lives with the depth decoder; re-exported here for the loss API.
__all__ = ["LossWeights", "combine_losses", "disp_to_depth", "total_loss"]


@dataclass(frozen=True)
class LossWeights:
    """Balancing coefficients of the paper (``lambda_1``, ``lambda_2``, ``lambda_3``).

    ``smoothness`` excludes the per-scale ``1 / 2^s`` factor (applied in :func:`total_loss`). Set ``radar`` to 0
    (or pass no radar target) before radar supervision is switched on (the paper enables it after epoch 30).
    """

    smoothness: float = 1e-3
    velocity: float = 0.02
    radar: float = 0.2


def combine_losses(
    photometric: Tensor | float,
    smoothness: Tensor | float,
    velocity: Tensor | float,
    radar: Tensor | float,
    weights: LossWeights | None = None,
) -> Tensor | float:
    """``L_p + w.smoothness * L_s + w.velocity * L_v + w.radar * L_r`` (scalars or 0-d tensors)."""
    w = weights if weights is not None else LossWeights()
    return photometric + w.smoothness * smoothness + w.velocity * velocity + w.radar * radar


def total_loss(
    target: Tensor,
    sources: Sequence[Tensor],
    poses: Sequence[Tensor],
    disps: Sequence[Tensor],
    K: Tensor,
    *,
    t_gt: Sequence[Tensor] | None = None,
    radar_depth: Tensor | None = None,
    radar_mask: Tensor | None = None,
    radar_weight: Tensor | None = None,
    radar: Any = None,
    weights: LossWeights | None = None,
    min_depth: float = 0.1,
    max_depth: float = 100.0,
    automask: bool = True,
    alpha: float = 0.85,
    generator: torch.Generator | None = None,
    maps: dict[str, Tensor] | None = None,
) -> tuple[Tensor, dict[str, Tensor]]:
    """Full R4Dyn loss for one batch.

    Args:
        target: ``(B, 3, H, W)`` target frame ``I_t``, intensities in ``[0, 1]``.
        sources: list over source frames (e.g. ``t-1, t+1``) of ``(B, 3, H, W)`` images ``I_s``.
        poses: list (same order) of ``(B, 4, 4)`` ``T_source_from_target`` (target camera -> source camera,
            metres), e.g. from ``models.pose.transformation_from_parameters``.
        disps: list over decoder scales ``s = 0..S-1`` of ``(B, 1, H_s, W_s)`` sigmoid disparities in
            ``[0, 1]`` (scale 0 = full resolution); converted with :func:`disp_to_depth`.
        K: ``(B, 3, 3)`` full-resolution intrinsics (pixels).
        t_gt: optional list (same order as ``poses``) of ``(B, 3)`` odometry translations for the same frame
            pairs, metres; the predicted translation is ``poses[i][:, :3, 3]`` (only norms are compared, so
            the direction convention of the transform does not matter). None: ``L_v = 0``.
        radar_depth: optional ``(B, 1, H, W)`` expanded radar depth target ``D``, metres (treated as constant).
        radar_mask: ``(B, 1, H, W)`` bool association map ``W``; required with ``radar_depth``.
        radar_weight: optional ``(B, 1, H, W)`` association value ``w`` weighting ``L_r`` on ``radar_mask``
            (ablation without the binary map, see :func:`r4dyn.losses.radar_loss`).
        radar: the settings of ``L_r``, a training config's ``loss.radar`` section
            (:class:`r4dyn.train.config.RadarLossConfig`; None = its defaults, the paper's reading): ``scales``
            ``all`` (every decoder scale, upsampled, averaged) or ``full`` (the full-resolution scale only; the
            paper states the multi-scale scheme for ``L_p`` and ``L_s``, not for ``L_r``); the rest is read by
            :func:`r4dyn.losses.radar.radar_term`.
        weights: :class:`LossWeights` (paper defaults).
        min_depth, max_depth: depth range of the disparity decoding, metres.
        automask: Monodepth2 automasking with identity reprojection errors.
        alpha: SSIM weight of the photometric error.
        generator: ``torch.Generator`` for the automask tie-breaking noise.
        maps: optional dict that receives detached maps of decoder scale 0 for logging: ``depth``
            ``(B, 1, H, W)`` metres and ``automask`` ``(B, 1, H, W)`` float (1 = pixel kept by the automask).

    Returns:
        ``(loss, components)``: ``loss`` is a 0-d tensor with gradients; ``components`` holds detached 0-d tensors
        ``loss``, ``photometric`` (``L_p``), ``smoothness`` (``mean_s L_s^(s) / 2^s``, before
        ``lambda_1``), ``velocity`` (``L_v``), ``radar`` (``L_r``) and ``automask_fraction`` (share of pixels
        kept by the automask, averaged over scales), such that ``loss == combine_losses(photometric,
        smoothness, velocity, radar, weights)``.
    """
    w = weights if weights is not None else LossWeights()
    if len(sources) != len(poses):
        raise ValueError(f"{len(sources)} source frames but {len(poses)} poses")
    if len(disps) == 0:
        raise ValueError("total_loss needs at least one disparity scale")
    if (radar_depth is None) != (radar_mask is None):
        raise ValueError("radar_depth and radar_mask must be given together")
    radar_scales = getattr(radar, "scales", "all")
    if radar_scales not in ("all", "full"):
        raise ValueError(f"radar scales must be 'all' or 'full', got {radar_scales!r}")
    h, w_img = target.shape[-2:]
    K_inv = torch.linalg.inv(K.to(target.dtype))

    identity_errors = [photometric_error(src, target, alpha) for src in sources] if automask else None

    zero = target.new_zeros(())
    l_p = zero
    l_s = zero
    l_r = zero
    mask_frac = zero
    for scale, disp in enumerate(disps):
        disp_full = F.interpolate(disp, size=(h, w_img), mode="bilinear", align_corners=False)
        _, depth_full = disp_to_depth(disp_full, min_depth, max_depth)
        errors = []
        for src, T in zip(sources, poses, strict=True):
            warped, _ = warp(src, depth_full, T, K, K_inv)
            errors.append(photometric_error(warped, target, alpha))
        loss_map, mask = min_reprojection(errors, identity_errors, automask=automask, generator=generator)
        l_p = l_p + loss_map.mean()
        mask_frac = mask_frac + mask.to(target.dtype).mean()
        if maps is not None and scale == 0:
            maps["depth"] = depth_full.detach()
            maps["automask"] = mask.detach().to(target.dtype).reshape(depth_full.shape)

        scaled_disp, _ = disp_to_depth(disp, min_depth, max_depth)
        if disp.shape[-2:] == target.shape[-2:]:
            img_s = target
        else:
            img_s = F.interpolate(target, size=disp.shape[-2:], mode="area")
        l_s = l_s + smoothness(scaled_disp, img_s) / (2**scale)

        if radar_depth is not None and radar_mask is not None and (radar_scales == "all" or scale == 0):
            l_r = l_r + radar_term(depth_full, radar_depth, radar_mask, radar_weight, radar)
    n = len(disps)
    l_p, l_s, mask_frac = l_p / n, l_s / n, mask_frac / n
    l_r = l_r / (n if radar_scales == "all" else 1)

    l_v = zero
    if t_gt is not None:
        if len(t_gt) != len(poses):
            raise ValueError(f"{len(t_gt)} odometry translations but {len(poses)} poses")
        l_v = sum((velocity_loss(T[:, :3, 3], t) for T, t in zip(poses, t_gt, strict=True)), zero) / len(poses)

    loss = combine_losses(l_p, l_s, l_v, l_r, w)
    # detached 0-d tensors: turning them into numbers costs a device sync, so that waits for the logger
    components = {"loss": loss.detach(), "photometric": l_p.detach(), "smoothness": l_s.detach(),
                  "velocity": l_v.detach(), "radar": l_r.detach(), "automask_fraction": mask_frac.detach()}
    return loss, components
