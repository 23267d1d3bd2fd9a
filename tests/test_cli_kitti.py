"""`simradar kitti` end to end: outputs, determinism, resume, shards, workers and user errors."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import kitti_fixtures as kf
import numpy as np
import pytest

from simradar.cli.main import main

DENSITY = "0.03%"
TARGET_DENSITY_PERCENT = 0.03
N_FRAMES = 4
FRAME_NAMES = [f"{k:010d}" for k in range(N_FRAMES)]


def run_cli(*args) -> int:
    return main([str(a) for a in args])


def radar_dir(out: Path) -> Path:
    return Path(out) / kf.DATE / kf.DRIVE_DIR / "radar_sim"


def velodyne_bin(root: Path, frame: int) -> Path:
    return Path(root) / kf.DATE / kf.DRIVE_DIR / "velodyne_points" / "data" / f"{frame:010d}.bin"


DEPTH_REL = "proj_depth/radar_sim/image_02"


def depth_dir(rdir: Path) -> Path:
    """The depth PNG folder of a drive's radar_sim folder (the KITTI depth-completion layout)."""
    return Path(rdir).parent / DEPTH_REL


def frame_files(rdir: Path) -> dict[str, bytes]:
    """{path relative to rdir: bytes} of every per-frame output (PCDs, provenance, depth PNGs)."""
    rdir = Path(rdir)
    out = {str(p.relative_to(rdir)): p.read_bytes()
           for sub in ("data", "provenance") for p in sorted((rdir / sub).glob("*")) if p.is_file()}
    out.update({f"../{DEPTH_REL}/{p.name}": p.read_bytes() for p in sorted(depth_dir(rdir).glob("*")) if p.is_file()})
    return out


def temp_files(folder: Path) -> list[Path]:
    return [p for p in Path(folder).rglob(".*")] + [p for p in Path(folder).rglob("*.tmp*")]


def read_meta(rdir: Path, name: str = "meta.json") -> dict:
    return json.loads((Path(rdir) / name).read_text())


def read_rigid(path: Path) -> np.ndarray:
    vals = {}
    for line in Path(path).read_text().splitlines():
        key, _, rest = line.partition(":")
        if key in ("R", "T"):
            vals[key] = np.array([float(v) for v in rest.split()])
    assert vals["R"].size == 9 and vals["T"].size == 3
    T = np.eye(4)
    T[:3, :3] = vals["R"].reshape(3, 3)
    T[:3, 3] = vals["T"]
    return T


def load_devkit(pcd: Path, filtered: bool):
    from nuscenes.utils.data_classes import RadarPointCloud

    if filtered:
        RadarPointCloud.default_filters()
    else:
        RadarPointCloud.disable_filters()
    return RadarPointCloud.from_file(str(pcd))


def one_error_line(err: str) -> str:
    """The one line of a failed run's stderr, progress lines (``DESC: 3/10 sweeps (30 %), ...``) aside."""
    import re

    lines = [line for line in err.splitlines() if line.strip() and not re.match(r"^.+: \d+/\d+ \w+ \(\d+ %\)", line)]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture(scope="module")
def tree(tmp_path_factory) -> Path:
    return kf.make_raw_tree(tmp_path_factory.mktemp("tree"), n_frames=N_FRAMES)


@pytest.fixture(scope="module")
def full(tree, tmp_path_factory) -> Path:
    """One full single-worker run with depth PNGs: the reference every other run is compared to."""
    out = tmp_path_factory.mktemp("full")
    assert run_cli("kitti", tree, "--density", DENSITY, "--seed", 7, "--out", out, "--depth-png") == 0
    return out


# ----------------------------------------------------------------------------------------------
# Outputs


