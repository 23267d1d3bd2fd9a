"""Hand-computed known answers for the R4Dyn losses (photometric, automask, smoothness, velocity, radar, total)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from r4dyn.losses import (
    LossWeights,
    combine_losses,
    disp_to_depth,
    min_reprojection,
    photometric_error,
    radar_loss,
    smoothness,
    ssim,
    ssim_loss,
    total_loss,
    velocity_loss,
)

C1, C2 = 0.01**2, 0.03**2
F64 = torch.float64


def _ssim_reference(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Independent SSIM: explicit 3x3 windows over a reflection-padded (no edge repeat) image, (H, W) arrays."""
    xp, yp = np.pad(x, 1, mode="reflect"), np.pad(y, 1, mode="reflect")
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        for j in range(x.shape[1]):
            wx, wy = xp[i : i + 3, j : j + 3], yp[i : i + 3, j : j + 3]
            mx, my = wx.mean(), wy.mean()
            vx, vy = ((wx - mx) ** 2).mean(), ((wy - my) ** 2).mean()
            cxy = ((wx - mx) * (wy - my)).mean()
            out[i, j] = (2 * mx * my + C1) * (2 * cxy + C2) / ((mx**2 + my**2 + C1) * (vx + vy + C2))
    return out


def _const_ssim_loss(a: float, b: float) -> float:
    """SSIM loss of two constant images: the variance terms vanish and only luminance remains."""
    s = (2 * a * b + C1) / (a * a + b * b + C1)
    return min(max((1 - s) / 2, 0.0), 1.0)


# --------------------------------------------------------------------------------------------- photometric


def test_ssim_of_image_with_itself_is_one():
    x = torch.rand(2, 3, 7, 9, generator=torch.Generator().manual_seed(0), dtype=F64)
    assert torch.allclose(ssim(x, x), torch.ones_like(x), atol=1e-12)
    assert torch.allclose(ssim_loss(x, x), torch.zeros_like(x), atol=1e-12)


def test_ssim_constant_3x3_by_hand():
    x = torch.full((1, 1, 3, 3), 0.5, dtype=F64)
    y = torch.full((1, 1, 3, 3), 0.7, dtype=F64)
    # mu_x = 0.5, mu_y = 0.7, all sigma terms 0 -> SSIM = (2 * 0.35 + C1) / (0.25 + 0.49 + C1)
    expected = (0.7 + C1) / (0.74 + C1)
    assert torch.allclose(ssim(x, y), torch.full_like(x, expected), atol=1e-10)
    assert torch.allclose(ssim_loss(x, y), torch.full_like(x, (1 - expected) / 2), atol=1e-10)
    assert ssim_loss(x, y).shape == (1, 1, 3, 3)


def test_ssim_matches_independent_reference_on_texture():
    g = torch.Generator().manual_seed(3)
    x = torch.rand(1, 1, 5, 6, generator=g, dtype=F64)
    y = (0.6 * x + 0.4 * torch.rand(1, 1, 5, 6, generator=g, dtype=F64)).clamp(0, 1)
    ref = _ssim_reference(x[0, 0].numpy(), y[0, 0].numpy())
    np.testing.assert_allclose(ssim(x, y)[0, 0].numpy(), ref, rtol=1e-10, atol=1e-12)


def test_ssim_loss_is_clamped_to_unit_interval():
    x = torch.rand(1, 1, 6, 6, generator=torch.Generator().manual_seed(4), dtype=F64)
    loss = ssim_loss(x, 1 - x)  # anti-correlated: SSIM < 0
    assert (loss >= 0).all() and (loss <= 1).all() and (loss > 0.5).any()


def test_photometric_error_constant_offset():
    target = torch.full((2, 3, 4, 5), 0.4, dtype=F64)
    pred = target + 0.2
    pe = photometric_error(pred, target)
    assert pe.shape == (2, 1, 4, 5)
    expected = 0.85 * _const_ssim_loss(0.6, 0.4) + 0.15 * 0.2
    assert torch.allclose(pe, torch.full_like(pe, expected), atol=1e-10)
    # alpha = 0 is pure L1, averaged over channels
    pred2 = target.clone()
    pred2[:, 0] += 0.3
    assert torch.allclose(photometric_error(pred2, target, alpha=0.0), torch.full_like(pe, 0.1), atol=1e-12)


