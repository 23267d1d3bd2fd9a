"""Speed of the synthetic-scene renderer: camera frames per second at 1600x900 (and the study
576x324), LiDAR sweeps per second (HDL-32E 20 Hz pattern, HDL-64E), mesh-radar sweeps per second,
and the resulting time for a 20 s nuScenes-format scene (240 camera frames, 400 LiDAR sweeps,
260 radar sweeps), single process; scenes are independent, so 2 workers render two at once.

  python benchmarks/bench_synth.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np

from simradar.config import SimConfig
from simradar.geometry import invert_transform
from simradar.sweep import CameraView
from simradar.synth import sensors
from simradar.synth.camera import render_camera
from simradar.synth.generate import ego_motion_in_sensor, scaled_camera
from simradar.synth.radar_mesh import simulate_radar_mesh
from simradar.synth.scene import FrameGeometry
from simradar.synth.world import generate_scene


def timed(fn, repeat: int) -> float:
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return statistics.median(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    scene = generate_scene(0, 20.0)
    t = 6.0
    T_we = scene.ego.pose_at(t)
    rng = np.random.default_rng(0)
    rows = []
    s_geom = timed(lambda: FrameGeometry(scene, t), args.repeat)
    fg = FrameGeometry(scene, t)
    rows.append(("frame geometry (BVH build)", s_geom))
    for scale, label in ((1.0, "camera 1600x900"), (0.36, "camera 576x324")):
        K, size = scaled_camera(sensors.NUSCENES_K_CAM_FRONT, sensors.NUSCENES_CAM_WH, scale)
        rows.append((label, timed(lambda K=K, size=size: render_camera(
            fg, T_we @ sensors.NUSCENES_T_EGO_FROM_CAM_FRONT, K, size, seed=0), args.repeat)))
    T_wl = T_we @ sensors.NUSCENES_T_EGO_FROM_LIDAR_TOP
    rows.append(("LiDAR HDL-32E sweep", timed(lambda: sensors.cast_lidar(fg, T_wl, sensors.hdl32e(), "y", rng),
                                               args.repeat)))
    rows.append(("LiDAR HDL-64E sweep", timed(lambda: sensors.cast_lidar(fg, T_wl, sensors.hdl64e(), "x", rng),
                                               args.repeat)))
    T_er = sensors.NUSCENES_T_EGO_FROM_RADAR_FRONT
    cfg = SimConfig()
    K, _ = scaled_camera(sensors.NUSCENES_K_CAM_FRONT, sensors.NUSCENES_CAM_WH, 0.36)
    view = CameraView(K=K, size_wh=(576, 324),
                      T_cam_from_radar=invert_transform(sensors.NUSCENES_T_EGO_FROM_CAM_FRONT) @ T_er)
    ego = ego_motion_in_sensor(scene, t, T_er)
    rows.append(("mesh radar sweep", timed(lambda: simulate_radar_mesh(fg, T_we @ T_er, ego, view, cfg, rng),
                                            args.repeat)))
    print(f"{'item':<28}{'ms':>10}{'per second':>12}")
    for name, s in rows:
        print(f"{name:<28}{s * 1e3:>10.1f}{1.0 / s:>12.2f}")
    d = dict(rows)
    per_sample_geom = d["frame geometry (BVH build)"]
    scene_s = (240 * (d["camera 1600x900"] + per_sample_geom) + 400 * (d["LiDAR HDL-32E sweep"] + per_sample_geom)
               + 260 * (d["mesh radar sweep"] + per_sample_geom))
    print(f"\n20 s nuScenes scene at full resolution, one process: {scene_s:.0f} s "
          f"(two scenes on 2 workers in about the same time; goal < 120 s per scene)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
