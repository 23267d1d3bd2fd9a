"""Tests of r4dyn.models: parameter counts vs the paper, torchvision naming, shapes, pose geometry."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch

from r4dyn.models import (
    DepthDecoder,
    DepthNet,
    PoseNet,
    RadarDepthNet,
    ResnetEncoder,
    count_parameters,
    disp_to_depth,
    load_imagenet_weights,
    resnet18,
    transformation_from_parameters,
)
from simradar.errors import UserError

# R4Dyn section 4.1: "The pose network comprised 13.0M parameters, while the depth network 14.8M. With the
# radar as input, an additional ResNet-18 encoder branch was used, increasing the depth parameters by 1.1M."
PAPER_DEPTH = 14.84e6
PAPER_POSE = 13.0e6
PAPER_RADAR_EXTRA = 1.1e6

# torchvision's resnet18 classifier head (512 * 1000 + 1000). The paper's figures match only with this
# unused head counted (Monodepth2 keeps the whole torchvision model inside its encoders); ours drop it.
FC_PARAMS = 512 * 1000 + 1000

# Exact counts of this implementation (encoders without fc).
DEPTH_PARAMS = 14_329_236  # encoder 11,176,512 + decoder 3,152,724
POSE_PARAMS = 12_498_950  # encoder (6-channel conv1) 11,185,920 + decoder 1,313,030
RADAR_EXTRA_PARAMS = 1_028_720  # quarter-width ResNet-18 on 1 channel 700,528 + fusion 1x1 conv 328,192


def torchvision_resnet18_keys() -> list[str]:
    """The state_dict keys of torchvision.models.resnet18(), written out from its layout."""
    bn = ("weight", "bias", "running_mean", "running_var", "num_batches_tracked")
    keys = ["conv1.weight", *(f"bn1.{s}" for s in bn)]
    for layer in range(1, 5):
        for block in range(2):
            pre = f"layer{layer}.{block}"
            keys += [f"{pre}.conv1.weight", *(f"{pre}.bn1.{s}" for s in bn)]
            keys += [f"{pre}.conv2.weight", *(f"{pre}.bn2.{s}" for s in bn)]
            if layer > 1 and block == 0:
                keys += [f"{pre}.downsample.0.weight", *(f"{pre}.downsample.1.{s}" for s in bn)]
    return keys + ["fc.weight", "fc.bias"]


def fake_torchvision_checkpoint(tmp_path: Path, seed: int = 123) -> tuple[Path, dict[str, torch.Tensor]]:
    """A random state_dict with torchvision resnet18's keys and shapes, saved with torch.save."""
    gen = torch.Generator().manual_seed(seed)
    shapes = {k: v.shape for k, v in resnet18().state_dict().items()}
    state: dict[str, torch.Tensor] = {}
    for key in torchvision_resnet18_keys():
        if key.endswith("num_batches_tracked"):
            state[key] = torch.tensor(7, dtype=torch.long)
        elif key.endswith("running_var"):
            state[key] = torch.rand(shapes[key], generator=gen) + 0.5
        else:
            state[key] = torch.randn(shapes[key], generator=gen)
    path = tmp_path / "resnet18-imagenet.pth"
    torch.save(state, path)
    return path, state


# --- parameter counts ---------------------------------------------------------------------------------------


def test_parameter_counts_match_paper() -> None:
    depth = count_parameters(DepthNet())
    pose = count_parameters(PoseNet())
    radar_net = RadarDepthNet()
    radar_extra = count_parameters(radar_net) - depth
    print(f"depth {depth:,}  pose {pose:,}  radar branch + fusion {radar_extra:,}")
    assert depth == DEPTH_PARAMS
    assert pose == POSE_PARAMS
    assert radar_extra == RADAR_EXTRA_PARAMS
    assert radar_extra == count_parameters(radar_net.radar_encoder) + count_parameters(radar_net.fusion)
    # The paper counts torchvision's unused 1000-class head: with it both figures agree to < 0.3 %.
    assert abs(depth + FC_PARAMS - PAPER_DEPTH) / PAPER_DEPTH < 0.02
    assert abs(pose + FC_PARAMS - PAPER_POSE) / PAPER_POSE < 0.03
    assert abs(radar_extra - PAPER_RADAR_EXTRA) / PAPER_RADAR_EXTRA < 0.15


def test_resnet18_matches_torchvision_layout() -> None:
    model = resnet18()
    assert list(model.state_dict()) == torchvision_resnet18_keys()
    assert count_parameters(model) == 11_689_512  # torchvision resnet18's documented count
    enc = ResnetEncoder()
    assert set(enc.state_dict()) == {k for k in torchvision_resnet18_keys() if not k.startswith("fc.")}