def test_writes_devkit_loadable_pcds_and_meta(full):
    rdir = radar_dir(full)
    pcds = sorted((rdir / "data").glob("*.pcd"))
    assert [p.stem for p in pcds] == FRAME_NAMES
    assert sorted(p.stem for p in (rdir / "provenance").glob("*.npy")) == FRAME_NAMES
    for pcd in pcds:
        raw = load_devkit(pcd, filtered=False)
        prov = np.load(rdir / "provenance" / f"{pcd.stem}.npy")
        assert raw.points.shape == (18, len(prov)) and raw.points.shape[1] > 0
        assert np.isfinite(raw.points).all()
        filtered = load_devkit(pcd, filtered=True)
        assert 0 < filtered.points.shape[1] <= raw.points.shape[1]

    meta = read_meta(rdir)
    assert meta["tool"] == "simradar kitti" and meta["version"]
    assert meta["seed"] == 7 and meta["config"]["seed"] == 7
    assert meta["config"]["density"]["density_percent"] == pytest.approx(TARGET_DENSITY_PERCENT)
    s = meta["summary"]
    assert s["frames"] == N_FRAMES and s["skipped"] == 0
    assert s["achieved_density_percent"] == pytest.approx(TARGET_DENSITY_PERCENT, rel=0.2)
    assert not temp_files(full)


def test_summary_table_printed(tree, tmp_path, capsys):
    assert run_cli("kitti", tree, "--date", kf.DATE, "--drive", 1, "--out", tmp_path) == 0
    out = capsys.readouterr().out
    assert "frames converted" in out and "achieved density" in out and "target 0.0300 %" in out
    assert len(list((radar_dir(tmp_path) / "data").glob("*.pcd"))) == N_FRAMES


def test_density_on_real_scans(real_data, tmp_path):
    root = kf.make_raw_tree_from_real(tmp_path, real_data)
    assert run_cli("kitti", root, "--density", DENSITY, "--out", tmp_path / "out") == 0
    rdir = radar_dir(tmp_path / "out")
    s = read_meta(rdir)["summary"]
    assert s["frames"] == 3
    assert s["achieved_density_percent"] == pytest.approx(TARGET_DENSITY_PERCENT, rel=0.2)
    for pcd in sorted((rdir / "data").glob("*.pcd")):
        assert load_devkit(pcd, filtered=True).points.shape[1] > 0


def test_calib_default_mount(full):
    T = read_rigid(radar_dir(full) / "calib_radar_to_velo.txt")
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-9)
    np.testing.assert_allclose(T[:3, 3], [2.4, 0.0, -1.23], atol=1e-9)
    np.testing.assert_allclose(np.array(read_meta(radar_dir(full))["T_velo_from_radar"]), T, atol=1e-9)


def test_mount_option_changes_calib(tree, tmp_path):
    assert run_cli("kitti", tree, "--out", tmp_path, "--mount", "3,0.5,-1.0,10") == 0
    T = read_rigid(radar_dir(tmp_path) / "calib_radar_to_velo.txt")
    c, s = math.cos(math.radians(10)), math.sin(math.radians(10))
    np.testing.assert_allclose(T[:3, :3], [[c, -s, 0], [s, c, 0], [0, 0, 1]], atol=1e-8)
    np.testing.assert_allclose(T[:3, 3], [3.0, 0.5, -1.0], atol=1e-9)
    # p_velo = R p_radar + T: the radar origin lands on the mount point, its x axis 10 deg left.
    np.testing.assert_allclose((T @ [1.0, 0, 0, 1])[:3] - T[:3, 3], [c, s, 0], atol=1e-8)


def test_depth_png(full):
    import cv2

    rdir = radar_dir(full)
    pngs = sorted(depth_dir(rdir).glob("*.png"))
    assert [p.stem for p in pngs] == FRAME_NAMES and not (rdir / "depth_02").exists()
    for png in pngs:
        img = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
        assert img is not None and img.dtype == np.uint16 and img.ndim == 2
        n_points = load_devkit(rdir / "data" / f"{png.stem}.pcd", filtered=False).points.shape[1]
        nz = img[img > 0]
        assert 0 < nz.size <= n_points
        depth = nz / 256.0
        assert (depth > 0).all() and (depth < 260).all()


