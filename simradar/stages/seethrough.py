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

from simradar.sweep import PROV_SEE_THROUGH, CameraView, RadarPoints


def camera_zbuffer(view: CameraView, xyz_radar_m: np.ndarray, dilate_px: int) -> np.ndarray:
    """(H,W) nearest camera depth (m) of the points, min-dilated by a (2d+1)^2 window; inf if empty."""
    w, h = view.size_wh
    uv, z, inside = view.project(xyz_radar_m)
    zbuf = np.full(h * w, np.inf)
    u = uv[inside, 0].astype(np.int64)
    v = uv[inside, 1].astype(np.int64)
    np.minimum.at(zbuf, v * w + u, z[inside])
    zbuf = zbuf.reshape(h, w)
    if dilate_px > 0:
        import cv2

        # Erosion on depth = min filter; inf is not representable in cv2 morphology for float32 max
        # search, so substitute a large value.
        big = np.where(np.isfinite(zbuf), zbuf, 1e9).astype(np.float32)
        k = np.ones((2 * dilate_px + 1, 2 * dilate_px + 1), np.uint8)
        zbuf = cv2.erode(big, k).astype(np.float64)
        zbuf[zbuf >= 1e8] = np.inf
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


def make_see_through(fov_points: RadarPoints, all_points: RadarPoints, detections: RadarPoints,
                     view: CameraView | None, n_target: int, collapse_elevation: bool, margin_m: float,
                     dilate_px: int, rng: np.random.Generator) -> RadarPoints:
    """Up to n_target see-through returns drawn uniformly from the candidates."""
    if view is None or n_target <= 0 or len(fov_points) == 0:
        return RadarPoints.empty()
    zbuf = camera_zbuffer(view, all_points.xyz_m, dilate_px)
    cand = see_through_candidates(fov_points, zbuf, view, detections.source_index, collapse_elevation, margin_m)
    if len(cand) == 0:
        return RadarPoints.empty()
    pick = np.sort(rng.choice(cand, size=min(n_target, len(cand)), replace=False))
    st = fov_points.take(pick)
    # A return through a multipath gap is weaker than a direct one.
    rcs = rng.normal(0.0, 3.0, len(st))
    return st.with_(provenance=np.full(len(st), PROV_SEE_THROUGH, dtype=np.uint8), rcs_dbsm=rcs)
