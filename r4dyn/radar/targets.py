"""Depth-gradient-preserving radar targets and the weak radar loss (R4Dyn section 3.2, eqs. 4-5).

For every supervised pixel p (binary map W(p) = 1) associated with the radar point r_j, j = j(p):

    Delta_j = D_radar(r_j) - D_hat(r_j)          (computed at the radar pixel r_j only)
    D(p)    = D_hat(p) + Delta_j                 (pseudo ground truth: the prediction shifted by Delta_j)

so the target keeps the predicted depth variations inside the object and moves them to the radar
depth. The target is a constant of the loss: both D_hat terms are detached, so in
L_r = 1/N sum_p |D_hat(p) - D(p)| W(p) the gradient flows through D_hat(p) of the first term only.

Tensors: depth maps (B,1,H,W) in metres at the resolution of the association maps (expand.py);
source_pixel (B,H,W) integer flat index row * W + col of the associated radar pixel r_j(p) (-1 where
W = 0); radar_depth (B,H,W) float metres d_j(p) (0 where W = 0); mask (B,H,W) bool W(p).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from r4dyn.radar.expand import AssociationMaps


def _as_b1hw(t: torch.Tensor) -> torch.Tensor:
    if t.dim() == 3:
        return t.unsqueeze(1)
    if t.dim() != 4 or t.shape[1] != 1:
        raise ValueError(f"expected (B,1,H,W) or (B,H,W), got {tuple(t.shape)}")
    return t


def depth_gradient_target(pred_depth: torch.Tensor, source_pixel: torch.Tensor, radar_depth: torch.Tensor,
                          mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Pseudo ground truth D = D_hat.detach() + (d_j - D_hat(r_j).detach()) on W, and W.

    pred_depth (B,1,H,W) metres; source_pixel, radar_depth, mask (B,H,W) or (B,1,H,W) as in the
    module docstring. Returns (target (B,1,H,W), detached, 0 where W = 0; mask (B,1,H,W) bool).
    """
    pred = _as_b1hw(pred_depth)
    b, _, h, w = pred.shape
    m = _as_b1hw(mask).to(torch.bool)
    src = _as_b1hw(source_pixel).to(device=pred.device, dtype=torch.long)
    d_r = _as_b1hw(radar_depth).to(device=pred.device, dtype=pred.dtype)
    if m.shape != pred.shape or src.shape != pred.shape or d_r.shape != pred.shape:
        raise ValueError(f"association maps {tuple(m.shape)} do not match the prediction {tuple(pred.shape)}")
    m = m.to(pred.device)
    p = pred.detach()
    at_r = torch.gather(p.reshape(b, h * w), 1, src.clamp(min=0).reshape(b, h * w)).reshape(b, 1, h, w)
    target = torch.where(m, p + (d_r - at_r), torch.zeros_like(p))
    return target, m


def stack_association_maps(maps: Sequence[AssociationMaps], device: torch.device | str | None = None
                           ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Batch per-sample AssociationMaps into tensors.

    Returns (source_pixel (B,H,W) int64, radar_depth (B,H,W) float32, mask (B,H,W) bool).
    """
    src = torch.from_numpy(np.stack([mp.source_pixel for mp in maps]).astype(np.int64))
    dep = torch.from_numpy(np.stack([mp.radar_depth for mp in maps]).astype(np.float32))
    msk = torch.from_numpy(np.stack([mp.mask for mp in maps]))
    return src.to(device), dep.to(device), msk.to(device)