def test_min_reprojection_minimum_and_automask():
    e1 = torch.tensor([[[[0.10, 0.50], [0.30, 0.20]]]], dtype=F64)
    e2 = torch.tensor([[[[0.40, 0.20], [0.35, 0.60]]]], dtype=F64)
    i1 = torch.tensor([[[[0.05, 0.90], [0.90, 0.90]]]], dtype=F64)
    i2 = torch.tensor([[[[0.90, 0.90], [0.25, 0.90]]]], dtype=F64)
    loss, mask = min_reprojection([e1, e2], [i1, i2], rng_noise=0.0)
    assert torch.allclose(loss, torch.tensor([[[[0.05, 0.20], [0.25, 0.20]]]], dtype=F64))
    # identity error smaller at (0, 0) (i1) and (1, 0) (i2): masked out there
    assert torch.equal(mask, torch.tensor([[[[False, True], [False, True]]]]))
    # no automask: plain minimum over warped sources, everything kept
    loss, mask = min_reprojection([e1, e2], [i1, i2], automask=False)
    assert torch.allclose(loss, torch.minimum(e1, e2)) and mask.all()
    loss, mask = min_reprojection([e1, e2], None)
    assert torch.allclose(loss, torch.minimum(e1, e2)) and mask.all() and mask.dtype == torch.bool


def test_min_reprojection_noise_is_deterministic_and_breaks_ties():
    e = torch.full((2, 1, 8, 8), 0.3, dtype=F64)
    out_a = min_reprojection([e], [e.clone()], generator=torch.Generator().manual_seed(7))
    out_b = min_reprojection([e], [e.clone()], generator=torch.Generator().manual_seed(7))
    assert torch.equal(out_a[0], out_b[0]) and torch.equal(out_a[1], out_b[1])
    loss, mask = out_a
    # exact ties: the noisy identity wins where its noise is negative, i.e. roughly half of the pixels
    assert 0.2 < mask.double().mean() < 0.8
    assert (loss - 0.3).abs().max() < 1e-4
    assert torch.allclose(loss[mask], e[mask])


# --------------------------------------------------------------------------------------------- smoothness


def test_smoothness_constant_disparity_is_zero():
    img = torch.rand(2, 3, 6, 7, generator=torch.Generator().manual_seed(5), dtype=F64)
    assert smoothness(torch.full((2, 1, 6, 7), 0.3, dtype=F64), img).abs() < 1e-12


def test_smoothness_ramp_on_flat_image_is_slope_over_mean():
    h, w, slope, offset = 5, 8, 0.02, 0.1
    disp = (offset + slope * torch.arange(w, dtype=F64)).expand(1, 1, h, w)
    mean = offset + slope * (w - 1) / 2
    flat = torch.full((1, 3, h, w), 0.5, dtype=F64)
    assert torch.isclose(smoothness(disp, flat), torch.tensor(slope / mean, dtype=F64), rtol=1e-6)
    # scale invariance from the mean normalisation
    assert torch.isclose(smoothness(7.0 * disp, flat), torch.tensor(slope / mean, dtype=F64), rtol=1e-6)
    # same ramp along y
    assert torch.isclose(
        smoothness(disp.transpose(2, 3), flat.transpose(2, 3)), torch.tensor(slope / mean, dtype=F64), rtol=1e-6
    )


def test_smoothness_edge_aware_weight():
    h, w, slope, g = 4, 6, 0.05, 0.1
    disp = (1.0 + slope * torch.arange(w, dtype=F64)).expand(1, 1, h, w)
    mean = 1.0 + slope * (w - 1) / 2
    img = (g * torch.arange(w, dtype=F64)).expand(1, 3, h, w).clone()
    img[:, 1] = 0.5 * img[:, 1]  # channel gradients g, g/2, g -> mean |dx I| = 5g/6
    expected = slope / mean * np.exp(-5 * g / 6)
    assert torch.isclose(smoothness(disp, img), torch.tensor(expected, dtype=F64), rtol=1e-6)


