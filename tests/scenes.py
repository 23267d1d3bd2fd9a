"""Small hand-made LiDAR scenes with known geometry, for the stage and pipeline tests."""

import numpy as np

from simradar.sweep import CLASS_ID, CameraView, LidarSweep

# Camera looking along the radar's x axis, at the radar origin (x right = -y_radar, y down = -z).
T_CAM_FROM_RADAR = np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1.0]])
K_REF = np.array([[400.0, 0, 288], [0, 400.0, 160], [0, 0, 1]])


def reference_view() -> CameraView:
    return CameraView(K=K_REF, size_wh=(576, 320), T_cam_from_radar=T_CAM_FROM_RADAR)


def wall(x_m: float, y_range=(-15.0, 15.0), z_range=(-0.4, 2.5), step_m=0.05) -> np.ndarray:
    """A vertical wall facing the radar at x = x_m (radar frame), points on a regular grid."""
    y, z = np.meshgrid(np.arange(*y_range, step_m), np.arange(*z_range, step_m))
    return np.column_stack([np.full(y.size, x_m), y.ravel(), z.ravel()])


def box_points(center, size_lwh, step_m=0.05) -> np.ndarray:
    """Points on the radar-facing face and the sides of an axis-aligned box."""
    cx, cy, cz = center
    L, W, H = size_lwh
    y, z = np.meshgrid(np.arange(cy - W / 2, cy + W / 2, step_m), np.arange(cz - H / 2, cz + H / 2, step_m))
    return np.column_stack([np.full(y.size, cx - L / 2), y.ravel(), z.ravel()])


def sweep_from(parts: list[tuple[np.ndarray, str | None, np.ndarray | None]], intensity=0.5) -> LidarSweep:
    """Concatenate (points, class name or None, velocity (3,) or None) parts into a radar-frame sweep."""
    pts, cls, vel, inst = [], [], [], []
    for i, (p, c, v) in enumerate(parts):
        pts.append(p)
        cls.append(np.full(len(p), -1 if c is None else CLASS_ID[c], dtype=np.int16))
        vel.append(np.tile(np.zeros(3) if v is None else np.asarray(v, float), (len(p), 1)))
        inst.append(np.full(len(p), -1 if c is None else i, dtype=np.int32))
    P = np.concatenate(pts)
    return LidarSweep(points_m=P, intensity=np.full(len(P), intensity), velocity_mps=np.concatenate(vel),
                      class_id=np.concatenate(cls), instance=np.concatenate(inst), frame="radar")
