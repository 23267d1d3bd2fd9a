"""``r4dyn viz CHECKPOINT --data nuscenes:ROOT``: one PNG per key frame with the paper's qualitative panels.

Samples: the CAM_FRONT key frames of the split, exactly those of ``r4dyn eval`` (:class:`r4dyn.data.NuScenesDepth`
with ``augment=False``, ``day_clear_only=False``, key frames with a prev and next record), in dataset order, at
most ``max_samples``; the dataset is built with ``radar_supervision=True`` and ``radar_input=True`` for every
preset, so the radar panels exist even for image-only checkpoints.

Each PNG ``DIR/<sample_token>.png`` (``sample_token``: the CAM_FRONT ``sample_data`` token, as in
:mod:`r4dyn.data.sample`) is a 2 x 3 grid of panels computed at the network resolution ``(W, H)`` = the
checkpoint's ``size_wh`` and upscaled by the integer ``s`` (pixel repetition; default :func:`panel_scale`, panels
at least ``MIN_PANEL_WIDTH_PX`` wide), above a colour key (:func:`legend_band`, ``LEGEND_ROWS s`` rows), so the
image is ``(2 H s + LEGEND_ROWS s, 3 W s, 3)`` uint8 BGR. Every panel carries a label drawn inside its top-left
corner (:func:`label_panel`); the panel makers below return the un-labelled panels at network size.

========================  =======================================================================================
row 1: image              the target frame ``I_t`` (:func:`image_panel`)
row 1: depth              predicted depth as colour-mapped inverse depth, percentile-normalised, ``MAGMA``
                          (near = bright), as ``r4dyn predict``'s preview (:func:`depth_panel`)
row 1: abs rel            ``|pred - gt| / gt`` at the LiDAR GT pixels (:func:`abs_rel_map`, with the eval's
                          median scaling and clipping), fixed scale 0 .. ``ERROR_MAX`` = 0.5 with ``JET``
                          (0 dark blue, >= 0.5 dark red), empty pixels within ``ERROR_DILATE_PX`` of a GT pixel
                          get the largest neighbouring error (visibility), black elsewhere (:func:`error_panel`)
row 2: radar              the image with the radar input points (filled dots: ``radar_image``, 4 sweeps t-3..t0)
                          and the supervising accumulated radar points (rings: the distinct
                          ``radar_source_pixel`` values of ``radar_mask``, 7 sweeps) coloured by depth, ``JET``
                          from red (0 m) to blue (>= ``RADAR_MAX_DEPTH_M``) (:func:`radar_overlay_panel`)
row 2: radar W            the radar supervision mask ``W`` (``radar_mask``): green where True, black elsewhere
                          (:func:`mask_panel`; the paper's green pixels)
row 2: automask           Monodepth2's automask ``M_a`` at decoder scale 0: red where a warped source wins
                          (pixel contributes to ``L_p``, the paper's red pixels), black where an un-warped source
                          is at least as good (masked out) (:func:`automask_map`); ``n/a`` when the checkpoint
                          holds no usable pose network
========================  =======================================================================================

Automask: poses from the checkpoint's pose net exactly as in training (:func:`predict_poses`: ``(t-1, t)`` and
``(t, t+1)`` in temporal order, the first inverted, both ``T_source_from_target``), sources warped with the
scale-0 depth and the item's ``K`` (:func:`r4dyn.geometry.warp`), photometric errors of
:func:`r4dyn.losses.photometric.photometric_error`. Unlike training no tie-breaking noise is added: a pixel is
kept iff ``min_s pe(I_t, I_hat_s) < min_s pe(I_t, I_s)`` (strict), so ties (e.g. identical frames, where the
identity error is exactly 0) count as masked out.

PNGs are encoded with ``cv2.imencode`` and written atomically.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from r4dyn.colormap import colorize
from r4dyn.data import NuScenesDepth
from r4dyn.data import sample as S
from r4dyn.data.spec import eval_spec
from r4dyn.eval.groundtruth import lidar_ground_truth
from r4dyn.eval.metrics import scale_and_clip
from r4dyn.eval.run import open_nuscenes
from r4dyn.geometry import warp
from r4dyn.losses.photometric import photometric_error
from r4dyn.models import PoseNet
from r4dyn.models.pose import neighbour_poses
from r4dyn.predict import load_depth_model, run_depth_net
from r4dyn.train import load_checkpoint
from simradar.errors import UserError
from simradar.io.atomic import atomic_write_bytes
from simradar.io.owned import check_own_file, with_png_fingerprint
from simradar.io.png import encode_image
from simradar.progress import Progress

__all__ = [
    "ERROR_DILATE_PX",
    "ERROR_MAX",
    "GREEN",
    "GRID_COLS",
    "LEGEND_BAR_ROW",
    "LEGEND_ROWS",
    "MIN_PANEL_WIDTH_PX",
    "PANEL_LABELS",
    "RADAR_MAX_DEPTH_M",
    "RED",
    "UserError",
    "abs_rel_map",
    "automask_map",
    "automask_panel",
    "depth_panel",
    "error_panel",
    "grid",
    "image_panel",
    "inverse_depth_range_m",
    "jet_colors",
    "label_panel",
    "legend_band",
    "mask_panel",
    "na_panel",
    "panel_scale",
    "pose_net_from_checkpoint",
    "predict_poses",
    "radar_overlay_panel",
    "radar_points",
    "upscale",
    "visualize",
]

#: The fingerprint of the panels r4dyn viz writes.
TOOL = "r4dyn viz"
ERROR_MAX = 0.5  # abs rel at the top of the error colour scale
ERROR_DILATE_PX = 1  # empty pixels within this Chebyshev distance of a GT pixel are coloured
RADAR_MAX_DEPTH_M = 60.0  # radar depth at the far (blue) end of the overlay colour scale, metres
GREEN = (0, 255, 0)  # BGR
RED = (0, 0, 255)  # BGR
GRID_COLS = 3
MIN_PANEL_WIDTH_PX = 384  # panels are upscaled (nearest) to at least this width, so that they can be read
LEGEND_ROWS, LEGEND_BAR_ROW = 36, 12  # height of the colour key under the grid and its bars' first row, scale 1
LEGEND_MARGIN_PX, LEGEND_GAP_PX = 6, 24  # space before and after each colour bar of the key
PANEL_LABELS = ("image", "depth", f"abs rel 0-{ERROR_MAX:g}", "radar", "radar W", "automask")




def _jet_lut() -> np.ndarray:
    import cv2

    return cv2.applyColorMap(np.arange(256, dtype=np.uint8)[:, None], cv2.COLORMAP_JET)[:, 0, :]


def jet_colors(values: np.ndarray) -> np.ndarray:
    """(N,) values in [0, 1] (clipped) -> (N, 3) uint8 BGR colours of ``cv2.COLORMAP_JET`` (index round(255 v))."""
    idx = np.round(np.clip(np.asarray(values, dtype=np.float64), 0.0, 1.0) * 255.0).astype(np.int64)
    return _jet_lut()[idx]


def image_panel(image: np.ndarray) -> np.ndarray:
    """(3, H, W) RGB float in [0, 1] (an item's ``image``) -> (H, W, 3) uint8 BGR."""
    rgb = np.clip(np.asarray(image, dtype=np.float64), 0.0, 1.0).transpose(1, 2, 0)
    return np.ascontiguousarray((rgb * 255.0).round().astype(np.uint8)[..., ::-1])


def depth_panel(depth_m: np.ndarray) -> np.ndarray:
    """(H, W) depth in metres (> 0) -> (H, W, 3) uint8 BGR inverse depth, ``MAGMA``, 1st..99th percentile."""

    return colorize(np.asarray(depth_m, dtype=np.float64))


def abs_rel_map(depth_m: np.ndarray, gt_uv: np.ndarray, gt_depth_m: np.ndarray,
                median_scaling: bool = False) -> np.ndarray:
    """(H, W) float64 ``|pred - gt| / gt`` at the GT pixels, NaN elsewhere.

    Args:
        depth_m: (H, W) predicted depth, metres, at the network resolution.
        gt_uv: (N, 2) int GT pixels (column, row) at that resolution (:class:`r4dyn.eval.groundtruth.GroundTruth`).
        gt_depth_m: (N,) GT camera-frame z, metres.
        median_scaling: scale the prediction by ``median(gt) / median(pred)`` first (the eval's M* protocol).

    The prediction is clipped to the metrics' depth range and GT outside it is dropped, exactly as
    :func:`r4dyn.eval.metrics.scale_and_clip` does for the metrics.
    """

    depth = np.asarray(depth_m, dtype=np.float64)
    uv = np.asarray(gt_uv, dtype=np.int64).reshape(-1, 2)
    out = np.full(depth.shape, np.nan)
    if len(uv) == 0:
        return out
    pred = depth[uv[:, 1], uv[:, 0]]
    valid, gt_v, pred_v, _ = scale_and_clip(gt_depth_m, pred, median_scaling)
    out[uv[valid, 1], uv[valid, 0]] = np.abs(gt_v - pred_v) / gt_v
    return out


def error_panel(err: np.ndarray, max_error: float = ERROR_MAX, dilate_px: int = ERROR_DILATE_PX) -> np.ndarray:
    """(H, W) abs-rel map (NaN = no GT) -> (H, W, 3) uint8 BGR on the fixed scale 0 .. ``max_error`` (``JET``).

    GT pixels show their own error; empty pixels within ``dilate_px`` (Chebyshev distance) of a GT pixel show the
    largest error of the GT pixels in their ``(2 dilate_px + 1)^2`` window; all other pixels are black.
    """
    import cv2

    err = np.asarray(err, dtype=np.float64)
    has = np.isfinite(err)
    norm = np.where(has, np.clip(err / max_error, 0.0, 1.0), -1.0).astype(np.float32)
    if dilate_px > 0:
        kernel = np.ones((2 * dilate_px + 1, 2 * dilate_px + 1), dtype=np.uint8)
        norm = np.where(has, norm, cv2.dilate(norm, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=-1.0))
    out = np.zeros((*err.shape, 3), dtype=np.uint8)
    shown = norm >= 0.0
    out[shown] = jet_colors(norm[shown])
    return out


def radar_points(radar_image: np.ndarray | None = None, source_pixel: np.ndarray | None = None,
                 radar_depth: np.ndarray | None = None, radar_mask: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Radar points to draw: ``(input_uv (N, 2), input_depth_m (N,), sup_uv (M, 2), sup_depth_m (M,))``.

    Input points: the non-zero pixels (column, row) of the (H, W) or (1, H, W) ``radar_image`` (metres).
    Supervision points: the distinct radar pixels ``radar_source_pixel`` (flat ``row * W + col``) referenced by the
    True pixels of ``radar_mask``, with their depth ``radar_depth`` (camera z, metres).
    """
    in_uv, in_d = np.zeros((0, 2), dtype=np.int64), np.zeros(0)
    sup_uv, sup_d = np.zeros((0, 2), dtype=np.int64), np.zeros(0)
    if radar_image is not None:
        img = np.asarray(radar_image, dtype=np.float64)
        img = img.reshape(img.shape[-2:])
        rows, cols = np.nonzero(img > 0)
        in_uv, in_d = np.stack([cols, rows], axis=1).astype(np.int64), img[rows, cols]
    if source_pixel is not None and radar_depth is not None and radar_mask is not None:
        mask = np.asarray(radar_mask, dtype=bool)
        src = np.asarray(source_pixel, dtype=np.int64)[mask]
        dep = np.asarray(radar_depth, dtype=np.float64)[mask]
        keep = src >= 0
        src, dep = src[keep], dep[keep]
        uniq, first = np.unique(src, return_index=True)
        rows, cols = np.divmod(uniq, mask.shape[1])
        sup_uv, sup_d = np.stack([cols, rows], axis=1).astype(np.int64), dep[first]
    return in_uv, in_d, sup_uv, sup_d


def radar_overlay_panel(image_bgr: np.ndarray, input_uv: np.ndarray, input_depth_m: np.ndarray,
                        sup_uv: np.ndarray | None = None, sup_depth_m: np.ndarray | None = None,
                        max_depth_m: float = RADAR_MAX_DEPTH_M, radius: int = 1) -> np.ndarray:
    """The image (H, W, 3) BGR with radar points drawn, coloured by depth (``JET``: 0 m red .. ``max_depth_m`` blue).

    Input points (column, row) are filled dots of ``radius`` pixels, supervision points rings of ``radius + 2``.
    Returns a new uint8 array; the input is not modified.
    """
    import cv2

    out = np.ascontiguousarray(image_bgr, dtype=np.uint8).copy()
    layers = [(input_uv, input_depth_m, radius, -1)]
    if sup_uv is not None and sup_depth_m is not None:
        layers.append((sup_uv, sup_depth_m, radius + 2, 1))
    for uv, depth, r, thickness in layers:
        uv = np.asarray(uv, dtype=np.int64).reshape(-1, 2)
        colors = jet_colors(1.0 - np.asarray(depth, dtype=np.float64) / max_depth_m)
        for (u, v), c in zip(uv, colors, strict=True):
            cv2.circle(out, (int(u), int(v)), int(r), tuple(int(x) for x in c), thickness, lineType=cv2.LINE_8)
    return out


def mask_panel(mask: np.ndarray, color: Sequence[int] = GREEN) -> np.ndarray:
    """(H, W) bool -> (H, W, 3) uint8: ``color`` (BGR) where True, black elsewhere."""
    m = np.asarray(mask, dtype=bool)
    out = np.zeros((*m.shape, 3), dtype=np.uint8)
    out[m] = np.asarray(color, dtype=np.uint8)
    return out


def na_panel(size_wh: tuple[int, int], text: str = "n/a") -> np.ndarray:
    """(H, W, 3) uint8 dark grey panel with ``text`` in the middle (a panel that cannot be computed)."""
    import cv2

    w, h = size_wh
    out = np.full((h, w, 3), 64, dtype=np.uint8)
    (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.5, 1)
    cv2.putText(out, text, ((w - tw) // 2, (h + th) // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1,
                cv2.LINE_AA)
    return out


def automask_panel(mask: np.ndarray | None, size_wh: tuple[int, int]) -> np.ndarray:
    """(H, W) automask (True = kept) -> red/black panel; ``None`` -> :func:`na_panel`."""
    return na_panel(size_wh) if mask is None else mask_panel(mask, RED)


def label_panel(panel: np.ndarray, text: str, scale: float = 0.3) -> np.ndarray:
    """A copy of ``panel`` with ``text`` in its top-left corner (white on a black outline, ``cv2.putText``)."""
    import cv2

    out = np.ascontiguousarray(panel, dtype=np.uint8).copy()
    org = (2, 2 + cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)[0][1])
    cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 2, cv2.LINE_AA)
    cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def panel_scale(size_wh: tuple[int, int], min_width_px: int = MIN_PANEL_WIDTH_PX) -> int:
    """The integer upscale that makes a network-size panel at least ``min_width_px`` wide (1 when it already is)."""
    return max(1, -(-int(min_width_px) // int(size_wh[0])))


def upscale(panel: np.ndarray, factor: int) -> np.ndarray:
    """(H, W, 3) -> (factor H, factor W, 3) by pixel repetition (nearest: every GT or radar pixel stays a block of
    its exact colour, so ``out[::factor, ::factor] == panel``)."""
    if factor == 1:
        return panel
    return np.repeat(np.repeat(panel, factor, axis=0), factor, axis=1)


def grid(panels: Sequence[np.ndarray], labels: Sequence[str] | None = None, cols: int = GRID_COLS,
         scale: int = 1) -> np.ndarray:
    """Panels (all (H, W, 3) uint8) row-major in a ``ceil(n / cols) x cols`` grid, empty cells black.

    Returns ``(rows H scale, cols W scale, 3)`` uint8: each panel upscaled by ``scale`` (:func:`upscale`), then,
    with ``labels``, labelled (:func:`label_panel`, text size growing with the scale up to 2x).
    """
    if not panels:
        raise ValueError("grid needs at least one panel")
    h, w = panels[0].shape[:2]
    for p in panels:
        if p.shape != (h, w, 3):
            raise ValueError(f"panel shape {p.shape} != {(h, w, 3)}")
    rows = -(-len(panels) // cols)
    hs, ws = h * scale, w * scale
    out = np.zeros((rows * hs, cols * ws, 3), dtype=np.uint8)
    text = 0.3 * min(scale, 2)
    for i, p in enumerate(panels):
        r, c = divmod(i, cols)
        big = upscale(p, scale)
        out[r * hs:(r + 1) * hs, c * ws:(c + 1) * ws] = label_panel(big, labels[i], text) if labels is not None else big
    return out


def inverse_depth_range_m(depth_m: np.ndarray) -> tuple[float, float]:
    """(near_m, far_m): the depths at the bright and dark ends of :func:`depth_panel`'s colour scale (the 99th and
    1st percentiles of inverse depth)."""
    inv = 1.0 / np.asarray(depth_m, dtype=np.float64)
    return 1.0 / float(np.percentile(inv, 99)), 1.0 / float(np.percentile(inv, 1))


def _bar(width: int, height: int, colours: np.ndarray) -> np.ndarray:
    """A horizontal colour bar: (256, 3) BGR colours stretched over ``width`` columns."""
    idx = np.round(np.linspace(0, 255, max(width, 1))).astype(np.int64)
    return np.repeat(colours[idx][None], height, axis=0)


def legend_band(width: int, near_m: float, far_m: float, scale: int = 1) -> np.ndarray:
    """The colour key under the grid, ``(LEGEND_ROWS scale, width, 3)`` uint8 BGR: three titled bars with their
    ends labelled: depth (``MAGMA``, far ``far_m`` .. near ``near_m``, this frame's range), abs rel (``JET``, 0 ..
    ``ERROR_MAX``) and radar depth (``JET``, 0 .. ``RADAR_MAX_DEPTH_M`` m), then what green and red mean. Bars
    start at row ``LEGEND_BAR_ROW scale``."""
    import cv2

    rows = LEGEND_ROWS * scale
    out = np.zeros((rows, width, 3), dtype=np.uint8)
    magma = cv2.applyColorMap(np.arange(256, dtype=np.uint8)[:, None], cv2.COLORMAP_MAGMA)[:, 0, :]
    keys = [(magma, "depth (this frame)", f"far {far_m:.3g} m", f"near {near_m:.3g} m"),  # 0.2 m, not "0 m"
            (_jet_lut(), "abs rel", "0", f"{ERROR_MAX:g}"),
            (_jet_lut()[::-1], "radar depth", "0 m", f"{RADAR_MAX_DEPTH_M:g} m")]
    cell = width // 4
    text = 0.3 * min(scale, 2)
    y_bar, bar_h = LEGEND_BAR_ROW * scale, 6 * scale
    bar_w = cell - LEGEND_MARGIN_PX - LEGEND_GAP_PX

    def put(words: str, x: int, y: int) -> None:
        cv2.putText(out, words, (x, y), cv2.FONT_HERSHEY_SIMPLEX, text, (255, 255, 255), 1, cv2.LINE_AA)

    for k, (lut, title, left, right) in enumerate(keys):
        x0 = k * cell + LEGEND_MARGIN_PX
        put(title, x0, y_bar - 3 * scale)
        out[y_bar:y_bar + bar_h, x0:x0 + bar_w] = _bar(bar_w, bar_h, lut)
        y = y_bar + bar_h + 10 * scale
        put(left, x0, y)
        put(right, x0 + bar_w - cv2.getTextSize(right, cv2.FONT_HERSHEY_SIMPLEX, text, 1)[0][0], y)
    x0 = 3 * cell + LEGEND_MARGIN_PX
    for j, (colour, words) in enumerate(((GREEN, "radar W: supervised"), (RED, "automask: in L_p"))):
        y0 = y_bar + j * 12 * scale
        out[y0:y0 + bar_h, x0:x0 + bar_h] = colour
        put(words, x0 + bar_h + 4 * scale, y0 + bar_h)
    return out


def predict_poses(pose_net, prev, target, nxt) -> list:
    """:func:`r4dyn.models.pose.neighbour_poses` without gradients: ``[T_prev_from_t, T_next_from_t]``, exactly the
    poses training uses (:class:`r4dyn.train.model.R4DynModel`)."""
    import torch


    with torch.no_grad():
        return neighbour_poses(pose_net, prev, target, nxt)


def automask_map(target, sources: Sequence, poses: Sequence, depth_m, K, alpha: float = 0.85) -> np.ndarray:
    """(H, W) bool automask of one frame: True where ``min_s pe(I_t, I_hat_s) < min_s pe(I_t, I_s)``.

    Args:
        target: (1, 3, H, W) tensor ``I_t`` in [0, 1].
        sources: (1, 3, H, W) tensors ``I_s`` (t-1, t+1).
        poses: (1, 4, 4) tensors ``T_source_from_target`` in the same order.
        depth_m: (1, 1, H, W) tensor, target z-depth, metres.
        K: (3, 3) or (1, 3, 3) tensor, intrinsics at H x W (pixel centres at integers, :mod:`r4dyn.geometry`).
        alpha: SSIM weight of the photometric error.

    Strict comparison without noise: ties are masked out (see the module docstring).
    """
    import torch


    if len(sources) != len(poses) or not sources:
        raise ValueError("automask_map needs one pose per source and at least one source")
    K = K.reshape(1, 3, 3).to(target.dtype)
    with torch.no_grad():
        ident = torch.cat([photometric_error(s, target, alpha) for s in sources], dim=1).min(dim=1).values
        warped = [warp(s, depth_m, T, K)[0] for s, T in zip(sources, poses, strict=True)]
        reproj = torch.cat([photometric_error(x, target, alpha) for x in warped], dim=1).min(dim=1).values
    return (reproj < ident)[0].numpy()


def pose_net_from_checkpoint(ckpt: Any):
    """The checkpoint's pose network in eval mode, or None when it holds none (or one that does not load)."""

    if not isinstance(ckpt, dict) or not isinstance(ckpt.get("pose_net"), dict):
        return None
    net = PoseNet()
    try:
        net.load_state_dict(ckpt["pose_net"])
    except RuntimeError:
        return None
    return net.eval()



def visualize(checkpoint: str | Path, dataroot: str | Path, version: str, split: str = "val",
              max_samples: int | None = None, out_dir: str | Path | None = None, nusc=None,
              warn: Callable[[str], None] | None = None, progress: bool = False,
              scale: int | None = None, radar_channel: str | None = None) -> list[Path]:
    """Write one panel grid PNG per key frame (see the module docstring); returns the paths in dataset order.

    ``radar_channel``: the channel of the radar panels (None: the config's input and supervision channels).

    ``scale``: the panels' integer upscale (None: :func:`panel_scale` of the checkpoint's size).

    ``out_dir`` default: the checkpoint's folder (a run directory itself) / ``viz``. ``warn``: called once with a
    one-line message when the automask panel is ``n/a``. ``progress``: :class:`simradar.progress.Progress`.
    """

    ckpt_path = Path(checkpoint)
    try:
        net, cfg = load_depth_model(ckpt_path)
    except UserError as exc:
        raise UserError(str(exc)) from None
    pose_net = pose_net_from_checkpoint(load_checkpoint(ckpt_path))
    if pose_net is None and warn is not None:
        warn(f"r4dyn: warning: checkpoint {ckpt_path} holds no usable pose network; automask panel n/a")
    if nusc is None:
        nusc = open_nuscenes(dataroot, version)
    spec = eval_spec(cfg, radar_channel, radar_supervision=True).replace(radar_input=True)
    if radar_channel is not None:
        spec = spec.replace(radar_supervision_channel=radar_channel)
    ds = NuScenesDepth(dataroot, version, split=split, spec=spec, nusc=nusc)
    n = len(ds) if max_samples is None else min(len(ds), max(0, int(max_samples)))
    if n == 0:
        raise UserError(f"no samples to visualize in {dataroot} ({version}, split {split})")
    out = Path(out_dir) if out_dir is not None else (ckpt_path.parent if ckpt_path.is_file() else ckpt_path) / "viz"
    median_scaling = bool(cfg.eval.median_scaling)
    scale = panel_scale(cfg.data.size_wh) if scale is None else int(scale)
    if scale < 1:
        raise UserError(f"panel scale must be >= 1, got {scale}")
    paths: list[Path] = []
    bar = Progress(n, "r4dyn viz", "frame", enabled=progress)
    for i in range(n):
        item = ds[i]
        target = item[S.IMAGE].unsqueeze(0)
        radar = item.get(S.RADAR_IMAGE)
        depth_t = run_depth_net(net, cfg, target, None if radar is None else radar.unsqueeze(0))
        depth = depth_t[0, 0].numpy().astype(np.float64)
        gt = lidar_ground_truth(nusc, item[S.SAMPLE_TOKEN], cfg.data.size_wh)
        img = image_panel(item[S.IMAGE].numpy())
        mask = None
        if pose_net is not None:
            prev, nxt = item[S.IMAGE_PREV].unsqueeze(0), item[S.IMAGE_NEXT].unsqueeze(0)
            mask = automask_map(target, [prev, nxt], predict_poses(pose_net, prev, target, nxt), depth_t, item[S.K])
        in_uv, in_d, sup_uv, sup_d = radar_points(item[S.RADAR_IMAGE].numpy(), item[S.RADAR_SOURCE_PIXEL].numpy(),
                                                  item[S.RADAR_DEPTH].numpy(), item[S.RADAR_MASK].numpy())
        panels = [
            img,
            depth_panel(depth),
            error_panel(abs_rel_map(depth, gt.uv, gt.depth, median_scaling)),
            radar_overlay_panel(img, in_uv, in_d, sup_uv, sup_d),
            mask_panel(item[S.RADAR_MASK].numpy()),
            automask_panel(mask, cfg.data.size_wh),
        ]
        path = out / f"{item[S.SAMPLE_TOKEN]}.png"
        panel_grid = grid(panels, PANEL_LABELS, scale=scale)
        key = legend_band(panel_grid.shape[1], *inverse_depth_range_m(depth), scale=scale)
        check_own_file(path, "--out", TOOL)  # a user's PNG of a sample token's name is not written over
        atomic_write_bytes(path, with_png_fingerprint(encode_image(np.concatenate([panel_grid, key], axis=0)), TOOL))
        paths.append(path)
        bar.update()
    bar.close()
    return paths
