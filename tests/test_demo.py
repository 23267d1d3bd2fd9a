import numpy as np
import pykitti
import pytest

from simradar.cli.main import main
from simradar.demo import DATE, DRIVE_NAME, EGO_SPEED_MPS, VELO_HEIGHT_M, T_world_from_velo, write_demo_drive
from simradar.io.pcd import read_radar_pcd
from simradar.sources.kitti import find_raw_drives, load_raw_frame


@pytest.fixture(scope="module")
def demo_tree(tmp_path_factory):
    return write_demo_drive(tmp_path_factory.mktemp("demo") / "kitti_raw", n_frames=3, seed=0)


def test_demo_tree_loads_with_pykitti_and_has_a_road_at_velodyne_height(demo_tree):
    ds = pykitti.raw(str(demo_tree), DATE, "0001")
    assert len(ds) == 3
    velo = ds.get_velo(0)
    assert 100_000 < len(velo) < 140_000  # HDL-64E-like revolution
    near_road = velo[(np.abs(velo[:, 0]) < 5) & (np.abs(velo[:, 1]) < 3)]
    assert np.median(near_road[:, 2]) == pytest.approx(-VELO_HEIGHT_M, abs=0.05)
    # OXTS: the ego drives east at the demo speed
    assert ds.oxts[0].packet.vf == pytest.approx(EGO_SPEED_MPS)


def test_leading_car_moves_with_the_ego_over_ground(demo_tree):
    drive = find_raw_drives(demo_tree)[0]
    frame = load_raw_frame(drive, 1)
    lead = frame.lidar.instance == 0
    assert lead.sum() > 50
    np.testing.assert_allclose(frame.lidar.velocity_mps[lead].mean(axis=0), [EGO_SPEED_MPS, 0, 0], atol=0.2)


def test_demo_command_end_to_end(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), "--frames", "2"]) == 0
    out = capsys.readouterr().out
    assert "achieved density" in out
    pcds = sorted((tmp_path / "kitti_raw" / DATE / DRIVE_NAME / "radar_sim" / "data").glob("*.pcd"))
    assert len(pcds) == 2
    rec = read_radar_pcd(pcds[0])
    # static world seen from the ego at 10 m/s: relative vx of stationary points is -10 m/s
    static = rec["dyn_prop"] == 1
    assert np.median(rec["vx"][static]) == pytest.approx(-EGO_SPEED_MPS, abs=0.3)
    # the FoV edge on the analytic drive: no kept cluster beyond 63 deg (3 of 1297 lay at 65-69 deg before the
    # azimuth error folded back inside the near beam's 60 deg)
    from simradar.io.pcd import default_filter_mask

    kept = np.concatenate([r[default_filter_mask(r)] for r in map(read_radar_pcd, pcds)])
    assert len(kept) > 50 and np.degrees(np.abs(np.arctan2(kept["y"], kept["x"]))).max() <= 63.0
    # the overlay of the radar on camera 2, and next commands that work as printed (they converted 0 frames)
    from simradar.io.owned import written_by

    overlay = tmp_path / "radar_on_image_02.png"
    assert f"radar clusters on camera 2 (frame 1, coloured by depth): {overlay}" in out
    assert written_by(overlay) == "simradar demo"
    import cv2

    img = cv2.imread(str(overlay))
    plain = cv2.imread(str(tmp_path / "kitti_raw" / DATE / DRIVE_NAME / "image_02" / "data" / "0000000001.png"))
    assert img.shape == plain.shape and (img != plain).any(axis=2).sum() > 50  # dots drawn on the frame
    nexts = [ln.split("   (")[0].replace("next:", "").strip() for ln in out.splitlines()
             if ln.startswith(("next:", "      simradar"))]
    assert [n.split()[:2] for n in nexts] == [["simradar", "kitti"], ["simradar", "stats"]]
    for cmd in nexts:
        assert main([*cmd.split()[1:], *(["--no-plot"] if " stats " in f" {cmd} " else [])]) == 0
    assert "frames converted                           2" in capsys.readouterr().out  # a new conversion


def test_demo_camera_sees_the_leading_car_where_the_calibration_projects_it(demo_tree):
    import cv2

    from simradar.demo import demo_actors, render_image_02
    from simradar.io.kitti import load_raw_calib

    drive = demo_tree / DATE / DRIVE_NAME
    images = sorted((drive / "image_02" / "data").glob("*.png"))
    assert [p.name for p in images] == [f"{k:010d}.png" for k in range(3)]
    assert len((drive / "image_02" / "timestamps.txt").read_text().splitlines()) == 3
    img = cv2.imread(str(images[1]), cv2.IMREAD_COLOR)
    calib = load_raw_calib(demo_tree / DATE)
    assert img.shape == (calib.image_wh[1], calib.image_wh[0], 3) == (375, 1242, 3)
    # the leading car (red, 22 m ahead at the ego's speed): the centre of its rear face, velodyne frame
    lead = demo_actors()[0]
    rear_world = lead.position(0.1) + [-lead.size_lwh[0] / 2, 0.0, lead.size_lwh[2] / 2]
    rear = (np.linalg.inv(T_world_from_velo(0.1)) @ np.append(rear_world, 1.0))[None, :3]
    uv, depth, inside = calib.project_velo(rear)
    assert inside[0] and depth[0] == pytest.approx(rear[0, 0] + calib.T_cam2_from_velo[2, 3], abs=0.05)
    b, g, r = img[int(round(uv[0, 1])), int(round(uv[0, 0]))].astype(int)
    assert r > 2 * g and r > 2 * b  # red paint
    b, g, r = img[5, 621].astype(int)
    assert b > r and b > 150  # sky straight ahead at the top
    again = render_image_02(demo_actors(), 0.1, calib.T_cam2_from_velo, calib.K_cam2, calib.image_wh)
    np.testing.assert_array_equal(again, img)  # deterministic; the PNG is lossless


@pytest.mark.parametrize("option, expect", [
    (["--points", "-1"], "--points must be >= 0"),
    (["--clutter", "-1"], "clutter_per_sweep must be in [0, 1000]"),
    (["--workers", "0"], "--workers must be >= 1"),
    (["--shard", "x"], "--shard must look like I/N"),
    (["--config", "NOPE"], "config file not found"),
])
def test_demo_bad_option_is_refused_before_the_drive_is_written(tmp_path, capsys, option, expect):
    out = tmp_path / "demo"
    option = [str(tmp_path / "nope.yaml") if a == "NOPE" else a for a in option]
    assert main(["demo", "--frames", "2", "--out", str(out), *option]) == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.strip().splitlines() if "error:" in ln]
    assert "Traceback" not in err and len(lines) == 1 and expect in lines[0], err
    assert not out.exists()  # the synthetic drive used to be written first
