"""Box-based radar noise filtering for the weak supervision (R4Dyn section 3.2, "Addressing Radar Noise").

Image conventions used throughout r4dyn.radar: uv (N,2) are continuous pixel coordinates (u column,
v row, v growing downwards); pixel (i, j) is centred at (i, j) and covers [i - 0.5, i + 0.5) x [j - 0.5, j + 0.5)
(:data:`simradar.geometry.PIXEL_CENTRE`, the ground truth's too). 2-D boxes are (M,4) float
arrays [u0, v0, u1, v1] in the same coordinates with u0 < u1, v0 < v1; a point is inside a box when
u0 <= u < u1 and v0 <= v < v1 (half-open, so boxes that only touch do not overlap). Depths are
camera z in metres.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np

from simradar.geometry import apply_transform

# Paper: tolerance beta = 2 m; upper 50 % and outer 20 % of each box are discarded.
CLUTTER_BETA_M: float = 2.0
TOP_FRACTION: float = 0.5
SIDE_FRACTION: float = 0.2

# Supplementary "Additional Implementation Details": only boxes of Vehicles (all sub-classes) and
# Pedestrians (all sub-classes) supervise. nuScenes category names with these prefixes.
SUPERVISION_CATEGORY_PREFIXES: tuple[str, ...] = ("vehicle.", "human.pedestrian.")


def is_supervision_category(category_name: str) -> bool:
    """True for nuScenes categories whose boxes filter the radar supervision (vehicle.*, human.pedestrian.*)."""
    return category_name.startswith(SUPERVISION_CATEGORY_PREFIXES)


def _as_boxes(boxes: np.ndarray) -> np.ndarray:
    return np.asarray(boxes, dtype=np.float64).reshape(-1, 4)


def points_in_boxes(uv: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(M,N) bool membership of N points uv (N,2) in M boxes (M,4) [u0, v0, u1, v1] (half-open)."""
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    b = _as_boxes(boxes)
    u, v = uv[None, :, 0], uv[None, :, 1]
    return (u >= b[:, 0:1]) & (u < b[:, 2:3]) & (v >= b[:, 1:2]) & (v < b[:, 3:4])


def clutter_removal(uv: np.ndarray, depth: np.ndarray, boxes: np.ndarray, beta_m: float = CLUTTER_BETA_M) -> np.ndarray:
    """Indices (K,) int64, ascending, of the box points that survive the per-box min-depth test.

    For every box b_i the minimum depth d_m of the points inside it is found and only points with
    d < d_m + beta_m are kept (paper: "only keep detections within b_i having d < d_m + beta").
    A point inside several boxes must pass the test of every box that holds it. Points outside all
    boxes are not box detections and are not returned (the paper discards background points).

    uv: (N,2) pixels; depth: (N,) metres; boxes: (M,4) pixels; beta_m: tolerance in metres.
    """
    d = np.asarray(depth, dtype=np.float64).reshape(-1)
    inside = points_in_boxes(uv, boxes)
    if inside.size == 0:
        return np.zeros(0, dtype=np.int64)
    d_min = np.where(inside, d[None, :], np.inf).min(axis=1)  # (M,), inf for empty boxes
    fails = inside & (d[None, :] >= d_min[:, None] + beta_m)
    keep = inside.any(axis=0) & ~fails.any(axis=0)
    return np.flatnonzero(keep).astype(np.int64)


def object_focus(uv: np.ndarray, boxes: np.ndarray, top_fraction: float = TOP_FRACTION,
                 side_fraction: float = SIDE_FRACTION) -> tuple[np.ndarray, np.ndarray]:
    """Object-focused filtering: keep points in the lower, central part of exactly one box.

    Dropped: points in the upper `top_fraction` of their box (v < v0 + top_fraction * h), points in
    the outer `side_fraction` of the width on the left and on the right (u < u0 + side_fraction * w
    or u >= u1 - side_fraction * w, so the central 1 - 2 * side_fraction of the width stays), points
    inside more than one box (overlap areas) and background points (inside no box).

    uv: (N,2) pixels; boxes: (M,4) pixels. Returns (index (K,) int64 ascending into uv,
    box_index (K,) int64 the box each kept point belongs to).
    """
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    b = _as_boxes(boxes)
    inside = points_in_boxes(uv, b)
    if inside.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    w = b[:, 2] - b[:, 0]
    h = b[:, 3] - b[:, 1]
    u, v = uv[None, :, 0], uv[None, :, 1]
    core = (
        inside
        & (v >= (b[:, 1] + top_fraction * h)[:, None])
        & (u >= (b[:, 0] + side_fraction * w)[:, None])
        & (u < (b[:, 2] - side_fraction * w)[:, None])
    )
    single = inside.sum(axis=0) == 1
    keep = single & core.any(axis=0)
    idx = np.flatnonzero(keep)
    return idx.astype(np.int64), np.argmax(inside[:, idx], axis=0).astype(np.int64)


