"""A built-in synthetic KITTI-raw drive, so `simradar demo` runs with no dataset at hand.

A straight street (road, facades, poles, parked cars) with the traffic R4Dyn is about: a car
leading at ego speed, an oncoming car and a crossing pedestrian. An HDL-64E-like LiDAR (64 beams,
+2 .. -24.8 deg, 0.17 deg azimuth steps, 1.73 m above the road) is ray cast with open3d against
trimesh boxes at each frame's time. Written in the KITTI raw layout with the real 2011_09_26
calibration numbers, OXTS packets (ego driving east), tracklet_labels.xml and camera-2 images
(image_02, 1242x375, ray cast against the same scene: Lambert-shaded boxes with world-fixed texture
noise), so every KITTI code path (pykitti, tracklet velocities, ego Doppler, the transfer study) is
exercised.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from simradar.errors import UserError
from simradar.io.atomic import atomic_write_bytes, atomic_write_text
from simradar.io.kitti import load_raw_calib
from simradar.io.owned import FINGERPRINT_KEY
from simradar.io.png import encode_image

DATE = "2011_09_26"
DRIVE_NAME = f"{DATE}_drive_0001_sync"
FRAME_PERIOD_S = 0.1
VELO_HEIGHT_M = 1.73
EARTH_RADIUS_M = 6378137.0  # pykitti's Mercator scale
LAT0_DEG, LON0_DEG, ALT0_M = 49.015003823272, 8.4342971002335, 116.43032836914

# The official 2011_09_26 calibration (calib_cam_to_cam / velo_to_cam / imu_to_velo), camera 2 and
# the keys pykitti needs; values as published with the dataset.
_CAM_TO_CAM = """calib_time: 09-Jan-2012 13:57:47
corner_dist: 9.950000e-02
S_rect_00: 1.242000e+03 3.750000e+02
R_rect_00: 9.999239e-01 9.837760e-03 -7.445048e-03 -9.869795e-03 9.999421e-01 -4.278459e-03 7.402527e-03 4.351614e-03 9.999631e-01
P_rect_00: 7.215377e+02 0.000000e+00 6.095593e+02 0.000000e+00 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
S_rect_01: 1.242000e+03 3.750000e+02
R_rect_01: 9.996878e-01 -8.976826e-03 2.331651e-02 8.876121e-03 9.999508e-01 4.418952e-03 -2.335503e-02 -4.210612e-03 9.997184e-01
P_rect_01: 7.215377e+02 0.000000e+00 6.095593e+02 -3.875744e+02 0.000000e+00 7.215377e+02 1.728540e+02 0.000000e+00 0.000000e+00 0.000000e+00 1.000000e+00 0.000000e+00
S_rect_02: 1.242000e+03 3.750000e+02
R_rect_02: 9.998817e-01 1.511453e-02 -2.841595e-03 -1.511724e-02 9.998853e-01 -9.338510e-04 2.827154e-03 9.766976e-04 9.999955e-01
P_rect_02: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03
S_rect_03: 1.242000e+03 3.750000e+02
R_rect_03: 9.998321e-01 -7.193136e-03 1.685599e-02 7.232804e-03 9.999712e-01 -2.293585e-03 -1.683901e-02 2.415116e-03 9.998553e-01
P_rect_03: 7.215377e+02 0.000000e+00 6.095593e+02 -3.395242e+02 0.000000e+00 7.215377e+02 1.728540e+02 2.199936e+00 0.000000e+00 0.000000e+00 1.000000e+00 2.729905e-03
"""
_VELO_TO_CAM = """calib_time: 15-Mar-2012 11:37:16
R: 7.533745e-03 -9.999714e-01 -6.166020e-04 1.480249e-02 7.280733e-04 -9.998902e-01 9.998621e-01 7.523790e-03 1.480755e-02
T: -4.069766e-03 -7.631618e-02 -2.717806e-01
delta_f: 0.000000e+00 0.000000e+00
delta_c: 0.000000e+00 0.000000e+00
"""
_IMU_TO_VELO = """calib_time: 25-May-2012 16:47:16
R: 9.999976e-01 7.553071e-04 -2.035826e-03 -7.854027e-04 9.998898e-01 -1.482298e-02 2.024406e-03 1.482454e-02 9.998881e-01
T: -8.086759e-01 3.195559e-01 -7.997231e-01
"""


def _rigid_from_text(text: str) -> np.ndarray:
    vals = {k: np.array(v.split(), float) for k, _, v in (ln.partition(":") for ln in text.splitlines())
            if k in ("R", "T")}
    T = np.eye(4)
    T[:3, :3] = vals["R"].reshape(3, 3)
    T[:3, 3] = vals["T"]
    return T


T_VELO_FROM_IMU = _rigid_from_text(_IMU_TO_VELO)
# The scene lives in pykitti's OXTS world frame (IMU of frame 0 at the origin, x east, z up); the
# road lies VELO_HEIGHT_M below the velodyne, i.e. this far below the IMU:
GROUND_Z_M = float(np.linalg.inv(T_VELO_FROM_IMU)[2, 3]) - VELO_HEIGHT_M


def T_world_from_velo(t_s: float) -> np.ndarray:
    """Velodyne pose at time t_s, as pykitti computes it: oxts T_w_imu (level, heading east,
    EGO_SPEED_MPS * t east of the start) composed with inv(T_velo_from_imu)."""
    T_w_imu = np.eye(4)
    T_w_imu[0, 3] = EGO_SPEED_MPS * t_s
    return T_w_imu @ np.linalg.inv(T_VELO_FROM_IMU)


@dataclass(frozen=True)
class Actor:
    """A box-shaped object: KITTI type, size (l, w, h) m, position of its bottom centre at t = 0
    (m, x east, y north, z height above the road), constant world velocity (m/s), reflectance."""

    kind: str
    size_lwh: tuple[float, float, float]
    start_xyz: tuple[float, float, float]
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    reflectance: float = 0.4

    def position(self, t_s: float) -> np.ndarray:
        """World position (m) of the bottom centre at t_s."""
        return np.asarray(self.start_xyz) + t_s * np.asarray(self.velocity) + [0.0, 0.0, GROUND_Z_M]


EGO_SPEED_MPS = 10.0


def demo_actors() -> list[Actor]:
    """The traffic and parked objects of the demo street (ego drives east along y = 0)."""
    actors = [
        Actor("Car", (4.5, 1.8, 1.5), (22.0, 0.0, 0.0), (EGO_SPEED_MPS, 0.0, 0.0), 0.6),   # leading
        Actor("Car", (4.5, 1.8, 1.5), (60.0, 3.5, 0.0), (-12.0, 0.0, 0.0), 0.6),          # oncoming
        Actor("Van", (5.2, 2.0, 2.2), (90.0, 3.5, 0.0), (-8.0, 0.0, 0.0), 0.6),           # oncoming
        Actor("Pedestrian", (0.5, 0.6, 1.75), (35.0, -6.0, 0.0), (0.0, 1.4, 0.0), 0.3),   # crossing
        Actor("Cyclist", (1.8, 0.6, 1.7), (45.0, -3.0, 0.0), (5.0, 0.0, 0.0), 0.4),
    ]
    for i, x in enumerate(np.arange(8.0, 110.0, 11.0)):
        side = 6.0 if i % 2 else -6.0
        actors.append(Actor("Car", (4.4, 1.8, 1.5), (float(x), side, 0.0), (0.0, 0.0, 0.0), 0.55))
    return actors


def _static_meshes():
    import trimesh

    parts = [trimesh.creation.box(extents=(400, 40, 0.2), transform=_tr(80, 0, -0.1))]  # road
    for y in (-12.0, 12.0):
        for x0 in np.arange(-40.0, 200.0, 24.0):  # facades with gaps between buildings
            parts.append(trimesh.creation.box(extents=(20, 1.0, 9.0 + (x0 % 7)), transform=_tr(x0 + 10, y, 4.5)))
    for x in np.arange(0.0, 200.0, 15.0):
        for y in (-8.0, 8.0):
            parts.append(trimesh.creation.cylinder(radius=0.15, height=5.0, sections=8, transform=_tr(x, y, 2.5)))
    return parts


def _tr(x, y, z_above_road):
    T = np.eye(4)
    T[:3, 3] = (x, y, z_above_road + GROUND_Z_M)
    return T


def _scene(actors: list[Actor], t_s: float):
    """(open3d RaycastingScene, (G,) LiDAR reflectance per geometry id) of the street at time t_s."""
    import open3d as o3d
    import trimesh

    static = _static_meshes()
    meshes = static + [trimesh.creation.box(extents=a.size_lwh, transform=_tr(*(a.position(t_s)
                                            + [0, 0, a.size_lwh[2] / 2 - GROUND_Z_M]))) for a in actors]
    refl = np.concatenate([[0.08], np.full(len(static) - 1, 0.25)])
    refl = np.concatenate([refl, [a.reflectance for a in actors]])
    scene = o3d.t.geometry.RaycastingScene()
    for m in meshes:
        scene.add_triangles(o3d.core.Tensor(np.asarray(m.vertices, np.float32)),
                            o3d.core.Tensor(np.asarray(m.faces, np.uint32)))
    return scene, refl


def cast_hdl64(actors: list[Actor], t_s: float, seed: int) -> np.ndarray:
    """(N,4) float32 velodyne-frame x y z reflectance of one revolution at time t_s."""
    import open3d as o3d

    scene, refl = _scene(actors, t_s)
    el = np.radians(np.linspace(2.0, -24.8, 64))
    az = np.radians(np.arange(-180.0, 180.0, 0.17))
    E, A = np.meshgrid(el, az, indexing="ij")
    d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], axis=-1).reshape(-1, 3)
    T = T_world_from_velo(t_s)
    rays = np.hstack([np.broadcast_to(T[:3, 3], d.shape), d @ T[:3, :3].T]).astype(np.float32)
    hit = scene.cast_rays(o3d.core.Tensor(rays))
    t = hit["t_hit"].numpy()
    geom = hit["geometry_ids"].numpy()
    ok = np.isfinite(t) & (t < 120.0)
    g = np.random.default_rng(seed)
    pts = d[ok] * t[ok, None] + g.normal(0.0, 0.02, (ok.sum(), 3))  # HDL-64E range noise ~2 cm
    r = np.clip(refl[geom[ok]] + g.normal(0.0, 0.05, ok.sum()), 0.0, 1.0)
    return np.column_stack([pts, r]).astype(np.float32)


#: Direction towards the sun in the world frame (x east, y north, z up), for the camera's Lambert shading.
SUN_DIR = np.array([0.35, -0.45, 0.82]) / np.linalg.norm([0.35, -0.45, 0.82])


def _geometry_colours(n_static: int, actors: list[Actor]) -> np.ndarray:
    """(G, 3) RGB albedo in [0, 1] per geometry id: road, facades, poles, then the actors."""
    facades = n_static - 1 - 2 * len(np.arange(0.0, 200.0, 15.0))
    cols = [(0.22, 0.22, 0.24)]  # road
    palette = [(0.72, 0.62, 0.48), (0.55, 0.32, 0.25), (0.66, 0.66, 0.62), (0.48, 0.52, 0.58)]
    cols += [palette[i % len(palette)] for i in range(facades)]
    cols += [(0.35, 0.35, 0.35)] * (n_static - 1 - facades)  # poles
    cars = [(0.75, 0.08, 0.08), (0.12, 0.25, 0.65), (0.85, 0.85, 0.82), (0.15, 0.15, 0.15), (0.25, 0.55, 0.3)]
    cols += [cars[i % len(cars)] for i in range(len(actors))]
    return np.asarray(cols, dtype=np.float64)


def render_image_02(actors: list[Actor], t_s: float, T_cam2_from_velo: np.ndarray, K_cam2: np.ndarray,
                    image_wh: tuple[int, int]) -> np.ndarray:
    """(H, W, 3) uint8 BGR camera-2 image at time t_s: one open3d ray per pixel centre against the same scene
    the LiDAR sees, Lambert shading under ``SUN_DIR`` with a sky gradient for misses, and a fixed world-space
    value noise (0.25 m cells) on every surface so that the photometric loss has texture to match. Deterministic:
    no random draws."""
    import open3d as o3d

    scene, refl = _scene(actors, t_s)
    albedo = _geometry_colours(len(refl) - len(actors), actors)
    w, h = image_wh
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    pix = np.stack([u.ravel(), v.ravel(), np.ones(u.size)])
    d_cam = np.linalg.solve(np.asarray(K_cam2, dtype=np.float64), pix).T
    T_world_from_cam = T_world_from_velo(t_s) @ np.linalg.inv(T_cam2_from_velo)
    d_world = d_cam @ T_world_from_cam[:3, :3].T
    d_world /= np.linalg.norm(d_world, axis=1, keepdims=True)
    origin = np.broadcast_to(T_world_from_cam[:3, 3], d_world.shape)
    hit = scene.cast_rays(o3d.core.Tensor(np.hstack([origin, d_world]).astype(np.float32)))
    t = hit["t_hit"].numpy().astype(np.float64)
    geom = hit["geometry_ids"].numpy()
    normal = hit["primitive_normals"].numpy().astype(np.float64)
    ok = np.isfinite(t)
    rgb = np.empty((d_world.shape[0], 3))
    up = np.clip(d_world[:, 2], 0.0, 1.0)[:, None]
    rgb[:] = (1 - up) * np.array([0.78, 0.84, 0.92]) + up * np.array([0.35, 0.55, 0.85])  # sky
    p = origin[ok] + d_world[ok] * t[ok, None]
    n = normal[ok]
    n *= np.where(np.sum(n * d_world[ok], axis=1, keepdims=True) > 0, -1.0, 1.0)  # face the camera
    lambert = 0.35 + 0.65 * np.clip(n @ SUN_DIR, 0.0, 1.0)
    cell = np.floor(p / 0.25).astype(np.int64)
    noise = ((cell[:, 0] * 73856093) ^ (cell[:, 1] * 19349663) ^ (cell[:, 2] * 83492791)) % 1009 / 1008.0
    rgb[ok] = albedo[geom[ok]] * (lambert * (0.8 + 0.4 * noise))[:, None]
    img = np.clip(rgb.reshape(h, w, 3) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    return np.ascontiguousarray(img[..., ::-1])


def _oxts_line(t_s: float) -> str:
    east = EGO_SPEED_MPS * t_s
    lon = LON0_DEG + east * 180.0 / (math.cos(math.radians(LAT0_DEG)) * math.pi * EARTH_RADIUS_M)
    v = EGO_SPEED_MPS
    vals = [LAT0_DEG, lon, ALT0_M, 0.0, 0.0, 0.0, 0.0, v, v, 0.0, 0.0,
            0.0, 0.0, 9.81, 0.0, 0.0, 9.81, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.1, 0.05, 4, 11, 6, 6, 6]
    return " ".join(repr(float(x)) if i < 25 else str(int(x)) for i, x in enumerate(vals)) + "\n"


def _timestamp(t_s: float) -> str:
    ns = int(round((13 * 3600 + 2 * 60 + 25.0 + t_s) * 1e9))
    s, frac = divmod(ns, 1_000_000_000)
    return f"2011-09-26 {s // 3600:02d}:{s // 60 % 60:02d}:{s % 60:02d}.{frac:09d}\n"


def tracklet_xml(tracks: list[dict]) -> str:
    """KITTI tracklet_labels.xml (boost serialisation); each track: type, h, w, l, first_frame,
    poses [(tx, ty, tz, rx, ry, rz)] in each frame's velodyne frame (t = box bottom centre)."""
    out = ['<?xml version="1.0" encoding="UTF-8" standalone="yes" ?>', "<!DOCTYPE boost_serialization>",
           '<boost_serialization signature="serialization::archive" version="9">',
           '<tracklets class_id="0" tracking_level="0" version="0">',
           f"\t<count>{len(tracks)}</count>", "\t<item_version>1</item_version>"]
    for t in tracks:
        out += ['\t<item class_id="1" tracking_level="0" version="1">',
                f"\t\t<objectType>{t['type']}</objectType>",
                f"\t\t<h>{t['h']!r}</h>", f"\t\t<w>{t['w']!r}</w>", f"\t\t<l>{t['l']!r}</l>",
                f"\t\t<first_frame>{t['first_frame']}</first_frame>",
                '\t\t<poses class_id="2" tracking_level="0" version="0">',
                f"\t\t\t<count>{len(t['poses'])}</count>", "\t\t\t<item_version>2</item_version>"]
        for p in t["poses"]:
            keys = ("tx", "ty", "tz", "rx", "ry", "rz")
            fields = "".join(f"<{k}>{float(v)!r}</{k}>" for k, v in zip(keys, p, strict=True))
            out.append('\t\t\t<item class_id="3" tracking_level="0" version="2">' + fields
                       + "<state>1</state><occlusion>0</occlusion><occlusion_kf>0</occlusion_kf>"
                       "<truncation>0</truncation><amt_occlusion>0.0</amt_occlusion>"
                       "<amt_occlusion_kf>-1</amt_occlusion_kf><amt_border_l>0.0</amt_border_l>"
                       "<amt_border_r>0.0</amt_border_r><amt_border_kf>-1</amt_border_kf></item>")
        out += ["\t\t</poses>", "\t\t<finished>1</finished>", "\t</item>"]
    out += ["</tracklets>", "</boost_serialization>"]
    return "\n".join(out) + "\n"


