"""KITTI sources: raw drives (ROOT/YYYY_MM_DD/YYYY_MM_DD_drive_XXXX_sync) and the object benchmark.

A `KittiFrame` carries one velodyne sweep as a `LidarSweep` in the velodyne frame, the OXTS packet
of that frame and the camera-2 calibration. For raw drives with tracklet_labels.xml, points inside
a tracklet box get the box's class, track index and over-ground velocity (velodyne axes).
"""

from __future__ import annotations

import functools
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from simradar.errors import UserError
from simradar.geometry import matmul_portable, rotate_vectors
from simradar.io.kitti import (
    FRAME_PERIOD_S,
    BoxState,
    KittiCameraCalib,
    OxtsMotion,
    Tracklet,
    boxes_at_frame,
    load_object_calib,
    load_raw_calib,
    points_in_boxes,
    read_oxts_motion,
    read_oxts_world_poses,
    read_timestamps,
    read_tracklets,
    read_velodyne_bin,
    world_from_velo_poses,
)
from simradar.sweep import EgoMotion, LidarSweep

VELO_FRAME = "velodyne"
_DATE_RE = re.compile(r"^\d{4}_\d{2}_\d{2}$")
_DRIVE_RE = re.compile(r"^(\d{4}_\d{2}_\d{2})_drive_(\d{4})_sync$")
_FRAME_RE = re.compile(r"^\d{10}$")
_OBJECT_SPLITS = ("training", "testing")


# ----------------------------------------------------------------------------------------------
# Raw drives


@dataclass(frozen=True)
class RawDrive:
    """One synced KITTI raw drive.

    date 'YYYY_MM_DD'; drive 4-digit string; path the DATE_drive_XXXX_sync folder; frame_names the
    sorted 10-digit stems of velodyne_points/data/*.bin; timestamps_s (len(frame_names),) seconds
    (velodyne_points/timestamps.txt, else oxts/timestamps.txt, else frame number * 0.1 s; see
    simradar.io.kitti.read_timestamps for the time origin); timestamps_source names which.
    """

    date: str
    drive: str
    path: Path
    calib: KittiCameraCalib
    frame_names: list[str]
    timestamps_s: np.ndarray
    timestamps_source: str = "frame_index"

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def tracklets_path(self) -> Path:
        return self.path / "tracklet_labels.xml"

    def velodyne_path(self, frame_index: int) -> Path:
        return self.path / "velodyne_points" / "data" / f"{frame_index:010d}.bin"

    def oxts_path(self, frame_index: int) -> Path:
        return self.path / "oxts" / "data" / f"{frame_index:010d}.txt"


def normalise_drive(drive: int | str) -> str:
    """'0001' from 1, '1', '0001' or '2011_09_26_drive_0001_sync'."""
    if isinstance(drive, str):
        m = _DRIVE_RE.match(drive)
        text = m.group(2) if m else drive.strip()
        if not text.isdigit() or len(text) > 4:
            raise UserError(f"drive {drive!r} is not a drive number (e.g. 1 or '0001')")
        return f"{int(text):04d}"
    if isinstance(drive, bool) or not isinstance(drive, int | np.integer) or not 0 <= int(drive) <= 9999:
        raise UserError(f"drive {drive!r} is not a drive number (e.g. 1 or '0001')")
    return f"{int(drive):04d}"


def _frame_timestamps(drive_dir: Path, frame_names: list[str]) -> tuple[np.ndarray, str]:
    numbers = np.array([int(n) for n in frame_names], dtype=np.int64)
    for source in ("velodyne_points", "oxts"):
        path = drive_dir / source / "timestamps.txt"
        if path.is_file():
            stamps = read_timestamps(path)
            if len(numbers) and numbers.max() >= len(stamps):
                raise UserError(f"{len(stamps)} timestamps but a scan numbered {int(numbers.max())}", path)
            return stamps[numbers], source
    return numbers * FRAME_PERIOD_S, "frame_index"


def _scan_drive(date_dir: Path, drive_dir: Path, calib: KittiCameraCalib) -> RawDrive:
    m = _DRIVE_RE.match(drive_dir.name)
    assert m is not None
    data = drive_dir / "velodyne_points" / "data"
    if not data.is_dir():
        raise UserError("drive has no velodyne_points/data folder", drive_dir)
    names = sorted(p.stem for p in data.glob("*.bin") if _FRAME_RE.match(p.stem))
    stamps, source = _frame_timestamps(drive_dir, names)
    return RawDrive(date=m.group(1), drive=m.group(2), path=drive_dir, calib=calib, frame_names=names,
                    timestamps_s=stamps, timestamps_source=source)