# ----------------------------------------------------------------------------------------------- velocity


def test_velocity_loss_known_answer():
    assert torch.isclose(
        velocity_loss(torch.tensor([[3.0, 4.0, 0.0]]), torch.tensor([[0.0, 0.0, 2.0]])), torch.tensor(3.0)
    )
    t_pred = torch.tensor([[3.0, 4.0, 0.0], [1.0, 0.0, 0.0]])
    t_gt = torch.tensor([[0.0, 0.0, 2.0], [0.0, 0.0, 0.0]])
    assert torch.isclose(velocity_loss(t_pred, t_gt), torch.tensor(2.0))


def test_velocity_loss_gradient_finite_at_zero():
    t_pred = torch.zeros(2, 3, requires_grad=True)
    velocity_loss(t_pred, torch.tensor([[0.0, 1.0, 0.0], [0.0, 0.0, 2.0]])).backward()
    assert torch.isfinite(t_pred.grad).all()


# -------------------------------------------------------------------------------------------------- radar


def test_radar_loss_2x2_by_hand():
    pred = torch.tensor([[[[1.0, 2.0], [3.0, 4.0]]]], dtype=F64, requires_grad=True)
    target = torch.tensor([[[[1.5, 0.0], [5.0, float("nan")]]]], dtype=F64, requires_grad=True)
    mask = torch.tensor([[[[True, False], [True, False]]]])
    loss = radar_loss(pred, target, mask)
    assert torch.isclose(loss, torch.tensor((0.5 + 2.0) / 2, dtype=F64))
    loss.backward()
    assert torch.allclose(pred.grad, torch.tensor([[[[-0.5, 0.0], [-0.5, 0.0]]]], dtype=F64))
    assert target.grad is None  # gradient only through the prediction


def test_log_l1_radar_penalty_by_hand_and_through_the_config():
    """loss.radar.penalty: log_l1 compares log depths: 10 m against 20 m and 30 m against 15 m are both ln 2 off, so
    the mean is ln 2 (the metric l1 would give 12.5 m); the gradient at a pixel is sign / D_hat / N."""
    from r4dyn.losses.radar import radar_term
    from r4dyn.train import load_preset

    pred = torch.tensor([[[[10.0, 30.0], [1.0, 7.0]]]], dtype=F64, requires_grad=True)
    target = torch.tensor([[[[20.0, 15.0], [0.0, 7.0]]]], dtype=F64)
    mask = torch.tensor([[[[True, True], [False, False]]]])
    loss = radar_loss(pred, target, mask, penalty="log_l1")
    assert loss.item() == pytest.approx(np.log(2.0))
    loss.backward()
    assert torch.allclose(pred.grad, torch.tensor([[[[-1 / 10 / 2, 1 / 30 / 2], [0.0, 0.0]]]], dtype=F64))
    assert radar_loss(pred, target, mask).item() == pytest.approx(12.5)
    cfg = load_preset("r4dyn-l").replace({"loss.radar.penalty": "log_l1"})
    assert radar_term(pred, target, mask, None, cfg.loss.radar).item() == pytest.approx(np.log(2.0))
    assert radar_term(pred, target, mask, None, load_preset("r4dyn-l").loss.radar).item() == pytest.approx(12.5)
    with pytest.raises(ValueError, match="loss.radar.penalty must be one of l1, log_l1"):
        load_preset("r4dyn-l").replace({"loss.radar.penalty": "l2"})


def test_radar_loss_empty_mask_is_zero_without_nan():
    pred = torch.rand(2, 1, 3, 4, dtype=F64, requires_grad=True)
    target = torch.full((2, 1, 3, 4), float("nan"), dtype=F64)
    loss = radar_loss(pred, target, torch.zeros(2, 1, 3, 4, dtype=torch.bool))
    assert loss.item() == 0.0
    loss.backward()
    assert torch.equal(pred.grad, torch.zeros_like(pred))