#: The record of a demo tree (its options), written before the drive: a folder holds a demo only with it.
DEMO_RECORD = ".simradar-demo.json"


def claim_demo_root(root: Path, n_frames: int, seed: int) -> None:
    """Make ``root`` a demo tree of these options, or UserError (one line) before anything is written: a folder with
    files but no demo record is not the demo's (a user's KITTI tree), and a demo of other options is not rewritten
    (its radar sweeps would no longer match its drive)."""
    want = {FINGERPRINT_KEY: "simradar demo", "frames": int(n_frames), "seed": int(seed)}
    record = root / DEMO_RECORD
    if record.is_file():
        try:
            have = json.loads(record.read_text())
        except (OSError, ValueError):
            have = None
        if have == want:
            return
        if isinstance(have, dict) and have.get(FINGERPRINT_KEY) == "simradar demo":
            raise UserError(f"{root} holds a {have.get('frames')}-frame demo (seed {have.get('seed')}): choose another "
                            f"--out for {n_frames} frames (seed {seed}), or remove it")
    if root.is_dir() and any(root.iterdir()) and not record.is_file():
        raise UserError(f"{root} holds files simradar demo did not write: choose another --out")
    if record.is_file():
        raise UserError(f"{record} is not a demo record: choose another --out")
    atomic_write_text(record, json.dumps(want) + "\n")