def filter_radar(uv: np.ndarray, depth: np.ndarray, boxes: np.ndarray, beta_m: float = CLUTTER_BETA_M,
                 top_fraction: float = TOP_FRACTION, side_fraction: float = SIDE_FRACTION
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Reliable detections R_df: clutter_removal, then object_focus on the survivors (the paper's order).

    The per-box minimum depth of the clutter test is taken over all points of the box, before the
    object-focused filter. Returns (index (K,) int64 into uv, box_index (K,) int64).
    """
    kept = clutter_removal(uv, depth, boxes, beta_m)
    sub, box_index = object_focus(np.asarray(uv).reshape(-1, 2)[kept], boxes, top_fraction, side_fraction)
    return kept[sub], box_index


_PAIRS = np.array(list(combinations(range(8), 2)), dtype=np.int64)  # (28,2)


def project_boxes_2d(corners: np.ndarray, T_cam_from_frame: np.ndarray, K: np.ndarray, size_wh: tuple[int, int],
                     min_depth_m: float = 0.1, min_size_px: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """2-D boxes from 3-D box corners: the extremes of the projected corners, clipped to the image.

    corners: (M,8,3) metres in some frame (any corner order); T_cam_from_frame (4,4); K (3,3);
    size_wh = (W, H). Parts of a box behind the plane z = min_depth_m are cut off first (the
    segments between corners are clipped to that plane), so boxes reaching behind the camera get
    the extent of their visible part. Returns (boxes (M,4) float64 [u0, v0, u1, v1] clipped to the image's
    extent [-0.5, W - 0.5] x [-0.5, H - 0.5] (pixel centres at integers, :data:`simradar.geometry.PIXEL_CENTRE`),
    valid (M,) bool: some part in front of the camera and both sides of the clipped box at least min_size_px).
    """
    c = np.asarray(corners, dtype=np.float64).reshape(-1, 8, 3)
    m = len(c)
    pc = apply_transform(np.asarray(T_cam_from_frame, float), c.reshape(-1, 3)).reshape(m, 8, 3)
    a, b = pc[:, _PAIRS[:, 0]], pc[:, _PAIRS[:, 1]]  # (M,28,3)
    za, zb = a[..., 2], b[..., 2]
    crosses = (za - min_depth_m) * (zb - min_depth_m) < 0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(crosses, (min_depth_m - za) / (zb - za), 0.0)
    cut = a + t[..., None] * (b - a)  # (M,28,3), on the plane where the segment crosses it
    verts = np.concatenate([pc, cut], axis=1)  # (M,36,3)
    ok = np.concatenate([pc[..., 2] >= min_depth_m, crosses], axis=1)
    z = np.where(ok, verts[..., 2], 1.0)
    proj = verts @ np.asarray(K, float).T
    u = np.where(ok, proj[..., 0] / z, np.nan)
    v = np.where(ok, proj[..., 1] / z, np.nan)
    any_ok = ok.any(axis=1)
    w_img, h_img = size_wh
    out = np.zeros((m, 4))
    if any_ok.any():
        uo, vo = u[any_ok], v[any_ok]
        out[any_ok] = np.stack([np.nanmin(uo, 1), np.nanmin(vo, 1), np.nanmax(uo, 1), np.nanmax(vo, 1)], axis=1)
    out[:, [0, 2]] = np.clip(out[:, [0, 2]], -0.5, w_img - 0.5)
    out[:, [1, 3]] = np.clip(out[:, [1, 3]], -0.5, h_img - 0.5)
    valid = any_ok & (out[:, 2] - out[:, 0] >= min_size_px) & (out[:, 3] - out[:, 1] >= min_size_px)
    return out, valid


# Detector boxes (paper table 2, row L7: 2-D boxes of an off-the-shelf detector instead of projected annotations).
#: Class names of a detector file that supervise: the COCO names of vehicles and persons (the paper's detector,
#: Scaled-YOLOv4, is trained on MS COCO) and any nuScenes ``vehicle.*`` / ``human.pedestrian.*`` category.
DETECTOR_SUPERVISION_CLASSES: frozenset[str] = frozenset(
    {"car", "truck", "bus", "motorcycle", "bicycle", "train", "person", "pedestrian"})


def is_detector_supervision_class(name: str) -> bool:
    """True for detector class names whose boxes supervise (see DETECTOR_SUPERVISION_CLASSES, case-insensitive)."""
    n = str(name).strip().lower()
    return n in DETECTOR_SUPERVISION_CLASSES or is_supervision_category(n)


def parse_boxes_file(data: object, source: str = "boxes file") -> dict[str, np.ndarray]:
    """Validate the decoded JSON of a detector boxes file and return {token: (M,6) object array rows}.

    Layout: ``{"<sample_data token or sample token>": [[x0, y0, x1, y1, "class", score], ...], ...}`` with
    x0 < x1, y0 < y1 in pixels of the ORIGINAL camera image (pixel (i, j) covering [i, i+1) x [j, j+1)),
    class a string (e.g. COCO "car", "person") and score a float in [0, 1]. ValueError naming ``source``
    and the token on a malformed entry.
    """
    if not isinstance(data, dict):
        raise ValueError(f"{source}: expected a JSON object mapping tokens to box lists")
    out: dict[str, np.ndarray] = {}
    for token, rows in data.items():
        if not isinstance(rows, list):
            raise ValueError(f"{source}: entry {token!r} must be a list of [x0, y0, x1, y1, class, score]")
        for row in rows:
            ok = isinstance(row, list) and len(row) == 6 and isinstance(row[4], str)
            ok = ok and all(isinstance(v, int | float) and not isinstance(v, bool) for v in row[:4] + [row[5]])
            if not ok:
                raise ValueError(f"{source}: entry {token!r} has a malformed box {row!r} "
                                 "(need [x0, y0, x1, y1, class, score])")
        out[str(token)] = np.array(rows, dtype=object).reshape(-1, 6)
    return out


def detector_boxes_2d(rows: np.ndarray, orig_wh: tuple[int, int], size_wh: tuple[int, int],
                      min_score: float = 0.0) -> np.ndarray:
    """(M,4) float64 supervising boxes [u0, v0, u1, v1] at the network size from detector rows.

    rows: (N,6) [x0, y0, x1, y1, class, score] at the original image size orig_wh = (W0, H0), pixels.
    rows' coordinates count pixel i over [i, i+1) (COCO's and most detectors' convention, see
    :func:`parse_boxes_file`). Keeps supervising classes (is_detector_supervision_class) with score >= min_score,
    scales by (W / W0, H / H0) (pixel edges map to pixel edges) and shifts by -0.5 px into the toolkit's
    convention (pixel centres at integers), clips to [-0.5, W - 0.5] x [-0.5, H - 0.5] and drops boxes narrower or
    lower than 1 px after clipping.
    """
    r = np.asarray(rows, dtype=object).reshape(-1, 6)
    if len(r) == 0:
        return np.zeros((0, 4))
    keep = np.array([is_detector_supervision_class(c) and float(s) >= min_score for c, s in zip(r[:, 4], r[:, 5],
                                                                                                strict=True)])
    b = r[keep, :4].astype(np.float64).reshape(-1, 4)
    sx, sy = size_wh[0] / orig_wh[0], size_wh[1] / orig_wh[1]
    b = b * np.array([sx, sy, sx, sy])
    b[:, [0, 2]] = np.clip(b[:, [0, 2]], 0.0, float(size_wh[0])) - 0.5
    b[:, [1, 3]] = np.clip(b[:, [1, 3]], 0.0, float(size_wh[1])) - 0.5
    return b[(b[:, 2] - b[:, 0] >= 1.0) & (b[:, 3] - b[:, 1] >= 1.0)]
