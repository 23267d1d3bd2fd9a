"""ResNet-18 with torchvision's parameter names, and the multi-scale encoder built on it.

Written from the architecture (He et al. 2016; BasicBlock, layers [2, 2, 2, 2]) only. Parameter and
buffer names are those of ``torchvision.models.resnet18`` (``conv1``, ``bn1``, ``layer1.0.conv1``, ...,
``layer2.0.downsample.0``/``.1``, ``fc``), so a torchvision ImageNet checkpoint loads with
:func:`load_imagenet_weights` without renaming.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import Tensor, nn

from r4dyn.models.state_file import read_state_dict
from simradar.errors import UserError

__all__ = [
    "BasicBlock",
    "ResNet",
    "ResnetEncoder",
    "count_parameters",
    "imagenet_weights_path",
    "load_imagenet_weights",
    "resnet18",
]

#: Monodepth2's input normalisation for images in [0, 1]: ``(x - 0.45) / 0.225``.
IMAGE_MEAN = 0.45
IMAGE_STD = 0.225

#: Blocks per stage of ResNet-18.
RESNET18_LAYERS = (2, 2, 2, 2)


def count_parameters(module: nn.Module) -> int:
    """Number of scalar parameters of ``module`` (buffers such as BatchNorm running stats excluded)."""
    return sum(p.numel() for p in module.parameters())


class BasicBlock(nn.Module):
    """Two 3x3 conv + BN layers with an identity (or 1x1 conv + BN projection) shortcut.

    Input (B, in_ch, H, W) -> output (B, out_ch, ceil(H / stride), ceil(W / stride)), post-ReLU.
    """

    def __init__(self, in_ch: int, out_ch: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_ch, out_ch, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(out_ch)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(out_ch, out_ch, 3, stride=1, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(out_ch)
        self.downsample: nn.Sequential | None = None
        if stride != 1 or in_ch != out_ch:
            self.downsample = nn.Sequential(
                nn.Conv2d(in_ch, out_ch, 1, stride=stride, bias=False),
                nn.BatchNorm2d(out_ch),
            )

    def forward(self, x: Tensor) -> Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class ResNet(nn.Module):
    """ResNet with BasicBlocks and torchvision's module names.

    Args:
        layers: blocks per stage (ResNet-18: ``(2, 2, 2, 2)``).
        in_channels: channels of the input tensor (3 for RGB, 6 for two stacked RGB frames, 1 for a
            sparse depth image).
        width: channels of ``conv1`` and ``layer1``; stages 2..4 use 2x, 4x, 8x (64 gives the standard
            64/64/128/256/512, 16 the quarter-width 16/16/32/64/128).
        num_classes: size of the ``fc`` classifier head; ``None`` builds no ``avgpool``/``fc`` (encoder use).

    ``forward`` maps (B, in_channels, H, W) to logits (B, num_classes); only defined with a head.
    """

    def __init__(
        self,
        layers: tuple[int, ...] = RESNET18_LAYERS,
        in_channels: int = 3,
        width: int = 64,
        num_classes: int | None = 1000,
    ) -> None:
        super().__init__()
        if len(layers) != 4:
            raise ValueError(f"ResNet needs 4 stages, got layers={layers}")
        if width < 1 or in_channels < 1:
            raise ValueError(f"width and in_channels must be positive, got {width}, {in_channels}")
        self.width = width
        self.in_channels = in_channels
        self.num_ch_enc: tuple[int, ...] = (width, width, 2 * width, 4 * width, 8 * width)
        self.conv1 = nn.Conv2d(in_channels, width, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        stage_ch = self.num_ch_enc[1:]
        in_ch = width
        for i, (blocks, out_ch) in enumerate(zip(layers, stage_ch, strict=True)):
            stride = 1 if i == 0 else 2
            stage = [BasicBlock(in_ch, out_ch, stride)] + [BasicBlock(out_ch, out_ch) for _ in range(blocks - 1)]
            self.add_module(f"layer{i + 1}", nn.Sequential(*stage))
            in_ch = out_ch
        self.avgpool: nn.Module | None = None
        self.fc: nn.Linear | None = None
        if num_classes is not None:
            self.avgpool = nn.AdaptiveAvgPool2d(1)
            self.fc = nn.Linear(in_ch, num_classes)
        self._init_weights()

    def _init_weights(self) -> None:
        """He (fan-out) init for convs, BN weight 1 and bias 0, as torchvision does."""
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def stages(self) -> list[nn.Sequential]:
        """``[layer1, layer2, layer3, layer4]``."""
        return [self.layer1, self.layer2, self.layer3, self.layer4]

    def forward_features(self, x: Tensor) -> list[Tensor]:
        """(B, in_channels, H, W) -> 5 maps: relu(bn1(conv1)) at 1/2, layer1 1/4, layer2 1/8, layer3 1/16,
        layer4 1/32, with channels ``num_ch_enc``."""
        feats = [self.relu(self.bn1(self.conv1(x)))]
        out = self.maxpool(feats[0])
        for stage in self.stages():
            out = stage(out)
            feats.append(out)
        return feats

    def forward(self, x: Tensor) -> Tensor:
        if self.fc is None or self.avgpool is None:
            raise RuntimeError("this ResNet has no classifier head; use forward_features")
        return self.fc(torch.flatten(self.avgpool(self.forward_features(x)[-1]), 1))


def resnet18(in_channels: int = 3, width: int = 64, num_classes: int | None = 1000) -> ResNet:
    """ResNet-18 (BasicBlock, [2, 2, 2, 2]); with the defaults its state_dict keys equal torchvision's."""
    return ResNet(RESNET18_LAYERS, in_channels=in_channels, width=width, num_classes=num_classes)


