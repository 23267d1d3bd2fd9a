"""Synthetic and real-data KITTI raw trees for the KITTI loader tests (a helper module, not a conftest).

`make_raw_tree` writes ROOT/2011_09_26/{calib_*.txt, 2011_09_26_drive_0001_sync/...} with a known
scene: ground at z = GROUND_Z_M, a wall at x = WALL_X_M (velodyne frame of frame 0), an ego
driving east (yaw 0) at `ego_speed_mps` and one Car driving east over ground at `car_speed_mps`,
annotated in each frame's velodyne frame as KITTI does. `make_raw_tree_from_real` wraps the three
real object-benchmark scans in the real 2011_09_26 raw calibration.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np

from simradar.demo import tracklet_xml

DATE = "2011_09_26"
DRIVE = "0001"
DRIVE_DIR = f"{DATE}_drive_{DRIVE}_sync"
FRAME_PERIOD_S = 0.1
T0_TEXT = "2011-09-26 13:02:25.964389445"
T0_NS_OF_DAY = (13 * 3600 + 2 * 60 + 25) * 1_000_000_000 + 964_389_445

LAT0_DEG, LON0_DEG, ALT0_M = 49.015003823272, 8.4342971002335, 116.43032836914
EARTH_RADIUS_M = 6378137.0  # pykitti's Mercator constant

GROUND_Z_M = -1.75
WALL_X_M = 20.0
CAR_START_VELO_M = np.array([10.0, 3.0, -1.73])  # bottom centre, velodyne frame of frame 0
CAR_HWL_M = (1.5, 1.6, 4.0)

# Synthetic calibration: identity rectification, the usual velodyne -> camera axis swap.
FX, CX, CY = 700.0, 600.0, 180.0
BASELINE_CAM2_M = 0.06
R_CAM0_FROM_VELO = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
T_CAM0_FROM_VELO_M = np.array([0.0, -0.08, -0.27])
T_VELO_FROM_IMU_M = np.array([-0.81, 0.32, -0.80])


def _fmt(values) -> str:
    return " ".join(repr(float(v)) for v in np.asarray(values, dtype=float).reshape(-1))


def format_timestamp(ns_of_day: int) -> str:
    """'2011-09-26 HH:MM:SS.fffffffff' for nanoseconds since midnight of DATE."""
    s, frac = divmod(int(ns_of_day), 1_000_000_000)
    return f"2011-09-26 {s // 3600:02d}:{s // 60 % 60:02d}:{s % 60:02d}.{frac:09d}"


def synthetic_cam_to_cam_text() -> str:
    lines = ["calib_time: 09-Jan-2012 13:57:47", "corner_dist: 9.950000e-02"]
    shifts = {"00": 0.0, "01": -0.54, "02": BASELINE_CAM2_M, "03": -0.48}
    for cam, shift in shifts.items():
        K = np.array([[FX, 0, CX], [0, FX, CY], [0, 0, 1]])
        P = np.hstack([K, K @ np.array([[shift], [0.0], [0.0]])])
        lines += [
            f"S_{cam}: 1.392000e+03 5.120000e+02",
            f"K_{cam}: {_fmt(K)}",
            f"D_{cam}: 0 0 0 0 0",
            f"R_{cam}: {_fmt(np.eye(3))}",
            f"T_{cam}: {_fmt([shift, 0, 0])}",
            f"S_rect_{cam}: 1.242000e+03 3.750000e+02",
            f"R_rect_{cam}: {_fmt(np.eye(3))}",
            f"P_rect_{cam}: {_fmt(P)}",
        ]
    return "\n".join(lines) + "\n"


def synthetic_velo_to_cam_text() -> str:
    return (f"calib_time: 15-Mar-2012 11:37:16\nR: {_fmt(R_CAM0_FROM_VELO)}\nT: {_fmt(T_CAM0_FROM_VELO_M)}\n"
            "delta_f: 0.000000e+00 0.000000e+00\ndelta_c: 0.000000e+00 0.000000e+00\n")


def synthetic_imu_to_velo_text() -> str:
    return f"calib_time: 25-May-2012 16:47:16\nR: {_fmt(np.eye(3))}\nT: {_fmt(T_VELO_FROM_IMU_M)}\n"


def _read_rigid(text: str) -> np.ndarray:
    vals = {}
    for line in text.splitlines():
        k, _, v = line.partition(":")
        if k in ("R", "T"):
            vals[k] = np.array([float(x) for x in v.split()])
    T = np.eye(4)
    T[:3, :3] = vals["R"].reshape(3, 3)
    T[:3, 3] = vals["T"]
    return T


def oxts_values(frame: int, ego_speed_mps: float) -> list[float]:
    """30 OXTS values: level, heading east (yaw 0), moving east at ego_speed_mps since frame 0."""
    scale = math.cos(math.radians(LAT0_DEG))
    east_m = ego_speed_mps * frame * FRAME_PERIOD_S
    lon = LON0_DEG + east_m * 180.0 / (scale * math.pi * EARTH_RADIUS_M)
    motion = [0.0, ego_speed_mps, ego_speed_mps, 0.0, 0.0]  # vn ve vf vl vu
    accel = [0.0, 0.0, 9.81, 0.0, 0.0, 9.81]  # ax ay az af al au
    rates = [0.0] * 6  # wx wy wz wf wl wu
    return [LAT0_DEG, lon, ALT0_M, 0.0, 0.0, 0.0, *motion, *accel, *rates, 0.1, 0.05, 4, 11, 6, 6, 6]


def T_world_from_velo(frame: int, ego_speed_mps: float, T_velo_from_imu: np.ndarray) -> np.ndarray:
    """The pose pykitti's oxts[frame].T_w_imu @ inv(T_velo_from_imu) gives for this synthetic drive."""
    T_w_imu = np.eye(4)
    T_w_imu[0, 3] = ego_speed_mps * frame * FRAME_PERIOD_S
    return T_w_imu @ np.linalg.inv(T_velo_from_imu)


