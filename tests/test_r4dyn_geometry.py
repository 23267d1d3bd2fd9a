"""Known-answer tests for r4dyn.geometry (back-projection, projection, inverse warping, intrinsics scaling)."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from r4dyn.geometry import (
    backproject,
    pixel_grid,
    pixels_to_grid,
    project,
    project_to_pixels,
    scale_intrinsics,
    warp,
)

H, W = 12, 20  # non-square so that a row/column mix-up fails


def _K(b: int = 2, fx: float = 30.0, fy: float = 25.0, cx: float = 9.5, cy: float = 5.5) -> torch.Tensor:
    K = torch.tensor([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=torch.float64)
    return K.expand(b, 3, 3).clone()


def _translation(b: int, tx: float = 0.0, ty: float = 0.0, tz: float = 0.0) -> torch.Tensor:
    T = torch.eye(4, dtype=torch.float64).expand(b, 4, 4).clone()
    T[:, 0, 3], T[:, 1, 3], T[:, 2, 3] = tx, ty, tz
    return T


def test_pixel_grid_convention():
    pix = pixel_grid(2, 3)
    # row-major: index i*W + j -> (u=j, v=i, 1)
    expected = torch.tensor([[0, 1, 2, 0, 1, 2], [0, 0, 0, 1, 1, 1], [1, 1, 1, 1, 1, 1]], dtype=pix.dtype)
    assert torch.equal(pix, expected)


def test_backproject_known_point():
    K = _K(1)
    depth = torch.full((1, 1, H, W), 4.0, dtype=torch.float64)
    pts = backproject(depth, torch.linalg.inv(K)).reshape(1, 3, H, W)
    # pixel (row 2, col 15): X = (15 - 9.5) * 4 / 30, Y = (2 - 5.5) * 4 / 25, Z = 4
    assert torch.allclose(pts[0, :, 2, 15], torch.tensor([5.5 * 4 / 30, -3.5 * 4 / 25, 4.0], dtype=torch.float64))
    # the principal point is the centre of a 20x12 image under the pixel-centre-at-integer convention
    assert torch.allclose(pts[0, :2].mean(dim=(1, 2)), torch.zeros(2, dtype=torch.float64), atol=1e-12)


def test_backproject_then_project_is_identity_on_pixels():
    g = torch.Generator().manual_seed(0)
    K = _K(2)
    depth = 0.5 + 50.0 * torch.rand(2, 1, H, W, generator=g, dtype=torch.float64)
    pts = backproject(depth, torch.linalg.inv(K))
    uv, z = project_to_pixels(pts, K)
    pix = pixel_grid(H, W, dtype=torch.float64)[:2]
    assert torch.allclose(uv, pix.expand_as(uv), atol=1e-9)
    assert torch.allclose(z.reshape_as(depth), depth)
    # normalised grid: pixel centres map to (2u + 1) / W - 1, the cell centres of align_corners=False
    grid = project(pts, K, H, W)
    assert grid.shape == (2, H, W, 2)
    jj = torch.arange(W, dtype=torch.float64)
    ii = torch.arange(H, dtype=torch.float64)
    assert torch.allclose(grid[0, 3, :, 0], (2 * jj + 1) / W - 1, atol=1e-9)
    assert torch.allclose(grid[1, :, 7, 1], (2 * ii + 1) / H - 1, atol=1e-9)
    # the image extent [-0.5, W - 0.5] maps to [-1, 1]
    edge = pixels_to_grid(torch.tensor([[[-0.5] * (H * W), [H - 0.5] * (H * W)]]), H, W)
    assert torch.allclose(edge[..., 0], torch.tensor(-1.0)) and torch.allclose(edge[..., 1], torch.tensor(1.0))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_identity_pose_reproduces_source(dtype):
    g = torch.Generator().manual_seed(1)
    src = torch.rand(2, 3, H, W, generator=g).to(dtype)
    depth = (0.2 + 80.0 * torch.rand(2, 1, H, W, generator=g)).to(dtype)
    warped, valid = warp(src, depth, torch.eye(4).expand(2, 4, 4).to(dtype), _K(2).to(dtype))
    assert warped.dtype == dtype and valid.dtype == torch.bool
    assert torch.allclose(warped, src, atol=1e-5, rtol=0)
    assert valid.all()


@pytest.mark.parametrize("shift", [2.0, 1.5])
def test_x_translation_shifts_ramp_by_fb_over_z(shift):
    fx, Z = 30.0, 6.0
    b = shift * Z / fx  # baseline so that f * b / Z == shift pixels
    ramp = torch.arange(W, dtype=torch.float64).expand(1, 1, H, W) * 0.04 + 0.1  # intensity = 0.04 u + 0.1
    src = ramp.expand(2, 3, H, W).clone()
    depth = torch.full((2, 1, H, W), Z, dtype=torch.float64)
    # the source camera sits at +b along x of the target camera: p_s = p_t - (b, 0, 0)
    warped, valid = warp(src, depth, _translation(2, tx=-b), _K(2, fx=fx))
    # target pixel u samples the source at u - f b / Z: the image content moves right by `shift` pixels
    n = math.ceil(shift)
    expected = ramp[..., n:] - 0.04 * shift
    assert torch.allclose(warped[..., n:], expected.expand_as(warped[..., n:]), atol=1e-9)
    # valid iff the sample point u - shift lies inside the source extent [-0.5, W - 0.5]
    u = torch.arange(W, dtype=torch.float64)
    assert torch.equal(valid[0, 0, 0], u - shift >= -0.5)


def test_y_translation_shifts_rows():
    fy, Z, shift = 25.0, 5.0, 3.0
    ramp = torch.arange(H, dtype=torch.float64).reshape(1, 1, H, 1).expand(1, 1, H, W) * 0.05
    depth = torch.full((1, 1, H, W), Z, dtype=torch.float64)
    warped, valid = warp(ramp, depth, _translation(1, ty=shift * Z / fy), _K(1, fy=fy))
    # p_s = p_t + (0, b, 0): v_s = v_t + f b / Z, content moves up by `shift` rows
    assert torch.allclose(warped[..., : H - 3, :], ramp[..., 3:, :], atol=1e-9)
    assert valid[..., : H - 3, :].all() and not valid[..., H - 3 :, :].any()


def test_points_behind_source_camera_are_invalid():
    depth = torch.full((1, 1, H, W), 2.0, dtype=torch.float64)
    src = torch.rand(1, 1, H, W, dtype=torch.float64)
    _, valid = warp(src, depth, _translation(1, tz=-3.0), _K(1))
    assert not valid.any()


def test_warp_is_differentiable_wrt_depth_and_pose():
    g = torch.Generator().manual_seed(2)
    src = torch.rand(1, 3, H, W, generator=g, dtype=torch.float64)
    depth = torch.full((1, 1, H, W), 5.0, dtype=torch.float64, requires_grad=True)
    T = _translation(1, tx=0.3).requires_grad_(True)
    warped, _ = warp(src, depth, T, _K(1))
    warped.sum().backward()
    assert torch.isfinite(depth.grad).all() and depth.grad.abs().sum() > 0
    assert torch.isfinite(T.grad).all() and T.grad[0, 0, 3] != 0


def test_scale_intrinsics_half_pixel_matches_area_resize():
    K = _K(1, fx=40.0, fy=30.0, cx=9.5, cy=5.5)
    Ks = scale_intrinsics(K, 0.5)
    assert torch.allclose(Ks[0], torch.tensor([[20.0, 0, 4.5], [0, 15.0, 2.5], [0, 0, 1]], dtype=torch.float64))
    assert torch.equal(K, _K(1, fx=40.0, fy=30.0))  # input untouched
    # a horizontal ramp image u -> u keeps being "u" in old-pixel units after an area 2x downsample:
    # new pixel j holds the mean of old columns 2j, 2j+1 = 2j + 0.5 = (j + 0.5) / s - 0.5
    u_old = torch.arange(W, dtype=torch.float64).expand(1, 1, H, W)
    small = F.interpolate(u_old, scale_factor=0.5, mode="area")
    jj = torch.arange(W // 2, dtype=torch.float64)
    assert torch.allclose(small[0, 0, 0], (jj + 0.5) / 0.5 - 0.5)
    # so a 3-D point projects consistently: u_new = s (u_old + 0.5) - 0.5
    p = torch.tensor([[[1.2], [-0.7], [6.0]]], dtype=torch.float64)
    uv_old, _ = project_to_pixels(p, K)
    uv_new, _ = project_to_pixels(p, Ks)
    assert torch.allclose(uv_new, 0.5 * (uv_old + 0.5) - 0.5)


def test_scale_intrinsics_anisotropic_plain_and_roundtrip():
    K = _K(3)
    Kp = scale_intrinsics(K, (0.25, 0.5), half_pixel=False)
    assert torch.allclose(Kp[:, 0], K[:, 0] * 0.25) and torch.allclose(Kp[:, 1], K[:, 1] * 0.5)
    assert torch.allclose(scale_intrinsics(scale_intrinsics(K, (0.25, 0.5)), (4.0, 2.0)), K)
    assert scale_intrinsics(K[0], 2.0).shape == (3, 3)
