"""Image transforms for training samples (no torchvision): resize, horizontal flip, colour jitter.

All randomness comes from an explicit ``torch.Generator`` so a sample is a pure function of
``(seed, epoch, index)`` (see :func:`item_generator`).
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import Tensor

from r4dyn.data import sample as S
from r4dyn.geometry import resize_intrinsics
from simradar.errors import UserError, read_input_bytes

__all__ = [
    "ColorJitterParams",
    "adjust_brightness",
    "adjust_contrast",
    "adjust_hue",
    "adjust_saturation",
    "color_jitter",
    "flip_intrinsics",
    "flip_item",
    "hsv_to_rgb",
    "item_generator",
    "jpeg_size_wh",
    "load_image",
    "reduced_factor",
    "resize_intrinsics",
    "rgb_to_hsv",
    "sample_jitter",
]


def item_generator(seed: int, epoch: int, index: int) -> torch.Generator:
    """CPU generator seeded from ``(seed, epoch, index)`` through numpy's SeedSequence (well mixed, stable)."""
    state = np.random.SeedSequence([int(seed), int(epoch), int(index)]).generate_state(2, dtype=np.uint32)
    g = torch.Generator()
    g.manual_seed(int(state[0]) << 32 | int(state[1]))
    return g


#: Smallest camera image a dataset or predict takes (a 1x1 "image" is a broken file, not a camera frame).
MIN_IMAGE_SIDE_PX = 16


def read_bgr(path: str | os.PathLike) -> np.ndarray:
    """A camera image as BGR uint8 (H, W, 3); :class:`simradar.errors.UserError` naming the file when it is
    missing, not an image, a truncated JPEG (no end-of-image marker) or smaller than ``MIN_IMAGE_SIDE_PX``."""
    p = Path(path)
    return _decode_bgr(read_input_bytes(p, "image"), p)


def _decode_bgr(data: bytes, p: Path, flag: int = cv2.IMREAD_COLOR) -> np.ndarray:
    """:func:`read_bgr` on bytes already read (``flag``: OpenCV's decode flag, e.g. a reduced-size one)."""
    if data[:2] == b"\xff\xd8" and not data.rstrip(b"\x00").endswith(b"\xff\xd9"):
        raise UserError("truncated JPEG (no end-of-image marker)", p)
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), flag) if data else None
    if bgr is None:
        raise UserError("not a readable image", p)
    if min(bgr.shape[:2]) < MIN_IMAGE_SIDE_PX:
        raise UserError(f"image of {bgr.shape[1]}x{bgr.shape[0]} pixels is too small to be a camera frame", p)
    return bgr


#: JPEG start-of-frame markers (baseline, extended, progressive, lossless; Huffman and arithmetic coding): their
#: segment holds the image's height and width.
_JPEG_SOF = frozenset({0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF})
_REDUCED_FLAGS = {2: cv2.IMREAD_REDUCED_COLOR_2, 4: cv2.IMREAD_REDUCED_COLOR_4, 8: cv2.IMREAD_REDUCED_COLOR_8}


def jpeg_size_wh(data: bytes) -> tuple[int, int] | None:
    """(W, H) of a JPEG from its start-of-frame segment, without decoding (None: not a JPEG, or no frame header)."""
    if data[:2] != b"\xff\xd8":
        return None
    i = 2
    while i + 9 <= len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in _JPEG_SOF:
            h, w = int.from_bytes(data[i + 5:i + 7], "big"), int.from_bytes(data[i + 7:i + 9], "big")
            return (w, h) if w and h else None
        if 0xD0 <= marker <= 0xD9:  # markers without a length
            i += 2
            continue
        i += 2 + int.from_bytes(data[i + 2:i + 4], "big")
    return None


