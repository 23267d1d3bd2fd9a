import numpy as np
import pytest
from nuscenes.utils.data_classes import RadarPointCloud

from simradar.errors import UserError
from simradar.io.pcd import (
    FIELD_NAMES,
    RADAR_DTYPE,
    decode_radar_pcd,
    default_filter_mask,
    empty_records,
    encode_radar_pcd,
    read_radar_pcd,
    records_to_matrix,
    write_radar_pcd,
)


def _records(n=5, seed=0):
    g = np.random.default_rng(seed)
    r = empty_records(n)
    for name in FIELD_NAMES:
        kind = RADAR_DTYPE[name].kind
        r[name] = g.uniform(-50, 50, n) if kind == "f" else g.integers(0, 8, n)
    r["invalid_state"] = 0
    r["ambig_state"] = 3
    r["dyn_prop"] = 1
    return r


def test_layout_is_43_bytes_and_11_header_lines():
    data = encode_radar_pcd(_records(3))
    header = data.split(b"\n")[:11]
    assert header[0] == b"# .PCD v0.7 - Point Cloud Data file format"
    assert header[6] == b"WIDTH 3" and header[9] == b"POINTS 3" and header[10] == b"DATA binary"
    header_len = sum(len(h) + 1 for h in header)
    assert len(data) == header_len + 3 * 43 + 1  # one trailing byte, as the devkit needs


def test_devkit_reads_what_we_write_field_for_field(tmp_path):
    rec = _records(7)
    path = tmp_path / "a.pcd"
    write_radar_pcd(path, rec)
    RadarPointCloud.disable_filters()
    pts = RadarPointCloud.from_file(str(path)).points
    assert pts.shape == (18, 7)
    for i, name in enumerate(FIELD_NAMES):
        np.testing.assert_array_equal(pts[i], rec[name].astype(np.float64), err_msg=name)
    np.testing.assert_array_equal(read_radar_pcd(path), rec)


def test_empty_sweep_convention(tmp_path):
    path = tmp_path / "e.pcd"
    write_radar_pcd(path, empty_records(0))
    assert b"POINTS 1" in path.read_bytes()
    assert RadarPointCloud.from_file(str(path)).points.shape == (18, 0)
    assert len(read_radar_pcd(path)) == 0


def test_reader_ignores_trailing_padding():
    rec = _records(4)
    data = encode_radar_pcd(rec) + b"\0" * 3000
    np.testing.assert_array_equal(decode_radar_pcd(data), rec)


@pytest.mark.parametrize("mangle, msg", [
    (lambda d: d[: len(d) - 60], "need"),
    (lambda d: d.replace(b"FIELDS x y z", b"FIELDS a b c"), "FIELDS"),
    (lambda d: d.replace(b"DATA binary", b"DATA ascii "), "DATA"),
    (lambda d: d.replace(b"# .PCD", b"#  PCD"), "magic"),
    (lambda d: d.split(b"\n", 4)[0], "fewer than 11"),
])
def test_corrupt_files_raise_user_error(tmp_path, mangle, msg):
    path = tmp_path / "bad.pcd"
    path.write_bytes(mangle(encode_radar_pcd(_records(3))))
    with pytest.raises(UserError, match=msg) as e:
        read_radar_pcd(path)
    assert "bad.pcd" in str(e.value) and "\n" not in str(e.value)


def test_atomic_write_leaves_no_temp_files(tmp_path):
    write_radar_pcd(tmp_path / "x.pcd", _records(2))
    assert [p.name for p in tmp_path.iterdir()] == ["x.pcd"]


def test_atomic_write_onto_a_directory_names_the_directory(tmp_path):
    from simradar.io.atomic import atomic_write_bytes

    with pytest.raises(IsADirectoryError) as e:
        atomic_write_bytes(tmp_path, b"x")
    assert e.value.filename == str(tmp_path) and e.value.strerror == "is a directory, expected a file path"
    assert list(tmp_path.iterdir()) == []


def test_default_filter_mask_matches_devkit(tmp_path):
    rec = _records(6)
    rec["invalid_state"][1] = 1
    rec["dyn_prop"][2] = 7
    rec["ambig_state"][3] = 2
    write_radar_pcd(tmp_path / "f.pcd", rec)
    RadarPointCloud.default_filters()
    n_devkit = RadarPointCloud.from_file(str(tmp_path / "f.pcd")).points.shape[1]
    assert default_filter_mask(rec).sum() == n_devkit == 3


def test_reads_the_real_radar_sweeps_like_the_devkit(real_data):
    files = sorted((real_data / "nuscenes-scene-0523/samples/RADAR_FRONT").glob("*.pcd"))
    assert len(files) == 40
    RadarPointCloud.disable_filters()
    for f in files[:10]:
        ours = records_to_matrix(read_radar_pcd(f))
        theirs = RadarPointCloud.from_file(str(f)).points
        np.testing.assert_array_equal(ours, theirs)
        assert 124 <= ours.shape[1] <= 125


def test_radar_pcd_size_is_the_encoded_size():
    from simradar.io.pcd import encode_radar_pcd, radar_pcd_size

    for n in (0, 1, 7, 300):
        rec = empty_records(n)
        assert len(encode_radar_pcd(rec)) == radar_pcd_size(n)