def _drive_dirs(date_dir: Path) -> list[Path]:
    return sorted(p for p in date_dir.iterdir()
                  if p.is_dir() and (m := _DRIVE_RE.match(p.name)) and m.group(1) == date_dir.name)


def find_raw_drives(root: str | os.PathLike, date: str | None = None,
                    drive: int | str | None = None) -> list[RawDrive]:
    """Synced drives under a KITTI raw root (ROOT/YYYY_MM_DD/YYYY_MM_DD_drive_XXXX_sync), sorted.

    `root` may also be a date folder itself. `date` ('2011_09_26') and `drive` (1 or '0001')
    filter; asking for one that is not there is a UserError, as is a root without any drive.
    """
    root = Path(root)
    if not root.is_dir():
        raise UserError("KITTI raw root not found", root)
    if _DATE_RE.match(root.name) and _drive_dirs(root):
        root = root.parent
    layout = "wrong layout: expected ROOT/YYYY_MM_DD/YYYY_MM_DD_drive_XXXX_sync"
    date_dirs = {p.name: p for p in sorted(root.iterdir()) if p.is_dir() and _DATE_RE.match(p.name)}
    date_dirs = {k: v for k, v in date_dirs.items() if _drive_dirs(v)}
    if not date_dirs:
        raise UserError(layout, root)
    if date is not None:
        if date not in date_dirs:
            raise UserError(f"no date folder {date!r} with drives (have: {', '.join(date_dirs)})", root)
        date_dirs = {date: date_dirs[date]}
    want = None if drive is None else normalise_drive(drive)
    drives: list[RawDrive] = []
    for date_dir in date_dirs.values():
        dirs = [d for d in _drive_dirs(date_dir) if want is None or _DRIVE_RE.match(d.name).group(2) == want]
        if not dirs:
            continue
        calib = load_raw_calib(date_dir)
        drives.extend(_scan_drive(date_dir, d, calib) for d in dirs)
    if not drives:
        raise UserError(f"no drive {want} under the date folders {', '.join(date_dirs)}", root)
    return drives


@functools.lru_cache(maxsize=8)
def _tracklets_cached(path: str, mtime_ns: int) -> tuple[Tracklet, ...]:
    return tuple(read_tracklets(path))


@functools.lru_cache(maxsize=8)
def _world_poses_cached(oxts_dir: str, mtime_ns: int, n_files: int) -> dict[int, np.ndarray]:
    """T_world_from_imu by frame number for every oxts/data/*.txt (pykitti's ENU world)."""
    paths = sorted(p for p in Path(oxts_dir).glob("*.txt") if _FRAME_RE.match(p.stem))
    poses = read_oxts_world_poses(paths)
    return {int(p.stem): T for p, T in zip(paths, poses, strict=True)}


def drive_world_poses(drive: RawDrive) -> dict[int, np.ndarray] | None:
    """T_world_from_velo (4,4) by frame number from the drive's OXTS files, None without them."""
    oxts_dir = drive.path / "oxts" / "data"
    if not oxts_dir.is_dir():
        return None
    n = sum(1 for _ in oxts_dir.glob("*.txt"))
    if n == 0:
        return None
    T_w_imu = _world_poses_cached(str(oxts_dir), oxts_dir.stat().st_mtime_ns, n)
    return {k: world_from_velo_poses(T, drive.calib.T_velo_from_imu) for k, T in T_w_imu.items()}


def drive_tracklets(drive: RawDrive) -> list[Tracklet]:
    """The drive's tracklets (parsed once per file version), [] without tracklet_labels.xml."""
    path = drive.tracklets_path
    if path.exists() and not path.is_file():
        raise UserError("tracklet_labels.xml is not a file", path)
    if not path.is_file():
        return []
    return list(_tracklets_cached(str(path), path.stat().st_mtime_ns))


def _frame_boxes(drive: RawDrive, frame_index: int) -> list[BoxState]:
    tracklets = [t for t in drive_tracklets(drive) if t.covers(frame_index)]
    if not tracklets:
        return []
    poses = drive_world_poses(drive)
    if poses is not None:
        needed = {frame_index - 1, frame_index, frame_index + 1}
        needed = {f for f in needed if any(t.covers(f) for t in tracklets)}
        if not needed <= poses.keys():
            poses = None  # partial OXTS: fall back to relative-frame differences
    return boxes_at_frame(tracklets, frame_index, FRAME_PERIOD_S, poses)


