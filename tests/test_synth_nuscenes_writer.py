"""simradar.synth.write_nuscenes against the real nuScenes devkit, on two tiny synthetic scenes."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import cv2  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from nuscenes.nuscenes import NuScenes  # noqa: E402
from nuscenes.utils.data_classes import RadarPointCloud  # noqa: E402
from nuscenes.utils.data_io import load_bin_file  # noqa: E402
from pyquaternion import Quaternion  # noqa: E402

from simradar.io.pcd import empty_records, write_radar_pcd  # noqa: E402
from simradar.synth.record import Box, KeyFrame, SceneRecording, SensorCalibration, SensorSample  # noqa: E402
from simradar.synth.write_nuscenes import (  # noqa: E402
    ATTRIBUTES,
    LIDARSEG_INDEX,
    TABLE_NAMES,
    quaternion_from_rotation,
    write_nuscenes_tables,
)

VERSION = "v1.0-synth"
EGO_SPEED = 10.0
CAR_SPEED = 5.0
YAW = 0.3  # ego heading in the world
KF_PERIOD_US = 500_000
N_KF = 3
N_LIDAR_PTS = 40
W, H = 160, 90
CHANNELS = ("CAM_FRONT", "LIDAR_TOP", "RADAR_FRONT")


def _T(R: np.ndarray, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


T_EGO_CAM = _T(np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]), [1.7, 0.0, 1.5])
T_EGO_LIDAR = _T(np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]), [0.98, 0.0, 1.84])
T_EGO_RADAR = _T(np.eye(3), [3.4, 0.0, 0.5])
K = np.array([[100.0, 0.0, 80.0], [0.0, 100.0, 45.0], [0.0, 0.0, 1.0]])


def _ego0(scene_idx: int) -> np.ndarray:
    return np.array([100.0 + 50.0 * scene_idx, 200.0, 0.0])


def _ego_pose(scene_idx: int, t_s: float) -> np.ndarray:
    pos = _ego0(scene_idx) + EGO_SPEED * t_s * np.array([np.cos(YAW), np.sin(YAW), 0.0])
    return _T(_rz(YAW), pos)


def _car_center(scene_idx: int, t_s: float) -> np.ndarray:
    c0 = _ego0(scene_idx) + _rz(YAW) @ np.array([15.0, 0.0, 0.0]) + np.array([0.0, 0.0, 0.8])
    return c0 + np.array([CAR_SPEED * t_s, 0.0, 0.0])


def _ped_center(scene_idx: int) -> np.ndarray:
    return _ego0(scene_idx) + _rz(YAW) @ np.array([12.0, 3.0, 0.9])


def _t0(scene_idx: int) -> int:
    return 1_600_000_000_000_000 + scene_idx * 100_000_000


def _lidar_points(ts: int) -> np.ndarray:
    rng = np.random.default_rng(ts % 2**32)
    pts = np.zeros((N_LIDAR_PTS, 5), dtype=np.float32)
    pts[:, 0] = rng.uniform(-4.0, 4.0, N_LIDAR_PTS)  # lidar x: right
    pts[:, 1] = rng.uniform(5.0, 30.0, N_LIDAR_PTS)  # lidar y: forward
    pts[:, 2] = rng.uniform(-1.6, 0.5, N_LIDAR_PTS)
    pts[:, 3] = rng.uniform(0.0, 100.0, N_LIDAR_PTS)
    pts[:, 4] = rng.integers(0, 32, N_LIDAR_PTS)
    return pts


def _radar_records() -> np.ndarray:
    rec = empty_records(3)
    rec["x"] = [10.0, 15.0, 20.0]
    rec["y"] = [0.0, 1.0, -2.0]
    rec["rcs"] = 5.0
    rec["ambig_state"] = 3
    rec["invalid_state"] = 0
    rec["dyn_prop"] = 0
    rec["vx_comp"] = [0.5, -5.0, 0.0]
    return rec


def _timeline(t0: int, period_us: float, offset_us: int, i_range: range) -> list[int]:
    return [t0 + offset_us + round(i * period_us) for i in i_range]


def make_recording(root: Path, scene_idx: int, name: str, description: str, condition: str) -> SceneRecording:
    """3 key frames at 2 Hz; CAM_FRONT 12 Hz, LIDAR_TOP 20 Hz, RADAR_FRONT 13 Hz, with leading and trailing
    sweeps; files written at their relpaths."""
    t0 = _t0(scene_idx)
    kf_ts = [t0 + k * KF_PERIOD_US for k in range(N_KF)]
    times = {
        "CAM_FRONT": _timeline(t0, 1e6 / 12, -3_000, range(-1, 15)),
        "LIDAR_TOP": _timeline(t0, 50_000, 0, range(-2, 23)),
        "RADAR_FRONT": _timeline(t0, 1e6 / 13, 10_000, range(-1, 16)),
    }
    samples = []
    for channel, ts_list in times.items():
        ts_arr = np.array(ts_list)
        kf_of = {int(np.argmin(np.abs(ts_arr - kt))): k for k, kt in enumerate(kf_ts)}
        for i, ts in enumerate(ts_list):
            k = kf_of.get(i, -1)
            folder = "samples" if k >= 0 else "sweeps"
            ext = {"CAM_FRONT": "jpg", "LIDAR_TOP": "pcd.bin", "RADAR_FRONT": "pcd"}[channel]
            rel = f"{folder}/{channel}/{name}__{channel}__{ts}.{ext}"
            path = root / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            labels = None
            if channel == "CAM_FRONT":
                img = np.full((H, W, 3), 40 + 10 * (i % 10), np.uint8)
                assert cv2.imwrite(str(path), img)
            elif channel == "LIDAR_TOP":
                pts = _lidar_points(ts)
                path.write_bytes(pts.tobytes())
                if k >= 0:
                    labels = np.where(pts[:, 2] < -1.0, LIDARSEG_INDEX["flat.driveable_surface"],
                                      LIDARSEG_INDEX["vehicle.car"]).astype(np.uint8)
            else:
                write_radar_pcd(path, _radar_records())
            samples.append(SensorSample(channel, ts, _ego_pose(scene_idx, (ts - t0) * 1e-6), rel, k, labels))
    key_frames = []
    for k, kt in enumerate(kf_ts):
        t_s = (kt - t0) * 1e-6
        boxes = [Box(1, "vehicle.car", "vehicle.moving", _car_center(scene_idx, t_s), (1.8, 4.5, 1.6), 0.0,
                     num_lidar_pts=12, num_radar_pts=1, visibility=4,
                     velocity_world_mps=np.array([CAR_SPEED, 0.0, 0.0]))]
        if k >= 1:
            boxes.append(Box(2, "human.pedestrian.adult", "pedestrian.standing", _ped_center(scene_idx),
                             (0.6, 0.7, 1.8), YAW, num_lidar_pts=3, visibility=2))
        key_frames.append(KeyFrame(kt, tuple(boxes)))
    calibs = (
        SensorCalibration("CAM_FRONT", "camera", T_EGO_CAM, K, (W, H)),
        SensorCalibration("LIDAR_TOP", "lidar", T_EGO_LIDAR),
        SensorCalibration("RADAR_FRONT", "radar", T_EGO_RADAR),
    )
    # Deliberately unsorted sample order: the writer sorts.
    samples = samples[::-1]
    return SceneRecording(name, description, condition, "synth-town", "2020-09-13", calibs, tuple(key_frames),
                          tuple(samples))


SPLIT_OF = {"scene-synth-0001": "train", "scene-synth-0002": "val"}


def make_recordings(root: Path) -> list[SceneRecording]:
    return [
        make_recording(root, 0, "scene-synth-0001", "Straight road, one car ahead, rain", "rain"),
        make_recording(root, 1, "scene-synth-0002", "Straight road, one car ahead", "night"),
    ]


@pytest.fixture(scope="module")
def written(tmp_path_factory) -> tuple[Path, list[SceneRecording]]:
    root = tmp_path_factory.mktemp("nusc")
    recs = make_recordings(root)
    write_nuscenes_tables(root, VERSION, recs, SPLIT_OF)
    return root, recs


@pytest.fixture(scope="module")
def nusc(written) -> NuScenes:
    root, _ = written
    return NuScenes(version=VERSION, dataroot=str(root), verbose=False)


def _scene(nusc: NuScenes, name: str) -> dict:
    return next(s for s in nusc.scene if s["name"] == name)


def _scene_idx(name: str) -> int:
    return sorted(SPLIT_OF).index(name)


def _writer_files(root: Path) -> dict[str, str]:
    out = {}
    for sub in (VERSION, f"lidarseg/{VERSION}", "maps"):
        for p in sorted((root / sub).rglob("*")):
            if p.is_file():
                out[str(p.relative_to(root))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def test_tables_load_and_samples(nusc):
    assert len(nusc.sample) == 2 * N_KF
    assert len(nusc.scene) == 2 and len(nusc.log) == 2
    assert {s["channel"] for s in nusc.sensor} == set(CHANNELS)
    assert len(nusc.calibrated_sensor) == 2 * len(CHANNELS)
    assert len(nusc.attribute) == 8 and {a["name"] for a in nusc.attribute} == set(ATTRIBUTES)
    assert [v["level"] for v in sorted(nusc.visibility, key=lambda v: v["token"])] == [
        "v0-40", "v40-60", "v60-80", "v80-100"]
    assert {log["token"] for log in nusc.log} == set(nusc.map[0]["log_tokens"])
    assert nusc.map[0]["mask"].mask().shape == (8, 8)  # the PNG exists and decodes
    for scene in nusc.scene:
        tok, n, last = scene["first_sample_token"], 0, ""
        while tok:
            sample = nusc.get("sample", tok)
            assert sample["scene_token"] == scene["token"]
            assert set(sample["data"]) == set(CHANNELS)
            n, last, tok = n + 1, tok, sample["next"]
        assert n == scene["nbr_samples"] == N_KF
        assert last == scene["last_sample_token"]
        assert nusc.get("log", scene["log_token"])["map_token"] == nusc.map[0]["token"]


def test_sample_data_chains(nusc, written):
    _, recs = written
    for rec in recs:
        scene = _scene(nusc, rec.name)
        sample_tokens = set()
        tok = scene["first_sample_token"]
        while tok:
            sample_tokens.add(tok)
            tok = nusc.get("sample", tok)["next"]
        last_sample = scene["last_sample_token"]
        for channel in CHANNELS:
            sds = [sd for sd in nusc.sample_data if sd["channel"] == channel and sd["sample_token"] in sample_tokens]
            expected = sorted(s.timestamp_us for s in rec.samples if s.channel == channel)
            assert len(sds) == len(expected)
            head = [sd for sd in sds if sd["prev"] == ""]
            assert len(head) == 1
            chain, sd = [], head[0]
            while True:
                chain.append(sd)
                if not sd["next"]:
                    break
                sd = nusc.get("sample_data", sd["next"])
            assert [c["timestamp"] for c in chain] == expected
            assert sum(not c["is_key_frame"] for c in chain) == len(expected) - N_KF
            for c in chain:
                assert c["fileformat"] == ("jpg" if channel == "CAM_FRONT" else "pcd")
                assert (c["width"], c["height"]) == ((W, H) if channel == "CAM_FRONT" else (0, 0))
                assert Path(nusc.get_sample_data_path(c["token"])).is_file()
                pose = nusc.get("ego_pose", c["ego_pose_token"])
                assert pose["timestamp"] == c["timestamp"]
                # The sample is that of the next key frame of this channel at or after it, else the last one.
                kf_after = [k for k in chain if k["is_key_frame"] and k["timestamp"] >= c["timestamp"]]
                assert c["sample_token"] == (kf_after[0]["sample_token"] if kf_after else last_sample)
            assert chain[0]["sample_token"] == scene["first_sample_token"]  # leading sweeps
            assert chain[-1]["sample_token"] == last_sample and not chain[-1]["is_key_frame"]  # trailing sweeps


def test_calibration_and_pose_rotations(nusc):
    for cs in nusc.calibrated_sensor:
        channel = nusc.get("sensor", cs["sensor_token"])["channel"]
        T = {"CAM_FRONT": T_EGO_CAM, "LIDAR_TOP": T_EGO_LIDAR, "RADAR_FRONT": T_EGO_RADAR}[channel]
        np.testing.assert_allclose(Quaternion(cs["rotation"]).rotation_matrix, T[:3, :3], atol=1e-12)
        np.testing.assert_allclose(cs["translation"], T[:3, 3])
        if channel == "CAM_FRONT":
            np.testing.assert_allclose(cs["camera_intrinsic"], K)
        else:
            assert cs["camera_intrinsic"] == []
    for pose in nusc.ego_pose[:10]:
        np.testing.assert_allclose(Quaternion(pose["rotation"]).rotation_matrix, _rz(YAW), atol=1e-12)
    rng = np.random.default_rng(0)
    for _ in range(50):
        q = Quaternion(rng.normal(size=4)).normalised
        assert np.allclose(Quaternion(quaternion_from_rotation(q.rotation_matrix)).rotation_matrix,
                           q.rotation_matrix, atol=1e-12)
        assert quaternion_from_rotation(q.rotation_matrix)[0] >= 0.0


def test_annotations_velocity_and_boxes(nusc):
    cars = [a for a in nusc.sample_annotation if a["category_name"] == "vehicle.car"]
    assert len(cars) == 2 * N_KF
    for ann in cars:
        np.testing.assert_allclose(nusc.box_velocity(ann["token"]), [CAR_SPEED, 0.0, 0.0], atol=1e-6)
        assert [nusc.get("attribute", t)["name"] for t in ann["attribute_tokens"]] == ["vehicle.moving"]
        assert ann["visibility_token"] == "4" and ann["num_lidar_pts"] == 12 and ann["num_radar_pts"] == 1
    peds = [a for a in nusc.sample_annotation if a["category_name"] == "human.pedestrian.adult"]
    assert len(peds) == 2 * (N_KF - 1)
    for inst in nusc.instance:
        chain, tok = [], inst["first_annotation_token"]
        while tok:
            chain.append(nusc.get("sample_annotation", tok))
            tok = chain[-1]["next"]
        assert len(chain) == inst["nbr_annotations"] and chain[-1]["token"] == inst["last_annotation_token"]
        times = [nusc.get("sample", a["sample_token"])["timestamp"] for a in chain]
        assert times == sorted(times)

    for scene in nusc.scene:
        idx = _scene_idx(scene["name"])
        t0 = _t0(idx)
        # A LIDAR_TOP sweep a quarter second in: boxes are interpolated between samples 0 and 1.
        sweep = next(sd for sd in nusc.sample_data
                     if sd["channel"] == "LIDAR_TOP" and sd["timestamp"] == t0 + 250_000)
        assert not sweep["is_key_frame"]
        car = next(b for b in nusc.get_boxes(sweep["token"]) if b.name == "vehicle.car")
        np.testing.assert_allclose(car.center, _car_center(idx, 0.25), atol=1e-6)

        # Key frame LIDAR_TOP: boxes in the sensor frame where the geometry puts them.
        sample = nusc.get("sample", nusc.get("sample", scene["first_sample_token"])["next"])
        sd_token = sample["data"]["LIDAR_TOP"]
        sd = nusc.get("sample_data", sd_token)
        _, boxes, intrinsic = nusc.get_sample_data(sd_token)
        assert intrinsic is None
        t_s = (sd["timestamp"] - t0) * 1e-6
        T_sensor_world = np.linalg.inv(_ego_pose(idx, t_s) @ T_EGO_LIDAR)
        car = next(b for b in boxes if b.name == "vehicle.car")
        np.testing.assert_allclose(car.center, (T_sensor_world @ np.append(_car_center(idx, t_s), 1.0))[:3],
                                   atol=1e-6)
        np.testing.assert_allclose(car.rotation_matrix, T_sensor_world[:3, :3], atol=1e-9)
        np.testing.assert_allclose(car.wlh, [1.8, 4.5, 1.6])
        _, cam_boxes, cam_k = nusc.get_sample_data(sample["data"]["CAM_FRONT"])
        np.testing.assert_allclose(cam_k, K)


def test_lidarseg(nusc, written):
    root, _ = written
    assert len(nusc.lidarseg) == 2 * N_KF
    assert nusc.lidarseg_idx2name_mapping == {v: k for k, v in LIDARSEG_INDEX.items()}
    assert nusc.lidarseg_name2idx_mapping["vehicle.car"] == 17
    for sample in nusc.sample:
        sd_token = sample["data"]["LIDAR_TOP"]
        rec = nusc.get("lidarseg", sd_token)
        assert rec["sample_data_token"] == sd_token
        assert rec["filename"] == f"lidarseg/{VERSION}/{sd_token}_lidarseg.bin"
        labels = load_bin_file(str(root / rec["filename"]), type="lidarseg")
        assert labels.dtype == np.uint8 and len(labels) == N_LIDAR_PTS
        assert set(np.unique(labels)) <= {17, 24}


def test_radar_multisweep_and_render(nusc, written, tmp_path):
    for sample in nusc.sample:
        pc, times = RadarPointCloud.from_file_multisweep(nusc, sample, "RADAR_FRONT", "LIDAR_TOP", nsweeps=3)
        assert pc.points.shape[0] == 18 and pc.points.shape[1] >= 3
        assert times.shape == (1, pc.points.shape[1])
    sample_token = nusc.scene[0]["first_sample_token"]
    sample_token = nusc.get("sample", sample_token)["next"]
    try:
        for channel in ("LIDAR_TOP", "RADAR_FRONT"):
            out = tmp_path / f"x_{channel}.png"
            nusc.render_pointcloud_in_image(sample_token, pointsensor_channel=channel, out_path=str(out),
                                            verbose=False)
            assert out.is_file()
        out = tmp_path / "seg.png"
        nusc.render_pointcloud_in_image(sample_token, pointsensor_channel="LIDAR_TOP", out_path=str(out),
                                        show_lidarseg=True, verbose=False)
        assert out.is_file()
        data = nusc.get("sample", sample_token)["data"]
        for channel in ("LIDAR_TOP", "RADAR_FRONT"):
            pts, _, _ = nusc.explorer.map_pointcloud_to_image(data[channel], data["CAM_FRONT"])
            assert pts.shape[1] > 0
    finally:
        plt.close("all")


def test_descriptions_and_splits(nusc, written):
    root, _ = written
    desc = {s["name"]: s["description"].lower() for s in nusc.scene}
    assert "rain" in desc["scene-synth-0001"] and "night" not in desc["scene-synth-0001"]
    assert "night" in desc["scene-synth-0002"] and "rain" not in desc["scene-synth-0002"]
    splits = json.loads((root / VERSION / "splits.json").read_text())
    assert splits == {"train": ["scene-synth-0001"], "val": ["scene-synth-0002"]}
    for name in TABLE_NAMES + ("lidarseg",):
        assert isinstance(json.loads((root / VERSION / f"{name}.json").read_text()), list)
    for table in ("sample", "sample_data", "scene", "instance", "sample_annotation", "ego_pose", "log"):
        for rec in getattr(nusc, table):
            assert len(rec["token"]) == 32 and int(rec["token"], 16) >= 0


def test_rerun_is_byte_identical(written, tmp_path):
    root, recs = written
    before = _writer_files(root)
    stale = root / "lidarseg" / VERSION / ("0" * 32 + "_lidarseg.bin")
    stale.write_bytes(b"\x00")
    write_nuscenes_tables(root, VERSION, recs[::-1], SPLIT_OF)
    assert not stale.exists()
    assert _writer_files(root) == before
    # Another dataroot (files written afresh) gives the same bytes: tokens and names are path-independent.
    other = make_recordings(tmp_path)
    write_nuscenes_tables(tmp_path, VERSION, other, SPLIT_OF)
    assert _writer_files(tmp_path) == before
    NuScenes(version=VERSION, dataroot=str(root), verbose=False)


def test_rejects_bad_input(tmp_path, written):
    _, recs = written
    rec = recs[0]
    with pytest.raises(ValueError, match="split"):
        write_nuscenes_tables(tmp_path, VERSION, [rec], {})
    clear_terrain = dataclasses.replace(rec, condition="clear", description="Open terrain")
    with pytest.raises(ValueError, match="rain"):
        write_nuscenes_tables(tmp_path, VERSION, [clear_terrain], SPLIT_OF)
    radar = next(s for s in rec.samples if s.channel == "RADAR_FRONT")
    bad_seg = dataclasses.replace(rec, samples=(*rec.samples, dataclasses.replace(
        radar, timestamp_us=radar.timestamp_us + 1, lidarseg=np.zeros(3, np.uint8))))
    with pytest.raises(ValueError, match="lidarseg"):
        write_nuscenes_tables(tmp_path, VERSION, [bad_seg], SPLIT_OF)
    kf = rec.key_frames[0]
    bad_cat = dataclasses.replace(rec, key_frames=(
        KeyFrame(kf.timestamp_us, (dataclasses.replace(kf.boxes[0], category="vehicle.bus"),)), *rec.key_frames[1:]))
    with pytest.raises(ValueError, match="category"):
        write_nuscenes_tables(tmp_path, VERSION, [bad_cat], SPLIT_OF)
    mirrored = rec.calibrations[0].T_ego_from_sensor @ np.diag([1.0, -1.0, 1.0, 1.0])  # a reflection, det -1
    bad_cal = dataclasses.replace(rec, calibrations=(
        dataclasses.replace(rec.calibrations[0], T_ego_from_sensor=mirrored), *rec.calibrations[1:]))
    with pytest.raises(ValueError, match="CAM_FRONT T_ego_from_sensor: not a rigid transform"):
        write_nuscenes_tables(tmp_path, VERSION, [bad_cal], SPLIT_OF)
    assert not (tmp_path / VERSION).exists()