def test_radar_loss_pools_over_batch():
    pred = torch.zeros(2, 1, 1, 2, dtype=F64)
    target = torch.tensor([1.0, 2.0, 3.0, 4.0], dtype=F64).reshape(2, 1, 1, 2)
    mask = torch.tensor([True, False, True, True]).reshape(2, 1, 1, 2)
    assert torch.isclose(radar_loss(pred, target, mask), torch.tensor(8.0 / 3.0, dtype=F64))


# -------------------------------------------------------------------------------------------------- total


def test_loss_weights_are_the_papers_and_frozen():
    w = LossWeights()
    assert (w.smoothness, w.velocity, w.radar) == (1e-3, 0.02, 0.2)
    with pytest.raises(dataclasses.FrozenInstanceError):
        w.radar = 1.0  # type: ignore[misc]
    assert combine_losses(1.0, 2.0, 3.0, 4.0) == pytest.approx(1.0 + 2e-3 + 0.06 + 0.8)
    assert combine_losses(1.0, 2.0, 3.0, 4.0, LossWeights(radar=0.0)) == pytest.approx(1.0 + 2e-3 + 0.06)


def test_disp_to_depth_range():
    scaled, depth = disp_to_depth(torch.tensor([0.0, 1.0], dtype=F64))
    assert torch.allclose(depth, torch.tensor([100.0, 0.1], dtype=F64)) and torch.allclose(
        scaled * depth, torch.ones(2, dtype=F64)
    )


def _inputs(b: int = 2, h: int = 16, w: int = 24):
    K = torch.tensor([[20.0, 0, (w - 1) / 2], [0, 20.0, (h - 1) / 2], [0, 0, 1]], dtype=F64).expand(b, 3, 3)
    eye = torch.eye(4, dtype=F64).expand(b, 4, 4).clone()
    return K, eye


def test_total_loss_known_components():
    b, h, w = 2, 16, 24
    K, eye = _inputs(b, h, w)
    target = torch.full((b, 3, h, w), 0.5, dtype=F64)
    sources = [torch.full((b, 3, h, w), 0.6, dtype=F64), torch.full((b, 3, h, w), 0.6, dtype=F64)]
    poses = [eye.clone(), eye.clone()]  # identity: warped source == source
    slope, offset = 0.01, 0.1
    d0 = (offset + slope * torch.arange(w, dtype=F64)).expand(b, 1, h, w).clone()  # sigmoid disparity ramp
    disps = [d0] + [torch.full((b, 1, h >> s, w >> s), 0.3, dtype=F64) for s in (1, 2, 3)]
    t_gt = [torch.tensor([[3.0, 4.0, 0.0]] * b, dtype=F64), torch.tensor([[0.0, 0.0, 2.0]] * b, dtype=F64)]
    radar_depth = torch.full((b, 1, h, w), 3.0, dtype=F64)
    radar_mask = torch.zeros(b, 1, h, w, dtype=torch.bool)
    radar_mask[0, 0, 2:5, 5] = True

    loss, comp = total_loss(
        target, sources, poses, disps, K, t_gt=t_gt, radar_depth=radar_depth, radar_mask=radar_mask, automask=False
    )

    a, k = 1 / 100, 1 / 0.1 - 1 / 100  # inverse depth = a + k * sigmoid
    exp_p = 0.85 * _const_ssim_loss(0.6, 0.5) + 0.15 * 0.1  # same at every scale (identity warp)
    exp_s = (k * slope / (a + k * (offset + slope * (w - 1) / 2))) / 4  # only scale 0 is non-constant; 1/2^0
    exp_v = (5.0 + 2.0) / 2  # |0 - 5| and |0 - 2|, averaged over the two sources
    depth0 = 1 / (a + k * (offset + slope * 5))  # column 5 at scale 0
    depth_c = 1 / (a + k * 0.3)  # constant lower scales, upsampled
    exp_r = (abs(depth0 - 3.0) + 3 * abs(depth_c - 3.0)) / 4

    assert comp["photometric"] == pytest.approx(exp_p, rel=1e-9)
    assert comp["smoothness"] == pytest.approx(exp_s, rel=1e-5)
    assert comp["velocity"] == pytest.approx(exp_v, rel=1e-12)
    assert comp["radar"] == pytest.approx(exp_r, rel=1e-9)
    assert comp["automask_fraction"] == 1.0
    expected = exp_p + 1e-3 * exp_s + 0.02 * exp_v + 0.2 * exp_r
    assert loss.item() == pytest.approx(expected, rel=1e-6)
    assert comp["loss"] == pytest.approx(
        combine_losses(comp["photometric"], comp["smoothness"], comp["velocity"], comp["radar"])
    )
    assert all(torch.is_tensor(v) and v.dim() == 0 and not v.requires_grad for v in comp.values())


