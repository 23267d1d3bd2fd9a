"""nuScenes as a simulator source: LIDAR_TOP sweeps with box classes and velocities, ego motion
from ego poses, RADAR_FRONT and CAM_FRONT calibration, all through the nuscenes-devkit.

Frames: points stay in the LIDAR_TOP sensor frame; `T_radar_from_lidar` maps them into the
RADAR_FRONT sensor frame of the same sample (both calibrations at the LiDAR's ego pose).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from simradar.errors import UserError
from simradar.geometry import (
    affine_rows,
    apply_transform,
    invert_transform,
    matmul_portable,
    points_in_oriented_boxes,
    rotate_vectors,
)
from simradar.io.nuscenes import T_from_pose_record, T_global_from_sensor, read_lidar_top
from simradar.stages.mount import NUSCENES_T_EGO_FROM_RADAR_FRONT
from simradar.stages.static_map import voxel_downsample
from simradar.sweep import UNKNOWN_CLASS, CameraView, EgoMotion, LidarSweep, ObjectBoxes, class_id_from_name

NUSCENES_IMAGE_WH = (1600, 900)


def sim_file_name(lidar_filename: str) -> str:
    """'samples/LIDAR_TOP/X.pcd.bin' -> 'X.pcd' (the LiDAR file name stem plus .pcd)."""
    name = Path(lidar_filename).name
    return name[: -len(".pcd.bin")] + ".pcd" if name.endswith(".pcd.bin") else Path(name).stem + ".pcd"


def lidar_tokens(nusc) -> list[str]:
    """All LIDAR_TOP sample_data tokens (key frames and sweeps), sorted by timestamp."""
    recs = [sd for sd in nusc.sample_data if sd["channel"] == "LIDAR_TOP"]
    return [sd["token"] for sd in sorted(recs, key=lambda sd: (sd["timestamp"], sd["token"]))]


def _sensor_record(nusc, sample_token: str, channel: str):
    sample = nusc.get("sample", sample_token)
    tok = sample["data"].get(channel)
    return None if tok is None else nusc.get("sample_data", tok)


def ego_motion_ego_frame(nusc, sd_token: str) -> tuple[np.ndarray, np.ndarray]:
    """(velocity_mps, angular_velocity_rps) of the ego frame at a sample_data, in the ego frame,
    by central differences of the ego poses of the neighbouring records of the same channel."""
    sd = nusc.get("sample_data", sd_token)
    prev_sd = nusc.get("sample_data", sd["prev"]) if sd["prev"] else sd
    next_sd = nusc.get("sample_data", sd["next"]) if sd["next"] else sd
    if prev_sd["token"] == next_sd["token"]:
        return np.zeros(3), np.zeros(3)
    Ta = T_from_pose_record(nusc.get("ego_pose", prev_sd["ego_pose_token"]))
    Tb = T_from_pose_record(nusc.get("ego_pose", next_sd["ego_pose_token"]))
    T = T_from_pose_record(nusc.get("ego_pose", sd["ego_pose_token"]))
    dt = (next_sd["timestamp"] - prev_sd["timestamp"]) * 1e-6
    v_global = (Tb[:3, 3] - Ta[:3, 3]) / dt
    dR = Rotation.from_matrix(matmul_portable(Ta[:3, :3].T, Tb[:3, :3])).as_rotvec() / dt  # body rates, frame a
    return matmul_portable(T[:3, :3].T, v_global), dR


def _instance_index(nusc) -> dict[str, int]:
    """instance token -> row of instance.json, built once per NuScenes object."""
    cached = getattr(nusc, "_simradar_instance_index", None)
    if cached is None:
        cached = {rec["token"]: i for i, rec in enumerate(nusc.instance)}
        nusc._simradar_instance_index = cached
    return cached


@dataclass(frozen=True)
class NuscenesFrame:
    key: str
    lidar: LidarSweep
    T_radar_from_lidar: np.ndarray
    ego: EgoMotion
    view: CameraView
    n_boxes: int


def reference_view(nusc, sample_token: str, T_ego_from_radar: np.ndarray,
                   reference_wh: tuple[int, int]) -> CameraView:
    """CAM_FRONT resized (no crop, as the R4Dyn group does) to the reference size."""
    cam = _sensor_record(nusc, sample_token, "CAM_FRONT")
    if cam is None:
        raise UserError(f"sample {sample_token} has no CAM_FRONT record")
    cs = nusc.get("calibrated_sensor", cam["calibrated_sensor_token"])
    K = np.array(cs["camera_intrinsic"], float)
    W, H = cam.get("width") or NUSCENES_IMAGE_WH[0], cam.get("height") or NUSCENES_IMAGE_WH[1]
    sx, sy = reference_wh[0] / W, reference_wh[1] / H
    K = matmul_portable(np.diag([sx, sy, 1.0]), K)
    T_cam_from_radar = matmul_portable(invert_transform(T_from_pose_record(cs)), T_ego_from_radar)
    return CameraView(K=K, size_wh=tuple(reference_wh), T_cam_from_radar=T_cam_from_radar)


#: (dataroot, table set, scene token, voxel) -> (global xyz (M,3), reflectance (M,)); the last two scenes
_STATIC_MAPS: dict[tuple[str, str, str, float], tuple[np.ndarray, np.ndarray]] = {}


def scene_static_map(nusc, scene_token: str, voxel_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The scene's static map: the unlabelled LIDAR_TOP points (outside every annotated box of a class) of all its
    key frames, in the global frame (metres), one point per ``voxel_m`` voxel; with their reflectance. Cached per
    scene. Read without :func:`load_frame` (no velocities, camera view or ego motion); the same bytes, and about as
    fast (0.87-1.17x in two runs, 2026-12-25): reading the 40 sweeps and the box test are its time."""

    key = (str(Path(nusc.dataroot).resolve()), str(nusc.version), scene_token, float(voxel_m))
    if key not in _STATIC_MAPS:
        pts, inten = [], []
        tok = nusc.get("scene", scene_token)["first_sample_token"]
        while tok:
            sample = nusc.get("sample", tok)
            lidar = sample["data"].get("LIDAR_TOP")
            if lidar:
                sd = nusc.get("sample_data", lidar)
                xyz_lidar, intensity = read_lidar_points(nusc, sd)
                T_global_from_lidar = T_global_from_sensor(nusc, sd)
                keep = np.ones(len(xyz_lidar), dtype=bool)
                boxes = nusc.get_boxes(lidar)
                if boxes:  # unlabelled as load_frame labels: outside every box, or in one of a category without a class
                    centers, sizes, rotations = boxes_in_lidar(boxes, invert_transform(T_global_from_lidar))
                    which = points_in_oriented_boxes(xyz_lidar, centers, sizes, rotations=rotations)
                    box_class = np.array([class_id_from_name(b.name) for b in boxes] + [UNKNOWN_CLASS], np.int16)
                    keep = box_class[which] == UNKNOWN_CLASS  # which = -1 picks the appended UNKNOWN_CLASS
                pts.append(apply_transform(T_global_from_lidar, xyz_lidar[keep].astype(float)))
                inten.append(intensity[keep])
            tok = sample["next"]
        xyz = np.concatenate(pts) if pts else np.zeros((0, 3))
        refl = np.concatenate(inten) if inten else np.zeros(0)
        first = voxel_downsample(xyz, voxel_m)
        if len(_STATIC_MAPS) >= 2:
            _STATIC_MAPS.pop(next(iter(_STATIC_MAPS)))
        map_xyz, map_refl = xyz[first], refl[first]
        for a in (map_xyz, map_refl):  # every sweep of the scene holds these very arrays: none may write to them
            a.setflags(write=False)
        _STATIC_MAPS[key] = (map_xyz, map_refl)
    return _STATIC_MAPS[key]