def car_pose_velo(frame: int, ego_speed_mps: float, car_speed_mps: float, T_velo_from_imu: np.ndarray
                  ) -> tuple[np.ndarray, float]:
    """(bottom centre (3,) in frame's velodyne frame, yaw about velodyne z) of the Car."""
    start_world = (T_world_from_velo(0, ego_speed_mps, T_velo_from_imu) @ np.append(CAR_START_VELO_M, 1))[:3]
    p_world = start_world + np.array([car_speed_mps * frame * FRAME_PERIOD_S, 0.0, 0.0])
    T_velo_from_world = np.linalg.inv(T_world_from_velo(frame, ego_speed_mps, T_velo_from_imu))
    heading = T_velo_from_world[:3, :3] @ np.array([1.0, 0.0, 0.0])
    return (T_velo_from_world @ np.append(p_world, 1))[:3], math.atan2(heading[1], heading[0])


def car_points_velo(bottom_velo: np.ndarray, yaw: float) -> np.ndarray:
    """27 points strictly inside the Car box (a 3x3x3 grid 0.2 m inside its faces)."""
    h, w, l = CAR_HWL_M
    g = np.array(np.meshgrid([-1, 0, 1], [-1, 0, 1], [-1, 0, 1], indexing="ij")).reshape(3, -1).T
    local = g * np.array([l / 2 - 0.2, w / 2 - 0.2, h / 2 - 0.2])
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    return local @ R.T + bottom_velo + np.array([0, 0, h / 2])


def static_scene_points() -> tuple[np.ndarray, np.ndarray]:
    """(points (N,3), reflectance (N,)) of the ground grid and the wall at WALL_X_M."""
    gx, gy = np.meshgrid(np.arange(2.0, 30.0, 1.0), np.arange(-10.0, 10.5, 1.0), indexing="ij")
    ground = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, GROUND_Z_M)], axis=1)
    wy, wz = np.meshgrid(np.arange(-8.0, 8.5, 0.5), np.arange(-1.5, 2.75, 0.5), indexing="ij")
    wall = np.stack([np.full(wy.size, WALL_X_M), wy.ravel(), wz.ravel()], axis=1)
    pts = np.vstack([ground, wall])
    refl = np.concatenate([np.full(len(ground), 0.1), np.full(len(wall), 0.3)])
    return pts, refl


