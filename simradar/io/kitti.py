"""KITTI file readers: velodyne scans, calibration, OXTS, timestamps and tracklets (SPEC.md section 4).

Frames: `velo` is the Velodyne HDL-64E frame (x forward, y left, z up, metres); `cam2` is the
rectified camera-2 frame of P_rect_02 (x right, y down, z forward); `imu` is the OXTS frame
(x forward, y left, z up); `world` is pykitti's East-North-Up frame whose origin is the first
OXTS position of a drive. Transforms are 4x4 `T_a_from_b` (T_cam2_from_velo @ p_velo = p_cam2).
Every reader raises `UserError(problem, path)` on bad input.
"""

from __future__ import annotations

import calendar
import datetime as dt
import os
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from simradar.errors import UserError, read_input_bytes
from simradar.geometry import (
    invert_transform,
    is_rotation,
    make_transform,
    matmul_portable,
    points_in_oriented_boxes,
    project_points,
)
from simradar.sweep import class_id_from_name

DEFAULT_IMAGE_WH: tuple[int, int] = (1242, 375)
"""Camera-2 image size used when neither S_rect_02 nor an image file says otherwise (2011_09_26)."""

FRAME_PERIOD_S = 0.1
"""Nominal Velodyne revolution period (10 Hz): the spacing of KITTI raw / tracklet frames."""

OXTS_FIELDS: tuple[str, ...] = (
    "lat", "lon", "alt", "roll", "pitch", "yaw", "vn", "ve", "vf", "vl", "vu",
    "ax", "ay", "az", "af", "al", "au", "wx", "wy", "wz", "wf", "wl", "wu",
    "pos_accuracy", "vel_accuracy", "navstat", "numsats", "posmode", "velmode", "orimode",
)
_OXTS = {name: i for i, name in enumerate(OXTS_FIELDS)}


# ----------------------------------------------------------------------------------------------
# Velodyne scans


def read_ascii(path: Path, what: str) -> str:
    """Text of a small ASCII file; a missing or unreadable file is a one-line UserError."""
    data = read_input_bytes(path, what)
    try:
        return data.decode("ascii")
    except UnicodeDecodeError:
        raise UserError(f"cannot read {what} (not ASCII text)", path) from None


#: A LiDAR return farther than this is not a measurement (the HDL-64E reaches 120 m).
MAX_LIDAR_RANGE_M = 1000.0


