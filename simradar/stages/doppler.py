"""Stage 11, Doppler and the nuScenes radar fields.

Range rate of a scatterer: v_d = u . (v_point - v_radar), with u the unit line of sight, v_point
its over-ground velocity and v_radar the radar's own (ego velocity + yaw rate x lever arm); the
rotation of the radar frame adds nothing to the range rate (u . (w x p) = 0).
Fields as the ARS 408 reports them (checked on the real RADAR_FRONT sweeps):
- vx, vy: relative velocity, the Doppler resolved along x with the lateral relative velocity of
  the static world (vy = -(v_radar + w x p)_y), so vx = (v_d - vy sin az) / cos az.
- vx_comp, vy_comp: ego-compensated radial velocity as a vector, (v_d + u . v_radar) u.
- dyn_prop from the true over-ground motion: 1 stationary (or 3 stationary candidate), 0 moving
  (away), 2 oncoming, 6 crossing moving.
"""

from __future__ import annotations

import numpy as np

from simradar.config import MeasurementConfig
from simradar.io.pcd import RADAR_DTYPE
from simradar.spec import RadarSpec
from simradar.stages.noise import position_sigmas
from simradar.sweep import (
    PROV_CLUTTER,
    PROV_GHOST_DOUBLE,
    PROV_GHOST_MIRROR,
    PROV_REAL,
    PROV_SEE_THROUGH,
    EgoMotion,
    RadarPoints,
)

# ARS 408 5-bit standard-deviation codes: geometric from 0.005 to 10 over codes 0..30 (approx.).
RMS_CODE_VALUES = 0.005 * (10.0 / 0.005) ** (np.arange(31) / 30.0)

# pdh0 (false-alarm probability code) by provenance: 1 <25 %, 2 50 %, 5 99 %, 6 99.9 %, 7 <=100 %.
PDH0_BY_PROVENANCE = {PROV_REAL: 1, PROV_SEE_THROUGH: 2, PROV_GHOST_MIRROR: 5, PROV_GHOST_DOUBLE: 6,
                      PROV_CLUTTER: 7}

PROVENANCE_DTYPE = np.dtype([
    ("provenance", "u1"), ("source_index", "<i4"), ("elevation_m", "<f4"),
    ("class_id", "<i2"), ("instance", "<i4"), ("in_view", "u1"),
])

DYN_MOVING, DYN_STATIONARY, DYN_ONCOMING, DYN_STATIONARY_CANDIDATE, DYN_CROSSING_MOVING = 0, 1, 2, 3, 6


def rms_code(sigma: np.ndarray) -> np.ndarray:
    """Nearest (in log) ARS rms code for standard deviations (m or m/s)."""
    s = np.maximum(np.asarray(sigma, float), RMS_CODE_VALUES[0])
    return np.clip(np.round(np.log(s / 0.005) / np.log(10.0 / 0.005) * 30.0), 0, 30).astype(np.int8)


def quantise(x: np.ndarray, step: float) -> np.ndarray:
    return np.round(np.asarray(x, float) / step) * step + 0.0  # + 0.0 turns -0.0 into 0.0


def dynamic_property(velocity_mps: np.ndarray, los_unit: np.ndarray, cfg: MeasurementConfig,
                     rng: np.random.Generator) -> np.ndarray:
    """dyn_prop codes from over-ground velocity (N,3) and line of sight (N,3)."""
    speed = np.linalg.norm(velocity_mps[:, :2], axis=1)
    moving = speed >= cfg.moving_threshold_mps
    cos_a = np.einsum("ij,ij->i", velocity_mps[:, :2], los_unit[:, :2]) / np.maximum(speed, 1e-9)
    out = np.where(rng.random(len(speed)) < cfg.stationary_candidate_share,
                   DYN_STATIONARY_CANDIDATE, DYN_STATIONARY)
    out = np.where(moving & (cos_a > 0.5), DYN_MOVING, out)
    out = np.where(moving & (cos_a < -0.5), DYN_ONCOMING, out)
    out = np.where(moving & (np.abs(cos_a) <= 0.5), DYN_CROSSING_MOVING, out)
    return out.astype(np.int8)


