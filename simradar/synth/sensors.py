"""Sensor rigs and the ray-cast LiDAR.

Rigs give each sensor's pose in the ego frame (x forward, y left, z up, origin on the ground below
the rear axle). nuScenes: the real calibration of scene-0523's CAM_FRONT, LIDAR_TOP and
RADAR_FRONT. KITTI: the 2011_09_26 calibration (velodyne 1.73 m above the road, camera 2 from
P_rect_02 / R_rect_00 / velo_to_cam, IMU from imu_to_velo).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from simradar.geometry import invert_transform, transform_from_quaternion
from simradar.stages.mount import NUSCENES_T_EGO_FROM_LIDAR_TOP, NUSCENES_T_EGO_FROM_RADAR_FRONT
from simradar.synth.scene import FrameGeometry

# CAM_FRONT of scene-0523 (calibrated_sensor.json), 1600x900.
NUSCENES_T_EGO_FROM_CAM_FRONT = transform_from_quaternion(
    [0.5077241387638071, -0.4973392230703816, 0.49837167536166627, -0.4964832014373754],
    [1.72200568478, 0.00475453292289, 1.49491291905],
)
NUSCENES_K_CAM_FRONT = np.array([[1252.8131021185304, 0.0, 826.588114781398],
                                 [0.0, 1252.8131021185304, 469.9846626224581], [0.0, 0.0, 1.0]])
NUSCENES_CAM_WH = (1600, 900)


@dataclass(frozen=True)
class LidarPattern:
    """A spinning LiDAR: beam elevations (rad, top to bottom), azimuth steps per revolution, max
    range (m), range noise sigma (m)."""

    name: str
    elevations_rad: np.ndarray
    azimuth_steps: int
    max_range_m: float
    range_sigma_m: float = 0.02

    def directions_sensor(self, forward_axis: str = "x") -> tuple[np.ndarray, np.ndarray]:
        """Unit ray directions (B*A, 3) in the sensor frame and the ring index (B*A,) per ray.

        forward_axis 'x' (KITTI velodyne: x forward, y left) or 'y' (nuScenes LIDAR_TOP: x right,
        y forward); azimuth runs over the full circle either way."""
        az = np.linspace(-np.pi, np.pi, self.azimuth_steps, endpoint=False)
        E, A = np.meshgrid(self.elevations_rad, az, indexing="ij")
        c = np.cos(E)
        if forward_axis == "x":
            d = np.stack([c * np.cos(A), c * np.sin(A), np.sin(E)], axis=-1)
        else:
            d = np.stack([-c * np.sin(A), c * np.cos(A), np.sin(E)], axis=-1)
        ring = np.broadcast_to(np.arange(len(self.elevations_rad))[:, None], E.shape)
        return d.reshape(-1, 3), ring.reshape(-1).astype(np.float32)


def hdl32e(azimuth_steps: int = 1084) -> LidarPattern:
    """Velodyne HDL-32E: 32 beams from +10.67 to -30.67 deg (1.33 deg apart); 1084 steps is the
    nuScenes 20 Hz sweep (~34k points)."""
    return LidarPattern("HDL-32E", np.radians(np.linspace(10.67, -30.67, 32)), azimuth_steps, 70.0)


def hdl64e(azimuth_steps: int = 2083) -> LidarPattern:
    """Velodyne HDL-64E (KITTI): 64 beams from +2.0 to -24.8 deg, 0.17 deg azimuth at 10 Hz."""
    el = np.concatenate([np.linspace(2.0, -8.33, 32), np.linspace(-8.87, -24.87, 32)])
    return LidarPattern("HDL-64E", np.radians(el), azimuth_steps, 120.0)


def reduced(p: LidarPattern, beam_stride: int, azimuth_factor: float) -> LidarPattern:
    """A thinner pattern of the same sensor, for the tiny preset."""
    return LidarPattern(p.name + "-reduced", p.elevations_rad[::beam_stride],
                        max(16, int(p.azimuth_steps * azimuth_factor)), p.max_range_m, p.range_sigma_m)


@dataclass
class LidarScan:
    """points_sensor_m (N,3) float32 sensor frame; intensity (N,) in [0,1]; ring (N,); body (N,)
    index into scene.bodies; instance (N,); category (N,) object names; range_m (N,) the
    ray-cast distance (before noise); velocity_world (N,3) over-ground velocity of the hit point."""

    points_sensor_m: np.ndarray
    intensity: np.ndarray
    ring: np.ndarray
    body: np.ndarray
    instance: np.ndarray
    range_m: np.ndarray
    velocity_world: np.ndarray


def cast_lidar(fg: FrameGeometry, T_world_from_sensor: np.ndarray, pattern: LidarPattern, forward_axis: str,
               rng: np.random.Generator) -> LidarScan:
    """One revolution, all rays cast at the frame's time (no rolling shutter)."""
    d_sensor, ring = pattern.directions_sensor(forward_axis)
    d_world = d_sensor @ T_world_from_sensor[:3, :3].T
    hits = fg.cast(T_world_from_sensor[:3, 3], d_world)
    ok = hits.hit & (hits.t_m <= pattern.max_range_m) & (hits.t_m > 0.5)
    t_true = hits.t_m[ok]
    t_meas = t_true + rng.normal(0.0, pattern.range_sigma_m, len(t_true))
    pts = d_sensor[ok] * t_meas[:, None]
    mats = fg.scene.materials
    refl = np.array([m.lidar_reflectance for m in mats])[hits.material[ok]]
    cos_inc = np.abs(np.einsum("ij,ij->i", hits.normal_world[ok], d_world[ok]))
    intensity = np.clip(refl * (0.4 + 0.6 * cos_inc) + rng.normal(0.0, 0.02, len(t_true)), 0.0, 1.0)
    vel = fg.body_velocity_world(hits.body[ok], hits.point_world_m[ok])
    return LidarScan(points_sensor_m=pts.astype(np.float32), intensity=intensity, ring=ring[ok],
                     body=hits.body[ok], instance=hits.instance[ok], range_m=t_true, velocity_world=vel)


