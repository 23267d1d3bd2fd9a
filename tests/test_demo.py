import numpy as np
import pykitti
import pytest

from simradar.cli.main import main
from simradar.demo import DATE, DRIVE_NAME, EGO_SPEED_MPS, VELO_HEIGHT_M, write_demo_drive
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
