"""Depth as pictures: inverse depth colour-mapped (``cv2.COLORMAP_MAGMA``, near = bright, the 1st-99th percentile
of inverse depth) and its colour key in metres, shared by ``r4dyn predict``'s previews, ``r4dyn viz`` and the
training's TensorBoard images."""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["KEY_ROWS_PX", "colorize", "depth_key", "key_labels", "preview_image"]


def colorize(depth: np.ndarray) -> np.ndarray:
    """(H, W) depth in metres (> 0) -> (H, W, 3) uint8 BGR inverse depth, MAGMA, 1st..99th percentile."""
    inv = 1.0 / depth
    lo, hi = float(np.percentile(inv, 1)), float(np.percentile(inv, 99))
    norm = np.clip((inv - lo) / max(hi - lo, 1e-12), 0.0, 1.0)
    return cv2.applyColorMap((norm * 255).round().astype(np.uint8), cv2.COLORMAP_MAGMA)


#: Rows of the colour key under a preview.
KEY_ROWS_PX = 34


def depth_key(width: int, depth: np.ndarray) -> np.ndarray:
    """(KEY_ROWS_PX, width, 3) uint8 BGR: the colour bar of :func:`colorize` for ``depth`` (metres) with the depths
    in metres at its ends and middle (the scale is linear in inverse depth: the middle is the harmonic mean), so a
    map whose depths span 0.200-0.201 m says so instead of looking structured."""
    out = np.zeros((KEY_ROWS_PX, width, 3), dtype=np.uint8)
    margin, bar_h = 6, 8
    lut = cv2.applyColorMap(np.arange(256, dtype=np.uint8)[:, None], cv2.COLORMAP_MAGMA)[:, 0, :]
    bar_w = max(width - 2 * margin, 1)
    idx = np.round(np.linspace(0, 255, bar_w)).astype(np.int64)
    out[4:4 + bar_h, margin:margin + bar_w] = lut[idx][None]
    for text, at in zip(key_labels(depth), (0.0, 0.5, 1.0), strict=True):
        (tw, _), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.35, 1)
        x = int(round(margin + at * (bar_w - tw)))
        cv2.putText(out, text, (x, 4 + bar_h + 14), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def key_labels(depth: np.ndarray) -> list[str]:
    """The key's three labels: the depths (metres, 3 figures) at the far end, the middle and the near end of
    :func:`colorize`'s scale (the 1st and 99th percentiles of inverse depth, and their mean)."""
    inv = 1.0 / np.asarray(depth, dtype=np.float64)
    lo, hi = float(np.percentile(inv, 1)), float(np.percentile(inv, 99))
    return [f"far {1.0 / lo:.3g} m", f"{2.0 / (lo + hi):.3g} m", f"near {1.0 / hi:.3g} m"]


def preview_image(depth: np.ndarray) -> np.ndarray:
    """The preview PNG's pixels: the colour-mapped inverse depth with its key (:func:`depth_key`) underneath."""
    img = colorize(depth)
    return np.concatenate([img, depth_key(img.shape[1], depth)], axis=0)