@dataclass(frozen=True)
class KittiRig:
    """KITTI sensor poses in the ego frame, from a KittiCameraCalib-like set of matrices."""

    T_ego_from_imu: np.ndarray
    T_velo_from_imu: np.ndarray
    T_cam2_from_velo: np.ndarray
    K_cam2: np.ndarray
    image_wh: tuple[int, int]

    @property
    def T_ego_from_velo(self) -> np.ndarray:
        return self.T_ego_from_imu @ invert_transform(self.T_velo_from_imu)

    @property
    def T_ego_from_cam2(self) -> np.ndarray:
        return self.T_ego_from_velo @ invert_transform(self.T_cam2_from_velo)


def kitti_rig(calib, velodyne_height_m: float = 1.73) -> KittiRig:
    """Place the KITTI sensors on the ego: the IMU above the rear axle, at the height that puts
    the velodyne `velodyne_height_m` above the road."""
    velo_in_imu_m = invert_transform(calib.T_velo_from_imu)[:3, 3]
    imu_height = velodyne_height_m - float(velo_in_imu_m[2])
    T_ego_from_imu = np.eye(4)
    T_ego_from_imu[2, 3] = imu_height
    return KittiRig(T_ego_from_imu=T_ego_from_imu, T_velo_from_imu=calib.T_velo_from_imu,
                    T_cam2_from_velo=calib.T_cam2_from_velo, K_cam2=calib.K_cam2, image_wh=calib.image_wh)


def T_ego_from_nuscenes(channel: str) -> np.ndarray:
    return {"CAM_FRONT": NUSCENES_T_EGO_FROM_CAM_FRONT, "LIDAR_TOP": NUSCENES_T_EGO_FROM_LIDAR_TOP,
            "RADAR_FRONT": NUSCENES_T_EGO_FROM_RADAR_FRONT}[channel]
