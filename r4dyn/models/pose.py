"""Pose network (separate ResNet-18 on a stacked frame pair + small conv decoder) and axis-angle geometry.

The decoder follows the architecture facts of Monodepth2's pose head: 1x1 squeeze conv to 256, two
3x3 convs with 256 channels, 1x1 conv to ``6 * num_frames_to_predict``, ReLU in between, global mean
over space, scaled by 0.01. Outputs are axis-angle rotations (radians) and translations (metres up to
the network's scale).
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import Tensor, nn

from r4dyn.models.resnet import ResnetEncoder

__all__ = ["PoseDecoder", "PoseNet", "neighbour_poses", "rot_from_axisangle", "transformation_from_parameters"]

#: Output scaling of the pose head (keeps initial motions small).
POSE_OUTPUT_SCALE = 0.01


class PoseDecoder(nn.Module):
    """Map the 1/32 encoder map to per-frame axis-angle and translation.

    Args:
        num_ch_enc_last: channels of the last encoder map (512 for ResNet-18).
        num_frames_to_predict: transforms to predict (1 for a pair).

    ``forward(feature)``: (B, num_ch_enc_last, h, w) -> (axisangle, translation), each
    (B, num_frames_to_predict, 3); axis-angle in radians.
    """

    def __init__(self, num_ch_enc_last: int = 512, num_frames_to_predict: int = 1) -> None:
        super().__init__()
        if num_frames_to_predict < 1:
            raise ValueError(f"num_frames_to_predict must be >= 1, got {num_frames_to_predict}")
        self.num_frames_to_predict = num_frames_to_predict
        self.squeeze = nn.Conv2d(num_ch_enc_last, 256, 1)
        self.conv1 = nn.Conv2d(256, 256, 3, padding=1)
        self.conv2 = nn.Conv2d(256, 256, 3, padding=1)
        self.out = nn.Conv2d(256, 6 * num_frames_to_predict, 1)
        self.relu = nn.ReLU()

    def forward(self, feature: Tensor) -> tuple[Tensor, Tensor]:
        x = self.relu(self.squeeze(feature))
        x = self.relu(self.conv1(x))
        x = self.relu(self.conv2(x))
        x = self.out(x).mean(dim=(2, 3)) * POSE_OUTPUT_SCALE
        x = x.view(-1, self.num_frames_to_predict, 6)
        return x[..., :3], x[..., 3:]


class PoseNet(nn.Module):
    """Separate ResNet-18 encoder on two stacked RGB frames (6 channels) + :class:`PoseDecoder`.

    Args:
        pretrained_path: optional local torchvision ``resnet18`` ImageNet checkpoint; its conv1 weight is
            repeated over the two frames and halved.
        num_frames_to_predict: transforms predicted per pair (1).

    ``forward(frame_a, frame_b)``: two (B, 3, H, W) images in [0, 1], stacked in this order ->
    (axisangle, translation), each (B, num_frames_to_predict, 3). Monodepth2's convention is to feed
    the temporally earlier frame first and to invert the transform when the source frame is earlier.
    """

    def __init__(self, pretrained_path: str | Path | None = None, num_frames_to_predict: int = 1) -> None:
        super().__init__()
        self.encoder = ResnetEncoder(num_input_images=2, pretrained_path=pretrained_path)
        self.decoder = PoseDecoder(self.encoder.num_ch_enc[-1], num_frames_to_predict)

    def forward(self, frame_a: Tensor, frame_b: Tensor) -> tuple[Tensor, Tensor]:
        return self.decoder(self.encoder(torch.cat((frame_a, frame_b), dim=1))[-1])


def _skew(v: Tensor) -> Tensor:
    """(..., 3) -> (..., 3, 3) cross-product matrix ``[v]_x`` with ``[v]_x @ u = v x u``."""
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack((o, -z, y, z, o, -x, -y, x, o), dim=-1).unflatten(-1, (3, 3))


def rot_from_axisangle(axisangle: Tensor) -> Tensor:
    """Rodrigues: axis-angle (..., 3) in radians (direction = axis, norm = angle) -> rotation (..., 3, 3).

    ``R = I + a [v]_x + b [v]_x^2`` with ``a = sin(t) / t``, ``b = (1 - cos(t)) / t^2``, ``t = |v|``;
    a Taylor expansion is used for ``t < 1e-4``, so the result and its gradient are finite at zero.
    """
    theta2 = (axisangle * axisangle).sum(-1, keepdim=True).unsqueeze(-1)  # (..., 1, 1)
    small = theta2 < 1e-8
    theta = theta2.clamp_min(1e-8).sqrt()
    a = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(theta)) / theta.square())
    k = _skew(axisangle)
    eye = torch.eye(3, dtype=axisangle.dtype, device=axisangle.device).expand_as(k)
    return eye + a * k + b * (k @ k)


def transformation_from_parameters(axisangle: Tensor, translation: Tensor, invert: bool = False) -> Tensor:
    """Build 4x4 rigid transforms from axis-angle and translation.

    Args:
        axisangle: (B, 1, 3) or (B, 3), radians.
        translation: same shape, metres.
        invert: return the inverse ``[R^T | -R^T t]`` instead of ``[R | t]``.

    Returns:
        (B, 4, 4) homogeneous matrices ``T`` with ``T @ [p; 1] = [R p + t; 1]`` (not inverted).
    """
    if axisangle.shape != translation.shape or axisangle.shape[-1] != 3:
        raise ValueError(
            f"axisangle {tuple(axisangle.shape)} and translation {tuple(translation.shape)} must be (B,[1,]3)"
        )
    aa = axisangle.reshape(-1, 3)
    t = translation.reshape(-1, 3)
    if aa.shape[0] != axisangle.shape[0]:
        raise ValueError(f"expected one transform per batch element, got axisangle of shape {tuple(axisangle.shape)}")
    rot = rot_from_axisangle(aa)
    if invert:
        rot = rot.transpose(1, 2)
        t = -(rot @ t.unsqueeze(-1)).squeeze(-1)
    out = torch.zeros(aa.shape[0], 4, 4, dtype=aa.dtype, device=aa.device)
    out[:, :3, :3] = rot
    out[:, :3, 3] = t
    out[:, 3, 3] = 1.0
    return out


def neighbour_poses(pose_net, prev: Tensor, target: Tensor, nxt: Tensor) -> list[Tensor]:
    """``[T_prev_from_t, T_next_from_t]``, each (B, 4, 4) ``T_source_from_target`` (metres up to the net's scale).

    The pose net sees the pairs (t-1, t) and (t, t+1) in temporal order; the first transform is inverted so
    both map target-frame points into the source frame. Images (B, 3, H, W) in [0, 1]; ``pose_net`` may be
    wrapped (e.g. DistributedDataParallel). Gradients flow unless the caller disables them.
    """
    aa_p, t_p = pose_net(prev, target)
    aa_n, t_n = pose_net(target, nxt)
    return [transformation_from_parameters(aa_p[:, 0], t_p[:, 0], invert=True),
            transformation_from_parameters(aa_n[:, 0], t_n[:, 0])]
