"""Stage 7, measurement noise: range and azimuth errors per beam (azimuth error grows with angle).

Quantisation to the CAN resolution happens when records are built (`stages.doppler`), so the
provenance sidecar can keep the un-quantised truth.
"""

from __future__ import annotations

import numpy as np

from simradar.spec import RadarSpec, interp_table
from simradar.stages.fov import FAR, beam_index
from simradar.sweep import RadarPoints


def position_sigmas(spec: RadarSpec, range_m: np.ndarray, azimuth_rad: np.ndarray):
    """(sigma_range_m, sigma_azimuth_rad) per point from the beam that covers it."""
    beam = beam_index(spec, range_m, azimuth_rad)
    far = beam == FAR
    s_r = np.where(far, spec.far.range_accuracy_m, spec.near.range_accuracy_m)
    s_a = np.where(far, interp_table(spec.far.azimuth_accuracy, azimuth_rad),
                   interp_table(spec.near.azimuth_accuracy, azimuth_rad))
    return s_r, s_a


def add_position_noise(points: RadarPoints, spec: RadarSpec, rng: np.random.Generator) -> RadarPoints:
    """Gaussian range and azimuth errors; z (0 after elevation collapse) is kept."""
    r = points.range_m
    az = points.azimuth_rad
    s_r, s_a = position_sigmas(spec, r, az)
    r2 = np.maximum(r + rng.normal(0.0, 1.0, len(r)) * s_r, spec.min_range_m)
    az2 = az + rng.normal(0.0, 1.0, len(r)) * s_a
    xyz = points.xyz_m.copy()
    xyz[:, 0] = r2 * np.cos(az2)
    xyz[:, 1] = r2 * np.sin(az2)
    return points.with_(xyz_m=xyz)
