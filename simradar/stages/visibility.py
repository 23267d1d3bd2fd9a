"""Stage 3, visibility from the radar viewpoint: a spherical z-buffer around the radar origin.

The radar sits lower than the LiDAR, so surfaces the LiDAR saw can be hidden from it (and the
other way round). Within each azimuth x elevation bin only points within `depth_tolerance_m` of
the nearest surface are visible.
"""

from __future__ import annotations

import numpy as np

from simradar.geometry import row_norms
from simradar.sweep import RadarPoints


def radar_visibility_mask(xyz_radar_m: np.ndarray, azimuth_bin_rad: float, elevation_bin_rad: float,
                          depth_tolerance_m: float) -> np.ndarray:
    if len(xyz_radar_m) == 0:
        return np.zeros(0, dtype=bool)
    rng3 = row_norms(xyz_radar_m)
    az = np.arctan2(xyz_radar_m[:, 1], xyz_radar_m[:, 0])
    el = np.arcsin(np.clip(xyz_radar_m[:, 2] / np.maximum(rng3, 1e-9), -1.0, 1.0))
    ia = np.floor((az + np.pi) / azimuth_bin_rad).astype(np.int64)
    ie = np.floor((el + np.pi / 2) / elevation_bin_rad).astype(np.int64)
    n_el = int(np.ceil(np.pi / elevation_bin_rad)) + 1
    n_az = int(np.ceil(2 * np.pi / azimuth_bin_rad)) + 1
    cell = ia * n_el + ie
    # A dense grid (~10^5 cells at default bins) is cheaper than np.unique over the points.
    nearest = np.full(n_az * n_el, np.inf)
    np.minimum.at(nearest, cell, rng3)
    return rng3 <= nearest[cell] + depth_tolerance_m


def radar_visibility(points: RadarPoints, azimuth_bin_rad: float, elevation_bin_rad: float,
                     depth_tolerance_m: float) -> RadarPoints:
    """Mark (not drop) points hidden from the radar; later stages detect only visible ones."""
    vis = radar_visibility_mask(points.xyz_m, azimuth_bin_rad, elevation_bin_rad, depth_tolerance_m)
    return points.with_(visible=vis)
