"""Stage 10, clutter: a few random false alarms per sweep, uniform over the near beam."""

from __future__ import annotations

import numpy as np

from simradar.spec import RadarSpec
from simradar.stages.fov import beam_range_limit_m
from simradar.sweep import PROV_CLUTTER, RadarPoints


def make_clutter(spec: RadarSpec, mean_count: float, rng: np.random.Generator) -> RadarPoints:
    """Poisson(mean_count) false alarms: azimuth uniform over the near beam, range uniform up to
    the beam limit there, low RCS (-10..0 dBsm), small random over-ground velocity, z = 0."""
    n = int(rng.poisson(mean_count)) if mean_count > 0 else 0
    half = spec.near.half_azimuth_rad
    az = rng.uniform(-half, half, n)
    r_max = beam_range_limit_m(spec.near, az)
    r = rng.uniform(spec.min_range_m, np.maximum(r_max, spec.min_range_m + 1.0))
    xyz = np.stack([r * np.cos(az), r * np.sin(az), np.zeros(n)], axis=1)
    vel = np.zeros((n, 3))
    vel[:, :2] = rng.normal(0.0, 1.0, (n, 2))
    return RadarPoints.from_arrays(
        xyz,
        velocity_mps=vel,
        rcs_dbsm=rng.uniform(-10.0, 0.0, n),
        provenance=np.full(n, PROV_CLUTTER),
        source_index=np.full(n, -1),
        elevation_m=np.zeros(n),
    )