def test_width_scales_channels() -> None:
    enc = ResnetEncoder(width=16, in_channels_per_image=1, normalize=False)
    assert enc.num_ch_enc == (16, 16, 32, 64, 128)
    assert enc.conv1.weight.shape == (16, 1, 7, 7)
    feats = enc(torch.rand(1, 1, 64, 96))
    assert [tuple(f.shape) for f in feats] == [
        (1, 16, 32, 48),
        (1, 16, 16, 24),
        (1, 32, 8, 12),
        (1, 64, 4, 6),
        (1, 128, 2, 3),
    ]


# --- ImageNet weight loading -----------------------------------------------------------------------------


def test_load_imagenet_weights_single_image(tmp_path: Path) -> None:
    path, state = fake_torchvision_checkpoint(tmp_path)
    enc = ResnetEncoder(pretrained_path=path)
    own = enc.state_dict()
    for key, value in state.items():
        if not key.startswith("fc."):
            assert torch.equal(own[key], value), key
    # The full model with its head takes fc too.
    full = load_imagenet_weights(resnet18(), path)
    assert torch.equal(full.fc.weight, state["fc.weight"])


def test_load_imagenet_weights_pose_encoder_averages_conv1(tmp_path: Path) -> None:
    path, state = fake_torchvision_checkpoint(tmp_path)
    pose = PoseNet(pretrained_path=path)
    w = state["conv1.weight"]
    assert pose.encoder.conv1.weight.shape == (64, 6, 7, 7)
    assert torch.allclose(pose.encoder.conv1.weight, torch.cat((w, w), dim=1) / 2)
    assert torch.equal(pose.encoder.layer4[1].bn2.running_var, state["layer4.1.bn2.running_var"])
    # Two identical frames give the single-frame conv1 response.
    single = ResnetEncoder(pretrained_path=path).eval()
    pose.eval()
    img = torch.rand(1, 3, 64, 96)
    with torch.no_grad():
        a = single(img)[0]
        b = pose.encoder(torch.cat((img, img), dim=1))[0]
    assert torch.allclose(a, b, atol=1e-4)


def test_load_imagenet_weights_errors(tmp_path: Path) -> None:
    missing = tmp_path / "nope.pth"
    with pytest.raises(UserError, match="nope.pth"):
        load_imagenet_weights(ResnetEncoder(), missing)
    path, state = fake_torchvision_checkpoint(tmp_path)
    del state["layer3.1.conv2.weight"]
    state["extra.weight"] = torch.zeros(1)
    broken = tmp_path / "broken.pth"
    torch.save(state, broken)
    with pytest.raises(UserError, match=r"broken\.pth.*layer3\.1\.conv2\.weight"):
        load_imagenet_weights(ResnetEncoder(), broken)
    with pytest.raises(UserError, match="resnet18-imagenet.pth"):  # quarter width: shapes differ
        load_imagenet_weights(ResnetEncoder(width=16), path)
    garbage = tmp_path / "garbage.pth"
    garbage.write_bytes(b"not a checkpoint")
    with pytest.raises(UserError, match="garbage.pth"):
        load_imagenet_weights(ResnetEncoder(), garbage)


# --- depth networks --------------------------------------------------------------------------------------