# ----------------------------------------------------------------------------------------------
# Frames


@dataclass(frozen=True)
class KittiFrame:
    """One KITTI sweep with its context.

    key a stable id ('2011_09_26_drive_0001_sync/0000000005' or 'training/000005'); lidar the scan
    in the velodyne frame (velocity_mps over ground, velodyne axes); oxts the frame's OXTS packet
    or None; calib camera-2 calibration; timestamp_s seconds (0 for the object benchmark);
    boxes the annotated tracklet boxes of this frame (velodyne frame), empty when unlabelled.
    """

    key: str
    lidar: LidarSweep
    oxts: OxtsMotion | None
    calib: KittiCameraCalib
    timestamp_s: float
    boxes: list[BoxState] = field(default_factory=list)


def labelled_sweep(points_velo_m: np.ndarray, reflectance: np.ndarray, boxes: list[BoxState],
                   timestamp_s: float) -> LidarSweep:
    """LidarSweep in the velodyne frame; points inside a box get its class, track, ground velocity."""
    sweep = LidarSweep.from_points(points_velo_m, reflectance, frame=VELO_FRAME, timestamp_s=timestamp_s)
    if not boxes:
        return sweep
    idx = points_in_boxes(sweep.points_m, boxes)
    inside = idx >= 0
    velocity = sweep.velocity_mps.copy()
    class_id = sweep.class_id.copy()
    instance = sweep.instance.copy()
    velocity[inside] = np.stack([b.velocity_over_ground_velo_mps for b in boxes])[idx[inside]]
    class_id[inside] = np.array([b.class_id for b in boxes], dtype=np.int16)[idx[inside]]
    instance[inside] = np.array([b.track_index for b in boxes], dtype=np.int32)[idx[inside]]
    return LidarSweep(points_m=sweep.points_m, intensity=sweep.intensity, velocity_mps=velocity,
                      class_id=class_id, instance=instance, frame=VELO_FRAME, timestamp_s=timestamp_s)


def load_raw_frame(drive: RawDrive, frame_index: int) -> KittiFrame:
    """Frame `frame_index` (the number in the 10-digit file name) of a raw drive.

    oxts is read from oxts/data/{frame_index:010d}.txt when present. Box velocities are over
    ground when the drive's OXTS files cover the frames differenced, else relative to the sensor
    (see simradar.io.kitti.boxes_at_frame).
    """
    name = f"{int(frame_index):010d}"
    try:
        pos = drive.frame_names.index(name)
    except ValueError:
        raise UserError(f"no velodyne scan {name}.bin in this drive", drive.path) from None
    points, reflectance = read_velodyne_bin(drive.velodyne_path(int(frame_index)))
    oxts_path = drive.oxts_path(int(frame_index))
    if not oxts_path.is_file() and oxts_path.parent.is_dir() and any(oxts_path.parent.glob("*.txt")):
        # a drive with OXTS lacks this frame's packet: its ego motion is unknown, not at rest
        raise UserError(f"no OXTS packet for scan {name} (the drive's oxts/data/ has others, not {oxts_path.name}); "
                        f"the ego motion of that frame is unknown", drive.path)
    oxts = read_oxts_motion(oxts_path) if oxts_path.is_file() else None
    stamp = float(drive.timestamps_s[pos])
    boxes = _frame_boxes(drive, int(frame_index))
    return KittiFrame(key=f"{drive.name}/{name}", lidar=labelled_sweep(points, reflectance, boxes, stamp),
                      oxts=oxts, calib=drive.calib, timestamp_s=stamp, boxes=boxes)


# ----------------------------------------------------------------------------------------------
# Object benchmark


@dataclass(frozen=True)
class ObjectFrameRef:
    """One object-benchmark frame on disk: split ('training'/'testing'), name ('000005'), files."""

    split: str
    name: str
    velodyne_path: Path
    calib_path: Path
    image_path: Path | None

    @property
    def key(self) -> str:
        return f"{self.split}/{self.name}"


