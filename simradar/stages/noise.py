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


def fold_into_fov(azimuth_rad: np.ndarray, half_fov_rad: float) -> np.ndarray:
    """Azimuths beyond +-``half_fov_rad`` reflected back inside (then clipped): the sensor's angle estimator
    scans only its processed field of view, so an estimate never leaves it and an error near the edge folds
    back in. Without it the 5 deg (1 sigma) azimuth error of the ARS 408 near beam at 60 deg put clusters at
    65-74 deg (on a wide wall at 4 m), where the real RADAR_FRONT of scene-0523 has none beyond 63 deg (its 0.2 m
    position grid near the sensor accounts for the last 3 deg)."""
    a = np.where(azimuth_rad > half_fov_rad, 2.0 * half_fov_rad - azimuth_rad, azimuth_rad)
    a = np.where(a < -half_fov_rad, -2.0 * half_fov_rad - a, a)
    return np.clip(a, -half_fov_rad, half_fov_rad)


def add_position_noise(points: RadarPoints, spec: RadarSpec, rng: np.random.Generator) -> RadarPoints:
    """Gaussian range and azimuth errors, the azimuth kept inside the widest beam's field of view
    (:func:`fold_into_fov`: the same draws, so the random stream is unchanged); z (0 after elevation collapse) is
    kept."""
    r = points.range_m
    az = points.azimuth_rad
    s_r, s_a = position_sigmas(spec, r, az)
    r2 = np.maximum(r + rng.normal(0.0, 1.0, len(r)) * s_r, spec.min_range_m)
    az2 = fold_into_fov(az + rng.normal(0.0, 1.0, len(r)) * s_a, spec.half_azimuth_rad)
    xyz = points.xyz_m.copy()
    xyz[:, 0] = r2 * np.cos(az2)
    xyz[:, 1] = r2 * np.sin(az2)
    return points.with_(xyz_m=xyz)
