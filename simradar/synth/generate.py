"""Render a generated scene with the nuScenes or the KITTI sensor set and write its files.

Every sensor sample is rendered at its own timestamp with bodies and ego at their poses then.
nuScenes: CAM_FRONT 12 Hz, LIDAR_TOP (HDL-32E-like) 20 Hz, RADAR_FRONT (mesh radar model) 13 Hz,
key frames at 2 Hz on LiDAR times. KITTI: image_02, velodyne (HDL-64E-like) and OXTS at 10 Hz.
Side folders hold dense ground truth per camera frame: depth (uint16 PNG, metres x 256, 0 = sky)
and instance ids (uint16 PNG, 0 = static world or sky).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Protocol

import numpy as np

from simradar import demo
from simradar.config import SimConfig
from simradar.demo import tracklet_xml
from simradar.geometry import apply_transform, invert_transform, project_points
from simradar.io.atomic import atomic_write_bytes
from simradar.io.kitti import load_raw_calib
from simradar.io.nuscenes import LIDARSEG_INDEX
from simradar.io.pcd import write_radar_pcd
from simradar.io.png import encode_image
from simradar.pipeline import sweep_rng
from simradar.sweep import CameraView, EgoMotion
from simradar.synth import sensors
from simradar.synth.camera import render_camera
from simradar.synth.radar_mesh import simulate_radar_mesh
from simradar.synth.record import Box, KeyFrame, SceneRecording, SensorCalibration, SensorSample
from simradar.synth.scene import FrameGeometry, Scene
from simradar.synth.ticks import tick


@dataclass(frozen=True)
class SynthPreset:
    """Resolution and rate settings. camera_scale multiplies the native image size (intrinsics
    scale with it); lidar_beam_stride / lidar_azimuth_factor thin the LiDAR pattern."""

    name: str
    camera_scale: float
    lidar_beam_stride: int
    lidar_azimuth_factor: float
    scene_density: float = 1.0


PRESETS = {
    "tiny": SynthPreset("tiny", 0.25, 2, 0.25, 0.5),
    "study": SynthPreset("study", 0.36, 1, 1.0),
    "full": SynthPreset("full", 1.0, 1, 1.0),
}

NUSCENES_RATES_HZ = {"CAM_FRONT": 12.0, "LIDAR_TOP": 20.0, "RADAR_FRONT": 13.0}
KEY_FRAME_HZ = 2.0
BASE_TIMESTAMP_US = 1_765_584_000_000_000  # 2025-12-13 00:00 UTC; scenes are spaced 1 h apart
BOX_RANGE_M = 80.0


def scaled_camera(K: np.ndarray, size_wh: tuple[int, int], scale: float) -> tuple[np.ndarray, tuple[int, int]]:
    """Intrinsics and size of an image resized by `scale` (same pinhole, coarser pixels)."""
    w, h = (max(8, int(round(size_wh[0] * scale))), max(8, int(round(size_wh[1] * scale))))
    sx, sy = w / size_wh[0], h / size_wh[1]
    return np.diag([sx, sy, 1.0]) @ K, (w, h)


def _png16(img: np.ndarray) -> bytes:
    return encode_image(img.astype(np.uint16))


def _jpg(rgb: np.ndarray, quality: int = 92) -> bytes:
    import cv2

    return encode_image(np.ascontiguousarray(rgb[:, :, ::-1]), ".jpg", (cv2.IMWRITE_JPEG_QUALITY, quality))


def _png_rgb(rgb: np.ndarray) -> bytes:
    return encode_image(np.ascontiguousarray(rgb[:, :, ::-1]))


def depth_instance_pngs(frame) -> tuple[bytes, bytes]:
    depth = np.clip(np.round(frame.depth_m * 256.0), 0, 65535)
    return _png16(depth), _png16(np.clip(frame.instance, 0, 65535))


def ego_motion_in_sensor(scene: Scene, t_s: float, T_ego_from_sensor: np.ndarray):
    """EgoMotion (simradar.sweep) in a sensor frame: the ego reference point's over-ground
    velocity and yaw rate rotated into the sensor axes, lever arm = sensor origin in those axes."""

    T_we = scene.ego.pose_at(t_s)
    R_se = T_ego_from_sensor[:3, :3].T
    v_ego = T_we[:3, :3].T @ scene.ego.velocity_at(t_s)
    w_ego = np.array([0.0, 0.0, scene.ego.yaw_rate_at(t_s)])
    return EgoMotion(velocity_mps=R_se @ v_ego, angular_velocity_rps=R_se @ w_ego,
                     lever_arm_m=R_se @ T_ego_from_sensor[:3, 3])


def attribute_of(body, speed_mps: float) -> str:
    if body.attribute:
        return body.attribute
    cat = body.category
    if cat.startswith("vehicle.bicycle") or cat.startswith("vehicle.motorcycle"):
        return "cycle.with_rider"
    if cat.startswith("vehicle."):
        return "vehicle.moving" if speed_mps > 0.5 else "vehicle.stopped"
    if cat.startswith("human.pedestrian"):
        return "pedestrian.moving" if speed_mps > 0.3 else "pedestrian.standing"
    return ""


def boxes_at(scene: Scene, t_s: float, lidar_counts: dict[int, int], radar_counts: dict[int, int],
             visibility: dict[int, int]) -> tuple[Box, ...]:
    """Annotation boxes of the annotated bodies within BOX_RANGE_M of the ego that a LiDAR or
    radar point hit (the nuScenes annotation rule)."""
    ego_xy = scene.ego.pose_at(t_s)[:2, 3]
    out = []
    for body in scene.bodies:
        if not body.annotated:
            continue
        T = body.trajectory.pose_at(t_s)
        if np.hypot(*(T[:2, 3] - ego_xy)) > BOX_RANGE_M:
            continue
        n_l, n_r = lidar_counts.get(body.instance_id, 0), radar_counts.get(body.instance_id, 0)
        if n_l + n_r == 0:
            continue
        L, W, H = body.size_lwh_m
        v = body.trajectory.velocity_at(t_s)
        out.append(Box(instance_id=body.instance_id, category=body.category,
                       attribute=attribute_of(body, float(np.hypot(v[0], v[1]))),
                       center_m=T[:3, 3] + np.array([0.0, 0.0, H / 2]), size_wlh_m=(W, L, H),
                       yaw_rad=float(math.atan2(T[1, 0], T[0, 0])), num_lidar_pts=n_l, num_radar_pts=n_r,
                       visibility=visibility.get(body.instance_id, 4), velocity_world_mps=v))
    return tuple(out)


def visibility_levels(frame, scene: Scene, T_world_from_cam: np.ndarray, K: np.ndarray, t_s: float) -> dict[int, int]:
    """nuScenes visibility bin (1..4) per instance from the camera: visible pixels over the area of
    the projected box (its 2-D bounding rectangle x 0.75); instances outside the view get 4."""
    H, W = frame.instance.shape
    ids, counts = np.unique(frame.instance[frame.instance > 0], return_counts=True)
    seen = dict(zip(ids.tolist(), counts.tolist(), strict=True))
    T_cam_from_world = invert_transform(T_world_from_cam)
    out = {}
    for body in scene.bodies:
        if not body.annotated or body.instance_id not in seen:
            continue
        L, Wb, Hb = body.size_lwh_m
        corners = np.array([[x, y, z] for x in (-L / 2, L / 2) for y in (-Wb / 2, Wb / 2) for z in (0, Hb)])
        cw = apply_transform(body.trajectory.pose_at(t_s), corners)
        uv, z, _ = project_points(cw, T_cam_from_world, K, (W, H))
        if (z <= 0.1).any():
            continue
        u0, u1 = np.clip([uv[:, 0].min(), uv[:, 0].max()], 0, W)
        v0, v1 = np.clip([uv[:, 1].min(), uv[:, 1].max()], 0, H)
        area = max((u1 - u0) * (v1 - v0) * 0.75, 1.0)
        ratio = seen[body.instance_id] / area
        out[body.instance_id] = 1 if ratio < 0.4 else 2 if ratio < 0.6 else 3 if ratio < 0.8 else 4
    return out


# ----------------------------------------------------------------------------------------------
# nuScenes


def nuscenes_times(duration_s: float) -> dict[str, np.ndarray]:
    """Sample times (s from scene start) per channel; sensors start slightly staggered."""
    offsets = {"LIDAR_TOP": 0.0, "CAM_FRONT": 0.012, "RADAR_FRONT": 0.031}
    return {ch: np.arange(offsets[ch], duration_s, 1.0 / hz) for ch, hz in NUSCENES_RATES_HZ.items()}


@dataclass
class Capture:
    """What one sensor sample leaves for the tables: lidarseg labels (LiDAR key frames), per-instance point counts
    (LiDAR and radar key frames, for the boxes' num_lidar_pts / num_radar_pts) or visibility levels (camera)."""

    lidarseg: np.ndarray | None = None
    counts: dict[int, int] | None = None
    visibility: dict[int, int] | None = None


class NuscenesSensor(Protocol):
    """A sensor of the synthetic nuScenes rig: ``channel``, file extension and ``capture``, which writes one sample
    at time ``t`` (world frame ``fg``, sensor pose ``T_world_from_sensor``) to ``root / rel`` and returns its
    :class:`Capture` (``key``: the sample is a key frame)."""

    channel: str
    ext: str

    def capture(self, root: Path, rel: str, fg: FrameGeometry, T_world_from_sensor: np.ndarray, scene: Scene,
                t: float, index: int, rng: np.random.Generator, key: bool) -> Capture: ...


@dataclass
class LidarTop:
    """HDL-32E-like LiDAR: ``.pcd.bin`` (x, y, z, intensity 0-255, ring), lidarseg labels on key frames."""

    pattern: object
    seg_of: np.ndarray  # lidarseg index per body
    channel: str = "LIDAR_TOP"
    ext: str = "pcd.bin"

    def capture(self, root, rel, fg, T_world_from_sensor, scene, t, index, rng, key) -> Capture:
        scan = sensors.cast_lidar(fg, T_world_from_sensor, self.pattern, "y", rng)
        data = np.column_stack([scan.points_sensor_m, scan.intensity * 255.0, scan.ring]).astype("<f4")
        atomic_write_bytes(root / rel, data.tobytes())
        if not key:
            return Capture()
        seg = np.where(scan.body >= 0, self.seg_of[np.maximum(scan.body, 0)], 0).astype(np.uint8)
        ids, cnt = np.unique(scan.instance[scan.instance > 0], return_counts=True)
        return Capture(lidarseg=seg, counts=dict(zip(ids.tolist(), cnt.tolist(), strict=True)))


@dataclass
class CamFront:
    """Ray-cast camera: the JPEG, and dense depth and instance ground truth under ``gt/CAM_FRONT/``."""

    K: np.ndarray
    size_wh: tuple[int, int]
    channel: str = "CAM_FRONT"
    ext: str = "jpg"

    def capture(self, root, rel, fg, T_world_from_sensor, scene, t, index, rng, key) -> Capture:
        frame = render_camera(fg, T_world_from_sensor, self.K, self.size_wh, seed=scene.seed * 1000 + index)
        atomic_write_bytes(root / rel, _jpg(frame.rgb))
        d_png, i_png = depth_instance_pngs(frame)
        stem = Path(rel).name[: -len(".jpg")]
        atomic_write_bytes(root / "gt" / self.channel / "depth" / f"{stem}.png", d_png)
        atomic_write_bytes(root / "gt" / self.channel / "instance" / f"{stem}.png", i_png)
        if not key:
            return Capture()
        return Capture(visibility=visibility_levels(frame, scene, T_world_from_sensor, self.K, t))


@dataclass
class RadarFront:
    """The mesh radar (:func:`simradar.synth.radar_mesh.simulate_radar_mesh`) with the simulator's config ``cfg``;
    the density target refers to ``reference_view``."""

    T_ego_from_sensor: np.ndarray
    reference_view: object
    cfg: object
    channel: str = "RADAR_FRONT"
    ext: str = "pcd"

    def capture(self, root, rel, fg, T_world_from_sensor, scene, t, index, rng, key) -> Capture:
        ego = ego_motion_in_sensor(scene, t, self.T_ego_from_sensor)
        res = simulate_radar_mesh(fg, T_world_from_sensor, ego, self.reference_view, self.cfg, rng)
        write_radar_pcd(root / rel, res.records)
        if not key:
            return Capture()
        # direct returns only: a ghost carries its target's instance but lies elsewhere
        inst = res.provenance["instance"][res.provenance["provenance"] == 0]
        ids, cnt = np.unique(inst[inst > 0], return_counts=True)
        return Capture(counts=dict(zip(ids.tolist(), cnt.tolist(), strict=True)))


def nuscenes_rig(scene: Scene, preset: SynthPreset, radar_cfg=None) -> tuple[list[SensorCalibration],
                                                                            list[NuscenesSensor]]:
    """The calibrations and sensors of the synthetic nuScenes rig (CAM_FRONT, LIDAR_TOP, RADAR_FRONT) at a preset's
    resolution; ``radar_cfg`` (a :class:`simradar.config.SimConfig`, default the simulator's defaults) drives the
    mesh radar."""

    cfg = radar_cfg or SimConfig()
    K, size = scaled_camera(sensors.NUSCENES_K_CAM_FRONT, sensors.NUSCENES_CAM_WH, preset.camera_scale)
    calibs = [
        SensorCalibration("CAM_FRONT", "camera", sensors.NUSCENES_T_EGO_FROM_CAM_FRONT, K, size),
        SensorCalibration("LIDAR_TOP", "lidar", sensors.NUSCENES_T_EGO_FROM_LIDAR_TOP),
        SensorCalibration("RADAR_FRONT", "radar", sensors.NUSCENES_T_EGO_FROM_RADAR_FRONT),
    ]
    T_es = {c.channel: c.T_ego_from_sensor for c in calibs}
    view = CameraView(K=K, size_wh=size, T_cam_from_radar=invert_transform(T_es["CAM_FRONT"]) @ T_es["RADAR_FRONT"])
    ref_K, ref_wh = scaled_camera(sensors.NUSCENES_K_CAM_FRONT, sensors.NUSCENES_CAM_WH, 1.0)
    ref_K = np.diag([cfg.density.reference_wh[0] / ref_wh[0], cfg.density.reference_wh[1] / ref_wh[1], 1.0]) @ ref_K
    seg_of = np.array([LIDARSEG_INDEX.get(b.category, LIDARSEG_INDEX["static.other"]) for b in scene.bodies], np.uint8)
    rig: list[NuscenesSensor] = [
        LidarTop(sensors.reduced(sensors.hdl32e(), preset.lidar_beam_stride, preset.lidar_azimuth_factor), seg_of),
        CamFront(K, size),
        RadarFront(T_es["RADAR_FRONT"], replace(view, K=ref_K, size_wh=cfg.density.reference_wh), cfg),
    ]
    return calibs, rig


def samples_per_scene(fmt: str, seconds: float) -> int:
    """How many sensor samples (nuScenes: every channel's samples and sweeps; KITTI: frames) one scene renders,
    the unit of ``simradar synth``'s progress."""
    if fmt == "nuscenes":
        return sum(len(ts) for ts in nuscenes_times(seconds).values())
    if fmt == "kitti":
        return len(np.arange(0.0, seconds, 1.0 / KITTI_HZ))
    raise ValueError(f"fmt must be nuscenes or kitti, got {fmt!r}")


def render_nuscenes_scene(scene: Scene, scene_index: int, root: Path, preset: SynthPreset,
                          radar_cfg=None) -> SceneRecording:
    """Render and write every sensor sample of one scene under the dataroot (each at its own time, sensor by
    sensor); return its recording."""

    log = f"nsynth-{scene.seed:06d}"
    t0_us = BASE_TIMESTAMP_US + scene_index * 3_600_000_000
    calibs, rig = nuscenes_rig(scene, preset, radar_cfg)
    T_es = {c.channel: c.T_ego_from_sensor for c in calibs}
    times = nuscenes_times(scene.duration_s)
    lidar_key = np.arange(0, len(times["LIDAR_TOP"]), int(round(NUSCENES_RATES_HZ["LIDAR_TOP"] / KEY_FRAME_HZ)))
    key_times = times["LIDAR_TOP"][lidar_key]
    key_index = {}  # (channel, sample index) -> key frame index
    for ch, ts in times.items():
        for k, tk in enumerate(key_times):
            key_index[(ch, int(np.argmin(np.abs(ts - tk))))] = k
    samples: list[SensorSample] = []
    captured: dict[str, dict[int, Capture]] = {s.channel: {} for s in rig}
    for sensor in rig:
        ch = sensor.channel
        for i, t in enumerate(times[ch]):
            ts_us = t0_us + int(round(t * 1e6))
            k = key_index.get((ch, i), -1)
            rel = f"{'samples' if k >= 0 else 'sweeps'}/{ch}/{log}__{ch}__{ts_us}.{sensor.ext}"
            T_we = scene.ego.pose_at(t)
            cap = sensor.capture(root, rel, FrameGeometry(scene, t), T_we @ T_es[ch], scene, t, i,
                                 sweep_rng(scene.seed, rel), k >= 0)
            if k >= 0:
                captured[ch][k] = cap
            samples.append(SensorSample(ch, ts_us, T_we, rel, k, cap.lidarseg))
            tick()

    def stat(ch: str, k: int, field_name: str) -> dict[int, int]:
        cap = captured.get(ch, {}).get(k)
        return (getattr(cap, field_name) if cap is not None else None) or {}

    key_frames = tuple(
        KeyFrame(timestamp_us=t0_us + int(round(tk * 1e6)),
                 boxes=boxes_at(scene, float(tk), stat("LIDAR_TOP", k, "counts"), stat("RADAR_FRONT", k, "counts"),
                                stat("CAM_FRONT", k, "visibility")))
        for k, tk in enumerate(key_times))
    return SceneRecording(name=scene.name, description=scene.description, condition=scene.condition,
                          log_location="synthetic-town", date_captured="2025-12-13", calibrations=tuple(calibs),
                          key_frames=key_frames, samples=tuple(samples))


# ----------------------------------------------------------------------------------------------
# KITTI raw

KITTI_DATE = "2011_09_26"  # the calibration used is that date's; drives are numbered per scene
KITTI_HZ = 10.0
EARTH_RADIUS_M = 6378137.0  # pykitti's Mercator scale
LAT0_DEG, LON0_DEG, ALT0_M = 49.015003823272, 8.4342971002335, 116.43032836914


def kitti_calibration(preset: SynthPreset):
    """(calib texts {name: text}, KittiCameraCalib) for the preset's image size: the official
    2011_09_26 numbers with P_rect / S_rect scaled to the rendered resolution."""

    s = preset.camera_scale
    lines = []
    for line in demo._CAM_TO_CAM.splitlines():
        key, _, val = line.partition(":")
        if key.startswith("S_rect"):
            w, h = (float(x) for x in val.split())
            val = f" {round(w * s):.6e} {round(h * s):.6e}"
        elif key.startswith("P_rect"):
            P = np.array([float(x) for x in val.split()]).reshape(3, 4)
            P[:2] *= np.array([[round(1242 * s) / 1242], [round(375 * s) / 375]])
            val = " " + " ".join(f"{x:.6e}" for x in P.ravel())
        lines.append(f"{key}:{val}" if _ else line)
    texts = {"calib_cam_to_cam.txt": "\n".join(lines) + "\n", "calib_velo_to_cam.txt": demo._VELO_TO_CAM,
             "calib_imu_to_velo.txt": demo._IMU_TO_VELO}
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        for name, text in texts.items():
            (Path(d) / name).write_text(text)
        calib = load_raw_calib(d)
    return texts, calib


def _timestamp_line(t_s: float, scene_index: int) -> str:
    ns = int(round((8 * 3600 + scene_index * 600 + t_s) * 1e9))
    sec, frac = divmod(ns, 1_000_000_000)
    return f"{KITTI_DATE.replace('_', '-')} {sec // 3600:02d}:{sec // 60 % 60:02d}:{sec % 60:02d}.{frac:09d}\n"


def oxts_line(scene: Scene, t_s: float, T_world_from_imu0: np.ndarray, T_ego_from_imu: np.ndarray) -> str:
    """One OXTS packet consistent with the ego motion: position through pykitti's Mercator
    projection (so pykitti's T_w_imu reproduces the IMU pose relative to frame 0), level attitude,
    yaw = heading, velocities and angular rates in the IMU frame."""
    T_wi = scene.ego.pose_at(t_s) @ T_ego_from_imu
    p = invert_transform(T_world_from_imu0) @ np.append(T_wi[:3, 3], 1.0)
    yaw0 = math.atan2(T_world_from_imu0[1, 0], T_world_from_imu0[0, 0])
    yaw = math.atan2(T_wi[1, 0], T_wi[0, 0]) - yaw0
    scale = math.cos(math.radians(LAT0_DEG))
    mx0 = scale * math.radians(LON0_DEG) * EARTH_RADIUS_M
    my0 = scale * EARTH_RADIUS_M * math.log(math.tan(math.radians(90.0 + LAT0_DEG) / 2.0))
    lon = math.degrees((mx0 + p[0]) / (scale * EARTH_RADIUS_M))
    lat = math.degrees(2.0 * math.atan(math.exp((my0 + p[1]) / (scale * EARTH_RADIUS_M)))) - 90.0
    v_world = scene.ego.velocity_at(t_s)
    c0, s0 = math.cos(-yaw0), math.sin(-yaw0)
    v_enu = np.array([c0 * v_world[0] - s0 * v_world[1], s0 * v_world[0] + c0 * v_world[1], 0.0])
    v_imu = T_wi[:3, :3].T @ v_world
    w = scene.ego.yaw_rate_at(t_s)
    dt = 0.05
    a_world = (scene.ego.velocity_at(t_s + dt) - scene.ego.velocity_at(t_s - dt)) / (2 * dt)
    a_imu = T_wi[:3, :3].T @ a_world
    vals = [lat, lon, ALT0_M + p[2], 0.0, 0.0, yaw, v_enu[1], v_enu[0], v_imu[0], v_imu[1], v_imu[2],
            a_imu[0], a_imu[1], a_imu[2] + 9.81, a_imu[0], a_imu[1], a_imu[2] + 9.81,
            0.0, 0.0, w, 0.0, 0.0, w, 0.05, 0.02, 4, 11, 6, 6, 6]
    return " ".join(repr(float(x)) if i < 25 else str(int(x)) for i, x in enumerate(vals)) + "\n"


def render_kitti_scene(scene: Scene, scene_index: int, root: Path, preset: SynthPreset) -> Path:
    """Write one KITTI raw drive (image_02, velodyne_points, oxts, timestamps, tracklets, and
    gt/ depth and instance maps) for the scene; returns the drive folder."""

    texts, calib = kitti_calibration(preset)
    date_dir = root / KITTI_DATE
    for name, text in texts.items():
        atomic_write_bytes(date_dir / name, text.encode())
    drive = date_dir / f"{KITTI_DATE}_drive_{scene_index + 1:04d}_sync"
    rig = sensors.kitti_rig(calib)
    pattern = sensors.reduced(sensors.hdl64e(), preset.lidar_beam_stride, preset.lidar_azimuth_factor)
    times = np.arange(0.0, scene.duration_s, 1.0 / KITTI_HZ)
    T_wi0 = scene.ego.pose_at(0.0) @ rig.T_ego_from_imu
    stamps = "".join(_timestamp_line(t, scene_index) for t in times)
    for sensor in ("image_02", "velodyne_points", "oxts"):
        atomic_write_bytes(drive / sensor / "timestamps.txt", stamps.encode())
    tracks: dict[int, dict] = {}
    for k, t in enumerate(times):
        T_we = scene.ego.pose_at(t)
        fg = FrameGeometry(scene, t)
        rng = sweep_rng(scene.seed, f"kitti/{scene.name}/{k}")
        T_wv = T_we @ rig.T_ego_from_velo
        scan = sensors.cast_lidar(fg, T_wv, pattern, "x", rng)
        data = np.column_stack([scan.points_sensor_m, scan.intensity]).astype("<f4")
        atomic_write_bytes(drive / "velodyne_points" / "data" / f"{k:010d}.bin", data.tobytes())
        frame = render_camera(fg, T_we @ rig.T_ego_from_cam2, calib.K_cam2, calib.image_wh, seed=scene.seed * 1000 + k)
        atomic_write_bytes(drive / "image_02" / "data" / f"{k:010d}.png", _png_rgb(frame.rgb))
        tick()
        d_png, i_png = depth_instance_pngs(frame)
        # the KITTI depth-completion layout (dense here: the renderer's true depth)
        atomic_write_bytes(drive / "proj_depth" / "groundtruth" / "image_02" / f"{k:010d}.png", d_png)
        atomic_write_bytes(drive / "gt" / "instance_02" / f"{k:010d}.png", i_png)
        oxts = oxts_line(scene, t, T_wi0, rig.T_ego_from_imu)
        atomic_write_bytes(drive / "oxts" / "data" / f"{k:010d}.txt", oxts.encode())
        T_vw = invert_transform(T_wv)
        hit_ids = set(np.unique(scan.instance[scan.instance > 0]).tolist())
        for body in scene.bodies:
            if not body.annotated:
                continue
            tr = tracks.get(body.instance_id)
            if tr is None and body.instance_id not in hit_ids:
                continue
            T_b = body.trajectory.pose_at(t)
            p = T_vw[:3, :3] @ T_b[:3, 3] + T_vw[:3, 3]
            hd = T_vw[:3, :3] @ T_b[:3, 0]
            if tr is None:
                L, W, H = body.size_lwh_m
                kitti_type = kitti_object_type(body.category)
                tr = tracks[body.instance_id] = {"type": kitti_type, "h": H, "w": W, "l": L, "first_frame": k,
                                                 "poses": []}
            if tr["first_frame"] + len(tr["poses"]) == k:
                tr["poses"].append((p[0], p[1], p[2], 0.0, 0.0, math.atan2(hd[1], hd[0])))
    atomic_write_bytes(drive / "tracklet_labels.xml", tracklet_xml(list(tracks.values())).encode())
    return drive


def kitti_object_type(category: str) -> str:
    table = (("vehicle.car", "Car"), ("vehicle.truck", "Truck"), ("vehicle.bus", "Tram"),
             ("vehicle.bicycle", "Cyclist"), ("vehicle.motorcycle", "Cyclist"), ("human.pedestrian", "Pedestrian"))
    for prefix, name in table:
        if category.startswith(prefix):
            return name
    return "Misc"
