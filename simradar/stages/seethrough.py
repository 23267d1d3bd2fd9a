"""Stage 9, see-through: returns from surfaces the camera cannot see.

The radar reaches surfaces behind a nearer object (under and past vehicles, or above them, where
the collapsed elevation puts the return at radar height). Projected into the camera such a point
lands on the foreground object with a too-large depth, the error the R4Dyn filters fight.
A candidate is any FoV point that is not already a detection and whose reported position
projects to a pixel where the camera's z-buffer (all LiDAR points, dilated) is nearer by more
than `see_through_margin_m`.
"""

from __future__ import annotations

import numpy as np

from simradar.geometry import nearest_depth_per_pixel
from simradar.sweep import PROV_SEE_THROUGH, CameraView, RadarPoints


def camera_zbuffer(view: CameraView, xyz_radar_m: np.ndarray, dilate_px: int) -> np.ndarray:
    """(H,W) nearest camera depth (m) of the points, min-dilated by a (2d+1)^2 window; inf if empty."""
    w, h = view.size_wh
    uv, z, inside = view.project(xyz_radar_m)
    pix = uv[inside, 1].astype(np.int64) * w + uv[inside, 0].astype(np.int64)
    zbuf = nearest_depth_per_pixel(pix, z[inside].astype(np.float32), h * w).reshape(h, w)
    if dilate_px > 0:
        import cv2

        # Erosion of a depth image is a min filter (cv2 turns inf into FLT_MAX; restore it).
        zbuf = cv2.erode(zbuf, np.ones((2 * dilate_px + 1, 2 * dilate_px + 1), np.uint8),
                         borderType=cv2.BORDER_REPLICATE)
        zbuf[zbuf >= np.finfo(np.float32).max] = np.inf
    return zbuf


def reported_xyz(points: RadarPoints, collapse_elevation: bool) -> np.ndarray:
    """Positions as the radar will report them (z = 0 after elevation collapse)."""
    if not collapse_elevation:
        return points.xyz_m
    xyz = points.xyz_m.copy()
    xyz[:, 2] = 0.0
    return xyz


def see_through_candidates(fov_points: RadarPoints, zbuf: np.ndarray, view: CameraView,
                           exclude_source: np.ndarray, collapse_elevation: bool, margin_m: float) -> np.ndarray:
    """Indices into fov_points of hidden-from-camera points (see module docstring)."""
    xyz = reported_xyz(fov_points, collapse_elevation)
    uv, z, inside = view.project(xyz)
    idx = np.flatnonzero(inside & ~np.isin(fov_points.source_index, exclude_source))
    if len(idx) == 0:
        return idx
    w = view.size_wh[0]
    pix = uv[idx, 1].astype(np.int64) * w + uv[idx, 0].astype(np.int64)
    hidden = z[idx] > zbuf.reshape(-1)[pix] + margin_m
    return idx[hidden]


def make_see_through(fov_points: RadarPoints, xyz_occluders_radar_m: np.ndarray, detections: RadarPoints,
                     view: CameraView | None, n_target: int, collapse_elevation: bool, margin_m: float,
                     dilate_px: int, rng: np.random.Generator) -> RadarPoints:
    """Up to n_target see-through returns drawn uniformly from the candidates (FoV points).

    `xyz_occluders_radar_m` (M,3): the points that make the camera's z-buffer (the whole sweep, or
    just its part in front of the radar)."""
    if view is None or n_target <= 0 or len(fov_points) == 0:
        return RadarPoints.empty()
    zbuf = camera_zbuffer(view, xyz_occluders_radar_m, dilate_px)
    # Test a uniform random subset first (a uniform draw from it is a uniform draw from all
    # candidates); fall back to every FoV point when the subset holds too few hidden ones.
    pool = np.arange(len(fov_points))
    if len(pool) > 40 * n_target:
        pool = np.sort(rng.choice(pool, size=40 * n_target, replace=False))
    cand = pool[see_through_candidates(fov_points.take(pool), zbuf, view, detections.source_index,
                                       collapse_elevation, margin_m)]
    if len(cand) < n_target and len(pool) < len(fov_points):
        cand = see_through_candidates(fov_points, zbuf, view, detections.source_index, collapse_elevation, margin_m)
    if len(cand) == 0:
        return RadarPoints.empty()
    pick = np.sort(rng.choice(cand, size=min(n_target, len(cand)), replace=False))
    st = fov_points.take(pick)
    # A return through a multipath gap is weaker than a direct one.
    rcs = rng.normal(0.0, 3.0, len(st))
    return st.with_(provenance=np.full(len(st), PROV_SEE_THROUGH, dtype=np.uint8), rcs_dbsm=rcs)
