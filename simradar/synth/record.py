"""What a generated scene recorded, independent of the output format: sensor samples with their
timestamps and ego poses, calibrations, and per-key-frame annotation boxes. The nuScenes and KITTI
writers turn a `SceneRecording` into tables and files.

Frames: world z-up (the scene's world), ego frame x forward, y left, z up with its origin on the
ground below the rear axle (as nuScenes), sensor frames as each dataset defines them. Timestamps
are integer microseconds (nuScenes convention).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class SensorCalibration:
    """One sensor: channel name ('CAM_FRONT', 'LIDAR_TOP', 'RADAR_FRONT'), modality ('camera',
    'lidar', 'radar'), T_ego_from_sensor (4,4) and, for cameras, K (3,3) at size_wh."""

    channel: str
    modality: str
    T_ego_from_sensor: np.ndarray
    K: np.ndarray | None = None
    size_wh: tuple[int, int] | None = None


@dataclass(frozen=True)
class SensorSample:
    """One sample_data: a file written under the dataroot at `relpath` (e.g.
    'samples/LIDAR_TOP/x.pcd.bin' or 'sweeps/...'), taken at timestamp_us with the ego at
    T_world_from_ego. `key_frame_index` is the index of the key frame it belongs to when it is a
    key frame (else -1). `lidarseg` (N,) uint8 nuScenes lidarseg class indices per LiDAR point
    (LIDAR_TOP key frames), or None."""

    channel: str
    timestamp_us: int
    T_world_from_ego: np.ndarray
    relpath: str
    key_frame_index: int = -1
    lidarseg: np.ndarray | None = None

    @property
    def is_key_frame(self) -> bool:
        return self.key_frame_index >= 0


@dataclass(frozen=True)
class Box:
    """An annotated object at a key frame, world frame: centre (3,) of the box (not the bottom),
    size_wlh_m (width, length, height) as nuScenes stores it, yaw_rad about world z, category
    (nuScenes name), attribute (nuScenes name or ''), instance_id (>= 1, stable over the scene),
    num_lidar_pts / num_radar_pts (points inside the box), visibility (1..4 nuScenes bins:
    '1' 0-40 %, '2' 40-60 %, '3' 60-80 %, '4' 80-100 %), velocity_world_mps (3,) the true
    velocity (for tests; nuScenes derives velocities from positions)."""

    instance_id: int
    category: str
    attribute: str
    center_m: np.ndarray
    size_wlh_m: tuple[float, float, float]
    yaw_rad: float
    num_lidar_pts: int = 0
    num_radar_pts: int = 0
    visibility: int = 4
    velocity_world_mps: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass(frozen=True)
class KeyFrame:
    """A nuScenes sample: its timestamp (the LIDAR_TOP key frame time) and annotations."""

    timestamp_us: int
    boxes: tuple[Box, ...]


@dataclass(frozen=True)
class SceneRecording:
    """Everything a writer needs for one scene. `condition` is 'clear' | 'rain' | 'night';
    `description` names it the nuScenes way (contains 'rain' / 'night' when so)."""

    name: str
    description: str
    condition: str
    log_location: str
    date_captured: str  # 'YYYY-MM-DD'
    calibrations: tuple[SensorCalibration, ...]
    key_frames: tuple[KeyFrame, ...]
    samples: tuple[SensorSample, ...]  # all channels, any order; writers sort by time