def _check_disp(out: dict[tuple[str, int], torch.Tensor], h: int, w: int) -> None:
    assert set(out) == {("disp", s) for s in range(4)}
    for s in range(4):
        d = out[("disp", s)]
        assert d.shape == (1, 1, h // 2**s, w // 2**s)
        assert torch.isfinite(d).all()
        assert (d > 0).all() and (d < 1).all()


def test_depth_and_radar_nets_full_resolution() -> None:
    torch.manual_seed(0)
    image = torch.rand(1, 3, 320, 576)
    radar = torch.zeros(1, 1, 320, 576)
    radar[0, 0, 200, 100:400:20] = torch.linspace(5.0, 60.0, 15)
    with torch.no_grad():
        _check_disp(DepthNet().eval()(image), 320, 576)
        _check_disp(RadarDepthNet().eval()(image, radar), 320, 576)


def test_radar_input_changes_output() -> None:
    torch.manual_seed(0)
    net = RadarDepthNet().eval()
    image = torch.rand(1, 3, 64, 96)
    radar = torch.zeros(1, 1, 64, 96)
    with torch.no_grad():
        rgb = net.encoder(image)[-1]
        fused_base = net.fusion(torch.cat((rgb, net.radar_encoder(radar / net.radar_scale_m)[-1]), dim=1))
        base = net(image, radar)[("disp", 0)]
        radar[0, 0, 40, 10:90:8] = 20.0
        fused = net.fusion(torch.cat((rgb, net.radar_encoder(radar / net.radar_scale_m)[-1]), dim=1))
        changed = net(image, radar)[("disp", 0)]
    assert (fused - fused_base).abs().max() > 1e-3 * fused_base.abs().max()
    assert not torch.equal(base, changed)


def test_input_size_checks() -> None:
    with pytest.raises(ValueError, match="multiples of 32"):
        DepthNet()(torch.rand(1, 3, 60, 96))
    with pytest.raises(ValueError, match="radar"):
        RadarDepthNet()(torch.rand(1, 3, 64, 96), torch.rand(1, 1, 32, 96))


def test_decoder_backward_reaches_encoder() -> None:
    torch.manual_seed(0)
    net = DepthNet()
    out = net(torch.rand(2, 3, 64, 96))
    sum(v.mean() for v in out.values()).backward()
    assert net.encoder.conv1.weight.grad is not None and net.encoder.conv1.weight.grad.abs().sum() > 0
    assert isinstance(net.decoder, DepthDecoder)


def test_disp_to_depth_hand_values() -> None:
    disp = torch.tensor([0.0, 1.0, 0.5])
    scaled, depth = disp_to_depth(disp, 0.1, 100.0)
    expected = torch.tensor([100.0, 0.1, 1.0 / (0.01 + 9.99 * 0.5)])
    assert torch.allclose(depth, expected, rtol=1e-6)
    assert torch.allclose(scaled * depth, torch.ones(3))
    with pytest.raises(ValueError):
        disp_to_depth(disp, 10.0, 1.0)


def test_determinism_with_seed() -> None:
    outs = []
    for _ in range(2):
        torch.manual_seed(42)
        net = RadarDepthNet().eval()
        torch.manual_seed(7)
        image, radar = torch.rand(1, 3, 64, 96), torch.rand(1, 1, 64, 96) * 50
        with torch.no_grad():
            outs.append((net.state_dict(), net(image, radar)))
    (sd_a, out_a), (sd_b, out_b) = outs
    assert all(torch.equal(sd_a[k], sd_b[k]) for k in sd_a)
    assert all(torch.equal(out_a[k], out_b[k]) for k in out_a)


# --- pose ------------------------------------------------------------------------------------------------


def test_pose_net_shapes_and_scale() -> None:
    torch.manual_seed(0)
    net = PoseNet().eval()
    with torch.no_grad():
        axisangle, translation = net(torch.rand(2, 3, 64, 96), torch.rand(2, 3, 64, 96))
    assert axisangle.shape == (2, 1, 3) and translation.shape == (2, 1, 3)
    assert transformation_from_parameters(axisangle, translation).shape == (2, 4, 4)


def test_zero_axisangle_is_identity() -> None:
    aa = torch.zeros(2, 1, 3, requires_grad=True)
    t = torch.tensor([[[1.0, 2.0, 3.0]], [[0.0, 0.0, 0.0]]])
    m = transformation_from_parameters(aa, t)
    assert torch.equal(m[:, :3, :3], torch.eye(3).expand(2, 3, 3))
    assert torch.equal(m[0, :3, 3], torch.tensor([1.0, 2.0, 3.0]))
    assert torch.equal(m[:, 3], torch.tensor([0.0, 0.0, 0.0, 1.0]).expand(2, 4))
    m.sum().backward()
    assert torch.isfinite(aa.grad).all()


def test_rotation_about_z_maps_x_to_y() -> None:
    aa = torch.tensor([[[0.0, 0.0, math.pi / 2]]])
    m = transformation_from_parameters(aa, torch.zeros(1, 1, 3))
    x = torch.tensor([1.0, 0.0, 0.0, 1.0])
    assert torch.allclose(m[0] @ x, torch.tensor([0.0, 1.0, 0.0, 1.0]), atol=1e-6)
    assert torch.allclose(m[0, :3, :3] @ m[0, :3, :3].T, torch.eye(3), atol=1e-6)
    assert torch.allclose(torch.linalg.det(m[0, :3, :3]), torch.tensor(1.0))


def test_invert_gives_matrix_inverse() -> None:
    gen = torch.Generator().manual_seed(3)
    aa = torch.randn(5, 1, 3, generator=gen, dtype=torch.float64)
    aa[0] = 0.0
    aa[1] = 1e-6
    t = torch.randn(5, 1, 3, generator=gen, dtype=torch.float64)
    fwd = transformation_from_parameters(aa, t)
    inv = transformation_from_parameters(aa, t, invert=True)
    eye = torch.eye(4, dtype=torch.float64).expand(5, 4, 4)
    assert torch.allclose(fwd @ inv, eye, atol=1e-10)
    assert torch.allclose(inv, torch.linalg.inv(fwd), atol=1e-10)