def to_records(points: RadarPoints, true_xyz_m: np.ndarray, ego: EgoMotion, spec: RadarSpec,
               cfg: MeasurementConfig, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Build (records RADAR_DTYPE, provenance PROVENANCE_DTYPE), sorted by range like the ARS ids.

    `points` holds the reported (noisy, collapsed) positions, `true_xyz_m` the true 3-D positions
    that define the line of sight for the Doppler.
    """
    n = len(points)
    v_radar = ego.radar_velocity_mps()
    omega = np.asarray(ego.angular_velocity_rps, float)
    los = true_xyz_m / np.maximum(np.linalg.norm(true_xyz_m, axis=1, keepdims=True), 1e-9)
    v_d = np.einsum("ij,ij->i", los, points.velocity_mps - v_radar)
    if cfg.velocity_noise:
        v_d = v_d + rng.normal(0.0, spec.velocity_accuracy_mps, n)
    az = points.azimuth_rad
    u2 = np.column_stack([np.cos(az), np.sin(az)])
    vy = -(v_radar[1] + np.cross(omega, points.xyz_m)[:, 1])
    cos_az = np.where(np.abs(u2[:, 0]) < 0.05, np.copysign(0.05, u2[:, 0]), u2[:, 0])
    vx = (v_d - vy * u2[:, 1]) / cos_az
    v_comp = v_d + np.einsum("ij,j->i", los, v_radar)
    q = spec.quantisation
    rec = np.zeros(n, dtype=RADAR_DTYPE)
    x, y, z = points.xyz_m[:, 0], points.xyz_m[:, 1], points.xyz_m[:, 2]
    rcs = np.clip(points.rcs_dbsm, q.rcs_min_dbsm, q.rcs_max_dbsm)
    if cfg.quantise:
        x, y = quantise(x, q.position_m), quantise(y, q.position_m)
        vx, vy = quantise(vx, q.velocity_mps), quantise(vy, q.velocity_mps)
        rcs = quantise(rcs, q.rcs_dbsm)
    rec["x"], rec["y"], rec["z"] = x, y, z
    rec["rcs"] = rcs
    rec["vx"], rec["vy"] = vx, vy
    rec["vx_comp"], rec["vy_comp"] = v_comp * u2[:, 0], v_comp * u2[:, 1]
    rec["dyn_prop"] = dynamic_property(points.velocity_mps, los, cfg, rng)
    rec["is_quality_valid"] = 1
    rec["ambig_state"] = 3
    rec["invalid_state"] = 0
    rec["pdh0"] = np.vectorize(PDH0_BY_PROVENANCE.get, otypes=[np.int8])(points.provenance) if n else 0
    s_r, s_a = position_sigmas(spec, points.range_m, az)
    r = points.range_m
    s_x = np.sqrt((np.cos(az) * s_r) ** 2 + (r * np.sin(az) * s_a) ** 2)
    s_y = np.sqrt((np.sin(az) * s_r) ** 2 + (r * np.cos(az) * s_a) ** 2)
    rec["x_rms"], rec["y_rms"] = rms_code(s_x), rms_code(s_y)
    rec["vx_rms"] = rms_code(np.full(n, spec.velocity_accuracy_mps))
    rec["vy_rms"] = rms_code(np.full(n, spec.velocity_accuracy_mps))
    prov = np.zeros(n, dtype=PROVENANCE_DTYPE)
    prov["provenance"] = points.provenance
    prov["source_index"] = points.source_index
    prov["elevation_m"] = points.elevation_m
    prov["class_id"] = points.class_id
    prov["instance"] = points.instance
    order = np.lexsort((rec["y"], np.hypot(rec["x"], rec["y"])))
    rec, prov = rec[order], prov[order]
    rec["id"] = np.arange(n, dtype=np.int16)
    return rec, prov
