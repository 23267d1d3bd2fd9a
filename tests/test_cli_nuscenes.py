"""`simradar nuscenes` and `simradar stats` on the real nuScenes scene-0523 excerpt (v1.0-mini)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from simradar.cli.main import main
from simradar.io.pcd import read_radar_pcd
from simradar.sweep import PROV_REAL

VERSION = "v1.0-mini"
TARGET_DENSITY_PERCENT = 0.03
N_SWEEPS = 40


def run_cli(*args) -> int:
    return main([str(a) for a in args])


def one_error_line(err: str) -> str:
    """The one line of a failed run's stderr, progress lines (``DESC: 3/10 sweeps (30 %), ...``) aside."""
    import re

    lines = [line for line in err.splitlines() if line.strip() and not re.match(r"^.+: \d+/\d+ \w+ \(\d+ %\)", line)]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def snapshot(folder: Path) -> dict[str, tuple[int, int, str]]:
    """{relative path: (size, mtime_ns, sha1)} of every file under folder."""
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns,
                                         hashlib.sha1(p.read_bytes()).hexdigest())
            for p in sorted(Path(folder).rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def dataroot(real_data) -> Path:
    root = real_data / "nuscenes-scene-0523"
    if not (root / VERSION).is_dir():
        pytest.skip(f"no {VERSION} tables under {root}")
    return root


@pytest.fixture(scope="module")
def converted(dataroot, tmp_path_factory):
    """(out folder, dataroot snapshot taken before the run): one conversion shared by the module."""
    before = snapshot(dataroot)
    out = tmp_path_factory.mktemp("nusc_sim")
    assert run_cli("nuscenes", dataroot, "--version", VERSION, "--out", out) == 0
    return out, before


def lidar_top_files(dataroot: Path) -> list[str]:
    rows = json.loads((dataroot / VERSION / "sample_data.json").read_text())
    return sorted(r["filename"] for r in rows if "/LIDAR_TOP/" in r["filename"])


def test_writes_one_devkit_loadable_pcd_per_lidar_top_sweep(converted, dataroot):
    from nuscenes.utils.data_classes import RadarPointCloud

    out, _ = converted
    lidar = lidar_top_files(dataroot)
    assert len(lidar) == N_SWEEPS and all(f.startswith("samples/LIDAR_TOP/") for f in lidar)
    expected = sorted(Path(f).name[: -len(".pcd.bin")] + ".pcd" for f in lidar)
    sim_dir = out / "samples" / "RADAR_FRONT_SIM"
    assert sorted(p.name for p in sim_dir.iterdir()) == expected
    assert not (out / "sweeps").exists()
    for name in expected:
        RadarPointCloud.disable_filters()
        raw = RadarPointCloud.from_file(str(sim_dir / name))
        prov = np.load(out / "samples" / "RADAR_FRONT_SIM_PROVENANCE" / (name[: -len(".pcd")] + ".npy"))
        assert raw.points.shape == (18, len(prov)) and raw.points.shape[1] > 0
        RadarPointCloud.default_filters()
        assert RadarPointCloud.from_file(str(sim_dir / name)).points.shape[1] > 0
    assert not [p for p in out.rglob(".*")]


def test_meta_density_and_provenance(converted):
    out, _ = converted
    meta = json.loads((out / "RADAR_FRONT_SIM_meta.json").read_text())
    assert meta["tool"] == "simradar nuscenes" and meta["version"] and meta["table_version"] == VERSION
    assert meta["seed"] == meta["config"]["seed"] == 0
    s = meta["summary"]
    assert s["frames"] == N_SWEEPS and s["skipped"] == 0
    assert s["achieved_density_percent"] == pytest.approx(TARGET_DENSITY_PERCENT, rel=0.2)


def test_dataroot_untouched(converted, dataroot):
    _, before = converted
    assert snapshot(dataroot) == before


def test_rerun_skips_all(converted, dataroot, capsys):
    out, _ = converted
    pcds = sorted((out / "samples" / "RADAR_FRONT_SIM").glob("*.pcd"))
    mtimes = [p.stat().st_mtime_ns for p in pcds]
    capsys.readouterr()
    assert run_cli("nuscenes", dataroot, "--version", VERSION, "--out", out) == 0
    table = capsys.readouterr().out
    assert [p.stat().st_mtime_ns for p in pcds] == mtimes
    assert json.loads((out / "RADAR_FRONT_SIM_meta.json").read_text())["summary"]["skipped"] == N_SWEEPS
    rows = dict(line.strip().rsplit(None, 1) for line in table.splitlines() if line.strip().startswith("frames"))
    assert rows == {"frames converted": "0", "frames skipped (done)": str(N_SWEEPS)}


def test_missing_dataroot(tmp_path, capsys):
    missing = tmp_path / "no_nuscenes"
    assert run_cli("nuscenes", missing, "--version", VERSION, "--out", tmp_path / "out") == 2
    assert str(missing) in one_error_line(capsys.readouterr().err)
    assert not (tmp_path / "out").exists()


def test_wrong_version(dataroot, tmp_path, capsys):
    assert run_cli("nuscenes", dataroot, "--version", "v1.0-nope", "--out", tmp_path / "out") == 2
    line = one_error_line(capsys.readouterr().err)
    assert "v1.0-nope" in line and str(dataroot) in line
    assert not (tmp_path / "out").exists()


def test_stats_real_vs_sim(converted, dataroot, capsys):
    out, _ = converted
    png = out / "s.png"
    capsys.readouterr()
    assert run_cli("stats", dataroot / "samples" / "RADAR_FRONT", out / "samples" / "RADAR_FRONT_SIM",
                   "--nuscenes", dataroot, "--version", VERSION, "--plot", png) == 0
    table = capsys.readouterr().out
    rows = {line.split()[0]: line.split()[1:] for line in table.splitlines() if line.strip()}
    for row in ("sweeps", "lidar_support_share", "in_box_share"):
        assert row in rows, table
    assert rows["sweeps"][:2] == [str(N_SWEEPS), str(N_SWEEPS)]
    for share in rows["lidar_support_share"][:2] + rows["in_box_share"][:2]:
        assert 0.0 <= float(share) <= 1.0
    assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_reporting_fields_match_the_real_sensor_on_scene_0523(converted, dataroot):
    """Issue "simradar fidelity" tolerances for the fields the sensor model now reports: total variation <= 0.10 for
    dyn_prop and pdh0 (the pdh0 / rms tables are fitted on this scene: the check is that they are applied, to every
    provenance, and that dyn_prop follows from the measured Doppler); no artefact is told apart by pdh0."""
    from simradar import stats

    out, _ = converted
    real = stats.load_radar_set(dataroot / "samples" / "RADAR_FRONT")
    sim = stats.load_radar_set(out / "samples" / "RADAR_FRONT_SIM")
    tv = stats.field_distances(real, sim)
    assert tv["dyn_prop"] <= 0.10 and tv["pdh0"] <= 0.10, tv
    # the flagged clusters: raw count within 25 %, validity fields within TV 0.10 (their ratio and code tables are
    # fitted on this scene)
    assert tv["invalid_state_raw"] <= 0.10 and tv["ambig_state_raw"] <= 0.10, tv
    assert np.mean(sim.raw_counts) == pytest.approx(np.mean(real.raw_counts), rel=0.25)
    prov = np.concatenate([np.load(p) for p in sorted((out / "samples" / "RADAR_FRONT_SIM_PROVENANCE").glob("*.npy"))])
    recs = np.concatenate([read_radar_pcd(p) for p in sorted((out / "samples" / "RADAR_FRONT_SIM").glob("*.pcd"))])
    kept = prov["kept"].astype(bool)
    artefact = (prov["provenance"] != PROV_REAL) & kept
    assert artefact.sum() > 50
    assert stats.total_variation(recs["pdh0"][artefact], recs["pdh0"][~artefact & kept]) < 0.05


def test_stats_check_on_scene_0523(converted, dataroot, tmp_path, capsys):
    """`simradar stats --check`: one verdict per tolerance, exit 1 exactly when one fails. The default run (the count
    follows detection, with the scene's static map) meets every row on scene-0523 (2026-12-16)."""
    out, _ = converted
    js = tmp_path / "check.json"
    rc = run_cli("stats", dataroot / "samples" / "RADAR_FRONT", out / "samples" / "RADAR_FRONT_SIM", "--nuscenes",
                 dataroot, "--version", VERSION, "--no-plot", "--check", "--json", js)
    checks = {c["check"]: c["passed"] for c in json.loads(js.read_text())["checks"]}
    assert len(checks) == 12 and rc == (1 if False in checks.values() else 0)
    assert all(passed is True for passed in checks.values()), checks
    assert rc == 0 and "12 of 12 checks pass or n/a" in capsys.readouterr().out


def test_fixed_density_on_scene_0523(dataroot, tmp_path):
    """`--density 0.03%` (the paper's fixed target): the run's meta records it, the kept count meets it (55.3 in
    the 576x320 view per sweep, within 20 %), the density stage's range weighting is off (the static map supplies
    the far range). On scene-0523 every check row passes but the count's sweep-to-sweep std, which the target
    pins."""
    out = tmp_path / "fixed"
    assert run_cli("nuscenes", dataroot, "--version", VERSION, "--out", out, "--density", "0.03%") == 0
    meta = json.loads((out / "RADAR_FRONT_SIM_meta.json").read_text())
    assert meta["config"]["density"]["density_percent"] == 0.03
    assert meta["config"]["density"]["range_weight_exponent"] == 0.0
    assert meta["summary"]["achieved_density_percent"] == pytest.approx(0.03, rel=0.2)
    js = tmp_path / "check.json"
    run_cli("stats", dataroot / "samples" / "RADAR_FRONT", out / "samples" / "RADAR_FRONT_SIM", "--nuscenes",
            dataroot, "--version", VERSION, "--no-plot", "--check", "--json", js)
    checks = {c["check"]: c["passed"] for c in json.loads(js.read_text())["checks"]}
    for name, passed in checks.items():
        assert passed is (name != "its sweep-to-sweep std >= 0.5x real"), name  # a fixed target pins the count


def test_no_static_map_option(dataroot, tmp_path):
    """`--no-static-map`: the meta records it and no cluster comes from the map (provenance 6)."""
    import numpy as np

    out = tmp_path / "nomap"
    assert run_cli("nuscenes", dataroot, "--version", VERSION, "--out", out, "--no-static-map",
                   "--key-frames-only") == 0
    meta = json.loads((out / "RADAR_FRONT_SIM_meta.json").read_text())
    assert meta["config"]["detection"]["static_map_voxel_m"] == 0.0
    assert meta["config"]["density"]["range_weight_exponent"] == 2.0  # no map: the fitted weighting stays
    prov = np.concatenate([np.load(f) for f in (out / "samples" / "RADAR_FRONT_SIM_PROVENANCE").glob("*.npy")])
    assert len(prov) > 0 and not (prov["provenance"] == 6).any()


def _tree(folder: Path) -> dict[str, str]:
    """{relative path: sha1 or 'dir'} of everything under folder (folders too: a refused run must not create one)."""
    return {str(p.relative_to(folder)): "dir" if p.is_dir() else hashlib.sha1(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*"))}


@pytest.mark.parametrize("name", ["../../escape", "sub/set", "..", "."])
def test_tables_name_must_be_a_folder_inside_the_dataroot(synth_root, tmp_path, capsys, name):
    import shutil

    root = Path(shutil.copytree(synth_root, tmp_path / "d" / "nusc"))
    before = _tree(tmp_path)
    assert run_cli("nuscenes", root, "--version", "v1.0-synth", "--key-frames-only", "--tables", name) == 2
    line = one_error_line(capsys.readouterr().err)
    assert line == ("simradar nuscenes: error: --tables must be a plain folder name inside the dataroot (no '/', "
                    f"not '.' or '..'), got {name!r}")
    assert _tree(tmp_path) == before  # ../../escape used to get the whole table set written outside the dataroot


@pytest.mark.parametrize("args, expect", [
    (["--channel", "RADAR_FRONT"], "v1.0-synth/sensor.json: v1.0-synth already has a sensor RADAR_FRONT"),
    (["--channel", "RADAR_FRONT", "--no-tables"], "v1.0-synth/sensor.json: v1.0-synth already has a sensor"),
    (["--tables", "v1.0-synth"], "v1.0-synth: the derived table set must not replace v1.0-synth"),
])
def test_refused_channel_or_table_set_leaves_the_dataroot_byte_identical(synth_root, tmp_path, capsys, args,
                                                                          expect):
    import shutil

    root = Path(shutil.copytree(synth_root, tmp_path / "nusc"))
    before = _tree(root)
    assert run_cli("nuscenes", root, "--version", "v1.0-synth", "--key-frames-only", *args) == 2
    line = one_error_line(capsys.readouterr().err)
    assert line.startswith(f"simradar nuscenes: error: {root}/") and expect in line, line
    assert _tree(root) == before  # the sweeps used to be written into samples/ before the tables were refused