def test_density_auto_on_real_scans_follows_detection(real_data, tmp_path):
    """`--density auto` on three real KITTI scans: no target in the meta; each scan's count is its own (the three
    differ, where the fixed density pins them), the list never holds more than the sensor's 125 clusters."""
    root = kf.make_raw_tree_from_real(tmp_path, real_data)
    assert run_cli("kitti", root, "--density", "auto", "--out", tmp_path / "out") == 0
    rdir = radar_dir(tmp_path / "out")
    meta = read_meta(rdir)
    assert meta["config"]["density"]["density_percent"] is None
    counts = [load_devkit(p, filtered=True).points.shape[1] for p in sorted((rdir / "data").glob("*.pcd"))]
    raw = [load_devkit(p, filtered=False).points.shape[1] for p in sorted((rdir / "data").glob("*.pcd"))]
    assert len(set(counts)) == 3 and all(0 < c <= r <= 125 for c, r in zip(counts, raw, strict=True))


def test_points_option(tree, tmp_path):
    assert run_cli("kitti", tree, "--points", 30, "--out", tmp_path) == 0
    meta = read_meta(radar_dir(tmp_path))
    assert meta["config"]["density"]["points_in_view"] == 30
    assert meta["summary"]["in_view_per_sweep_mean"] == pytest.approx(30, rel=0.2)


def test_keep_elevation(full, tree, tmp_path):
    flat = [load_devkit(p, False).points[2] for p in sorted((radar_dir(full) / "data").glob("*.pcd"))]
    assert all((z == 0).all() for z in flat)
    assert run_cli("kitti", tree, "--keep-elevation", "--out", tmp_path) == 0
    z = np.concatenate([load_devkit(p, False).points[2] for p in sorted((radar_dir(tmp_path) / "data").glob("*.pcd"))])
    assert np.count_nonzero(z) > 0 and np.abs(z).max() < 10


def _synthetic_object_calib() -> str:
    K = np.array([[kf.FX, 0, kf.CX], [0, kf.FX, kf.CY], [0, 0, 1]])
    P2 = np.hstack([K, K @ np.array([[kf.BASELINE_CAM2_M], [0.0], [0.0]])])
    Tr = np.hstack([kf.R_CAM0_FROM_VELO, kf.T_CAM0_FROM_VELO_M[:, None]])
    fmt = kf._fmt
    return (f"P0: {fmt(np.hstack([K, np.zeros((3, 1))]))}\nP1: {fmt(P2)}\nP2: {fmt(P2)}\nP3: {fmt(P2)}\n"
            f"R0_rect: {fmt(np.eye(3))}\nTr_velo_to_cam: {fmt(Tr)}\n"
            f"Tr_imu_to_velo: {fmt(np.hstack([np.eye(3), np.zeros((3, 1))]))}\n")


def _check_object_run(obj_root: Path, out: Path, names: list[str]) -> None:
    assert run_cli("kitti", obj_root, "--layout", "object", "--out", out) == 0
    rdir = out / "training" / "radar_sim"
    assert sorted(p.stem for p in (rdir / "data").glob("*.pcd")) == names
    for pcd in (rdir / "data").glob("*.pcd"):
        assert load_devkit(pcd, filtered=True).points.shape[1] > 0
    assert read_meta(rdir)["layout"] == "object"
    read_rigid(rdir / "calib_radar_to_velo.txt")


def test_object_layout_synthetic(tree, tmp_path):
    split = tmp_path / "obj" / "training"
    (split / "velodyne").mkdir(parents=True)
    (split / "calib").mkdir()
    for k in range(2):
        shutil.copyfile(velodyne_bin(tree, k), split / "velodyne" / f"{k:06d}.bin")
        (split / "calib" / f"{k:06d}.txt").write_text(_synthetic_object_calib())
    _check_object_run(tmp_path / "obj", tmp_path / "out", ["000000", "000001"])


