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
    """Points inside either beam, beyond min range and within the elevation acceptance.

    Written without trigonometry per point (|y| <= tan(a) x, r^2 <= R^2, |z| <= tan(e) r): this
    runs on every LiDAR point of a sweep.
    """
    x, y, z = xyz_radar_m[:, 0], xyz_radar_m[:, 1], xyz_radar_m[:, 2]
    r2 = x * x + y * y
    tan_e = np.tan(spec.elevation_half_fov_rad)
    ok = (x > 0) & (r2 >= spec.min_range_m**2) & (z * z <= tan_e * tan_e * r2)
    idx = np.flatnonzero(ok)  # the beam tests run on the front, elevation-accepted points only
    xs, ays, r2s = x[idx], np.abs(y[idx]), r2[idx]
    inside = np.zeros(len(idx), dtype=bool)
    for beam in spec.beams:
        for half_az, max_r in beam.azimuth_limits:
            if half_az < np.pi / 2:
                in_az = ays <= np.tan(half_az) * xs
            else:
                in_az = xs > np.cos(half_az) * np.sqrt(r2s)
            inside |= in_az & (r2s <= max_r * max_r)
    ok[idx] = inside
    return ok


def crop_fov(points: RadarPoints, spec: RadarSpec) -> RadarPoints:
    return points.take(fov_mask(spec, points.xyz_m))