def read_velodyne_bin(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a KITTI velodyne .bin (little-endian float32 records x y z reflectance).

    Returns points_velo_m (N,3) float32 metres in the velodyne frame and reflectance (N,) float32,
    the file's own precision (the radar model's per-point geometry runs in float32: 5-8x faster
    than float64 on (N,3) arrays here).
    """
    path = Path(path)
    data = read_input_bytes(path, "velodyne scan")
    if len(data) % 16:
        raise UserError(f"size {len(data)} bytes is not a multiple of 16 (float32 x y z r records)", path)
    if not data:
        raise UserError("empty scan (0 points)", path)
    scan = np.frombuffer(data, dtype="<f4").reshape(-1, 4)
    if not np.isfinite(scan).all():  # whole-array test first: the per-point one only for the message
        bad = ~np.isfinite(scan).all(axis=1)
        raise UserError(f"{int(bad.sum())} of {len(scan)} points hold NaN or inf (first: point "
                        f"{int(np.argmax(bad))})", path)
    # whole-array extremes first (contiguous, vectorised: 0.1 ms for 120k points; the per-point maximum over the
    # three strided columns took 2.9 ms, most of a read); the per-point test only when one may lie too far
    if scan.max() > MAX_LIDAR_RANGE_M or scan.min() < -MAX_LIDAR_RANGE_M:
        far = np.abs(scan[:, :3]).max(axis=1) > MAX_LIDAR_RANGE_M
        if far.any():
            raise UserError(f"{int(far.sum())} of {len(scan)} points lie beyond {MAX_LIDAR_RANGE_M:g} m (first: "
                            f"point {int(np.argmax(far))}): not a LiDAR scan in metres", path)
    return scan[:, :3].copy(), scan[:, 3].copy()


# ----------------------------------------------------------------------------------------------
# Calibration


#: Calibration keys that hold numbers (a non-number there is an error, not a skipped text line).
NUMERIC_KEYS = frozenset({"P_rect_00", "P_rect_01", "P_rect_02", "P_rect_03", "R_rect_00", "S_rect_02", "R", "T",
                          "P2", "R0_rect", "R_rect", "Tr_velo_to_cam", "Tr_velo_cam", "Tr_imu_to_velo",
                          "Tr_imu_velo"})
#: Largest image side a calibration may claim (a guard against absurd S_rect values, not a sensor limit).
MAX_IMAGE_SIDE_PX = 20000


def check_rotation(R: np.ndarray, what: str, path: object) -> np.ndarray:
    """UserError unless R (3,3) is a rotation (:func:`simradar.geometry.is_rotation`)."""
    R = np.asarray(R, dtype=np.float64).reshape(3, 3)
    if not is_rotation(R):
        raise UserError(f"{what} is not a rotation (R R^T != I or det != 1)", path)
    return R


def check_projection(P: np.ndarray, what: str, path: object) -> np.ndarray:
    """UserError unless P (3,4) is a camera projection with positive focal lengths and a last row (0, 0, 1, *)."""
    P = np.asarray(P, dtype=np.float64).reshape(3, 4)
    if not (P[0, 0] > 0 and P[1, 1] > 0 and np.allclose(P[2, :3], (0.0, 0.0, 1.0), atol=1e-6)):
        raise UserError(f"{what} is not a camera projection (need fx, fy > 0 and last row 0 0 1)", path)
    return P


def read_calib_file(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Parse `key: f0 f1 ...` lines into float64 arrays.

    Blank lines, lines without a colon and lines whose value is not all numbers (calib_time) are
    skipped. UserError if the file is missing, not text, or holds no numeric line at all.
    """
    path = Path(path)
    text = read_ascii(path, "calibration file")
    calib: dict[str, np.ndarray] = {}
    bad: dict[str, str] = {}
    seen: dict[str, int] = {}
    for number, line in enumerate(text.splitlines(), 1):
        key, sep, value = line.partition(":")
        if not sep or not key.strip():
            continue
        if key.strip() in seen:  # which of the two is the calibration? refusing beats taking the last silently
            raise UserError(f"calib key '{key.strip()}' appears twice (lines {seen[key.strip()]} and {number})", path)
        seen[key.strip()] = number
        try:
            calib[key.strip()] = np.array([float(v) for v in value.split()], dtype=np.float64)
        except ValueError:
            bad[key.strip()] = value.strip()
    for key, value in bad.items():  # calib_time and other text lines are skipped; a known key must be numbers
        if key in NUMERIC_KEYS:
            raise UserError(f"calib key '{key}' holds a non-number ({value[:30]!r})", path)
    if not calib:
        raise UserError("no 'key: numbers' lines (not a KITTI calibration file?)", path)
    return calib


def require(calib: Mapping[str, np.ndarray], key: str | Sequence[str], path: object, size: int) -> np.ndarray:
    """The flat float64 values of `key` (or of the first present of several alias keys).

    UserError("missing calib key 'P_rect_02'", path) when absent, or when it holds not `size` values.
    """
    keys = (key,) if isinstance(key, str) else tuple(key)
    for k in keys:
        if k in calib:
            values = np.asarray(calib[k], dtype=np.float64).reshape(-1)
            if values.size != size:
                raise UserError(f"calib key '{k}' has {values.size} values, expected {size}", path)
            if not np.isfinite(values).all():
                raise UserError(f"calib key '{k}' holds NaN or inf", path)
            return values.copy()
    raise UserError(f"missing calib key '{keys[0]}'", path)


def rigid_from_calib(calib: Mapping[str, np.ndarray], path: object, rot_key: str = "R",
                     trans_key: str = "T") -> np.ndarray:
    """4x4 transform from a 9-value rotation key and a 3-value translation key (calib_*_to_*.txt)."""
    R = check_rotation(require(calib, rot_key, path, 9), f"calib key '{rot_key}'", path)
    t = require(calib, trans_key, path, 3)
    if np.abs(t).max() > 100.0:
        raise UserError(f"calib key '{trans_key}' is {np.abs(t).max():g} m away: not a sensor mount", path)
    return make_transform(R, t)