def test_object_layout_real(real_data, tmp_path):
    src = real_data / "kitti-object" / "training"
    split = tmp_path / "obj" / "training"
    shutil.copytree(src / "velodyne", split / "velodyne")
    shutil.copytree(src / "calib", split / "calib")
    names = sorted(p.stem for p in (split / "velodyne").glob("*.bin"))
    _check_object_run(tmp_path / "obj", tmp_path / "out", names)


# ----------------------------------------------------------------------------------------------
# Determinism, resume, shards, workers


def test_rerun_skips_then_overwrite_rewrites_same_bytes(tree, full, tmp_path, capsys):
    assert run_cli("kitti", tree, "--seed", 7, "--out", tmp_path, "--depth-png") == 0
    rdir = radar_dir(tmp_path)
    first = frame_files(rdir)
    mtimes = {p: (rdir / p).stat().st_mtime_ns for p in first}
    capsys.readouterr()

    assert run_cli("kitti", tree, "--seed", 7, "--out", tmp_path, "--depth-png") == 0
    table = capsys.readouterr().out
    assert {p: (rdir / p).stat().st_mtime_ns for p in first} == mtimes
    meta = read_meta(rdir)["summary"]
    assert meta["skipped"] == N_FRAMES and meta["frames"] == N_FRAMES
    assert meta["achieved_density_percent"] == read_meta(radar_dir(full))["summary"]["achieved_density_percent"]
    rows = dict(line.strip().rsplit(None, 1) for line in table.splitlines() if line.strip().startswith("frames"))
    assert rows == {"frames converted": "0", "frames skipped (done)": str(N_FRAMES)}

    assert run_cli("kitti", tree, "--seed", 7, "--out", tmp_path, "--depth-png", "--overwrite") == 0
    assert read_meta(rdir)["summary"]["skipped"] == 0
    assert any((rdir / p).stat().st_mtime_ns != mtimes[p] for p in first)
    assert frame_files(rdir) == first == frame_files(radar_dir(full))


def test_same_seed_gives_identical_bytes_other_seed_differs(tree, full, tmp_path):
    assert run_cli("kitti", tree, "--density", DENSITY, "--seed", 7, "--out", tmp_path / "a", "--depth-png") == 0
    assert frame_files(radar_dir(tmp_path / "a")) == frame_files(radar_dir(full))
    assert run_cli("kitti", tree, "--density", DENSITY, "--seed", 8, "--out", tmp_path / "b") == 0
    b = frame_files(radar_dir(tmp_path / "b"))
    assert any(b[k] != v for k, v in frame_files(radar_dir(full)).items() if k in b)


def test_shards_together_equal_full_run(tree, full, tmp_path):
    for shard in ("0/2", "1/2"):
        assert run_cli("kitti", tree, "--seed", 7, "--shard", shard, "--out", tmp_path, "--depth-png") == 0
    rdir = radar_dir(tmp_path)
    assert frame_files(rdir) == frame_files(radar_dir(full))
    assert (rdir / "calib_radar_to_velo.txt").read_bytes() == (radar_dir(full) / "calib_radar_to_velo.txt").read_bytes()
    metas = [read_meta(rdir, f"meta.shard-{i}-of-2.json") for i in range(2)]
    assert [m["shard"] for m in metas] == [[0, 2], [1, 2]]
    assert sum(m["summary"]["frames"] for m in metas) == N_FRAMES


def test_workers_2_equal_workers_1(tree, full, tmp_path):
    assert run_cli("kitti", tree, "--seed", 7, "--workers", 2, "--out", tmp_path, "--depth-png") == 0
    assert frame_files(radar_dir(tmp_path)) == frame_files(radar_dir(full))


# ----------------------------------------------------------------------------------------------
# User errors: exit 2, one line naming the path, nothing (partial) written


def _copy_tree(tree: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(tree, tmp_path / "tree"))


def _nan_scan(path: Path) -> None:
    a = np.fromfile(path, "<f4")
    a[5] = np.nan
    a.tofile(path)


BAD_SCANS = {
    "17_bytes": (lambda p: p.write_bytes(b"\0" * 17), "multiple of 16"),
    "nan": (_nan_scan, "NaN"),
    "empty": (lambda p: p.write_bytes(b""), "empty"),
}


