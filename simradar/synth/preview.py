"""One synthetic CAM_FRONT frame with LiDAR points, radar points and 2-D boxes drawn on it."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from simradar.config import SimConfig
from simradar.geometry import apply_transform, invert_transform, project_points
from simradar.io.atomic import atomic_write_bytes
from simradar.pipeline import sweep_rng
from simradar.sweep import CameraView
from simradar.synth import sensors
from simradar.synth.camera import depth_colormap, preview_overlay, render_camera
from simradar.synth.generate import PRESETS, _png_rgb, ego_motion_in_sensor, scaled_camera
from simradar.synth.radar_mesh import simulate_radar_mesh
from simradar.synth.scene import FrameGeometry
from simradar.synth.world import generate_scene


def render_preview(seed: int = 0, preset: str = "full", condition: str = "clear", t_s: float = 6.0) -> np.ndarray:
    """(H,W,3) uint8: the camera image with LiDAR (small dots, coloured by depth), radar (large
    dots) and the 2-D boxes of annotated objects."""
    import cv2


    p = PRESETS[preset]
    scene = generate_scene(seed, max(t_s + 2.0, 10.0), condition, density=p.scene_density)
    K, size = scaled_camera(sensors.NUSCENES_K_CAM_FRONT, sensors.NUSCENES_CAM_WH, p.camera_scale)
    fg = FrameGeometry(scene, t_s)
    T_we = scene.ego.pose_at(t_s)
    T_wc = T_we @ sensors.NUSCENES_T_EGO_FROM_CAM_FRONT
    T_cw = invert_transform(T_wc)
    frame = render_camera(fg, T_wc, K, size, seed=seed)
    rng = sweep_rng(seed, "preview")
    T_wl = T_we @ sensors.NUSCENES_T_EGO_FROM_LIDAR_TOP
    scan = sensors.cast_lidar(fg, T_wl, sensors.reduced(sensors.hdl32e(), p.lidar_beam_stride,
                                                         p.lidar_azimuth_factor), "y", rng)
    uv, z, ok = project_points(scan.points_sensor_m, T_cw @ T_wl, K, size)
    img = preview_overlay(frame.rgb, uv[ok], z[ok])
    T_er = sensors.NUSCENES_T_EGO_FROM_RADAR_FRONT
    cfg = SimConfig()
    ref_K, _ = scaled_camera(sensors.NUSCENES_K_CAM_FRONT, sensors.NUSCENES_CAM_WH, 1.0)
    ref_K = np.diag([cfg.density.reference_wh[0] / 1600, cfg.density.reference_wh[1] / 900, 1.0]) @ ref_K
    view = CameraView(K=ref_K, size_wh=cfg.density.reference_wh,
                      T_cam_from_radar=invert_transform(sensors.NUSCENES_T_EGO_FROM_CAM_FRONT) @ T_er)
    res = simulate_radar_mesh(fg, T_we @ T_er, ego_motion_in_sensor(scene, t_s, T_er), view, cfg, rng)
    xyz = np.column_stack([res.records["x"], res.records["y"], res.records["z"]]).astype(float)
    ruv, rz, rok = project_points(xyz, T_cw @ T_we @ T_er, K, size)
    scale = max(1, int(round(size[0] / 400)))
    for u, v in ruv[rok]:
        cv2.circle(img, (int(u), int(v)), 3 * scale, (255, 255, 255), -1)
        cv2.circle(img, (int(u), int(v)), 2 * scale, (255, 0, 255), -1)
    for body in scene.bodies:
        if not body.annotated:
            continue
        L, W, H = body.size_lwh_m
        corners = np.array([[x, y, zz] for x in (-L / 2, L / 2) for y in (-W / 2, W / 2) for zz in (0, H)])
        cuv, cz, _ = project_points(apply_transform(body.trajectory.pose_at(t_s), corners), T_cw, K, size)
        if (cz <= 0.5).any() or (frame.instance == body.instance_id).sum() == 0:
            continue
        u0, v0 = np.clip(cuv.min(axis=0), 0, [size[0] - 1, size[1] - 1]).astype(int)
        u1, v1 = np.clip(cuv.max(axis=0), 0, [size[0] - 1, size[1] - 1]).astype(int)
        cv2.rectangle(img, (u0, v0), (u1, v1), (0, 255, 0), max(1, scale))
    return np.concatenate([img, legend_band(size[0], MAX_DEPTH_M)], axis=0)


MAX_DEPTH_M = 60.0  # preview_overlay's colour range


def legend_band(width: int, max_depth_m: float) -> np.ndarray:
    """(h, width, 3) uint8 strip under the preview: the LiDAR depth colour bar with metres, and the radar and box
    keys (so the figure reads without the code)."""
    import cv2


    scale = max(1.0, width / 800)
    h = int(round(46 * scale))
    band = np.full((h, width, 3), 255, np.uint8)
    font, fs, th = cv2.FONT_HERSHEY_SIMPLEX, 0.4 * scale, max(1, int(scale))
    x0, x1 = int(10 * scale), int(width * 0.45)
    ramp = depth_colormap(1.0 - np.linspace(0.0, 1.0, x1 - x0))  # near (left) to far (right)
    band[int(6 * scale):int(18 * scale), x0:x1] = ramp[None, :, :]
    for d in range(0, int(max_depth_m) + 1, 20):
        x = x0 + int((x1 - x0 - 1) * d / max_depth_m)
        cv2.putText(band, f"{d}", (x, int(30 * scale)), font, fs, (0, 0, 0), th, cv2.LINE_AA)
    cv2.putText(band, "LiDAR depth (m)", (x0, int(42 * scale)), font, fs, (0, 0, 0), th, cv2.LINE_AA)
    xr = x1 + int(30 * scale)
    cv2.circle(band, (xr, int(12 * scale)), int(3 * scale), (255, 0, 255), -1)
    cv2.putText(band, "radar detection", (xr + int(8 * scale), int(16 * scale)), font, fs, (0, 0, 0), th,
                cv2.LINE_AA)
    cv2.rectangle(band, (xr - int(4 * scale), int(26 * scale)), (xr + int(4 * scale), int(36 * scale)), (0, 255, 0),
                  th)
    cv2.putText(band, "2-D box of an annotated object", (xr + int(8 * scale), int(35 * scale)), font, fs, (0, 0, 0),
                th, cv2.LINE_AA)
    return band


def write_preview(path: Path, seed: int = 0, preset: str = "full", condition: str = "clear") -> None:
    atomic_write_bytes(Path(path), _png_rgb(render_preview(seed, preset, condition)))