def _object_split(split_dir: Path) -> list[ObjectFrameRef]:
    refs = []
    for bin_path in sorted((split_dir / "velodyne").glob("*.bin")):
        calib = split_dir / "calib" / f"{bin_path.stem}.txt"
        if not calib.is_file():
            raise UserError(f"scan {bin_path.name} has no calib/{calib.name}", split_dir)
        image = split_dir / "image_2" / f"{bin_path.stem}.png"
        refs.append(ObjectFrameRef(split=split_dir.name, name=bin_path.stem, velodyne_path=bin_path,
                                   calib_path=calib, image_path=image if image.is_file() else None))
    return refs


def find_object_frames(root: str | os.PathLike) -> list[ObjectFrameRef]:
    """Frames of the object benchmark: ROOT/{training,testing}/velodyne/*.bin with calib/*.txt.

    `root` may also point straight at a split folder (one holding velodyne/).
    """
    root = Path(root)
    if not root.is_dir():
        raise UserError("KITTI object root not found", root)
    if (root / "velodyne").is_dir():
        split_dirs = [root]
    else:
        split_dirs = [root / s for s in _OBJECT_SPLITS if (root / s / "velodyne").is_dir()]
    refs = [r for d in split_dirs for r in _object_split(d)]
    if not refs:
        raise UserError("wrong layout: expected ROOT/{training,testing}/velodyne/*.bin", root)
    return refs


def load_object_frame(ref: ObjectFrameRef) -> KittiFrame:
    """An object-benchmark frame: no OXTS, no tracklets, timestamp 0; image_wh from image_2."""
    calib = load_object_calib(ref.calib_path, ref.image_path)
    points, reflectance = read_velodyne_bin(ref.velodyne_path)
    return KittiFrame(key=ref.key, lidar=labelled_sweep(points, reflectance, [], 0.0), oxts=None,
                      calib=calib, timestamp_s=0.0)


# ----------------------------------------------------------------------------------------------
# Ego motion and pykitti


def ego_motion_in_frame(oxts: OxtsMotion, T_radar_from_velo: np.ndarray, T_velo_from_imu: np.ndarray
                        ) -> EgoMotion:
    """The OXTS motion expressed in the radar frame.

    velocity_mps and angular_velocity_rps are the IMU-frame (vf, vl, vu) and (wf, wl, wu) rotated
    into radar axes; lever_arm_m is the radar origin minus the IMU origin in radar axes, so the
    radar moves at velocity + omega x lever_arm.
    """
    T_radar_from_imu = matmul_portable(T_radar_from_velo, T_velo_from_imu)
    return EgoMotion(
        velocity_mps=rotate_vectors(T_radar_from_imu, oxts.velocity_imu_mps.reshape(1, 3))[0],
        angular_velocity_rps=rotate_vectors(T_radar_from_imu, oxts.angular_velocity_imu_rps.reshape(1, 3))[0],
        lever_arm_m=-T_radar_from_imu[:3, 3].copy(),
    )


def _first_blank_line_file(date_dir: Path) -> Path | None:
    for name in ("calib_imu_to_velo.txt", "calib_velo_to_cam.txt", "calib_cam_to_cam.txt"):
        path = date_dir / name
        if path.is_file() and any(not line.strip() for line in path.read_text(errors="replace").splitlines()):
            return path
    return None


def open_pykitti_raw(root: str | os.PathLike, date: str, drive: int | str):
    """pykitti.raw(root, date, drive) with its failures turned into one-line UserErrors.

    pykitti needs oxts/timestamps.txt (newline after every line), all P_rect_0X / R_rect_0X keys
    and calib files without blank lines (SPEC.md section 4).
    """
    import pykitti

    drive_s = normalise_drive(drive)
    date_dir = Path(root) / date
    drive_dir = date_dir / f"{date}_drive_{drive_s}_sync"
    if not drive_dir.is_dir():
        raise UserError("KITTI raw drive folder not found", drive_dir)
    try:
        return pykitti.raw(str(root), date, drive_s)
    except FileNotFoundError as e:
        raise UserError("pykitti: file not found", e.filename or drive_dir) from None
    except KeyError as e:
        raise UserError(f"pykitti: missing calib key {e}", date_dir) from None
    except ValueError as e:
        raise UserError(f"pykitti: unreadable line ({e}); it rejects blank lines in calib files",
                        _first_blank_line_file(date_dir) or drive_dir) from None
    except (OSError, IndexError, TypeError) as e:
        raise UserError(f"pykitti cannot load the drive ({type(e).__name__}: {e})", drive_dir) from None
