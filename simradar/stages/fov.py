"""Stage 2, field of view: the near and far beams, minimum range and elevation acceptance."""

from __future__ import annotations

import numpy as np

from simradar.spec import BeamSpec, RadarSpec
from simradar.sweep import RadarPoints

NEAR, FAR, OUTSIDE = 0, 1, -1


def beam_range_limit_m(beam: BeamSpec, azimuth_rad: np.ndarray) -> np.ndarray:
    """Max range (m) of a beam in each direction; 0 outside its azimuth span."""
    a = np.abs(azimuth_rad)
    limit = np.zeros_like(a, dtype=float)
    # Limits are sorted by angle: assign from the widest to the narrowest so the first that holds wins.
    for half_az, max_r in sorted(beam.azimuth_limits, reverse=True):
        limit = np.where(a <= half_az, max_r, limit)
    return limit


def beam_index(spec: RadarSpec, range_m: np.ndarray, azimuth_rad: np.ndarray) -> np.ndarray:
    """NEAR where the near beam covers a point, else FAR where the far beam does, else OUTSIDE."""
    near_ok = range_m <= beam_range_limit_m(spec.near, azimuth_rad)
    far_ok = range_m <= beam_range_limit_m(spec.far, azimuth_rad)
    return np.where(near_ok, NEAR, np.where(far_ok, FAR, OUTSIDE)).astype(np.int8)


def fov_mask(spec: RadarSpec, xyz_radar_m: np.ndarray) -> np.ndarray:
    """Points inside either beam, beyond min range and within the elevation acceptance."""
    r = np.hypot(xyz_radar_m[:, 0], xyz_radar_m[:, 1])
    az = np.arctan2(xyz_radar_m[:, 1], xyz_radar_m[:, 0])
    el = np.arctan2(xyz_radar_m[:, 2], r)
    return (
        (r >= spec.min_range_m)
        & (np.abs(el) <= spec.elevation_half_fov_rad)
        & (beam_index(spec, r, az) != OUTSIDE)
    )


def crop_fov(points: RadarPoints, spec: RadarSpec) -> RadarPoints:
    return points.take(fov_mask(spec, points.xyz_m))
