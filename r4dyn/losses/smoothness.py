"""Edge-aware disparity smoothness (Godard et al. 2017), as used by R4Dyn.

``L_s = mean_p |d_x d*| exp(-|d_x I|) + mean_p |d_y d*| exp(-|d_y I|)`` with ``d* = d / mean(d)`` the
mean-normalised inverse depth and the image gradient averaged over colour channels.
"""

from __future__ import annotations

from torch import Tensor

__all__ = ["smoothness"]


def smoothness(disp: Tensor, img: Tensor, eps: float = 1e-7) -> Tensor:
    """Edge-aware smoothness of a (mean-normalised) disparity map.

    Args:
        disp: ``(B, 1, H, W)`` disparity / inverse depth (any positive scale: it is divided by its per-sample
            mean over ``H, W``, so the loss is scale invariant).
        img: ``(B, C, H, W)`` image at the same resolution, intensities in ``[0, 1]``.
        eps: added to the mean before dividing.

    Returns:
        Scalar: mean over pixels of ``|dx d*| exp(-mean_c |dx I|)`` plus the same for y (forward differences
        between neighbouring pixels; ``H, W >= 2``). Units: 1/pixel of normalised disparity.
    """
    d = disp / (disp.mean(dim=(2, 3), keepdim=True) + eps)
    dx = (d[:, :, :, 1:] - d[:, :, :, :-1]).abs()
    dy = (d[:, :, 1:, :] - d[:, :, :-1, :]).abs()
    ix = (img[:, :, :, 1:] - img[:, :, :, :-1]).abs().mean(dim=1, keepdim=True)
    iy = (img[:, :, 1:, :] - img[:, :, :-1, :]).abs().mean(dim=1, keepdim=True)
    return (dx * (-ix).exp()).mean() + (dy * (-iy).exp()).mean()
