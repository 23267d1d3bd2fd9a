"""KITTI readers (simradar.io.kitti) and sources (simradar.sources.kitti): known answers.

Real-data tests read the shared data folder from R4DYN_REAL_DATA and skip when it is unset.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import kitti_fixtures as kf
import numpy as np
import pytest

from simradar.errors import UserError
from simradar.geometry import make_transform, transform_from_xyz_yaw
from simradar.io import kitti as kio
from simradar.sources import kitti as ksrc
from simradar.sweep import CLASS_ID, UNKNOWN_CLASS


@pytest.fixture
def real() -> Path:
    value = os.environ.get("R4DYN_REAL_DATA")
    if not value:
        pytest.skip("R4DYN_REAL_DATA is not set")
    path = Path(value)
    if not (path / "kitti-raw-calib").is_dir() or not (path / "kitti-object").is_dir():
        pytest.skip(f"R4DYN_REAL_DATA={value} lacks kitti-raw-calib/ or kitti-object/")
    return path


@pytest.fixture
def raw_root(tmp_path) -> Path:
    return kf.make_raw_tree(tmp_path)


def _bin(path: Path, rows) -> Path:
    np.asarray(rows, dtype="<f4").tofile(path)
    return path


# ---------------------------------------------------------------------------------------------- velodyne


def test_read_velodyne_bin_roundtrip(tmp_path):
    path = _bin(tmp_path / "a.bin", [[1.5, -2.0, 0.25, 0.5], [10.0, 0.0, -1.0, 0.0]])
    pts, refl = kio.read_velodyne_bin(path)
    assert pts.dtype == np.float32 and pts.shape == (2, 3) and refl.shape == (2,)
    np.testing.assert_array_equal(pts, [[1.5, -2.0, 0.25], [10.0, 0.0, -1.0]])
    np.testing.assert_array_equal(refl, [0.5, 0.0])


@pytest.mark.parametrize("content, message", [
    (b"\0" * 20, "not a multiple of 16"),
    (b"", "empty scan"),
    (np.array([[1, 2, 3, 0.1], [np.nan, 0, 0, 0]], "<f4").tobytes(), "NaN"),
    (np.array([[1, 2, np.inf, 0.1]], "<f4").tobytes(), "NaN or inf"),
])
def test_read_velodyne_bin_rejects(tmp_path, content, message):
    path = tmp_path / "bad.bin"
    path.write_bytes(content)
    with pytest.raises(UserError, match=message) as e:
        kio.read_velodyne_bin(path)
    assert str(path) in str(e.value) and "\n" not in str(e.value)


def test_read_velodyne_bin_missing(tmp_path):
    with pytest.raises(UserError, match="not found") as e:
        kio.read_velodyne_bin(tmp_path / "none.bin")
    assert "none.bin" in str(e.value)


def test_read_velodyne_bin_real(real):
    path = real / "kitti-object/training/velodyne/000000.bin"
    pts, refl = kio.read_velodyne_bin(path)
    assert len(pts) == path.stat().st_size // 16 and 100_000 < len(pts) < 130_000
    assert 0.0 <= refl.min() and refl.max() <= 1.0


# ---------------------------------------------------------------------------------------------- calib


def test_read_calib_file_skips_blank_and_text_lines(tmp_path):
    path = tmp_path / "c.txt"
    path.write_text("calib_time: 09-Jan-2012 13:57:47\n\nS_rect_02: 1242 375\nnonsense line\nA: 1 2 3\n\n")
    calib = kio.read_calib_file(path)
    assert set(calib) == {"S_rect_02", "A"}
    np.testing.assert_array_equal(calib["A"], [1, 2, 3])


def test_read_calib_file_missing_and_require(tmp_path):
    with pytest.raises(UserError, match="not found"):
        kio.read_calib_file(tmp_path / "none.txt")
    path = tmp_path / "c.txt"
    path.write_text("P_rect_00: 1 2 3\n")
    calib = kio.read_calib_file(path)
    with pytest.raises(UserError, match="missing calib key 'P_rect_02'") as e:
        kio.require(calib, "P_rect_02", path, 12)
    assert str(path) in str(e.value)
    with pytest.raises(UserError, match="has 3 values, expected 12"):
        kio.require(calib, "P_rect_00", path, 12)
    np.testing.assert_array_equal(kio.require(calib, ("X", "P_rect_00"), path, 3), [1, 2, 3])


def test_load_raw_calib_missing_key_names_file(tmp_path):
    root = kf.make_raw_tree(tmp_path, n_frames=1, with_tracklets=False)
    cam = root / kf.DATE / "calib_cam_to_cam.txt"
    kept = [line for line in cam.read_text().splitlines() if not line.startswith("P_rect_02")]
    cam.write_text("\n".join(kept))
    with pytest.raises(UserError, match="missing calib key 'P_rect_02'") as e:
        kio.load_raw_calib(root / kf.DATE)
    assert "calib_cam_to_cam.txt" in str(e.value)


def test_raw_calib_projection_hand_computed(raw_root):
    calib = kio.load_raw_calib(raw_root / kf.DATE)
    assert calib.image_wh == (1242, 375)
    np.testing.assert_allclose(calib.T_velo_from_imu[:3, 3], kf.T_VELO_FROM_IMU_M)
    # velo (10, -1, 0.5) -> cam0 (1, -0.58, 9.73) -> cam2 (1.06, -0.58, 9.73)
    uv, depth, inside = calib.project_velo(np.array([[10.0, -1.0, 0.5]]))
    np.testing.assert_allclose(depth, [9.73], atol=1e-12)
    np.testing.assert_allclose(uv[0], [700 * 1.06 / 9.73 + 600, 700 * -0.58 / 9.73 + 180], atol=1e-9)
    assert inside[0]


def _pykitti_projection(dataset, p_velo):
    p_cam = dataset.calib.T_cam2_velo @ np.append(p_velo, 1.0)
    uvw = dataset.calib.K_cam2 @ p_cam[:3]
    return uvw[:2] / uvw[2]


def test_raw_calib_matches_pykitti(raw_root):
    calib = kio.load_raw_calib(raw_root / kf.DATE)
    ds = ksrc.open_pykitti_raw(raw_root, kf.DATE, 1)
    np.testing.assert_allclose(calib.T_cam2_from_velo, ds.calib.T_cam2_velo, atol=1e-12)
    np.testing.assert_allclose(calib.K_cam2, ds.calib.K_cam2, atol=1e-12)
    np.testing.assert_allclose(calib.T_velo_from_imu, ds.calib.T_velo_imu, atol=1e-12)


def test_real_raw_calib_matches_pykitti(real, tmp_path):
    root = kf.make_raw_tree_from_real(tmp_path, real)
    calib = kio.load_raw_calib(root / kf.DATE)
    ds = ksrc.open_pykitti_raw(root, kf.DATE, "0001")
    assert calib.image_wh == (1242, 375)
    assert calib.K_cam2[0, 0] == pytest.approx(721.5377) and calib.K_cam2[0, 2] == pytest.approx(609.5593)
    np.testing.assert_allclose(calib.T_cam2_from_velo, ds.calib.T_cam2_velo, atol=1e-12)
    np.testing.assert_allclose(calib.K_cam2, ds.calib.K_cam2, atol=1e-12)
    np.testing.assert_allclose(calib.T_velo_from_imu, ds.calib.T_velo_imu, atol=1e-12)
    p = np.array([12.0, 1.5, -0.4])
    uv, _, inside = calib.project_velo(p[None])
    np.testing.assert_allclose(uv[0], _pykitti_projection(ds, p), atol=1e-9)
    assert inside[0]
    # The devkit's full P_rect_02 @ R_rect_00 @ Tr projection agrees to well under a pixel.
    cam = kio.read_calib_file(root / kf.DATE / "calib_cam_to_cam.txt")
    velo = kio.read_calib_file(root / kf.DATE / "calib_velo_to_cam.txt")
    R4 = np.eye(4)
    R4[:3, :3] = cam["R_rect_00"].reshape(3, 3)
    Tr = make_transform(velo["R"].reshape(3, 3), velo["T"])
    uvw = cam["P_rect_02"].reshape(3, 4) @ R4 @ Tr @ np.append(p, 1.0)
    assert np.abs(uvw[:2] / uvw[2] - uv[0]).max() < 0.5
    # Real scan 000000 projects into the image with pykitti's matrices point for point.
    ds_velo = ds.get_velo(0)[:, :3].astype(np.float64)
    frame = ksrc.load_raw_frame(ksrc.find_raw_drives(root)[0], 0)
    np.testing.assert_array_equal(frame.lidar.points_m, ds_velo)
    front = ds_velo[ds_velo[:, 0] > 5][:1000]
    uv_ours, _, _ = frame.calib.project_velo(front)
    uvw_pk = (ds.calib.K_cam2 @ (ds.calib.T_cam2_velo @ np.c_[front, np.ones(len(front))].T)[:3]).T
    np.testing.assert_allclose(uv_ours, uvw_pk[:, :2] / uvw_pk[:, 2:], atol=1e-6)


def test_load_object_calib_synthetic(tmp_path):
    P2 = np.array([[700.0, 0, 600, 42.0], [0, 700, 180, 0], [0, 0, 1, 0]])
    Tr = np.hstack([kf.R_CAM0_FROM_VELO, kf.T_CAM0_FROM_VELO_M[:, None]])
    path = tmp_path / "000000.txt"
    path.write_text(f"P2: {kf._fmt(P2)}\nR0_rect: {kf._fmt(np.eye(3))}\nTr_velo_to_cam: {kf._fmt(Tr)}\n\n")
    calib = kio.load_object_calib(path)
    assert calib.image_wh == kio.DEFAULT_IMAGE_WH
    np.testing.assert_array_equal(calib.T_velo_from_imu, np.eye(4))
    uv, depth, _ = calib.project_velo(np.array([[10.0, -1.0, 0.5]]))
    np.testing.assert_allclose(uv[0], [700 * 1.06 / 9.73 + 600, 700 * -0.58 / 9.73 + 180], atol=1e-9)
    path.write_text(f"P2: {kf._fmt(P2)}\nTr_velo_to_cam: {kf._fmt(Tr)}\n")
    with pytest.raises(UserError, match="missing calib key 'R0_rect'"):
        kio.load_object_calib(path)
    # Tr_velo_to_cam's 3x3 part must be a rotation too (a transposed-sign row makes it a reflection).
    flipped = Tr.copy()
    flipped[1, :3] *= -1
    path.write_text(f"P2: {kf._fmt(P2)}\nR0_rect: {kf._fmt(np.eye(3))}\nTr_velo_to_cam: {kf._fmt(flipped)}\n")
    with pytest.raises(UserError, match="'Tr_velo_to_cam' .* is not a rotation"):
        kio.load_object_calib(path)


def test_load_object_calib_real(real):
    split = real / "kitti-object/training"
    c0 = kio.load_object_calib(split / "calib/000000.txt", split / "image_2/000000.png")
    assert c0.image_wh == (1224, 370)
    c1 = kio.load_object_calib(split / "calib/000001.txt", split / "image_2/000001.png")
    assert c1.image_wh == (1242, 375)
    assert kio.load_object_calib(split / "calib/000000.txt").image_wh == (1242, 375)
    assert c0.K_cam2[0, 0] == pytest.approx(707.0493)
    assert c0.T_velo_from_imu[0, 3] == pytest.approx(-0.8086759)
    # x translation: (R0_rect @ t_velo_to_cam)[0] + P2[0,3] / P2[0,0], from the file's numbers
    r0_row0 = np.array([9.999128e-01, 1.009263e-02, -8.511932e-03])
    t_velo_to_cam = np.array([-2.457729e-02, -6.127237e-02, -3.321029e-01])
    expected_x = r0_row0 @ t_velo_to_cam + 4.575831e01 / 7.070493e02
    assert c0.T_cam2_from_velo[0, 3] == pytest.approx(expected_x, abs=1e-9)


# ---------------------------------------------------------------------------------------------- OXTS


def test_read_oxts_motion(tmp_path):
    values = kf.oxts_values(0, 7.0)
    values[20:23] = [0.01, -0.02, 0.3]
    path = tmp_path / "0.txt"
    path.write_text(" ".join(str(v) for v in values) + "\n")
    m = kio.read_oxts_motion(path)
    np.testing.assert_array_equal(m.velocity_imu_mps, [7.0, 0.0, 0.0])
    np.testing.assert_array_equal(m.angular_velocity_imu_rps, [0.01, -0.02, 0.3])
    assert m.values.shape == (30,) and m.field("numsats") == 11
    path.write_text("1 2 3\n")
    with pytest.raises(UserError, match="3 values, expected 30") as e:
        kio.read_oxts_motion(path)
    assert str(path) in str(e.value)


def test_read_oxts_motion_real(real):
    m = kio.read_oxts_motion(real / "kitti-raw-calib" / kf.DATE / kf.DRIVE_DIR / "oxts/data/0000000000.txt")
    np.testing.assert_allclose(m.velocity_imu_mps, [13.172716663769, -0.12475264293164, -0.032919903047354])
    np.testing.assert_allclose(m.angular_velocity_imu_rps, [0.0089018002187228, -0.022495299354602,
                                                           -0.018809330937153])


# ---------------------------------------------------------------------------------------------- timestamps


def test_read_timestamps_keeps_nanoseconds(tmp_path):
    path = tmp_path / "timestamps.txt"
    path.write_text("2011-09-26 13:02:25.964389445\n2011-09-26 13:02:26.064389445\n2011-09-26 13:02:26.1\n")
    t = kio.read_timestamps(path)
    assert t.dtype == np.float64
    assert t[1] - t[0] == pytest.approx(0.1, abs=1e-9)
    assert t[2] - t[1] == pytest.approx(0.035610555, abs=1e-9)
    assert t[0] == pytest.approx(13 * 3600 + 2 * 60 + 25.964389445, abs=1e-9)
    ns = kio.read_timestamps_ns(path)
    assert ns[1] - ns[0] == 100_000_000 and ns[0] % 1_000_000_000 == 964_389_445
    path.write_text("2011-09-26 13:02:25.964389445\nnot a time\n")
    with pytest.raises(UserError, match="line 2") as e:
        kio.read_timestamps(path)
    assert str(path) in str(e.value)


def test_read_timestamps_real(real):
    t = kio.read_timestamps(real / "kitti-raw-calib" / kf.DATE / kf.DRIVE_DIR / "oxts/timestamps.txt")
    assert len(t) == 108
    assert t[1] - t[0] == pytest.approx(26.074347616 - 25.964389445, abs=1e-9)


# ---------------------------------------------------------------------------------------------- tracklets


def test_read_tracklets_and_static_ego_velocity(tmp_path):
    root = kf.make_raw_tree(tmp_path, n_frames=4, ego_speed_mps=0.0, car_speed_mps=5.0)
    tracks = kio.read_tracklets(root / kf.DATE / kf.DRIVE_DIR / "tracklet_labels.xml")
    assert len(tracks) == 1
    trk = tracks[0]
    assert (trk.object_type, trk.first_frame, trk.poses.shape) == ("Car", 0, (4, 6))
    assert (trk.h_m, trk.w_m, trk.l_m) == kf.CAR_HWL_M
    for frame in range(4):  # one-sided at 0 and 3, central in between
        (box,) = kio.boxes_at_frame(tracks, frame)
        np.testing.assert_allclose(box.velocity_velo_mps, [5.0, 0.0, 0.0], atol=1e-6)
        np.testing.assert_allclose(box.velocity_over_ground_velo_mps, [5.0, 0.0, 0.0], atol=1e-6)
        assert not box.over_ground and box.class_id == CLASS_ID["car"] and box.track_index == 0
    (box,) = kio.boxes_at_frame(tracks, 2)
    np.testing.assert_allclose(box.centre_velo_m, kf.CAR_START_VELO_M + [1.0, 0.0, 0.75], atol=1e-9)
    np.testing.assert_allclose(box.size_lwh_m, [4.0, 1.6, 1.5])
    assert kio.boxes_at_frame(tracks, 4) == []


def test_boxes_over_ground_with_moving_ego(tmp_path):
    root = kf.make_raw_tree(tmp_path, n_frames=3, ego_speed_mps=10.0, car_speed_mps=5.0)
    tracks = kio.read_tracklets(root / kf.DATE / kf.DRIVE_DIR / "tracklet_labels.xml")
    T_velo_from_imu = kio.load_raw_calib(root / kf.DATE).T_velo_from_imu
    poses = [kf.T_world_from_velo(k, 10.0, T_velo_from_imu) for k in range(3)]
    for frame in range(3):
        (box,) = kio.boxes_at_frame(tracks, frame, 0.1, poses)
        np.testing.assert_allclose(box.velocity_velo_mps, [-5.0, 0.0, 0.0], atol=1e-6)
        np.testing.assert_allclose(box.velocity_over_ground_velo_mps, [5.0, 0.0, 0.0], atol=1e-6)
        assert box.over_ground
    with pytest.raises(UserError, match="no ego pose"):
        kio.boxes_at_frame(tracks, 2, 0.1, poses[:2])


def test_boxes_single_pose_zero_velocity_and_yaw():
    trk = kio.Tracklet("Pedestrian", 1.8, 0.6, 0.8, 5, np.array([[1.0, 2.0, -1.7, 0.0, 0.0, 0.3]]))
    assert kio.boxes_at_frame([trk], 4) == []
    (box,) = kio.boxes_at_frame([trk], 5, 0.1, {5: np.eye(4)})
    np.testing.assert_array_equal(box.velocity_velo_mps, np.zeros(3))
    np.testing.assert_array_equal(box.velocity_over_ground_velo_mps, np.zeros(3))
    assert box.class_id == CLASS_ID["pedestrian"] and box.yaw_rad == pytest.approx(0.3)
    np.testing.assert_allclose(box.centre_velo_m, [1.0, 2.0, -0.8])


@pytest.mark.parametrize("text, message", [
    ("<tracklets><count>1</count><item>", "malformed tracklet XML"),
    ("<boost_serialization><other/></boost_serialization>", "no <tracklets>"),
    ("<tracklets><count>2</count><item><objectType>Car</objectType></item></tracklets>", "<count> 2"),
    ("<tracklets><count>1</count><item><objectType>Car</objectType><h>1</h><w>1</w><l>x</l>"
     "<first_frame>0</first_frame><poses><count>0</count></poses></item></tracklets>", "<l> 'x'"),
])
def test_read_tracklets_rejects(tmp_path, text, message):
    path = tmp_path / "tracklet_labels.xml"
    path.write_text(text)
    with pytest.raises(UserError, match=message) as e:
        kio.read_tracklets(path)
    assert str(path) in str(e.value)


def _box(centre, lwh, yaw):
    return kio.BoxState("Car", 0, np.array(centre, float), np.array(lwh, float), yaw, np.zeros(3),
                        np.zeros(3), False, 0)


def test_points_in_boxes_oriented():
    boxes = [_box([10.0, 0.0, 0.0], [4.0, 2.0, 1.5], math.pi / 2),
             _box([0.0, 5.0, 0.0], [2.0, 2.0, 2.0], 0.0)]
    pts = np.array([
        [10.0, 1.9, 0.0],   # along the (now y-pointing) length: inside box 0
        [11.5, 0.0, 0.0],   # beyond the half width 1.0 across x: outside
        [10.9, -1.9, 0.7],  # inside box 0 near a corner
        [10.0, 0.0, 0.8],   # above the half height 0.75: outside
        [0.5, 5.5, -0.9],   # box 1
        [0.0, 0.0, 0.0],
    ])
    np.testing.assert_array_equal(kio.points_in_boxes(pts, boxes), [0, -1, 0, -1, 1, -1])
    assert kio.points_in_boxes(pts, []).tolist() == [-1] * 6


# ---------------------------------------------------------------------------------------------- sources


def test_find_raw_drives(raw_root):
    (drive,) = ksrc.find_raw_drives(raw_root)
    assert (drive.date, drive.drive, drive.name) == (kf.DATE, kf.DRIVE, kf.DRIVE_DIR)
    assert drive.frame_names == ["0000000000", "0000000001", "0000000002"]
    assert drive.timestamps_source == "velodyne_points"
    np.testing.assert_allclose(np.diff(drive.timestamps_s), [0.1, 0.1], atol=1e-9)
    assert ksrc.find_raw_drives(raw_root, date=kf.DATE, drive=1)[0].drive == "0001"
    assert ksrc.find_raw_drives(raw_root / kf.DATE, drive="0001")[0].path == drive.path
    with pytest.raises(UserError, match="no drive 0002"):
        ksrc.find_raw_drives(raw_root, drive=2)
    with pytest.raises(UserError, match="no date folder '2011_09_28'"):
        ksrc.find_raw_drives(raw_root, date="2011_09_28")


def test_find_raw_drives_errors(tmp_path, raw_root):
    with pytest.raises(UserError, match="not found"):
        ksrc.find_raw_drives(tmp_path / "nowhere")
    (tmp_path / "flat").mkdir()
    with pytest.raises(UserError, match="wrong layout: expected ROOT/YYYY_MM_DD/YYYY_MM_DD_drive_XXXX_sync"):
        ksrc.find_raw_drives(tmp_path / "flat")
    (raw_root / kf.DATE / f"{kf.DATE}_drive_0005_sync" / "oxts").mkdir(parents=True)
    with pytest.raises(UserError, match="no velodyne_points/data") as e:
        ksrc.find_raw_drives(raw_root)
    assert "drive_0005_sync" in str(e.value)


def test_timestamp_fallbacks(raw_root):
    drive_dir = raw_root / kf.DATE / kf.DRIVE_DIR
    (drive_dir / "velodyne_points" / "timestamps.txt").unlink()
    (drive,) = ksrc.find_raw_drives(raw_root)
    assert drive.timestamps_source == "oxts"
    assert drive.timestamps_s[0] == pytest.approx(kf.T0_NS_OF_DAY * 1e-9 - 0.0025, abs=1e-9)
    (drive_dir / "oxts" / "timestamps.txt").unlink()
    (drive,) = ksrc.find_raw_drives(raw_root)
    assert drive.timestamps_source == "frame_index"
    np.testing.assert_allclose(drive.timestamps_s, [0.0, 0.1, 0.2])


def test_load_raw_frame_labels_points(raw_root):
    (drive,) = ksrc.find_raw_drives(raw_root)
    frame = ksrc.load_raw_frame(drive, 1)
    assert frame.key == f"{kf.DRIVE_DIR}/0000000001"
    assert frame.lidar.frame == "velodyne" and frame.timestamp_s == pytest.approx(drive.timestamps_s[1])
    np.testing.assert_array_equal(frame.oxts.velocity_imu_mps, [10.0, 0.0, 0.0])
    n_static = len(kf.static_scene_points()[0])
    assert len(frame.lidar) == n_static + 27
    car = frame.lidar.instance == 0
    assert car.sum() == 27 and car[n_static:].all()
    assert (frame.lidar.class_id[car] == CLASS_ID["car"]).all()
    assert (frame.lidar.class_id[~car] == UNKNOWN_CLASS).all()
    np.testing.assert_allclose(frame.lidar.velocity_mps[car], np.tile([5.0, 0, 0], (27, 1)), atol=1e-6)
    np.testing.assert_array_equal(frame.lidar.velocity_mps[~car], 0.0)
    (box,) = frame.boxes
    assert box.over_ground
    np.testing.assert_allclose(box.velocity_velo_mps, [-5.0, 0.0, 0.0], atol=1e-6)
    # The wall stays put in the world: frame 1 sees it 1 m closer after 0.1 s at 10 m/s.
    wall = np.isclose(frame.lidar.intensity, 0.3)
    np.testing.assert_allclose(frame.lidar.points_m[wall, 0], kf.WALL_X_M - 1.0, atol=1e-5)
    with pytest.raises(UserError, match="no velodyne scan 0000000007.bin"):
        ksrc.load_raw_frame(drive, 7)


def test_load_raw_frame_without_tracklets_or_oxts(tmp_path):
    root = kf.make_raw_tree(tmp_path, n_frames=2, with_tracklets=False)
    for p in (root / kf.DATE / kf.DRIVE_DIR / "oxts" / "data").glob("*.txt"):
        p.unlink()
    frame = ksrc.load_raw_frame(ksrc.find_raw_drives(root)[0], 0)
    assert frame.oxts is None and frame.boxes == []
    assert (frame.lidar.instance == -1).all() and not frame.lidar.velocity_mps.any()


def test_moving_ego_real_calib_over_ground(real, tmp_path):
    root = kf.make_raw_tree(tmp_path, real_data_dir=real, n_frames=3)
    (drive,) = ksrc.find_raw_drives(root)
    frame = ksrc.load_raw_frame(drive, 0)
    R_velo_from_imu = drive.calib.T_velo_from_imu[:3, :3]
    (box,) = frame.boxes
    np.testing.assert_allclose(box.velocity_over_ground_velo_mps, R_velo_from_imu @ [5.0, 0, 0], atol=1e-6)
    assert (frame.lidar.instance == 0).sum() == 27


def test_object_frames_real(real):
    refs = ksrc.find_object_frames(real / "kitti-object")
    assert [r.key for r in refs] == ["training/000000", "training/000001", "training/000002"]
    assert [r.key for r in ksrc.find_object_frames(real / "kitti-object/training")] == [r.key for r in refs]
    frame = ksrc.load_object_frame(refs[0])
    assert frame.key == "training/000000" and frame.oxts is None and frame.calib.image_wh == (1224, 370)
    assert len(frame.lidar) == (real / "kitti-object/training/velodyne/000000.bin").stat().st_size // 16
    _, _, inside = frame.calib.project_velo(frame.lidar.points_m)
    assert 10_000 < inside.sum() < len(frame.lidar)


def test_find_object_frames_errors(tmp_path):
    with pytest.raises(UserError, match="wrong layout"):
        ksrc.find_object_frames(tmp_path)
    split = tmp_path / "training"
    (split / "velodyne").mkdir(parents=True)
    _bin(split / "velodyne" / "000003.bin", [[1, 2, 3, 0]])
    with pytest.raises(UserError, match="no calib/000003.txt"):
        ksrc.find_object_frames(tmp_path)


def test_pykitti_errors_are_user_errors(raw_root):
    date_dir = raw_root / kf.DATE
    cam = date_dir / "calib_cam_to_cam.txt"
    text = cam.read_text()
    cam.write_text(text.replace("corner_dist", "\ncorner_dist"))
    with pytest.raises(UserError, match="blank lines") as e:
        ksrc.open_pykitti_raw(raw_root, kf.DATE, 1)
    assert "calib_cam_to_cam.txt" in str(e.value)
    assert kio.load_raw_calib(date_dir).image_wh == (1242, 375)  # our reader takes blank lines
    cam.write_text("\n".join(line for line in text.splitlines() if not line.startswith("R_rect_03")) + "\n")
    with pytest.raises(UserError, match="missing calib key 'R_rect_03'"):
        ksrc.open_pykitti_raw(raw_root, kf.DATE, 1)
    cam.write_text(text)
    (date_dir / kf.DRIVE_DIR / "oxts" / "timestamps.txt").unlink()
    with pytest.raises(UserError, match="timestamps.txt"):
        ksrc.open_pykitti_raw(raw_root, kf.DATE, 1)


# ---------------------------------------------------------------------------------------------- ego motion


def test_ego_motion_yaw_rate_and_lever_arm():
    values = kf.oxts_values(0, 10.0)
    values[20:23] = [0.0, 0.0, 0.5]  # wf wl wu: pure yaw rate
    oxts = kio.oxts_motion_from_values(np.array(values, float))
    T_velo_from_imu = transform_from_xyz_yaw(0.5, 0.0, 0.8)   # IMU origin at velo (0.5, 0, 0.8)
    T_radar_from_velo = transform_from_xyz_yaw(-1.5, -0.5, 0.0)  # radar at velo (1.5, 0.5, 0)
    ego = ksrc.ego_motion_in_frame(oxts, T_radar_from_velo, T_velo_from_imu)
    np.testing.assert_allclose(ego.lever_arm_m, [1.0, 0.5, -0.8])  # radar minus IMU
    np.testing.assert_allclose(ego.velocity_mps, [10.0, 0, 0])
    np.testing.assert_allclose(ego.angular_velocity_rps, [0, 0, 0.5])
    # v + w x lever = (10, 0, 0) + (0, 0, 0.5) x (1, 0.5, -0.8) = (10 - 0.25, 0.5, 0)
    np.testing.assert_allclose(ego.radar_velocity_mps(), [9.75, 0.5, 0.0])


def test_ego_motion_rotated_radar():
    values = kf.oxts_values(0, 10.0)
    values[20:23] = [0.0, 0.0, 0.5]
    oxts = kio.oxts_motion_from_values(np.array(values, float))
    # Radar at velo (2, 0, 0) looking left (yaw +90 deg): T_radar_from_velo = inv(T_velo_from_radar).
    T_velo_from_radar = transform_from_xyz_yaw(2.0, 0.0, 0.0, math.pi / 2)
    ego = ksrc.ego_motion_in_frame(oxts, np.linalg.inv(T_velo_from_radar), np.eye(4))
    # In velo axes: v = (10, 0, 0) + (0, 0, 0.5) x (2, 0, 0) = (10, 1, 0); in radar axes (x left): (1, -10, 0)
    np.testing.assert_allclose(ego.radar_velocity_mps(), [1.0, -10.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(ego.lever_arm_m, [0.0, -2.0, 0.0], atol=1e-12)


def test_velodyne_range_check_names_far_points_on_either_side_and_ignores_reflectance(tmp_path):
    scan = np.tile(np.array([[5.0, 1.0, -1.0, 0.3]], np.float32), (100, 1))
    scan[7, 3] = 5000.0  # reflectance is not a coordinate: no refusal
    path = tmp_path / "a.bin"
    scan.tofile(path)
    pts, refl = kio.read_velodyne_bin(path)
    assert pts.shape == (100, 3) and refl[7] == 5000.0
    for col, value in ((1, -2000.0), (2, 1500.0)):
        bad = scan.copy()
        bad[42, col] = value
        bad.tofile(path)
        with pytest.raises(UserError, match=r"1 of 100 points lie beyond 1000 m \(first: point 42\)"):
            kio.read_velodyne_bin(path)
