"""Pinhole camera geometry for view synthesis (back-projection, projection, inverse warping).

Conventions (used consistently by every function here):

* Pixel grid: ``u`` is the column index and ``v`` the row index; the centre of pixel ``(row=i, col=j)``
  lies at the integer coordinate ``(u, v) = (j, i)``. This is the OpenCV / calibration-file convention, so
  a principal point ``c_x = (W - 1) / 2`` is the image centre.
* Intrinsics ``K`` map camera coordinates (metres, x right, y down, z forward) to these pixel
  coordinates: ``[u, v, 1]^T ~ K [X, Y, Z]^T``.
* Sampling uses ``torch.nn.functional.grid_sample(..., align_corners=False)``. With
  ``align_corners=False`` the normalised coordinate -1 is the left *edge* of pixel 0 and +1 the right
  edge of pixel W-1, so the centre of pixel ``j`` is ``x_n = (2 j + 1) / W - 1``. :func:`pixels_to_grid`
  uses exactly this map, which makes identity warping sample every pixel at its own centre (bilinear
  weights 1/0), i.e. it reproduces the source exactly up to float rounding.
* Poses are 4x4 homogeneous rigid transforms. ``T_source_from_target`` maps a point expressed in the
  target camera frame into the source camera frame: ``p_s = R p_t + t``.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor

__all__ = [
    "backproject",
    "pixel_grid",
    "pixels_to_grid",
    "project",
    "project_to_pixels",
    "resize_intrinsics",
    "scale_intrinsics",
    "warp",
]


def pixel_grid(
    height: int, width: int, *, dtype: torch.dtype | None = None, device: torch.device | str | None = None
) -> Tensor:
    """Homogeneous pixel coordinates of an ``height x width`` image.

    Returns:
        ``(3, H*W)`` tensor of rows ``[u, v, 1]`` (pixels), flattened row-major (index ``i*W + j`` is
        row ``i``, column ``j``, with ``u = j`` and ``v = i``).
    """
    v, u = torch.meshgrid(
        torch.arange(height, dtype=dtype, device=device),
        torch.arange(width, dtype=dtype, device=device),
        indexing="ij",
    )
    ones = torch.ones_like(u)
    return torch.stack([u.reshape(-1), v.reshape(-1), ones.reshape(-1)], dim=0)


def backproject(depth: Tensor, K_inv: Tensor) -> Tensor:
    """Lift every pixel to a 3-D point in its camera frame.

    Args:
        depth: ``(B, 1, H, W)`` z-depth in metres (distance along the optical axis, not along the ray).
        K_inv: ``(B, 3, 3)`` inverse intrinsics (pixel -> normalised camera coordinates).

    Returns:
        ``(B, 3, H*W)`` points ``[X, Y, Z]`` in metres, ``Z == depth``, pixels flattened row-major.
    """
    b, _, h, w = depth.shape
    pix = pixel_grid(h, w, dtype=depth.dtype, device=depth.device)  # (3, N)
    rays = K_inv.to(depth.dtype) @ pix.unsqueeze(0)  # (B, 3, N); rays have z == 1 for a pinhole K
    return rays * depth.reshape(b, 1, h * w)


def project_to_pixels(points_cam: Tensor, K: Tensor, eps: float = 1e-7) -> tuple[Tensor, Tensor]:
    """Perspective projection to (unnormalised) pixel coordinates.

    Args:
        points_cam: ``(B, 3, N)`` points in the camera frame, metres.
        K: ``(B, 3, 3)`` intrinsics.
        eps: depths below ``eps`` are clamped to ``eps`` before the division (points behind the camera
            then land far outside the image; callers mask them with the returned ``z``).

    Returns:
        ``uv``: ``(B, 2, N)`` pixel coordinates ``[u, v]`` (pixel-centre-at-integer convention);
        ``z``: ``(B, 1, N)`` depth of each point in this camera, metres (unclamped).
    """
    cam = K.to(points_cam.dtype) @ points_cam  # (B, 3, N)
    z = cam[:, 2:3]
    uv = cam[:, :2] / z.clamp(min=eps)
    return uv, points_cam[:, 2:3]


def pixels_to_grid(uv: Tensor, height: int, width: int) -> Tensor:
    """Convert pixel coordinates to ``grid_sample`` coordinates for ``align_corners=False``.

    Args:
        uv: ``(B, 2, H*W)`` pixel coordinates ``[u, v]``, one per target pixel, row-major.
        height, width: size ``H, W`` of the image that will be *sampled* (and of the target grid).

    Returns:
        ``(B, H, W, 2)`` grid with ``x_n = (2u + 1) / W - 1``, ``y_n = (2v + 1) / H - 1``; pixel centres
        map to the centres of ``grid_sample``'s cells, the image extent ``[-0.5, W - 0.5]`` to ``[-1, 1]``.
    """
    b = uv.shape[0]
    x = (2.0 * uv[:, 0] + 1.0) / width - 1.0
    y = (2.0 * uv[:, 1] + 1.0) / height - 1.0
    return torch.stack([x, y], dim=-1).reshape(b, height, width, 2)


def project(points_cam: Tensor, K: Tensor, height: int, width: int, eps: float = 1e-7) -> Tensor:
    """Project camera-frame points to a normalised sampling grid.

    Args:
        points_cam: ``(B, 3, H*W)`` points (metres), one per target pixel, row-major.
        K: ``(B, 3, 3)`` intrinsics of the camera the points are expressed in.
        height, width: image size ``H, W``.
        eps: minimum depth used in the perspective division.

    Returns:
        ``(B, H, W, 2)`` coordinates in ``[-1, 1]`` (inside the image) for
        ``F.grid_sample(..., align_corners=False)``; last dim is ``(x, y)``.
    """
    uv, _ = project_to_pixels(points_cam, K, eps)
    return pixels_to_grid(uv, height, width)


def warp(
    source: Tensor,
    depth: Tensor,
    T_source_from_target: Tensor,
    K: Tensor,
    K_inv: Tensor | None = None,
    *,
    padding_mode: str = "border",
    eps: float = 1e-7,
) -> tuple[Tensor, Tensor]:
    """Inverse-warp a source image into the target view (bilinear, differentiable).

    For each target pixel, lift it with the target ``depth``, move it into the source camera with
    ``T_source_from_target`` and sample ``source`` where it projects.

    Args:
        source: ``(B, C, H, W)`` source image.
        depth: ``(B, 1, H, W)`` target-view z-depth, metres.
        T_source_from_target: ``(B, 4, 4)`` rigid transform, target camera frame -> source camera frame.
        K: ``(B, 3, 3)`` intrinsics at resolution ``H x W`` (same camera for target and source).
        K_inv: optional ``(B, 3, 3)`` precomputed inverse of ``K``.
        padding_mode: ``grid_sample`` padding for samples outside the source image.
        eps: minimum depth used in the perspective division.

    Returns:
        ``warped``: ``(B, C, H, W)`` source resampled into the target view;
        ``valid``: ``(B, 1, H, W)`` bool, True where the projection lies inside the source image extent
        (``-0.5 <= u <= W - 0.5``, same for ``v``) and in front of the source camera (``z > eps``).
    """
    b, _, h, w = depth.shape
    dtype = source.dtype
    K = K.to(dtype)
    if K_inv is None:
        K_inv = torch.linalg.inv(K)
    points = backproject(depth.to(dtype), K_inv.to(dtype))  # (B, 3, N) target frame
    T = T_source_from_target.to(dtype)
    points_src = T[:, :3, :3] @ points + T[:, :3, 3:4]
    uv, z = project_to_pixels(points_src, K, eps)
    grid = pixels_to_grid(uv, h, w)
    warped = F.grid_sample(source, grid, mode="bilinear", padding_mode=padding_mode, align_corners=False)
    inside = (grid.abs() <= 1.0).all(dim=-1).unsqueeze(1)  # (B, 1, H, W)
    in_front = (z > eps).reshape(b, 1, h, w)
    return warped, inside & in_front


def scale_intrinsics(K: Tensor, factor: float | Sequence[float], *, half_pixel: bool = True) -> Tensor:
    """Intrinsics of the same camera after resizing its image by ``factor``.

    Args:
        K: ``(..., 3, 3)`` intrinsics (pixels), e.g. ``(3, 3)`` or ``(B, 3, 3)``.
        factor: new size / old size; a float, or ``(s_x, s_y)`` for width and height separately
            (e.g. ``(W_new / W_old, H_new / H_old)``).
        half_pixel: with the module's pixel-centre-at-integer convention and an image resized by
            area / ``align_corners=False`` interpolation, new pixel ``j`` covers old coordinate
            ``(j + 0.5) / s - 0.5``, hence ``c' = s (c + 0.5) - 0.5`` (default, exact). ``False`` gives
            the plain ``c' = s c`` scaling (pixel-corner convention).

    Returns:
        New ``(..., 3, 3)`` tensor (``K`` is not modified): ``f_x' = s_x f_x``, ``f_y' = s_y f_y``, skew
        scaled by ``s_x``, principal point as above.
    """
    if isinstance(factor, (int, float)):
        sx = sy = float(factor)
    else:
        sx, sy = (float(f) for f in factor)
    out = K.clone()
    out[..., 0, :] = K[..., 0, :] * sx
    out[..., 1, :] = K[..., 1, :] * sy
    if half_pixel:
        # Row 0 of K times [X, Y, Z] gives u*Z; with the bottom row [0, 0, 1] the principal point is the
        # affine offset, so shift it in pixel units.
        out[..., 0, 2] = out[..., 0, 2] + 0.5 * sx - 0.5
        out[..., 1, 2] = out[..., 1, 2] + 0.5 * sy - 0.5
    return out


def resize_intrinsics(K: Tensor, orig_wh: tuple[int, int], size_wh: tuple[int, int], half_pixel: bool = True) -> Tensor:
    """Intrinsics after resizing ``orig_wh`` to ``size_wh`` (no crop), ``s_x = W/W0``, ``s_y = H/H0``.

    ``half_pixel=True`` (default, exact for area resizing with pixel centres at integer coordinates, the
    ``r4dyn.geometry`` convention): ``f' = s f``, ``c' = s (c + 0.5) - 0.5``. ``half_pixel=False``: the plain
    ``K' = diag(s_x, s_y, 1) K`` (pixel-corner convention, differs by ``0.5 (1 - s)`` px in the principal point).
    """
    sx = size_wh[0] / orig_wh[0]
    sy = size_wh[1] / orig_wh[1]
    return scale_intrinsics(K, (sx, sy), half_pixel=half_pixel)
