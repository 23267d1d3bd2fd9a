"""Multi-scale disparity decoder (U-Net style, as described for Monodepth2) and disparity-to-depth.

Written from the architecture description only: per level a 3x3 conv + ELU, nearest x2 upsampling,
concatenation with the encoder skip, another 3x3 conv + ELU; reflection padding throughout; sigmoid
disparity heads at scales 0..3 (full resolution down to 1/8).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["DECODER_CHANNELS", "ConvBlock", "DepthDecoder", "disp_to_depth"]

#: Decoder channels per level 0..4 (level i outputs at 1 / 2^i of the input image).
DECODER_CHANNELS: tuple[int, ...] = (16, 32, 64, 128, 256)


def conv3x3(in_ch: int, out_ch: int) -> nn.Conv2d:
    """3x3 convolution with bias and reflection padding 1 (keeps H, W)."""
    return nn.Conv2d(in_ch, out_ch, 3, padding=1, padding_mode="reflect", bias=True)


class ConvBlock(nn.Module):
    """3x3 reflection-padded conv + ELU: (B, in_ch, H, W) -> (B, out_ch, H, W)."""

    def __init__(self, in_ch: int, out_ch: int) -> None:
        super().__init__()
        self.conv = conv3x3(in_ch, out_ch)
        self.act = nn.ELU(inplace=True)

    def forward(self, x: Tensor) -> Tensor:
        return self.act(self.conv(x))


class DepthDecoder(nn.Module):
    """Decode 5 encoder maps into sigmoid disparities at 4 scales.

    Args:
        num_ch_enc: encoder channels at 1/2, 1/4, 1/8, 1/16, 1/32 (ResNet-18: 64, 64, 128, 256, 512).
        scales: output scales, subset of 0..3; scale s has resolution (H / 2^s, W / 2^s).
        num_output_channels: channels per disparity map (1).
        use_skips: concatenate encoder features at each level.

    ``forward(features)``: list of 5 tensors (B, num_ch_enc[i], H / 2^(i+1), W / 2^(i+1)) ->
    ``{("disp", s): (B, num_output_channels, H / 2^s, W / 2^s)}``, values in (0, 1) (unitless,
    map to depth with :func:`disp_to_depth`).
    """

    def __init__(
        self,
        num_ch_enc: Sequence[int] = (64, 64, 128, 256, 512),
        scales: Sequence[int] = (0, 1, 2, 3),
        num_output_channels: int = 1,
        use_skips: bool = True,
    ) -> None:
        super().__init__()
        if len(num_ch_enc) != 5:
            raise ValueError(f"need 5 encoder channel counts, got {tuple(num_ch_enc)}")
        if not set(scales) <= {0, 1, 2, 3}:
            raise ValueError(f"scales must be within 0..3, got {tuple(scales)}")
        self.num_ch_enc = tuple(num_ch_enc)
        self.scales = tuple(sorted(set(scales)))
        self.use_skips = use_skips
        dec = DECODER_CHANNELS
        # Level i (4 down to 0): upconv0 reduces channels at the coarse size, upconv1 fuses after upsampling.
        upconv0: list[nn.Module] = []
        upconv1: list[nn.Module] = []
        for i in range(5):
            in0 = self.num_ch_enc[-1] if i == 4 else dec[i + 1]
            in1 = dec[i] + (self.num_ch_enc[i - 1] if use_skips and i > 0 else 0)
            upconv0.append(ConvBlock(in0, dec[i]))
            upconv1.append(ConvBlock(in1, dec[i]))
        self.upconv0 = nn.ModuleList(upconv0)  # index = level i
        self.upconv1 = nn.ModuleList(upconv1)
        self.dispconv = nn.ModuleDict({str(s): conv3x3(dec[s], num_output_channels) for s in self.scales})

    def forward(self, features: Sequence[Tensor]) -> dict[tuple[str, int], Tensor]:
        if len(features) != 5:
            raise ValueError(f"expected 5 encoder feature maps, got {len(features)}")
        outputs: dict[tuple[str, int], Tensor] = {}
        x = features[-1]
        for i in range(4, -1, -1):
            x = self.upconv0[i](x)
            x = F.interpolate(x, scale_factor=2.0, mode="nearest")
            if self.use_skips and i > 0:
                skip = features[i - 1]
                if skip.shape[-2:] != x.shape[-2:]:
                    raise ValueError(
                        f"skip at level {i} has size {tuple(skip.shape[-2:])}, upsampled {tuple(x.shape[-2:])};"
                        " input height and width must be multiples of 32"
                    )
                x = torch.cat((x, skip), dim=1)
            x = self.upconv1[i](x)
            if i in self.scales:
                outputs[("disp", i)] = self.dispconv[str(i)](x).sigmoid()
        return outputs


def disp_to_depth(disp: Tensor, min_depth: float = 0.1, max_depth: float = 100.0) -> tuple[Tensor, Tensor]:
    """Map a sigmoid output in [0, 1] to (scaled disparity in 1/m, depth in m).

    ``scaled = 1 / max_depth + (1 / min_depth - 1 / max_depth) * disp`` and ``depth = 1 / scaled``,
    so disp 0 gives ``max_depth`` and disp 1 gives ``min_depth`` (SPEC.md section 5).
    """
    if not 0.0 < min_depth < max_depth:
        raise ValueError(f"need 0 < min_depth < max_depth, got {min_depth}, {max_depth}")
    min_disp = 1.0 / max_depth
    max_disp = 1.0 / min_depth
    scaled_disp = min_disp + (max_disp - min_disp) * disp
    return scaled_disp, 1.0 / scaled_disp
