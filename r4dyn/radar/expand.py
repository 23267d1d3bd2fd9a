"""Radar expansion for the weak supervision (R4Dyn section 3.2, "Addressing Radar Sparsity").

Duplication: each reliable detection r (after filters.filter_radar) is copied, with its depth, along
the vertical axis to the middle row and to the lower-third row of its box.

Bilateral association (paper eq. 2 with the supplementary's per-axis, box-dependent sigma_d):

    w(p, r) = exp( - du^2 / (2 sigma_dx^2) - dv^2 / (2 sigma_dy^2) - ||I(p) - I(r)||^2 / (2 sigma_r^2) )

    sigma_dx = c * s * bb_w / 2,  sigma_dy = c * s * bb_h / 2,  c = 1.5,
    s = delta_side / (bb_w / 2) * delta_top / bb_h

with du, dv the pixel-index offsets of p from r's pixel, delta_side the horizontal distance of r to
the nearer side of its box and delta_top its vertical distance to the box top (so s is 1 at the
bottom centre and falls towards the sides and the top). w is clipped to r's box: it is zero on
pixels outside the box. The binary map is W(p) = [max_r w(p, r) > gamma] and the association of a
pixel is j(p) = argmax_r w(p, r).

Intensity scale (the paper fixes sigma_r = 1e-5 but not the scale of I): the intensity image is
given in [0, 1] (rgb_to_intensity: Rec. 601 luma of 8-bit RGB / 255) and multiplied by
`intensity_scale` before the range term, default 1e-4, so the paper's sigma_r = 1e-5 acts as a
standard deviation of 0.1 in [0, 1] grey levels (about 25 / 255), a usual bilateral-filter range
width. Only sigma_r / intensity_scale matters. gamma defaults to 0.5: a pixel is supervised when it
is more likely linked to some radar point than not (w is read as a link probability in the paper);
with the range term equal, this covers |du| < 1.18 sigma_dx on the row of r.

Pixels (:data:`simradar.geometry.PIXEL_CENTRE`): pixel (i, j) (column i, row j) is centred at (i, j) and covers
[i - 0.5, i + 0.5) x [j - 0.5, j + 0.5) of the continuous uv coordinates; a radar point's pixel is
:func:`simradar.geometry.pixel_index`, floor(uv + 0.5). A box [u0, v0, u1, v1] covers the pixels it overlaps:
columns floor(u0 + 0.5) .. ceil(u1 + 0.5) - 1 and rows floor(v0 + 0.5) .. ceil(v1 + 0.5) - 1, clipped to the
image.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from r4dyn.radar.accumulate import AccumulatedRadar, Sweep, accumulate_sweeps, project_radar
from r4dyn.radar.filters import CLUTTER_BETA_M, SIDE_FRACTION, TOP_FRACTION, filter_radar
from r4dyn.radar.modes import supervision_mode
from simradar.geometry import in_image, pixel_index

# Duplication rows as fractions of the box height from its top: the middle and the lower third.
DUPLICATE_ROW_FRACTIONS: tuple[float, ...] = (0.5, 2.0 / 3.0)
SIGMA_D_SCALE_C: float = 1.5  # supplementary: c = 1.5
SIGMA_R: float = 1e-5  # supplementary: sigma_r = 1e-5 (on intensity * intensity_scale)
INTENSITY_SCALE: float = 1e-4  # our choice: sigma_r / intensity_scale = 0.1 grey levels in [0, 1]
GAMMA: float = 0.5  # our choice of the binary-map threshold
_MIN_SIGMA_PX: float = 1e-3  # floor for sigma_d (a point on the box top/side edge: s = 0)

def rgb_to_intensity(image: np.ndarray) -> np.ndarray:
    """(H,W) float32 intensity in [0, 1] from an (H,W,3) RGB image (uint8 0..255, or float in [0, 1]).

    Rec. 601 luma 0.299 R + 0.587 G + 0.114 B. An (H,W) input is returned as float32 (uint8 / 255).
    """
    img = np.asarray(image)
    scale = 1.0 / 255.0 if img.dtype == np.uint8 else 1.0
    if img.ndim == 2:
        return (img.astype(np.float32) * scale).astype(np.float32)
    rgb = img[..., :3].astype(np.float32) * scale
    return (rgb @ np.array([0.299, 0.587, 0.114], dtype=np.float32)).astype(np.float32)


def duplicate_points(uv: np.ndarray, depth: np.ndarray, box_index: np.ndarray, boxes: np.ndarray,
                     row_fractions: Sequence[float] = DUPLICATE_ROW_FRACTIONS
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Copy each point with its depth to fixed rows of its box (paper: "Duplication").

    uv (K,2) pixels, depth (K,) metres, box_index (K,) into boxes (M,4) [u0, v0, u1, v1].
    Each copy keeps u and gets v = v0 + f * (v1 - v0) for f in row_fractions (default the middle 1/2
    and the lower third 2/3). Returns (uv (K*(1+F),2), depth, box_index, source (K*(1+F),) int64
    index of the original), the originals first, then all copies for the first fraction, and so on.
    """
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    d = np.asarray(depth, dtype=np.float64).reshape(-1)
    bi = np.asarray(box_index, dtype=np.int64).reshape(-1)
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)[bi]
    src = np.arange(len(uv), dtype=np.int64)
    uvs, ds, bis, srcs = [uv], [d], [bi], [src]
    for f in row_fractions:
        c = uv.copy()
        c[:, 1] = b[:, 1] + float(f) * (b[:, 3] - b[:, 1])
        uvs.append(c)
        ds.append(d)
        bis.append(bi)
        srcs.append(src)
    return np.concatenate(uvs), np.concatenate(ds), np.concatenate(bis), np.concatenate(srcs)