def test_total_loss_smoothness_uses_per_scale_halving():
    b, h, w = 1, 16, 24
    K, eye = _inputs(b, h, w)
    target = torch.full((b, 3, h, w), 0.5, dtype=F64)
    ramp = [(0.1 + 0.01 * torch.arange(w >> s, dtype=F64)).expand(b, 1, h >> s, w >> s).clone() for s in range(4)]
    flat = [torch.full_like(r, 0.3) for r in ramp]
    per_scale = []
    for s in range(4):
        disps = [ramp[i] if i == s else flat[i] for i in range(4)]
        _, comp = total_loss(target, [target], [eye], disps, K, automask=False)
        scaled, _ = disp_to_depth(ramp[s])
        per_scale.append(comp["smoothness"] * 4 / smoothness(scaled, target[..., : h >> s, : w >> s]).item())
    assert per_scale == pytest.approx([1.0, 0.5, 0.25, 0.125], rel=1e-9)


def test_total_loss_prefers_correct_depth_and_backpropagates():
    b, h, w, fx, Z, shift = 1, 16, 24, 20.0, 6.0, 2
    g = torch.Generator().manual_seed(11)
    wide = torch.rand(b, 3, h, w + shift, generator=g, dtype=F64)
    wide = torch.nn.functional.avg_pool2d(torch.nn.functional.pad(wide, (1, 1, 1, 1), mode="replicate"), 3, 1)
    target = wide[..., :w]
    source = wide[..., shift:]  # camera moved by +b along x: content appears `shift` px further left
    K, eye = _inputs(b, h, w)
    T = eye.clone()
    T[:, 0, 3] = -shift * Z / fx

    def sigmoid_for(depth: float) -> float:
        return (1 / depth - 1 / 100) / (1 / 0.1 - 1 / 100)

    losses = {}
    for name, depth in (("right", Z), ("wrong", 3 * Z)):
        disps = [
            torch.full((b, 1, h >> s, w >> s), sigmoid_for(depth), dtype=F64, requires_grad=True) for s in range(4)
        ]
        pose = T.clone().requires_grad_(True)
        loss, comp = total_loss(
            target,
            [source],
            [pose],
            disps,
            K,
            t_gt=[torch.tensor([[0.0, 0.0, 2.0]], dtype=F64)],
            generator=torch.Generator().manual_seed(0),
        )
        loss.backward()
        assert all(torch.isfinite(d.grad).all() for d in disps) and torch.isfinite(pose.grad).all()
        assert disps[0].grad.abs().sum() > 0
        losses[name] = comp["photometric"]
    assert losses["right"] < 0.5 * losses["wrong"]


def test_total_loss_radar_off_and_argument_checks():
    b, h, w = 1, 8, 8
    K, eye = _inputs(b, h, w)
    img = torch.full((b, 3, h, w), 0.5, dtype=F64)
    disps = [torch.full((b, 1, h >> s, w >> s), 0.3, dtype=F64) for s in range(4)]
    _, comp = total_loss(img, [img], [eye], disps, K, generator=torch.Generator().manual_seed(0))
    assert comp["radar"] == 0.0 and comp["velocity"] == 0.0
    with pytest.raises(ValueError):
        total_loss(img, [img, img], [eye], disps, K)
    with pytest.raises(ValueError):
        total_loss(img, [img], [eye], disps, K, radar_depth=img[:, :1])