class ResnetEncoder(ResNet):
    """ResNet-18 feature encoder (no ``fc``) returning 5 scales, as used by Monodepth2 and R4Dyn.

    Args:
        num_input_images: frames stacked along channels (1 for depth, 2 for the pose pair).
        pretrained_path: optional local torchvision ``resnet18`` ImageNet ``.pth`` to load.
        width: base width (64 standard; 16 the quarter-width radar branch).
        in_channels_per_image: channels of one frame (3 for RGB, 1 for a sparse depth image).
        normalize: apply ``(x - 0.45) / 0.225`` to the input (for images in [0, 1]); switch off for
            non-image inputs such as the radar depth image.

    ``forward``: (B, num_input_images * in_channels_per_image, H, W) -> list of 5 tensors
    (B, num_ch_enc[i], H / 2^(i+1), W / 2^(i+1)), i = 0..4 (sizes rounded up for odd inputs).
    """

    def __init__(
        self,
        num_input_images: int = 1,
        pretrained_path: str | Path | None = None,
        width: int = 64,
        in_channels_per_image: int = 3,
        normalize: bool = True,
    ) -> None:
        if num_input_images < 1:
            raise ValueError(f"num_input_images must be >= 1, got {num_input_images}")
        super().__init__(
            RESNET18_LAYERS, in_channels=num_input_images * in_channels_per_image, width=width, num_classes=None
        )
        self.num_input_images = num_input_images
        self.normalize = normalize
        if pretrained_path is not None:
            load_imagenet_weights(self, pretrained_path)

    def forward(self, x: Tensor) -> list[Tensor]:  # type: ignore[override]
        if x.shape[1] != self.in_channels:
            raise ValueError(f"expected {self.in_channels} input channels, got tensor of shape {tuple(x.shape)}")
        if self.normalize:
            x = (x - IMAGE_MEAN) / IMAGE_STD
        return self.forward_features(x)


def load_imagenet_weights(model: ResNet, path: str | Path) -> ResNet:
    """Load a torchvision ``resnet18`` state_dict from the local file ``path`` into ``model`` (in place).

    ``fc.*`` entries are dropped when ``model`` has no classifier head. When ``model.conv1`` takes
    ``n`` times the checkpoint's input channels (the pose encoder on ``n`` stacked frames), its weight
    becomes the checkpoint's weight repeated over the ``n`` frames and divided by ``n``, so that the
    response to ``n`` identical frames equals the single-frame response.

    Raises:
        UserError: naming ``path`` if the file is missing or unreadable, or its keys or shapes do not match.
    """
    path = Path(path)
    state = read_state_dict(path, "ImageNet checkpoint")
    if not all(isinstance(v, Tensor) for v in state.values()):
        raise UserError("ImageNet checkpoint does not hold a state_dict of tensors", path)
    if model.fc is None:
        state = {k: v for k, v in state.items() if not k.startswith("fc.")}

    own = model.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    if missing or unexpected:
        raise UserError(
            f"{path} does not match the ResNet-18 layout: missing {missing[:5]}{'...' if len(missing) > 5 else ''}"
            f" ({len(missing)}), unexpected {unexpected[:5]}{'...' if len(unexpected) > 5 else ''} ({len(unexpected)})"
        )

    w = state["conv1.weight"]
    target = own["conv1.weight"].shape
    if w.shape != target and w.dim() == 4 and w.shape[0] == target[0] and w.shape[2:] == target[2:]:
        if target[1] % w.shape[1] == 0:
            n = target[1] // w.shape[1]
            state["conv1.weight"] = torch.cat([w] * n, dim=1) / n

    bad = [f"{k}: {tuple(v.shape)} vs {tuple(own[k].shape)}" for k, v in state.items() if v.shape != own[k].shape]
    if bad:
        raise UserError(f"{path} has mismatched shapes for {len(bad)} tensors, e.g. {bad[:3]}")
    model.load_state_dict(state, strict=True)
    return model


#: torchvision's ImageNet ResNet-18 weights (``ResNet18_Weights.IMAGENET1K_V1``) and the hash prefix of the file.
IMAGENET_URL = "https://download.pytorch.org/models/resnet18-f37072fd.pth"
IMAGENET_HASH_PREFIX = "f37072fd"


def imagenet_weights_path(url: str = IMAGENET_URL) -> Path:
    """Local path of torchvision's ImageNet ResNet-18 weights, downloaded once into the torch hub cache.

    Raises:
        UserError: one line when the file is not cached and cannot be downloaded (e.g. no network), saying how to
            pass a local copy instead (``pretrained_path``).
    """
    name = url.rsplit("/", 1)[-1]
    path = Path(torch.hub.get_dir()) / "checkpoints" / name
    if path.is_file():
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        torch.hub.download_url_to_file(url, str(path), hash_prefix=IMAGENET_HASH_PREFIX, progress=False)
    except Exception as exc:  # URLError, HTTPError, timeouts, hash mismatch: all mean "no usable download"
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise UserError(f"cannot download the ImageNet ResNet-18 weights from {url} ({first}); download "
                         f"{name} elsewhere and pass --set model.pretrained_path=FILE") from None
    return path
