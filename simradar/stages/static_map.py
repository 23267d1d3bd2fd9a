"""The scene's static map beyond this sweep's LiDAR reach.

The radar sees farther than the LiDAR: nuScenes' 32-beam LIDAR_TOP returns little past 70 m inside the radar's
+-7 deg elevation band, while the ARS 408 reports clusters out to 100-200 m. The static world out there is known
from the scene's other LiDAR sweeps, taken when the car was closer. Per azimuth bin of the radar, the current
sweep's LiDAR covers up to its farthest point in the field of view; the map's points beyond that (plus a margin)
join the sweep's points, as static (zero velocity), unlabelled surfaces with provenance ``PROV_STATIC_MAP``. The
radar-visibility z-buffer then hides those behind what the current sweep sees, and they pass the same detection
model as every point. The map holds no labelled (annotated) point: objects move, and the ones the LiDAR misses
come from their boxes (:mod:`simradar.stages.unseen`).
"""

from __future__ import annotations

import math

import numpy as np

from simradar.geometry import apply_transform, matmul_portable
from simradar.spec import RadarSpec
from simradar.stages.fov import fov_mask_azimuth_range
from simradar.sweep import PROV_STATIC_MAP, LidarSweep, RadarPoints

AZIMUTH_BIN_DEG = 0.5
MARGIN_M = 1.0


def voxel_downsample(xyz_m: np.ndarray, voxel_m: float) -> np.ndarray:
    """Indices (ascending) of the first point of every occupied ``voxel_m`` voxel (deterministic)."""
    if len(xyz_m) == 0:
        return np.zeros(0, dtype=np.int64)
    v = np.floor(np.asarray(xyz_m, float) / voxel_m).astype(np.int64) & 0x1FFFFF  # 21 bits per axis
    key = (v[:, 0] << 42) | (v[:, 1] << 21) | v[:, 2]
    _, first = np.unique(key, return_index=True)
    return np.sort(first)


def coverage_range_m(fov_xyz_m: np.ndarray, azimuth_bin_rad: float) -> tuple[np.ndarray, int]:
    """(farthest bird's-eye range (m) of the current sweep's field-of-view points per azimuth bin, bin offset)."""
    n_bins = int(math.ceil(math.pi / azimuth_bin_rad)) * 2 + 2
    offset = n_bins // 2
    cover = np.zeros(n_bins)
    if len(fov_xyz_m):
        b = np.floor(np.arctan2(fov_xyz_m[:, 1], fov_xyz_m[:, 0]) / azimuth_bin_rad).astype(np.int64) + offset
        np.maximum.at(cover, b, np.hypot(fov_xyz_m[:, 0], fov_xyz_m[:, 1]))
    return cover, offset


def static_map_points(sweep: LidarSweep, T_radar_from_lidar: np.ndarray, spec: RadarSpec,
                      fov_xyz_m: np.ndarray) -> RadarPoints:
    """Radar-frame map points inside the field of view and beyond the current sweep's coverage of their azimuth
    (``fov_xyz_m``: the current sweep's points in the field of view, radar frame); ``provenance`` PROV_STATIC_MAP
    (the pipeline numbers their ``source_index`` past the sweep's points). One transform, map to radar frame."""
    if sweep.static_map_m is None or len(sweep.static_map_m) == 0:
        return RadarPoints.empty()
    T_radar_from_map = np.asarray(T_radar_from_lidar, float)
    if sweep.T_sweep_from_map is not None:
        T_radar_from_map = matmul_portable(T_radar_from_map, sweep.T_sweep_from_map)
    xyz = apply_transform(T_radar_from_map, np.asarray(sweep.static_map_m, float))
    # The tests on index arrays, the (n,3) points gathered once at the end (three row gathers of ~100k points were a
    # third of this stage); the FoV test's azimuths and ranges serve the coverage bins.
    inside, az, r_bev = fov_mask_azimuth_range(spec, xyz)
    idx = np.flatnonzero(inside)
    if spec.half_azimuth_rad >= math.pi / 2:  # narrower beams imply x > 0
        front = xyz[idx, 0] > 0
        idx, az, r_bev = idx[front], az[front], r_bev[front]
    bin_rad = math.radians(AZIMUTH_BIN_DEG)
    cover, offset = coverage_range_m(fov_xyz_m, bin_rad)
    b = np.floor(az / bin_rad).astype(np.int64) + offset
    reach = cover[b] + MARGIN_M
    beyond = r_bev > reach
    # The test is np.hypot's; sqrt(x*x + y*y) is within a few ulps of it (libm's hypot is within one), far inside
    # the 1e-12 below: only the points that close to their bin's reach take hypot (10-15x a sqrt's time).
    tie = np.flatnonzero(np.abs(r_bev - reach) <= 1e-12 * reach)
    if len(tie):
        beyond[tie] = np.hypot(xyz[idx[tie], 0], xyz[idx[tie], 1]) > reach[tie]
    idx = idx[beyond]
    xyz = xyz[idx]
    inten = (np.zeros(len(idx)) if sweep.static_map_intensity is None
             else np.asarray(sweep.static_map_intensity, float)[idx])
    n = len(idx)
    return RadarPoints.from_arrays(xyz, intensity=inten, provenance=np.full(n, PROV_STATIC_MAP),
                                   source_index=np.full(n, -1))
