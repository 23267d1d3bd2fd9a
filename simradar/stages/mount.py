"""Stage 1, radar mount: LiDAR-frame points and velocities into the radar frame (x fwd, y left, z up)."""

from __future__ import annotations

import numpy as np

from simradar.geometry import apply_transform, invert_transform, matmul_portable, rotate_vectors
from simradar.io.nuscenes import NUSCENES_T_EGO_FROM_LIDAR_TOP, NUSCENES_T_EGO_FROM_RADAR_FRONT
from simradar.sweep import LidarSweep, RadarPoints

__all__ = ["KITTI_RADAR_IN_VELO_XYZ_M", "KITTI_VELODYNE_HEIGHT_M", "NUSCENES_T_EGO_FROM_LIDAR_TOP",
           "NUSCENES_T_EGO_FROM_RADAR_FRONT", "kitti_default_T_velo_from_radar", "nuscenes_default_T_radar_from_lidar"]

# KITTI: the HDL-64E sits 1.73 m above the road. A bumper radar 0.5 m above the road (as on
# nuScenes), 2.4 m ahead of the velodyne (approximate front bumper of the VW Passat), facing forward.
KITTI_VELODYNE_HEIGHT_M = 1.73
KITTI_RADAR_IN_VELO_XYZ_M = (2.4, 0.0, 0.5 - KITTI_VELODYNE_HEIGHT_M)


def nuscenes_default_T_radar_from_lidar() -> np.ndarray:
    return matmul_portable(invert_transform(NUSCENES_T_EGO_FROM_RADAR_FRONT), NUSCENES_T_EGO_FROM_LIDAR_TOP)


def kitti_default_T_velo_from_radar() -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = KITTI_RADAR_IN_VELO_XYZ_M
    return T


def to_radar_frame(sweep: LidarSweep, T_radar_from_lidar: np.ndarray, index: np.ndarray | None = None,
                   xyz_radar_m: np.ndarray | None = None) -> RadarPoints:
    """LiDAR points (all, or those at `index`) as a RadarPoints set in the radar frame.

    `xyz_radar_m` (N,3), the already transformed positions of all points, saves the transform.
    """
    idx = np.arange(len(sweep), dtype=np.int32) if index is None else np.asarray(index, dtype=np.int32)
    xyz = apply_transform(T_radar_from_lidar, sweep.points_m[idx]) if xyz_radar_m is None else xyz_radar_m[idx]
    vel = sweep.velocity_mps[idx]
    n = len(idx)
    return RadarPoints(
        xyz_m=xyz.astype(np.float64),
        velocity_mps=rotate_vectors(T_radar_from_lidar, vel).astype(np.float64) if vel.any() else np.zeros((n, 3)),
        rcs_dbsm=np.zeros(n),
        intensity=sweep.intensity[idx].astype(np.float64),
        class_id=sweep.class_id[idx].astype(np.int16, copy=False),
        instance=sweep.instance[idx].astype(np.int32, copy=False),
        provenance=np.zeros(n, dtype=np.uint8),
        source_index=idx,
        elevation_m=xyz[:, 2].astype(np.float64),
        visible=np.ones(n, dtype=bool),
        normal=np.zeros((n, 3)),
    )
