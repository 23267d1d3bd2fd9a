"""The depth network, image only or with RGB + radar late fusion (:class:`DepthNet`, :class:`RadarDepthNet`).

R4Dyn section 3.4 / SPEC.md section 6: radar and camera are encoded separately; a quarter-width
ResNet-18 (16/16/32/64/128 channels) encodes the sparse radar depth image, its 1/32 map (128 ch) is
concatenated with the RGB encoder's 1/32 map (512 ch) and a 1x1 conv (+ ReLU) maps the 640 channels
back to 512, replacing the last RGB feature before the shared depth decoder.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import Tensor, nn

from r4dyn.models.depth_decoder import DepthDecoder
from r4dyn.models.resnet import ResnetEncoder

__all__ = ["DepthNet", "RadarDepthNet", "check_input_size"]

#: Radar depth image values (m) are divided by this before entering the radar branch (0 stays "no point").
RADAR_INPUT_SCALE_M = 80.0


def check_input_size(x: Tensor, multiple: int = 32) -> None:
    """Raise ValueError unless ``x`` is (B, C, H, W) with H and W multiples of ``multiple``."""
    if x.dim() != 4 or x.shape[-2] % multiple or x.shape[-1] % multiple:
        raise ValueError(f"expected (B, C, H, W) with H, W multiples of {multiple}, got {tuple(x.shape)}")


class DepthNet(nn.Module):
    """The depth network: ResNet-18 encoder + :class:`DepthDecoder` (Monodepth2 layout), with ``radar_input`` a
    quarter-width radar branch fused at the bottleneck (R4Dyn-LI).

    Args:
        pretrained_path: optional ImageNet checkpoint for the RGB encoder (the radar branch starts random).
        radar_input: build the radar branch (``radar_encoder``, ``fusion``).
        radar_width: base width of the radar ResNet-18 (16 gives 16/16/32/64/128).
        radar_scale_m: radar depths (m) are divided by this before the radar branch.

    ``forward(image, radar=None)``: image (B, 3, H, W) in [0, 1]; radar (B, 1, H, W) sparse depth image in metres,
    0 where no radar point projects (used only with ``radar_input``, where it is required; an image-only net
    ignores it, so callers pass whatever the batch holds); H and W multiples of 32 ->
    ``{("disp", s): (B, 1, H / 2^s, W / 2^s)}`` for s in 0..3, sigmoid disparities in (0, 1).
    """

    def __init__(self, pretrained_path: str | Path | None = None, radar_input: bool = False, radar_width: int = 16,
                 radar_scale_m: float = RADAR_INPUT_SCALE_M) -> None:
        super().__init__()
        if radar_scale_m <= 0:
            raise ValueError(f"radar_scale_m must be positive, got {radar_scale_m}")
        self.radar_input = bool(radar_input)
        self.radar_scale_m = radar_scale_m
        self.encoder = ResnetEncoder(num_input_images=1, pretrained_path=pretrained_path)
        if self.radar_input:
            self.radar_encoder = ResnetEncoder(width=radar_width, in_channels_per_image=1, normalize=False)
            rgb_ch = self.encoder.num_ch_enc[-1]
            self.fusion = nn.Sequential(
                nn.Conv2d(rgb_ch + self.radar_encoder.num_ch_enc[-1], rgb_ch, kernel_size=1),
                nn.ReLU(inplace=True),
            )
        self.decoder = DepthDecoder(self.encoder.num_ch_enc)

    def forward(self, image: Tensor, radar: Tensor | None = None) -> dict[tuple[str, int], Tensor]:
        check_input_size(image)
        feats = self.encoder(image)
        if self.radar_input:
            if radar is None:
                raise ValueError("this depth net takes a radar image: forward(image, radar)")
            if radar.shape[0] != image.shape[0] or radar.shape[1] != 1 or radar.shape[-2:] != image.shape[-2:]:
                raise ValueError(
                    f"radar must be (B, 1, H, W) matching image {tuple(image.shape)}, got {tuple(radar.shape)}"
                )
            radar_feats = self.radar_encoder(radar.to(image.dtype) / self.radar_scale_m)
            feats = [*feats[:-1], self.fusion(torch.cat((feats[-1], radar_feats[-1]), dim=1))]
        return self.decoder(feats)


class RadarDepthNet(DepthNet):
    """:class:`DepthNet` with the radar branch (``radar_input=True``), the R4Dyn-LI network."""

    def __init__(self, pretrained_path: str | Path | None = None, radar_width: int = 16,
                 radar_scale_m: float = RADAR_INPUT_SCALE_M) -> None:
        super().__init__(pretrained_path, radar_input=True, radar_width=radar_width, radar_scale_m=radar_scale_m)
