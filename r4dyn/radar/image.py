"""Radar as network input (R4Dyn section 3.4): accumulation, sliding-window min-pooling, sparse depth image.

At inference there are no boxes, so the clutter test of the supervision (keep d < d_min + beta) runs
in fixed windows slid over the projected points: 320 px tall, 8 px wide, stride 3 px, beta = 2 m
(paper section 4.1). Windows are placed at column starts 0, 3, 6, ... plus one flush with the right
image edge when the stride does not reach it (and likewise for rows when the image is taller than the
window; a window taller or wider than the image is cut to the image). A point lies in a window when
its pixel (:func:`simradar.geometry.pixel_index`, floor(uv + 0.5)) does.

Multi-window rule: a point is noise when ANY window containing it flags it (d >= d_min(window) +
beta), i.e. it must be within beta of the nearest point of every window that covers it. This is the
union of the per-window min-pooling removals, and is equivalent to: a point is removed when some
point nearer by at least beta shares a window with it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from r4dyn.radar.accumulate import AccumulatedRadar, Sweep, accumulate_sweeps, project_radar
from simradar.geometry import in_image, pixel_index

WINDOW_HW: tuple[int, int] = (320, 8)  # (height, width) pixels
WINDOW_STRIDE: int = 3
MINPOOL_BETA_M: float = 2.0


def window_starts(length: int, window: int, stride: int) -> np.ndarray:
    """(S,) int64 ascending window starts along one image axis of `length` pixels (window cut to the image)."""
    window = min(window, length)
    starts = list(range(0, length - window + 1, stride))
    if starts[-1] + window < length:
        starts.append(length - window)
    return np.asarray(starts, dtype=np.int64)


def _share_window(a: np.ndarray, b: np.ndarray, starts: np.ndarray, window: int) -> np.ndarray:
    """(len(a), len(b)) bool: some window [s, s + window), s in starts, holds both pixel indices."""
    lo = np.minimum(a[:, None], b[None, :])
    hi = np.maximum(a[:, None], b[None, :])
    # Need a start s with hi - window + 1 <= s <= lo.
    n_le_lo = np.searchsorted(starts, lo, side="right")
    n_lt_first = np.searchsorted(starts, hi - window + 1, side="left")
    return n_le_lo > n_lt_first


def minpool_filter(uv: np.ndarray, depth: np.ndarray, size_wh: tuple[int, int], window_hw: tuple[int, int] = WINDOW_HW,
                   stride: int = WINDOW_STRIDE, beta_m: float = MINPOOL_BETA_M, chunk: int = 1024) -> np.ndarray:
    """(N,) bool keep mask of the sliding-window min-pooling filter (see the module docstring for the rule).

    uv (N,2) pixels inside the size_wh = (W, H) image, depth (N,) metres, window_hw (height, width)
    pixels, stride pixels (both axes), beta_m metres. Cost O(N^2), evaluated `chunk` points at a time.
    """
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    d = np.asarray(depth, dtype=np.float64).reshape(-1)
    w_img, h_img = size_wh
    wh, ww = min(window_hw[0], h_img), min(window_hw[1], w_img)
    pix = pixel_index(uv)
    col = np.clip(pix[:, 0], 0, w_img - 1)
    row = np.clip(pix[:, 1], 0, h_img - 1)
    cs, rs = window_starts(w_img, ww, stride), window_starts(h_img, wh, stride)
    keep = np.ones(len(d), dtype=bool)
    for i0 in range(0, len(d), chunk):
        sl = slice(i0, i0 + chunk)
        nearer = d[None, :] <= d[sl, None] - beta_m  # (n, N): j nearer than i by at least beta
        share = _share_window(col[sl], col, cs, ww) & _share_window(row[sl], row, rs, wh)
        keep[sl] = ~(nearer & share).any(axis=1)
    return keep


def sparse_depth_image(uv: np.ndarray, depth: np.ndarray, size_wh: tuple[int, int]) -> np.ndarray:
    """(H,W) float32 depth image in metres, 0 = no point; on shared pixels the nearest point wins.

    uv (N,2) pixels (pixel :func:`simradar.geometry.pixel_index`; points whose pixel is outside the image are
    ignored), depth (N,) metres.
    """
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    d = np.asarray(depth, dtype=np.float64).reshape(-1)
    w_img, h_img = size_wh
    pix = pixel_index(uv)
    ok = in_image(pix, size_wh) & np.isfinite(d) & (d > 0)
    img = np.full((h_img, w_img), np.inf)
    np.minimum.at(img, (pix[ok, 1], pix[ok, 0]), d[ok])
    img[np.isinf(img)] = 0.0
    return img.astype(np.float32)


def radar_input_depth(radar: Sequence[Sweep] | AccumulatedRadar, T_cam_from_ref: np.ndarray, K: np.ndarray,
                      size_wh: tuple[int, int], window_hw: tuple[int, int] = WINDOW_HW, stride: int = WINDOW_STRIDE,
                      beta_m: float = MINPOOL_BETA_M, min_depth_m: float = 0.1, minpool: bool = True,
                      doppler: bool = True) -> np.ndarray:
    """Sparse radar depth input (H,W) float32 metres (0 = empty) of one sample.

    radar: the sweeps (paper: 4, t-3 .. t0, see accumulate.INPUT_SWEEP_OFFSETS) or an
    AccumulatedRadar in the reference frame; T_cam_from_ref (4,4), K (3,3), size_wh = (W, H).
    Accumulate, project, min-pool filter, rasterise. Ablation switches (paper table 3): ``doppler=False``
    accumulates with the ego pose change only (I4; ignored for an AccumulatedRadar), ``minpool=False``
    skips the min-pooling filter (I2-I5).
    """
    acc = radar if isinstance(radar, AccumulatedRadar) else accumulate_sweeps(radar, doppler=doppler)
    proj = project_radar(acc.points, T_cam_from_ref, K, size_wh, min_depth_m=min_depth_m)
    if not minpool:
        return sparse_depth_image(proj.uv, proj.depth, size_wh)
    keep = minpool_filter(proj.uv, proj.depth, size_wh, window_hw, stride, beta_m)
    return sparse_depth_image(proj.uv[keep], proj.depth[keep], size_wh)