def write_demo_drive(root: str | Path, n_frames: int = 10, seed: int = 0) -> Path:
    """Write (or complete) the demo KITTI raw tree under root; returns root. Deterministic by seed.

    Every file is written atomically; scans already present are kept, so a rerun resumes.
    """
    root = Path(root)
    claim_demo_root(root, n_frames, seed)
    date_dir = root / DATE
    drive = date_dir / DRIVE_NAME
    for name, text in (("calib_cam_to_cam.txt", _CAM_TO_CAM), ("calib_velo_to_cam.txt", _VELO_TO_CAM),
                       ("calib_imu_to_velo.txt", _IMU_TO_VELO)):
        atomic_write_text(date_dir / name, text)
    actors = demo_actors()
    times = [k * FRAME_PERIOD_S for k in range(n_frames)]
    stamps = "".join(_timestamp(t) for t in times)
    for sensor in ("velodyne_points", "oxts"):
        atomic_write_text(drive / sensor / "timestamps.txt", stamps)
    atomic_write_text(drive / "image_02" / "timestamps.txt", stamps)
    calib = load_raw_calib(date_dir)
    for k, t in enumerate(times):
        atomic_write_text(drive / "oxts" / "data" / f"{k:010d}.txt", _oxts_line(t))
        path = drive / "velodyne_points" / "data" / f"{k:010d}.bin"
        if not path.is_file():
            atomic_write_bytes(path, cast_hdl64(actors, t, seed * 100_003 + k).tobytes())
        image = drive / "image_02" / "data" / f"{k:010d}.png"
        if not image.is_file():
            atomic_write_bytes(image, encode_image(render_image_02(actors, t, calib.T_cam2_from_velo, calib.K_cam2,
                                                          calib.image_wh)))
    tracks = []
    for a in actors:
        l, w, h = a.size_lwh
        yaw = math.atan2(a.velocity[1], a.velocity[0]) if any(a.velocity) else 0.0
        poses = []
        for t in times:
            T_velo_from_world = np.linalg.inv(T_world_from_velo(t))
            p = T_velo_from_world[:3, :3] @ a.position(t) + T_velo_from_world[:3, 3]
            heading = T_velo_from_world[:3, :3] @ np.array([math.cos(yaw), math.sin(yaw), 0.0])
            poses.append((p[0], p[1], p[2], 0.0, 0.0, math.atan2(heading[1], heading[0])))
        tracks.append({"type": a.kind, "h": h, "w": w, "l": l, "first_frame": 0, "poses": poses})
    atomic_write_text(drive / "tracklet_labels.xml", tracklet_xml(tracks))
    return root