def _assert_nothing_written(out: Path) -> None:
    if out.exists():
        assert not list(out.rglob("*.pcd")) and not list(out.rglob("*.npy")) and not list(out.rglob("meta*.json"))
        assert not temp_files(out)


def test_missing_root(tmp_path, capsys):
    missing = tmp_path / "no_such_root"
    assert run_cli("kitti", missing, "--out", tmp_path / "out") == 2
    assert str(missing) in one_error_line(capsys.readouterr().err)
    _assert_nothing_written(tmp_path / "out")


@pytest.mark.parametrize("layout", ["raw", "object"])
def test_wrong_layout(tmp_path, capsys, layout):
    (tmp_path / "empty").mkdir()
    assert run_cli("kitti", tmp_path / "empty", "--layout", layout, "--out", tmp_path / "out") == 2
    line = one_error_line(capsys.readouterr().err)
    assert str(tmp_path / "empty") in line and "layout" in line
    _assert_nothing_written(tmp_path / "out")


def test_missing_calib_key(tree, tmp_path, capsys):
    root = _copy_tree(tree, tmp_path)
    cam = root / kf.DATE / "calib_cam_to_cam.txt"
    cam.write_text("".join(line + "\n" for line in cam.read_text().splitlines() if not line.startswith("P_rect_02")))
    assert run_cli("kitti", root, "--out", tmp_path / "out") == 2
    line = one_error_line(capsys.readouterr().err)
    assert str(cam) in line and "P_rect_02" in line
    _assert_nothing_written(tmp_path / "out")


@pytest.mark.parametrize("kind", sorted(BAD_SCANS))
def test_bad_first_scan(tree, tmp_path, capsys, kind):
    root = _copy_tree(tree, tmp_path)
    corrupt, words = BAD_SCANS[kind]
    bad = velodyne_bin(root, 0)
    corrupt(bad)
    assert run_cli("kitti", root, "--out", tmp_path / "out") == 2
    line = one_error_line(capsys.readouterr().err)
    assert str(bad) in line and words in line
    _assert_nothing_written(tmp_path / "out")


@pytest.mark.parametrize("workers", [1, 2])
def test_bad_scan_mid_drive_stops_keeps_finished_frames_and_resumes(tree, full, tmp_path, capsys, workers):
    root = _copy_tree(tree, tmp_path)
    bad = velodyne_bin(root, 2)
    good_bytes = bad.read_bytes()
    bad.write_bytes(b"")
    out = tmp_path / "out"
    assert run_cli("kitti", root, "--seed", 7, "--out", out, "--depth-png", "--workers", workers) == 2
    line = one_error_line(capsys.readouterr().err)
    assert str(bad) in line
    rdir = radar_dir(out)
    assert not temp_files(out) and not (rdir / "meta.json").exists()
    done = frame_files(rdir)
    reference = frame_files(radar_dir(full))
    assert f"data/{FRAME_NAMES[2]}.pcd" not in done
    if workers == 1:  # frames run in order: those before the bad scan are finished, none after it
        assert sorted(k for k in done if k.startswith("data/")) == [f"data/{n}.pcd" for n in FRAME_NAMES[:2]]
    for key, data in done.items():  # whatever was written is a complete, valid frame
        assert data == reference[key]
        if key.startswith("data/"):
            stem = Path(key).stem
            assert f"provenance/{stem}.npy" in done and f"../{DEPTH_REL}/{stem}.png" in done

    bad.write_bytes(good_bytes)
    assert run_cli("kitti", root, "--seed", 7, "--out", out, "--depth-png") == 0
    assert read_meta(rdir)["summary"]["skipped"] == sum(k.startswith("data/") for k in done)
    assert frame_files(rdir) == reference


@pytest.mark.parametrize("shard", ["x", "1", "2/2", "a/b", "-1/2"])
def test_bad_shard(tree, tmp_path, capsys, shard):
    assert run_cli("kitti", tree, f"--shard={shard}", "--out", tmp_path / "out") == 2
    assert "--shard" in one_error_line(capsys.readouterr().err)
    _assert_nothing_written(tmp_path / "out")