def reduced_factor(orig_wh: tuple[int, int], size_wh: tuple[int, int]) -> int:
    """The largest JPEG DCT scaling 1/f (f in 8, 4, 2; else 1) whose decoded image still has at least ``size_wh``
    pixels in each direction: the resize to the network size then only averages real pixels, never upsamples."""
    (w0, h0), (w, h) = orig_wh, size_wh
    for f in (8, 4, 2):
        if -(-w0 // f) >= w and -(-h0 // f) >= h:
            return f
    return 1


def load_image(path: str, size_wh: tuple[int, int], reduced: bool = False) -> tuple[Tensor, tuple[int, int]]:
    """Read an image file as RGB, resize to ``size_wh = (W, H)`` with ``cv2.INTER_AREA`` (no crop).

    ``reduced``: a JPEG is decoded at 1/2, 1/4 or 1/8 of its size by libjpeg's DCT scaling
    (:func:`reduced_factor`: the largest that keeps at least ``size_wh`` pixels), then resized: a 1600x900
    nuScenes frame for 576x320 is decoded at 800x450, about 3x faster than the full decode plus resize, with
    slightly different pixel values (another low-pass filter). Other formats are decoded in full.

    Returns ``((3, H, W) float32 in [0, 1], (W_orig, H_orig))``; bad files: :func:`read_bgr`.
    """
    p = Path(path)
    data = read_input_bytes(p, "image")
    wh = jpeg_size_wh(data) if reduced else None
    f = reduced_factor(wh, size_wh) if wh is not None else 1
    bgr = _decode_bgr(data, p, _REDUCED_FLAGS.get(f, cv2.IMREAD_COLOR))
    if f > 1 and bgr.shape[:2] != (-(-wh[1] // f), -(-wh[0] // f)):  # the header and the decode disagree: in full
        bgr, f = _decode_bgr(data, p), 1
    w0, h0 = wh if f > 1 else (bgr.shape[1], bgr.shape[0])
    w, h = size_wh
    if bgr.shape[:2] != (h, w):
        bgr = cv2.resize(bgr, (w, h), interpolation=cv2.INTER_AREA)
    rgb = np.ascontiguousarray(bgr[:, :, ::-1])
    return torch.from_numpy(rgb).permute(2, 0, 1).float().div_(255.0), (w0, h0)


def flip_intrinsics(K: Tensor, width: int) -> Tensor:
    """Intrinsics of the horizontally mirrored image: ``c_x -> W - 1 - c_x`` (pixel centres at integers)."""
    out = K.clone()
    out[..., 0, 2] = width - 1 - K[..., 0, 2]
    out[..., 0, 1] = -K[..., 0, 1]
    return out


def _gray(img: Tensor) -> Tensor:
    r, g, b = img.unbind(-3)
    return (0.299 * r + 0.587 * g + 0.114 * b).unsqueeze(-3)


def adjust_brightness(img: Tensor, factor: float) -> Tensor:
    return (img * factor).clamp(0.0, 1.0)


def adjust_contrast(img: Tensor, factor: float) -> Tensor:
    mean = _gray(img).mean(dim=(-3, -2, -1), keepdim=True)
    return (factor * img + (1.0 - factor) * mean).clamp(0.0, 1.0)


def adjust_saturation(img: Tensor, factor: float) -> Tensor:
    return (factor * img + (1.0 - factor) * _gray(img)).clamp(0.0, 1.0)


def rgb_to_hsv(img: Tensor) -> Tensor:
    """(3, H, W) RGB in [0, 1] -> HSV with hue in [0, 1)."""
    r, g, b = img.unbind(-3)
    maxc, _ = img.max(dim=-3)
    minc, _ = img.min(dim=-3)
    v = maxc
    delta = maxc - minc
    s = torch.where(maxc > 0, delta / maxc.clamp_min(1e-12), torch.zeros_like(maxc))
    dz = delta.clamp_min(1e-12)
    rc, gc, bc = (maxc - r) / dz, (maxc - g) / dz, (maxc - b) / dz
    h = torch.where(maxc == r, bc - gc, torch.where(maxc == g, 2.0 + rc - bc, 4.0 + gc - rc))
    h = torch.where(delta > 0, (h / 6.0) % 1.0, torch.zeros_like(h))
    return torch.stack((h, s, v), dim=-3)


def hsv_to_rgb(hsv: Tensor) -> Tensor:
    """Inverse of :func:`rgb_to_hsv`."""
    h, s, v = hsv.unbind(-3)
    i = torch.floor(h * 6.0)
    f = h * 6.0 - i
    i = i.long() % 6
    p = v * (1.0 - s)
    q = v * (1.0 - s * f)
    t = v * (1.0 - s * (1.0 - f))
    # sector i picks (r, g, b) from (v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q): one gather per
    # channel over its six candidates (the same values, 4x faster than six masked writes of all three channels)
    idx = i.unsqueeze(-3)
    return torch.cat([torch.stack(c, dim=-3).gather(-3, idx)
                      for c in ((v, q, p, p, t, v), (t, v, v, q, p, p), (p, p, t, v, v, q))], dim=-3)


def adjust_hue(img: Tensor, shift: float) -> Tensor:
    """Rotate the hue by ``shift`` turns (in [-0.5, 0.5])."""
    hsv = rgb_to_hsv(img)
    hsv[..., 0, :, :] = (hsv[..., 0, :, :] + shift) % 1.0
    return hsv_to_rgb(hsv).clamp(0.0, 1.0)


class ColorJitterParams(tuple):
    """``(order, brightness, contrast, saturation, hue)`` drawn by :func:`sample_jitter`."""


def sample_jitter(
    g: torch.Generator,
    brightness: float = 0.2,
    contrast: float = 0.2,
    saturation: float = 0.2,
    hue: float = 0.05,
) -> ColorJitterParams:
    """Random order of the four operations and factors in ``[1-b, 1+b]`` etc., hue shift in ``[-h, h]``."""
    order = torch.randperm(4, generator=g).tolist()
    u = torch.rand(4, generator=g, dtype=torch.float64).tolist()
    b = 1.0 - brightness + 2.0 * brightness * u[0]
    c = 1.0 - contrast + 2.0 * contrast * u[1]
    s = 1.0 - saturation + 2.0 * saturation * u[2]
    h = -hue + 2.0 * hue * u[3]
    return ColorJitterParams((order, b, c, s, h))


def color_jitter(img: Tensor, params: ColorJitterParams) -> Tensor:
    """Apply brightness, contrast, saturation and hue in ``params``' order (torchvision ColorJitter semantics)."""
    order, b, c, s, h = params
    ops = (
        lambda x: adjust_brightness(x, b),
        lambda x: adjust_contrast(x, c),
        lambda x: adjust_saturation(x, s),
        lambda x: adjust_hue(x, h),
    )
    out = img
    for k in order:
        out = ops[k](out)
    return out


def flip_item(item: dict, width: int) -> dict:
    """A sample mirrored horizontally, every key by its rule in :data:`r4dyn.data.sample.FLIP_RULES` (a new dict)."""

    out = dict(item)
    for key, rule in S.FLIP_RULES.items():
        if key not in item:
            continue
        v = item[key]
        if rule == "mirror":
            out[key] = v.flip(-1)
        elif rule == "intrinsics":
            out[key] = flip_intrinsics(v, width)
        elif rule == "translation":
            out[key] = v * torch.tensor([-1.0, 1.0, 1.0], dtype=v.dtype)
        elif rule == "source_pixel":
            src = v.flip(-1)
            row, col = src.div(width, rounding_mode="floor"), src.remainder(width)
            out[key] = torch.where(src >= 0, row * width + (width - 1 - col), torch.full_like(src, -1))
        elif rule == "boxes":
            valid = item[S.BOXES_VALID].bool()
            b = v.clone()
            b[valid, 0], b[valid, 2] = (width - 1) - v[valid, 2], (width - 1) - v[valid, 0]  # centres at integers
            out[key] = b
    return out