def write_bin(path: Path, points: np.ndarray, reflectance: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    np.hstack([points, reflectance[:, None]]).astype("<f4").tofile(path)


def _write_timestamps(path: Path, n_frames: int, offset_ns: int = 0) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    stamps = [format_timestamp(T0_NS_OF_DAY + offset_ns + k * 100_000_000) for k in range(n_frames)]
    path.write_text("".join(s + "\n" for s in stamps))


def make_raw_tree(tmp_path: Path, real_data_dir: Path | None = None, n_frames: int = 3,
                  with_tracklets: bool = True, *, ego_speed_mps: float = 10.0,
                  car_speed_mps: float = 5.0) -> Path:
    """Write a synthetic KITTI raw tree under tmp_path and return its root (holding 2011_09_26/).

    With real_data_dir (the shared data folder), the calib files are the real 2011_09_26 ones.
    """
    root = Path(tmp_path) / "kitti_raw"
    date_dir = root / DATE
    drive_dir = date_dir / DRIVE_DIR
    date_dir.mkdir(parents=True, exist_ok=True)
    if real_data_dir is not None:
        real_date = Path(real_data_dir) / "kitti-raw-calib" / DATE
        texts = {n: (real_date / n).read_text() for n in
                 ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt", "calib_imu_to_velo.txt")}
    else:
        texts = {"calib_cam_to_cam.txt": synthetic_cam_to_cam_text(),
                 "calib_velo_to_cam.txt": synthetic_velo_to_cam_text(),
                 "calib_imu_to_velo.txt": synthetic_imu_to_velo_text()}
    for name, text in texts.items():
        (date_dir / name).write_text(text)
    T_velo_from_imu = _read_rigid(texts["calib_imu_to_velo.txt"])

    static_pts, static_refl = static_scene_points()
    poses = []
    for k in range(n_frames):
        bottom, yaw = car_pose_velo(k, ego_speed_mps, car_speed_mps, T_velo_from_imu)
        poses.append([*bottom, 0.0, 0.0, yaw])
        car = car_points_velo(bottom, yaw)
        # The static world as seen from frame k: the ego has moved, so shift the frame-0 points.
        T_k_from_0 = np.linalg.inv(T_world_from_velo(k, ego_speed_mps, T_velo_from_imu)) @ T_world_from_velo(
            0, ego_speed_mps, T_velo_from_imu)
        static_k = static_pts @ T_k_from_0[:3, :3].T + T_k_from_0[:3, 3]
        write_bin(drive_dir / "velodyne_points" / "data" / f"{k:010d}.bin", np.vstack([static_k, car]),
                  np.concatenate([static_refl, np.full(len(car), 0.6)]))
        oxts = drive_dir / "oxts" / "data" / f"{k:010d}.txt"
        oxts.parent.mkdir(parents=True, exist_ok=True)
        oxts.write_text(" ".join(repr(v) if isinstance(v, float) else str(v)
                                 for v in oxts_values(k, ego_speed_mps)) + "\n")
    _write_timestamps(drive_dir / "velodyne_points" / "timestamps.txt", n_frames)
    _write_timestamps(drive_dir / "oxts" / "timestamps.txt", n_frames, offset_ns=-2_500_000)
    if with_tracklets:
        h, w, l = CAR_HWL_M
        (drive_dir / "tracklet_labels.xml").write_text(
            tracklet_xml([dict(type="Car", h=h, w=w, l=l, first_frame=0, poses=poses)]))
    return root


def make_raw_tree_from_real(tmp_path: Path, real: Path) -> Path:
    """A raw tree around the three real object scans: real 2011_09_26 calib, OXTS frame 0 repeated.

    Frames 0..2 are kitti-object/training/velodyne/00000{0,1,2}.bin, oxts/timestamps.txt is the
    real file cut to 3 lines; there are no velodyne timestamps and no tracklets.
    """
    real = Path(real)
    root = Path(tmp_path) / "kitti_raw_real"
    date_dir = root / DATE
    drive_dir = date_dir / DRIVE_DIR
    real_date = real / "kitti-raw-calib" / DATE
    (drive_dir / "velodyne_points" / "data").mkdir(parents=True, exist_ok=True)
    (drive_dir / "oxts" / "data").mkdir(parents=True, exist_ok=True)
    for name in ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt", "calib_imu_to_velo.txt"):
        shutil.copyfile(real_date / name, date_dir / name)
    real_oxts = real_date / DRIVE_DIR / "oxts"
    for k in range(3):
        shutil.copyfile(real / "kitti-object" / "training" / "velodyne" / f"{k:06d}.bin",
                        drive_dir / "velodyne_points" / "data" / f"{k:010d}.bin")
        shutil.copyfile(real_oxts / "data" / "0000000000.txt", drive_dir / "oxts" / "data" / f"{k:010d}.txt")
    lines = (real_oxts / "timestamps.txt").read_text().splitlines()[:3]
    (drive_dir / "oxts" / "timestamps.txt").write_text("".join(line + "\n" for line in lines))
    return root