def test_bad_density_is_argparse_error(tree, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        run_cli("kitti", tree, "--density", "abc", "--out", tmp_path / "out")
    assert exc.value.code == 2
    assert "density" in capsys.readouterr().err
    _assert_nothing_written(tmp_path / "out")


@pytest.mark.parametrize("cmd", ["demo --frames 2", "kitti TREE", "nuscenes TREE --version v1.0-synth",
                                 "synth --scenes 1 --seconds 1"])
@pytest.mark.parametrize("seed", ["-1", "abc"])
def test_negative_or_garbage_seed_is_argparse_error(tree, tmp_path, capsys, cmd, seed):
    # numpy's SeedSequence used to raise 'expected non-negative integer' with a traceback mid-run
    out = tmp_path / "out"
    args = [a.replace("TREE", str(tree)) for a in cmd.split()] + [f"--seed={seed}"]
    args += [str(out)] if cmd.startswith("synth") else ["--out", str(out)]
    with pytest.raises(SystemExit) as exc:
        run_cli(*args)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"argument --seed: seed must be a non-negative integer, got '{seed}'" in err and "Traceback" not in err
    assert not out.exists()


def test_stats_on_truncated_pcd(full, tmp_path, capsys):
    good = radar_dir(full) / "data"
    bad_dir = tmp_path / "bad"
    bad_dir.mkdir()
    src = good / f"{FRAME_NAMES[0]}.pcd"
    data = src.read_bytes()
    truncated = bad_dir / "truncated.pcd"
    truncated.write_bytes(data[: len(data) - 10])
    shutil.copyfile(good / f"{FRAME_NAMES[1]}.pcd", bad_dir / "ok.pcd")
    assert run_cli("stats", bad_dir, good, "--no-plot") == 2
    line = one_error_line(capsys.readouterr().err)
    assert str(truncated) in line and "corrupt" in line


# ----------------------------------------------------------------------------------------------
# As a real process


def test_subprocess_user_error_no_traceback(tmp_path):
    missing = tmp_path / "missing_root"
    proc = subprocess.run([sys.executable, "-m", "simradar", "kitti", str(missing), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    line = one_error_line(proc.stderr)
    assert line.startswith("simradar kitti: error:") and str(missing) in line
    assert proc.stdout == ""
    _assert_nothing_written(tmp_path / "o")


def test_subprocess_help():
    proc = subprocess.run([sys.executable, "-m", "simradar", "kitti", "--help"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stderr == ""
    for word in ("--density", "--shard", "--workers", "--overwrite", "--layout", "--depth-png", "--mount",
                 "calib_radar_to_velo.txt", "examples:"):
        assert word in proc.stdout
    top = subprocess.run([sys.executable, "-m", "simradar", "--help"], capture_output=True, text=True, timeout=60)
    assert top.returncode == 0
    assert all(cmd in top.stdout for cmd in ("kitti", "nuscenes", "stats"))


def test_bad_scan_with_workers_leaves_no_temp_or_half_written_frames(tmp_path, capsys):
    """A worker error must not kill the other workers mid-write (temp files, frames without sidecars)."""
    root = kf.make_raw_tree(tmp_path, n_frames=24, with_tracklets=False)
    bad = velodyne_bin(root, 4)
    bad.write_bytes(b"")
    out = tmp_path / "out"
    assert run_cli("kitti", root, "--out", out, "--depth-png", "--workers", 2) == 2
    assert str(bad) in one_error_line(capsys.readouterr().err)
    assert not temp_files(out)
    rdir = radar_dir(out)
    pcds = {p.stem for p in (rdir / "data").glob("*.pcd")}
    assert FRAME_NAMES[0] in pcds and "0000000004" not in pcds
    assert {p.stem for p in (rdir / "provenance").glob("*.npy")} == pcds
    assert {p.stem for p in depth_dir(rdir).glob("*.png")} == pcds