def domain_sigmas(uv: np.ndarray, box_index: np.ndarray, boxes: np.ndarray, c: float = SIGMA_D_SCALE_C) -> np.ndarray:
    """(J,2) float64 domain sigmas (sigma_dx, sigma_dy) in pixels of radar points uv (J,2) in their boxes.

    sigma_dx = c s bb_w / 2, sigma_dy = c s bb_h / 2, s = delta_side / (bb_w / 2) * delta_top / bb_h,
    delta_side = min(u - u0, u1 - u), delta_top = v - v0 (clipped at 0), floored at 1e-3 px.
    """
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)[np.asarray(box_index, dtype=np.int64).reshape(-1)]
    bw, bh = b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]
    side = np.clip(np.minimum(uv[:, 0] - b[:, 0], b[:, 2] - uv[:, 0]), 0.0, None)
    top = np.clip(uv[:, 1] - b[:, 1], 0.0, None)
    s = side / (bw / 2.0) * top / bh
    return np.maximum(np.stack([c * s * bw / 2.0, c * s * bh / 2.0], axis=1), _MIN_SIGMA_PX)


def box_pixel_ranges(boxes: np.ndarray, size_wh: tuple[int, int]) -> np.ndarray:
    """(M,4) int64 [c0, r0, c1, r1] half-open pixel ranges the boxes overlap, clipped to the image."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    w, h = size_wh
    c = b + 0.5  # pixel i covers [i - 0.5, i + 0.5): it overlaps [u0, u1] when i > u0 - 0.5 and i < u1 + 0.5
    out = np.stack([np.floor(c[:, 0]), np.floor(c[:, 1]), np.ceil(c[:, 2]), np.ceil(c[:, 3])], axis=1)
    out[:, [0, 2]] = np.clip(out[:, [0, 2]], 0, w)
    out[:, [1, 3]] = np.clip(out[:, [1, 3]], 0, h)
    return out.astype(np.int64)


@dataclass(frozen=True)
class AssociationMaps:
    """Pixel-radar association of one image (H,W) and the radar points R it was built from (J of them).

    weight: (H,W) float32 max_r w(p, r), 0 where no radar point's box covers p.
    mask: (H,W) bool the binary map W(p) = weight > gamma.
    assoc: (H,W) int32 j(p) = argmax_r w(p, r) where mask, -1 elsewhere.
    source_pixel: (H,W) int32 flat index row * W + col of the pixel of r_j(p) where mask, -1 elsewhere.
    radar_depth: (H,W) float32 depth d_j(p) in metres of the associated radar point where mask, 0 elsewhere.
    radar_pixel: (J,2) int64 (col, row) pixel of each radar point.
    depth: (J,) float64 metres; box_index: (J,) int64; sigma: (J,2) float64 (sigma_dx, sigma_dy) px.
    """

    weight: np.ndarray
    mask: np.ndarray
    assoc: np.ndarray
    source_pixel: np.ndarray
    radar_depth: np.ndarray
    radar_pixel: np.ndarray
    depth: np.ndarray
    box_index: np.ndarray
    sigma: np.ndarray


def bilateral_association(uv: np.ndarray, depth: np.ndarray, box_index: np.ndarray, boxes: np.ndarray,
                          intensity: np.ndarray, sigma_r: float = SIGMA_R, intensity_scale: float = INTENSITY_SCALE,
                          gamma: float = GAMMA, c: float = SIGMA_D_SCALE_C) -> AssociationMaps:
    """Bilateral pixel-radar association map, its binary map W and the argmax association j(p).

    uv (J,2) pixels, depth (J,) metres and box_index (J,) of the (duplicated) reliable radar points;
    boxes (M,4) [u0, v0, u1, v1] pixels; intensity (H,W) or (H,W,C) in [0, 1] (the range term uses
    the squared L2 norm over channels of intensity * intensity_scale). w(p, r) is evaluated on the
    pixels of r's box only (zero elsewhere). Ties in the argmax go to the point seen first (boxes in
    ascending order, then ascending index).
    """
    img = np.asarray(intensity, dtype=np.float32)
    if img.ndim == 2:
        img = img[..., None]
    h_img, w_img = img.shape[:2]
    planes = np.ascontiguousarray(np.moveaxis(img, -1, 0))  # (C,H,W)
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    d = np.asarray(depth, dtype=np.float64).reshape(-1)
    bi = np.asarray(box_index, dtype=np.int64).reshape(-1)
    pix = pixel_index(uv)
    pix[:, 0] = np.clip(pix[:, 0], 0, w_img - 1)
    pix[:, 1] = np.clip(pix[:, 1], 0, h_img - 1)
    sig = domain_sigmas(uv, bi, boxes, c) if len(uv) else np.zeros((0, 2))
    ranges = box_pixel_ranges(boxes, (w_img, h_img))

    e_min = np.full((h_img, w_img), np.inf, dtype=np.float32)
    arg = np.full((h_img, w_img), -1, dtype=np.int32)
    k_r = np.float32(intensity_scale**2 / (2.0 * sigma_r**2))  # on [0, 1] intensities
    for m in np.unique(bi):
        c0, r0, c1, r1 = (int(x) for x in ranges[m])
        if c1 <= c0 or r1 <= r0:
            continue
        # Running minimum of the exponent E = -log w over this box's points, written straight into the
        # global maps (so overlapping boxes compete). Branch-free updates: a boolean-masked store is
        # ~40x slower than arithmetic on these arrays.
        best = e_min[r0:r1, c0:c1]
        best_j = arg[r0:r1, c0:c1]
        crop = planes[:, r0:r1, c0:c1]  # (C, h, w)
        cols = np.arange(c0, c1, dtype=np.float32)
        rows = np.arange(r0, r1, dtype=np.float32)
        less = np.empty(best.shape, dtype=bool)
        for j in np.flatnonzero(bi == m):
            sx, sy = float(sig[j, 0]), float(sig[j, 1])
            eu = np.square(cols - np.float32(pix[j, 0])) * np.float32(0.5 / (sx * sx))
            ev = np.square(rows - np.float32(pix[j, 1])) * np.float32(0.5 / (sy * sy))
            i_r = planes[:, pix[j, 1], pix[j, 0]]
            e = np.square(crop[0] - i_r[0])
            for ch in range(1, len(planes)):
                e += np.square(crop[ch] - i_r[ch])
            e *= k_r
            e += ev[:, None]
            e += eu[None, :]
            np.less(e, best, out=less)
            np.minimum(best, e, out=best)
            best_j += less * (np.int32(j) - best_j)

    weight = np.exp(np.negative(e_min, out=e_min), out=e_min)
    mask = weight > gamma
    sel = np.flatnonzero(mask)
    j_sel = arg.reshape(-1)[sel]
    assoc = np.full((h_img, w_img), -1, dtype=np.int32)
    assoc.reshape(-1)[sel] = j_sel
    source_pixel = np.full((h_img, w_img), -1, dtype=np.int32)
    source_pixel.reshape(-1)[sel] = pix[j_sel, 1] * w_img + pix[j_sel, 0]
    radar_depth = np.zeros((h_img, w_img), dtype=np.float32)
    radar_depth.reshape(-1)[sel] = d[j_sel]
    return AssociationMaps(weight=weight, mask=mask, assoc=assoc, source_pixel=source_pixel, radar_depth=radar_depth,
                           radar_pixel=pix, depth=d, box_index=bi, sigma=sig)


def point_maps(uv: np.ndarray, depth: np.ndarray, size_wh: tuple[int, int]) -> AssociationMaps:
    """Association maps in which every radar point supervises only its own pixel (ablation rows L2, L3).

    uv (J,2) pixels (pixel :func:`simradar.geometry.pixel_index`; points whose pixel is outside the image are
    ignored), depth (J,) metres,
    size_wh = (W, H). On a pixel hit by several points the nearest wins (ties: the lower index). weight is
    1.0 on the hit pixels, mask = weight > 0, source_pixel the pixel itself, radar_depth the point's depth;
    box_index is -1 and sigma 0 (no boxes involved).
    """
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    d = np.asarray(depth, dtype=np.float64).reshape(-1)
    w_img, h_img = size_wh
    pix = pixel_index(uv)
    ok = in_image(pix, size_wh) & np.isfinite(d) & (d > 0)
    j = np.flatnonzero(ok)
    flat = pix[j, 1] * w_img + pix[j, 0]
    order = np.lexsort((j, d[j], flat))  # by pixel, then nearest, then index
    first = np.unique(flat[order], return_index=True)[1]
    j_sel, flat_sel = j[order][first], flat[order][first]
    weight = np.zeros((h_img, w_img), dtype=np.float32)
    assoc = np.full((h_img, w_img), -1, dtype=np.int32)
    source_pixel = np.full((h_img, w_img), -1, dtype=np.int32)
    radar_depth = np.zeros((h_img, w_img), dtype=np.float32)
    weight.reshape(-1)[flat_sel] = 1.0
    assoc.reshape(-1)[flat_sel] = j_sel
    source_pixel.reshape(-1)[flat_sel] = flat_sel
    radar_depth.reshape(-1)[flat_sel] = d[j_sel]
    return AssociationMaps(weight=weight, mask=weight > 0, assoc=assoc, source_pixel=source_pixel,
                           radar_depth=radar_depth, radar_pixel=np.clip(pix, 0, [w_img - 1, h_img - 1]), depth=d,
                           box_index=np.full(len(d), -1, dtype=np.int64), sigma=np.zeros((len(d), 2)))


def prepare_supervision(radar: Sequence[Sweep] | AccumulatedRadar, T_cam_from_ref: np.ndarray, K: np.ndarray,
                        boxes: np.ndarray, intensity: np.ndarray, beta_m: float = CLUTTER_BETA_M,
                        top_fraction: float = TOP_FRACTION, side_fraction: float = SIDE_FRACTION,
                        row_fractions: Sequence[float] = DUPLICATE_ROW_FRACTIONS, sigma_r: float = SIGMA_R,
                        intensity_scale: float = INTENSITY_SCALE, gamma: float = GAMMA, c: float = SIGMA_D_SCALE_C,
                        min_depth_m: float = 0.1, mode: str = "gradient") -> AssociationMaps:
    """Radar supervision of one sample: accumulate, project, filter, duplicate, associate.

    radar: the sweeps (accumulate_sweeps input; the paper uses 7, t-3 .. t+3) or an already
    accumulated AccumulatedRadar (reference frame). T_cam_from_ref (4,4), K (3,3) of the image
    whose size is intensity.shape[:2] = (H, W); boxes (M,4) pixels of the supervising objects;
    intensity (H,W) or (H,W,C) in [0, 1]. Order (paper figure 3): the reliable detections R_df
    (clutter removal, then object focus) are duplicated, then expanded with the bilateral map. (The
    text's "via duplication and accumulation we obtain R_d", filtered to R_df, would duplicate first;
    then copies of upper-half points would survive the object focus, so we follow the figure.)

    mode (a name of :data:`r4dyn.radar.modes.MODES`, the ablation rows of paper table 2): ``raw`` stops after the
    projection (:func:`point_maps` of all projected points, boxes unused), ``box`` after the filters
    (:func:`point_maps` of R_df), ``bilateral`` runs the association with gamma = 0 (mask = w > 0, the
    caller weights the loss by ``weight``), ``binary`` and ``gradient`` are the full pipeline.
    """
    row = supervision_mode(mode)
    acc = radar if isinstance(radar, AccumulatedRadar) else accumulate_sweeps(radar)
    h, w = np.asarray(intensity).shape[:2]
    proj = project_radar(acc.points, T_cam_from_ref, K, (w, h), min_depth_m=min_depth_m)
    if row.stage == "raw":
        return point_maps(proj.uv, proj.depth, (w, h))
    idx, box_index = filter_radar(proj.uv, proj.depth, boxes, beta_m, top_fraction, side_fraction)
    if row.stage == "box":
        return point_maps(proj.uv[idx], proj.depth[idx], (w, h))
    uv_d, d_d, bi_d, _ = duplicate_points(proj.uv[idx], proj.depth[idx], box_index, boxes, row_fractions)
    return bilateral_association(uv_d, d_d, bi_d, boxes, intensity, sigma_r, intensity_scale,
                                 gamma if row.gamma else 0.0, c)