def read_lidar_points(nusc, sd: dict) -> tuple[np.ndarray, np.ndarray]:
    """A LIDAR_TOP ``sample_data`` record's points (N,3) float32 in its sensor frame (metres) and their intensity (N,)
    in [0, 1]."""
    raw = read_lidar_top(Path(nusc.dataroot) / sd["filename"])
    return (np.ascontiguousarray(raw[:, :3], dtype=np.float32),
            np.clip(raw[:, 3].astype(np.float64) / 255.0, 0.0, 1.0))


def boxes_in_lidar(boxes, T_lidar_from_global: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centres (B,3) m, sizes (B,3) length-width-height m, rotations (B,3,3)) of devkit boxes (global frame) in
    the LiDAR frame. Full box orientation: LIDAR_TOP is tilted ~1-2 deg against the upright boxes."""
    R = T_lidar_from_global[:3, :3]
    centers = affine_rows(np.stack([box.center for box in boxes]), R, T_lidar_from_global[:3, 3])
    # scipy's quaternion -> matrix, not pyquaternion's (a 4x4 BLAS product: last bits per CPU)
    box_R = Rotation.from_quat(np.stack([np.roll(box.orientation.elements, -1) for box in boxes])).as_matrix()
    rotations = matmul_portable(R, box_R)
    sizes = np.stack([[box.wlh[1], box.wlh[0], box.wlh[2]] for box in boxes])  # wlh -> lwh
    return centers, sizes, rotations


def load_frame(nusc, sd_token: str, reference_wh: tuple[int, int],
               T_ego_from_radar_mount: np.ndarray | None = None, static_map_voxel_m: float = 0.0) -> NuscenesFrame:
    """One LIDAR_TOP sweep as a simulation input. The radar sits where the sample's RADAR_FRONT is calibrated
    (the rig default without one), or at ``T_ego_from_radar_mount`` (4x4, ego frame, metres) when given.
    ``static_map_voxel_m`` > 0 attaches the scene's static map (:func:`scene_static_map`, global frame, the cached
    read-only arrays) with its transform into this sweep's frame; the radar's field of view bounds it (the ARS 408's
    250 m; a cut at 300 m from the LiDAR before 2026-12-25)."""
    sd = nusc.get("sample_data", sd_token)
    pts, intensity = read_lidar_points(nusc, sd)
    cs_lidar = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
    T_ego_from_lidar = T_from_pose_record(cs_lidar)
    ego_pose = nusc.get("ego_pose", sd["ego_pose_token"])
    T_global_from_ego = T_from_pose_record(ego_pose)
    if T_ego_from_radar_mount is not None:
        T_ego_from_radar = np.asarray(T_ego_from_radar_mount, dtype=np.float64)
    else:
        radar_sd = _sensor_record(nusc, sd["sample_token"], "RADAR_FRONT")
        T_ego_from_radar = (T_from_pose_record(nusc.get("calibrated_sensor", radar_sd["calibrated_sensor_token"]))
                            if radar_sd is not None else NUSCENES_T_EGO_FROM_RADAR_FRONT)
    T_radar_from_lidar = matmul_portable(invert_transform(T_ego_from_radar), T_ego_from_lidar)

    # Boxes at the LiDAR timestamp (interpolated for sweeps), into the LiDAR frame.
    velocity = np.zeros(pts.shape)
    class_id = np.full(len(pts), UNKNOWN_CLASS, dtype=np.int16)
    instance = np.full(len(pts), -1, dtype=np.int32)
    T_lidar_from_global = invert_transform(matmul_portable(T_global_from_ego, T_ego_from_lidar))
    boxes = nusc.get_boxes(sd_token)
    object_boxes = None
    if boxes:
        inst_index = _instance_index(nusc)
        centers, sizes, rotations = boxes_in_lidar(boxes, T_lidar_from_global)
        which = points_in_oriented_boxes(pts, centers, sizes, rotations=rotations)
        anns = [nusc.get("sample_annotation", box.token) for box in boxes]
        v_global = np.nan_to_num(np.stack([nusc.box_velocity(box.token) for box in boxes]), nan=0.0)
        v_boxes = rotate_vectors(T_lidar_from_global, v_global)
        inside = which >= 0
        box_class = np.array([class_id_from_name(a["category_name"]) for a in anns], np.int16)
        box_instance = np.array([inst_index.get(a["instance_token"], -1) for a in anns], np.int32)
        velocity[inside] = v_boxes[which[inside]]
        class_id[inside] = box_class[which[inside]]
        instance[inside] = box_instance[which[inside]]
        object_boxes = ObjectBoxes(centers_m=centers, sizes_lwh_m=sizes, rotations=rotations, class_id=box_class,
                                   instance=box_instance, velocity_mps=v_boxes,
                                   lidar_points=np.bincount(which[inside], minlength=len(boxes)))

    v_ego, w_ego = ego_motion_ego_frame(nusc, sd_token)
    R_radar_from_ego = T_ego_from_radar[:3, :3].T
    ego = EgoMotion(
        velocity_mps=matmul_portable(R_radar_from_ego, v_ego),
        angular_velocity_rps=matmul_portable(R_radar_from_ego, w_ego),
        lever_arm_m=matmul_portable(R_radar_from_ego, T_ego_from_radar[:3, 3]),
    )
    map_xyz = map_refl = None
    if static_map_voxel_m > 0:  # the global frame's map, moved once per sweep by the stage that reads it
        scene = nusc.get("sample", sd["sample_token"])["scene_token"]
        map_xyz, map_refl = scene_static_map(nusc, scene, static_map_voxel_m)
    sweep = LidarSweep(points_m=pts, intensity=intensity, velocity_mps=velocity, class_id=class_id,
                       instance=instance, frame="LIDAR_TOP", timestamp_s=sd["timestamp"] * 1e-6,
                       boxes=object_boxes, static_map_m=map_xyz, static_map_intensity=map_refl,
                       T_sweep_from_map=None if map_xyz is None else T_lidar_from_global)
    view = reference_view(nusc, sd["sample_token"], T_ego_from_radar, reference_wh)
    return NuscenesFrame(key=sim_file_name(sd["filename"]), lidar=sweep, T_radar_from_lidar=T_radar_from_lidar,
                         ego=ego, view=view, n_boxes=len(boxes))