def rigid_from_3x4(values: np.ndarray) -> np.ndarray:
    """4x4 transform from 12 row-major values [R | t] (object-benchmark Tr_* keys)."""
    T = np.eye(4)
    T[:3, :] = np.asarray(values, dtype=np.float64).reshape(3, 4)
    return T


def rectified_cam_from_velo(P_rect: np.ndarray, R_rect_00: np.ndarray,
                            T_cam0_from_velo: np.ndarray) -> np.ndarray:
    """T_camN_from_velo (4,4) in the rectified frame of P_rect (3,4), pykitti's convention.

    T = T_baseline @ R_rect_00 @ T_cam0_from_velo with T_baseline a pure x shift of
    P_rect[0,3] / P_rect[0,0] metres. Like pykitti's calib.T_cam2_velo this ignores the tiny
    P_rect[1:,3] terms (about 0.2 px at 10 m on 2011_09_26 against the devkit's full P_rect).
    """
    T_base = np.eye(4)
    T_base[0, 3] = P_rect[0, 3] / P_rect[0, 0]
    R4 = np.eye(4)
    R4[:3, :3] = np.asarray(R_rect_00, dtype=np.float64).reshape(3, 3)
    return matmul_portable(T_base, R4, T_cam0_from_velo)


@dataclass(frozen=True)
class KittiCameraCalib:
    """Camera-2 and IMU calibration of one KITTI recording.

    T_cam2_from_velo (4,4): velodyne -> rectified camera-2 frame (R_rect_00 and the stereo
    baseline included), so K_cam2 @ (T_cam2_from_velo @ p_velo)[:3] gives pixels; same meaning as
    pykitti's calib.T_cam2_velo. K_cam2 (3,3) pixels; image_wh (W,H) pixels of image_02;
    T_velo_from_imu (4,4): IMU (OXTS) frame -> velodyne frame (identity when unknown).
    """

    T_cam2_from_velo: np.ndarray
    K_cam2: np.ndarray
    image_wh: tuple[int, int]
    T_velo_from_imu: np.ndarray

    def project_velo(self, points_velo_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """uv (N,2) pixels, depth_m (N,) camera-2 z, inside (N,) bool for velodyne-frame points."""
        return project_points(points_velo_m, self.T_cam2_from_velo, self.K_cam2, self.image_wh)


def load_raw_calib(date_dir: str | os.PathLike) -> KittiCameraCalib:
    """Calibration of a KITTI raw date folder (calib_cam_to_cam / velo_to_cam / imu_to_velo .txt).

    image_wh comes from S_rect_02 (1242x375 on 2011_09_26).
    """
    date_dir = Path(date_dir)
    if not date_dir.is_dir():
        raise UserError("KITTI raw date folder not found", date_dir)
    cam_path = date_dir / "calib_cam_to_cam.txt"
    velo_path = date_dir / "calib_velo_to_cam.txt"
    imu_path = date_dir / "calib_imu_to_velo.txt"
    cam = read_calib_file(cam_path)
    P_rect_02 = check_projection(require(cam, "P_rect_02", cam_path, 12), "calib key 'P_rect_02'", cam_path)
    R_rect_00 = check_rotation(require(cam, "R_rect_00", cam_path, 9), "calib key 'R_rect_00'", cam_path)
    w, h = require(cam, "S_rect_02", cam_path, 2)
    if not (1 <= w <= MAX_IMAGE_SIDE_PX and 1 <= h <= MAX_IMAGE_SIDE_PX):
        raise UserError(f"S_rect_02 image size {w:g} x {h:g} is outside 1..{MAX_IMAGE_SIDE_PX} pixels", cam_path)
    T_cam0_from_velo = rigid_from_calib(read_calib_file(velo_path), velo_path)
    T_velo_from_imu = rigid_from_calib(read_calib_file(imu_path), imu_path)
    return KittiCameraCalib(
        T_cam2_from_velo=rectified_cam_from_velo(P_rect_02, R_rect_00, T_cam0_from_velo),
        K_cam2=P_rect_02[:, :3].copy(),
        image_wh=(int(round(w)), int(round(h))),
        T_velo_from_imu=T_velo_from_imu,
    )


def image_size_wh(image_path: str | os.PathLike) -> tuple[int, int]:
    """(W, H) pixels from an image file's header (PIL reads no pixel data for this)."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(image_path) as im:
            return int(im.size[0]), int(im.size[1])
    except FileNotFoundError:
        raise UserError("image not found", image_path) from None
    except (OSError, UnidentifiedImageError) as e:
        raise UserError(f"cannot read image header ({type(e).__name__})", image_path) from None


def load_object_calib(calib_txt: str | os.PathLike, image_path: str | os.PathLike | None = None
                      ) -> KittiCameraCalib:
    """Calibration of one object-benchmark frame (calib/XXXXXX.txt: P2, R0_rect, Tr_velo_to_cam).

    Tr_imu_to_velo is used when present (identity otherwise). image_wh is read from `image_path`
    when that file exists, else DEFAULT_IMAGE_WH. Tracking-benchmark spellings (R_rect,
    Tr_velo_cam, Tr_imu_velo) are accepted too.
    """
    calib_txt = Path(calib_txt)
    c = read_calib_file(calib_txt)
    P2 = check_projection(require(c, "P2", calib_txt, 12), "calib key 'P2'", calib_txt)
    R0 = check_rotation(require(c, ("R0_rect", "R_rect"), calib_txt, 9), "calib key 'R0_rect'", calib_txt)
    T_cam0_from_velo = rigid_from_3x4(require(c, ("Tr_velo_to_cam", "Tr_velo_cam"), calib_txt, 12))
    check_rotation(T_cam0_from_velo[:3, :3], "calib key 'Tr_velo_to_cam' (its 3x3 part)", calib_txt)
    if "Tr_imu_to_velo" in c or "Tr_imu_velo" in c:
        T_velo_from_imu = rigid_from_3x4(require(c, ("Tr_imu_to_velo", "Tr_imu_velo"), calib_txt, 12))
        check_rotation(T_velo_from_imu[:3, :3], "calib key 'Tr_imu_to_velo' (its 3x3 part)", calib_txt)
    else:
        T_velo_from_imu = np.eye(4)
    has_image = image_path is not None and Path(image_path).is_file()
    wh = image_size_wh(image_path) if has_image else DEFAULT_IMAGE_WH
    return KittiCameraCalib(
        T_cam2_from_velo=rectified_cam_from_velo(P2, R0, T_cam0_from_velo),
        K_cam2=P2[:, :3].copy(),
        image_wh=wh,
        T_velo_from_imu=T_velo_from_imu,
    )


# ----------------------------------------------------------------------------------------------
# OXTS


@dataclass(frozen=True)
class OxtsMotion:
    """One OXTS packet.

    velocity_imu_mps (3,) = (vf, vl, vu) and angular_velocity_imu_rps (3,) = (wf, wl, wu), IMU frame
    (x forward, y left, z up; KITTI's vf/vl are parallel to the earth surface, i.e. the IMU frame
    up to roll/pitch); values (30,) the raw packet in dataformat.txt order (OXTS_FIELDS).
    """

    velocity_imu_mps: np.ndarray
    angular_velocity_imu_rps: np.ndarray
    values: np.ndarray

    def field(self, name: str) -> float:
        """A raw packet value by its dataformat.txt name ('lat', 'yaw', 'navstat', ...)."""
        return float(self.values[_OXTS[name]])


def oxts_motion_from_values(values: np.ndarray) -> OxtsMotion:
    """OxtsMotion from the 30 packet values."""
    v = np.asarray(values, dtype=np.float64).reshape(30)
    return OxtsMotion(
        velocity_imu_mps=v[[_OXTS["vf"], _OXTS["vl"], _OXTS["vu"]]].copy(),
        angular_velocity_imu_rps=v[[_OXTS["wf"], _OXTS["wl"], _OXTS["wu"]]].copy(),
        values=v.copy(),
    )


def read_oxts_motion(oxts_txt: str | os.PathLike) -> OxtsMotion:
    """Read one oxts/data/XXXXXXXXXX.txt (30 whitespace-separated numbers)."""
    oxts_txt = Path(oxts_txt)
    tokens = read_ascii(oxts_txt, "OXTS file").split()
    if len(tokens) != 30:
        raise UserError(f"OXTS packet has {len(tokens)} values, expected 30", oxts_txt)
    try:
        values = np.array([float(t) for t in tokens])
    except ValueError as e:
        raise UserError(f"OXTS packet holds a non-number ({e})", oxts_txt) from None
    if not np.isfinite(values).all():
        raise UserError("OXTS packet holds NaN or inf", oxts_txt)
    return oxts_motion_from_values(values)


def read_oxts_world_poses(oxts_txts: Sequence[str | os.PathLike]) -> np.ndarray:
    """T_world_from_imu (n,4,4) for a drive's OXTS files, via pykitti's Mercator poses.

    The world frame is East-North-Up with its origin at the first file's position (pykitti's
    oxts[i].T_w_imu). Every file is validated with read_oxts_motion first.
    """
    import pykitti.utils

    paths = [Path(p) for p in oxts_txts]
    for p in paths:
        read_oxts_motion(p)
    if not paths:
        return np.zeros((0, 4, 4))
    try:
        packets = pykitti.utils.load_oxts_packets_and_poses([str(p) for p in paths])
    except (OSError, ValueError, TypeError) as e:
        raise UserError(f"pykitti cannot read the OXTS packets ({e})", paths[0].parent) from None
    return np.stack([np.asarray(o.T_w_imu, dtype=np.float64) for o in packets])


# ----------------------------------------------------------------------------------------------
# Timestamps


def parse_timestamp_ns(text: str) -> int:
    """Nanoseconds since the Unix epoch of 'YYYY-MM-DD HH:MM:SS[.fffffffff]' (read as UTC).

    The fraction is parsed as an integer (datetime keeps only microseconds). ValueError if malformed.
    """
    text = text.strip()
    whole, _, frac = text.partition(".")
    t = dt.datetime.strptime(whole, "%Y-%m-%d %H:%M:%S")
    if frac and (not frac.isdigit() or len(frac) > 9):
        raise ValueError(f"bad fraction of a second {frac!r}")
    frac_ns = int(frac.ljust(9, "0")) if frac else 0
    return calendar.timegm(t.timetuple()) * 1_000_000_000 + frac_ns


def read_timestamps_ns(path: str | os.PathLike) -> np.ndarray:
    """int64 nanoseconds since the epoch, one per non-blank line of a KITTI timestamps.txt."""
    path = Path(path)
    lines = read_ascii(path, "timestamps file").splitlines()
    out = []
    for n, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            out.append(parse_timestamp_ns(line))
        except ValueError:
            raise UserError(f"line {n}: {line.strip()[:40]!r} is not 'YYYY-MM-DD HH:MM:SS.fffffffff'",
                            path) from None
    if not out:
        raise UserError("no timestamps in file", path)
    return np.array(out, dtype=np.int64)


def read_timestamps(path: str | os.PathLike) -> np.ndarray:
    """float64 seconds, one per line of a KITTI timestamps.txt, nanoseconds kept.

    Seconds are counted from 00:00:00 (UTC reading) of the date on the first line: float64 seconds
    since the epoch would round to ~0.2 microseconds, this keeps 1e-9 s. Use read_timestamps_ns
    for absolute epoch time.
    """
    ns = read_timestamps_ns(path)
    day0 = ns[0] - ns[0] % (86_400 * 1_000_000_000)
    return (ns - day0).astype(np.float64) * 1e-9


# ----------------------------------------------------------------------------------------------
# Tracklets and boxes


@dataclass(frozen=True)
class Tracklet:
    """One annotated object of a KITTI raw drive (tracklet_labels.xml).

    h_m, w_m, l_m box size; first_frame the frame of poses[0]; poses (n,6) tx ty tz rx ry rz per
    frame, in that frame's velodyne frame (metres, radians); t is the box bottom centre.
    """

    object_type: str
    h_m: float
    w_m: float
    l_m: float
    first_frame: int
    poses: np.ndarray

    @property
    def n_frames(self) -> int:
        return len(self.poses)

    def covers(self, frame: int) -> bool:
        return self.first_frame <= frame < self.first_frame + len(self.poses)


_POSE_KEYS = ("tx", "ty", "tz", "rx", "ry", "rz")


def _child_text(elem: ET.Element, tag: str, path: object, where: str) -> str:
    child = elem.find(tag)
    if child is None or child.text is None or not child.text.strip():
        raise UserError(f"{where}: missing <{tag}>", path)
    return child.text.strip()


def _child_float(elem: ET.Element, tag: str, path: object, where: str) -> float:
    text = _child_text(elem, tag, path, where)
    try:
        value = float(text)
    except ValueError:
        raise UserError(f"{where}: <{tag}> {text[:30]!r} is not a number", path) from None
    if not np.isfinite(value):
        raise UserError(f"{where}: <{tag}> is not finite", path)
    return value


def _check_count(elem: ET.Element, n_items: int, path: object, where: str) -> None:
    count = elem.find("count")
    if count is not None and count.text is not None and count.text.strip() != str(n_items):
        raise UserError(f"{where}: <count> {count.text.strip()} but {n_items} <item> entries", path)


def _parse_tracklet(item: ET.Element, path: object, where: str) -> Tracklet:
    poses_elem = item.find("poses")
    if poses_elem is None:
        raise UserError(f"{where}: missing <poses>", path)
    pose_items = poses_elem.findall("item")
    _check_count(poses_elem, len(pose_items), path, f"{where} <poses>")
    poses = np.array(
        [[_child_float(p, k, path, f"{where} pose {j}") for k in _POSE_KEYS]
         for j, p in enumerate(pose_items)],
        dtype=np.float64,
    ).reshape(-1, 6)
    first = _child_float(item, "first_frame", path, where)
    if first < 0 or first != int(first):
        raise UserError(f"{where}: <first_frame> {first} is not a frame number", path)
    size = [_child_float(item, k, path, where) for k in ("h", "w", "l")]
    if min(size) <= 0:
        raise UserError(f"{where}: box size h w l {size} is not positive", path)
    return Tracklet(object_type=_child_text(item, "objectType", path, where), h_m=size[0], w_m=size[1],
                    l_m=size[2], first_frame=int(first), poses=poses)


def read_tracklets(xml_path: str | os.PathLike) -> list[Tracklet]:
    """Parse a KITTI tracklet_labels.xml (boost serialization XML) into Tracklets, file order."""
    xml_path = Path(xml_path)
    try:
        root = ET.parse(xml_path).getroot()
    except FileNotFoundError:
        raise UserError("tracklet file not found", xml_path) from None
    except ET.ParseError as e:
        raise UserError(f"malformed tracklet XML ({e})", xml_path) from None
    except OSError as e:
        raise UserError(f"cannot read tracklet file ({e.strerror})", xml_path) from None
    tracklets = root if root.tag == "tracklets" else root.find("tracklets")
    if tracklets is None:
        raise UserError(f"no <tracklets> element (root is <{root.tag}>)", xml_path)
    items = tracklets.findall("item")
    _check_count(tracklets, len(items), xml_path, "<tracklets>")
    return [_parse_tracklet(item, xml_path, f"tracklet {i}") for i, item in enumerate(items)]


@dataclass(frozen=True)
class BoxState:
    """One tracklet box at one frame, in that frame's velodyne frame.

    centre_velo_m (3,) geometric centre (bottom centre + h/2 in z); size_lwh_m (3,) length width
    height; yaw_rad rotation about velodyne z (tracklet rz); velocity_velo_mps (3,) finite
    difference of the box position over frames in the (moving) velodyne frames, i.e. relative
    to the ego sensor; velocity_over_ground_velo_mps (3,) over-ground velocity rotated into this
    frame's velodyne axes (equal to velocity_velo_mps when no ego poses were given, see
    `over_ground`); track_index the tracklet's index in the file.
    """

    object_type: str
    class_id: int
    centre_velo_m: np.ndarray
    size_lwh_m: np.ndarray
    yaw_rad: float
    velocity_velo_mps: np.ndarray
    velocity_over_ground_velo_mps: np.ndarray
    over_ground: bool
    track_index: int


def _difference_indices(k: int, n: int) -> tuple[int, int]:
    """Pose indices (a, b) to difference at pose k of n: central inside, one-sided at the ends."""
    if n == 1:
        return k, k
    return max(k - 1, 0), min(k + 1, n - 1)


def _pose_at(poses: Sequence[np.ndarray] | Mapping[int, np.ndarray], frame: int) -> np.ndarray:
    try:
        T = np.asarray(poses[frame], dtype=np.float64)
    except (IndexError, KeyError):
        raise UserError(f"no ego pose (T_world_from_velo) for frame {frame}") from None
    if T.shape != (4, 4):
        raise ValueError(f"ego pose of frame {frame} has shape {T.shape}, expected (4, 4)")
    return T


def boxes_at_frame(tracklets: Sequence[Tracklet], frame: int, dt_s: float = FRAME_PERIOD_S,
                   T_world_from_velo: Sequence[np.ndarray] | Mapping[int, np.ndarray] | None = None,
                   ) -> list[BoxState]:
    """The boxes of all tracklets that cover `frame`, in that frame's velodyne frame.

    Velocities are central finite differences over frames spaced dt_s seconds (one-sided at a
    tracklet's ends, zero for a single pose). velocity_velo_mps differences the positions as
    annotated, each in its own velodyne frame, so it is relative to the moving sensor. With
    T_world_from_velo (per-frame (4,4) poses indexed by frame number, e.g. pykitti
    oxts[i].T_w_imu @ inv(T_velo_from_imu)), velocity_over_ground_velo_mps differences the
    positions in the world frame and rotates the result back into `frame`'s velodyne axes.
    Without poses it falls back to the relative-frame difference (over_ground=False), which is
    only over-ground velocity when the ego is static.
    """
    if dt_s <= 0:
        raise ValueError(f"dt_s must be positive, got {dt_s}")
    out: list[BoxState] = []
    for index, trk in enumerate(tracklets):
        if not trk.covers(frame):
            continue
        k = frame - trk.first_frame
        n = len(trk.poses)
        a, b = _difference_indices(k, n)
        span_s = (b - a) * dt_s
        t = trk.poses[:, :3]
        v_rel = (t[b] - t[a]) / span_s if b > a else np.zeros(3)
        if T_world_from_velo is None or b == a:
            v_ground = v_rel.copy()
        else:
            T_a = _pose_at(T_world_from_velo, trk.first_frame + a)
            T_b = _pose_at(T_world_from_velo, trk.first_frame + b)
            R_k = _pose_at(T_world_from_velo, frame)[:3, :3]
            p_a_world = matmul_portable(T_a[:3, :3], t[a]) + T_a[:3, 3]
            p_b_world = matmul_portable(T_b[:3, :3], t[b]) + T_b[:3, 3]
            v_ground = matmul_portable(R_k.T, (p_b_world - p_a_world) / span_s)
        out.append(BoxState(
            object_type=trk.object_type,
            class_id=class_id_from_name(trk.object_type),
            centre_velo_m=t[k] + np.array([0.0, 0.0, trk.h_m / 2.0]),
            size_lwh_m=np.array([trk.l_m, trk.w_m, trk.h_m]),
            yaw_rad=float(trk.poses[k, 5]),
            velocity_velo_mps=v_rel,
            velocity_over_ground_velo_mps=v_ground,
            over_ground=T_world_from_velo is not None,
            track_index=index,
        ))
    return out


def points_in_boxes(points_velo_m: np.ndarray, boxes: Sequence[BoxState]) -> np.ndarray:
    """box_index (N,) int64: the first box (list order) holding each velodyne-frame point, -1 if none.

    Oriented test: the point is rotated by -yaw about z around the box centre and compared with
    the half sizes (faces inclusive).
    """
    if not boxes:
        return np.full(len(np.asarray(points_velo_m).reshape(-1, 3)), -1, dtype=np.int64)
    return points_in_oriented_boxes(points_velo_m, np.stack([b.centre_velo_m for b in boxes]),
                                    np.stack([b.size_lwh_m for b in boxes]), np.array([b.yaw_rad for b in boxes]))


def world_from_velo_poses(T_world_from_imu: np.ndarray, T_velo_from_imu: np.ndarray) -> np.ndarray:
    """T_world_from_velo (n,4,4) = T_world_from_imu @ inv(T_velo_from_imu)."""
    return matmul_portable(T_world_from_imu, invert_transform(T_velo_from_imu))
