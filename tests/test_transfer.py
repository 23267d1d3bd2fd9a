"""The nuScenes -> KITTI transfer study: velodyne GT by hand, crafted predictions, the CLI end to end, errors."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from r4dyn.cli import main as r4dyn_main
from r4dyn.eval.metrics import METRICS
from r4dyn.transfer.eval_kitti import main
from r4dyn.transfer.frames import parse_split_lines, subsample, usable_frames
from r4dyn.transfer.groundtruth import kitti_categories, kitti_ground_truth, native_crop_intrinsics, network_intrinsics
from r4dyn.transfer.radar import KNOBS, default_config, knob_value, setting_name, with_knob
from r4dyn.transfer.run import GT_KEY, load_models, markdown_rows
from r4dyn.transfer.sweep import parse_sweep
from simradar.cli.main import main as simradar_main
from simradar.errors import UserError

SIZE = (128, 64)
DATE = "2011_09_26"
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module", autouse=True)
def _one_thread():
    """The tiny nets run fastest single-threaded on a busy 2-core machine."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def study(tmp_path_factory, _one_thread):
    """A tiny synthetic KITTI raw drive (10 scans, 8 usable frames), in-tree pseudo-radar, three checkpoints."""
    from simradar.synth.dataset import synthesize

    out = tmp_path_factory.mktemp("transfer")
    synthesize(out, "kitti", 1, 1.0, 0, "tiny", ("clear",))
    root = out / "kitti"
    assert simradar_main(["kitti", str(root)]) == 0  # in-tree radar_sim/ with simradar's defaults (--radar-dir)
    assert r4dyn_main(["train", "--preset", "baseline", "--data", f"kitti:{root}", "--out", str(out / "base"),
                       "--max-steps", "1", "--batch-size", "2", "--set", f"size_wh=[{SIZE[0]},{SIZE[1]}]",
                       "--quiet"]) == 0
    base = out / "base" / "checkpoints" / "last.ckpt"
    ckpt = torch.load(base, weights_only=False)
    md2 = out / "md2.ckpt"  # same weights, the M* protocol (median scaling)
    md2_config = {**ckpt["config"], "preset": "monodepth2", "median_scaling": True}
    torch.save({"config": md2_config, "depth_net": ckpt["depth_net"]}, md2)
    li = out / "li.ckpt"
    torch.save(_radar_checkpoint(), li)
    return {"out": out, "root": root, "base": base, "li": li, "md2": md2}


def _radar_checkpoint() -> dict:
    """An untrained r4dyn-li checkpoint: what `load_depth_model` reads (KITTI cannot train radar supervision)."""

    from r4dyn.models import RadarDepthNet
    from r4dyn.train.config import load_preset

    torch.manual_seed(0)
    cfg = load_preset("r4dyn-li").replace({"data.size_wh": SIZE})
    return {"config": cfg.to_dict(), "depth_net": RadarDepthNet().state_dict()}


def _drive(study):
    return usable_frames(study["root"])[0].drive


def test_gt_matches_pykitti_projection_and_the_crop(study):
    import cv2
    import pykitti

    from r4dyn.data.kitti import KittiDepth

    drive = _drive(study)
    frame = 4
    gt = kitti_ground_truth(drive, frame, SIZE)
    assert len(gt) > 30
    assert ((gt.depth > 1e-3) & (gt.depth < 80)).all()
    assert np.all(gt.attributes == "")

    # by hand: pykitti's calib, the 1.8-aspect centred crop of the real image, half-pixel resize
    raw = pykitti.raw(str(study["root"]), DATE, drive.drive)
    velo = raw.get_velo(frame)[:, :3].astype(np.float64)
    p = (raw.calib.T_cam2_velo @ np.column_stack([velo, np.ones(len(velo))]).T)[:3].T
    H0, W0 = cv2.imread(str(drive.path / "image_02" / "data" / f"{frame:010d}.png")).shape[:2]
    w_crop = int(round(H0 * SIZE[0] / SIZE[1]))
    x0 = (W0 - w_crop) // 2
    K = raw.calib.K_cam2
    z = p[:, 2]
    ok = (z > 1e-3) & (z < 80)
    u0 = K[0, 0] * p[ok, 0] / z[ok] + K[0, 2]
    v0 = K[1, 1] * p[ok, 1] / z[ok] + K[1, 2]
    u = np.floor((u0 - x0 + 0.5) * SIZE[0] / w_crop - 0.5 + 0.5).astype(int)
    v = np.floor((v0 + 0.5) * SIZE[1] / H0 - 0.5 + 0.5).astype(int)
    inside = (u >= 0) & (u < SIZE[0]) & (v >= 0) & (v < SIZE[1])
    nearest: dict[tuple[int, int], float] = {}
    for uu, vv, zz in zip(u[inside], v[inside], z[ok][inside], strict=True):
        nearest[(uu, vv)] = min(zz, nearest.get((uu, vv), math.inf))
    got = {(int(a), int(b)): d for (a, b), d in zip(gt.uv, gt.depth, strict=True)}
    assert got.keys() == nearest.keys()  # same pixels: one per pixel, only inside the crop
    assert all(got[k] == pytest.approx(nearest[k], abs=1e-6) for k in got)  # the nearest point wins
    k = len(gt) // 2
    assert gt.depth[k] == pytest.approx(p[gt.index[k], 2], abs=1e-9)

    # the evaluation GT: the same points at the native resolution of the crop window (no resize)
    native = kitti_ground_truth(drive, frame, SIZE, native=True)
    assert native.size_wh == (w_crop, H0)
    un = np.floor(u0 - x0 + 0.5).astype(int)
    vn = np.floor(v0 + 0.5).astype(int)
    inside = (un >= 0) & (un < w_crop) & (vn >= 0) & (vn < H0)
    nearest = {}
    for uu, vv, zz in zip(un[inside], vn[inside], z[ok][inside], strict=True):
        nearest[(uu, vv)] = min(zz, nearest.get((uu, vv), math.inf))
    got = {(int(a), int(b)): d for (a, b), d in zip(native.uv, native.depth, strict=True)}
    assert got.keys() == nearest.keys() and all(got[k] == pytest.approx(nearest[k], abs=1e-6) for k in got)
    assert native_crop_intrinsics(K, (W0, H0), SIZE[0] / SIZE[1])[1] == (w_crop, H0)

    # the network-size K is KittiDepth's item["K"]
    item = KittiDepth(study["root"], size_wh=SIZE)[0]
    np.testing.assert_allclose(network_intrinsics(drive.calib.K_cam2, drive.calib.image_wh, SIZE),
                               item["K"].double().numpy(), rtol=1e-6, atol=1e-4)


def test_gt_classes_from_tracklets_mapped_to_nuscenes():
    from simradar.io.kitti import BoxState

    def box(kind, x):
        return BoxState(object_type=kind, class_id=0, centre_velo_m=np.array([x, 0.0, 0.0]),
                        size_lwh_m=np.array([2.0, 2.0, 2.0]), yaw_rad=0.0, velocity_velo_mps=np.zeros(3),
                        velocity_over_ground_velo_mps=np.zeros(3), over_ground=False, track_index=0)

    kinds = ["Car", "Van", "Truck", "Tram", "Pedestrian", "Person_sitting", "Cyclist", "Misc", "DontCare"]
    boxes = [box(k, 10.0 * i) for i, k in enumerate(kinds)]
    pts = np.array([[10.0 * i, 0.5, 0.5] for i in range(len(kinds))] + [[5.0, 0.0, 0.0]])
    assert list(kitti_categories(pts, boxes)) == [
        "vehicle.car", "vehicle.car", "vehicle.truck", "vehicle.bus.rigid", "human.pedestrian.adult",
        "human.pedestrian.adult", "vehicle.bicycle", "movable_object.pushable_pullable", "static.other",
        "static.other"]


def test_gt_of_the_synthetic_drive_has_cars(study):
    drive = _drive(study)
    cats = np.concatenate([kitti_ground_truth(drive, f, SIZE).categories for f in (2, 5, 8)])
    assert "vehicle.car" in set(cats) and "static.other" in set(cats)


def _gt_depth_map(item, scale=1.0):
    gt = item[GT_KEY]
    depth = np.ones(gt.size_wh[::-1])
    depth[gt.uv[:, 1], gt.uv[:, 0]] = scale * gt.depth
    return depth


def test_crafted_predictions_give_the_known_metrics(study):
    from r4dyn.transfer.run import evaluate_model

    base, md2 = load_models([study["base"], study["md2"]])
    assert (base.median_scaling, md2.median_scaling) == (False, True)
    frames = subsample(usable_frames(study["root"]), 3)
    exact = evaluate_model(base, frames, study["root"], predict_fn=_gt_depth_map)
    assert exact.images == 3
    assert exact.results.value("all", "All", "abs_rel") == 0.0 and exact.results.value("all", "All", "rmse") == 0.0
    assert exact.results.value("all", "All", "d1") == 1.0 and exact.results.value("all", "Cars", "d1") == 1.0

    double = evaluate_model(base, frames, study["root"], predict_fn=lambda it: _gt_depth_map(it, 2.0))
    # by hand, per image then averaged over the 3 images; 2 gt is clipped to 80 m like every prediction
    per_image = []
    for f in frames:
        g = kitti_ground_truth(f.drive, f.frame, SIZE, native=True).depth
        p = np.minimum(2.0 * g, 80.0)
        t = np.maximum(g / p, p / g)
        per_image.append([np.mean(np.abs(g - p) / g), np.mean((g - p) ** 2 / g), np.sqrt(np.mean((g - p) ** 2)),
                          np.mean(t < 1.25), np.mean(t < 1.25**3), np.sqrt(np.mean((np.log(g) - np.log(p)) ** 2))])
    want = np.mean(per_image, axis=0)
    assert double.results.value("all", "All", "abs_rel") == pytest.approx(want[0], rel=1e-12)
    assert double.results.value("all", "All", "sq_rel") == pytest.approx(want[1], rel=1e-12)
    assert double.results.value("all", "All", "rmse") == pytest.approx(want[2], rel=1e-12)
    assert double.results.value("all", "All", "rmse_log") == pytest.approx(want[5], rel=1e-12)
    # thresh = max(g/p, p/g) = 2 > 1.25^3 except where the clip to 80 m brings p back near g
    assert double.results.value("all", "All", "d1") == pytest.approx(want[3], rel=1e-12)
    assert double.results.value("all", "All", "d3") == pytest.approx(want[4], rel=1e-12)
    assert double.results.value("all", "All", "abs_rel") < 1.0  # far points clipped to 80 m

    # half GT: nothing is clipped, so the closed forms hold exactly: |g - g/2| / g = 1/2, (g/2)^2 / g = g/4
    half = evaluate_model(base, frames, study["root"], predict_fn=lambda it: _gt_depth_map(it, 0.5))
    gts = [kitti_ground_truth(f.drive, f.frame, SIZE, native=True).depth for f in frames]
    hv = half.results.metrics[("all", "All")]
    assert hv["abs_rel"] == pytest.approx(0.5, rel=1e-12)
    assert hv["sq_rel"] == pytest.approx(np.mean([np.mean(g) / 4 for g in gts]), rel=1e-12)
    assert hv["rmse"] == pytest.approx(np.mean([np.sqrt(np.mean(g**2)) / 2 for g in gts]), rel=1e-12)
    assert hv["rmse_log"] == pytest.approx(np.log(2.0), rel=1e-12)
    assert hv["d1"] == 0.0 and hv["d3"] == 0.0  # thresh 2 > 1.25^3

    scaled = evaluate_model(md2, frames, study["root"], predict_fn=lambda it: _gt_depth_map(it, 2.0))
    assert scaled.results.value("all", "All", "abs_rel") == pytest.approx(0.0, abs=1e-12)  # median scaling undoes 2x
    assert scaled.results.value("all", "All", "d1") == 1.0


def test_table_relative_improvement_is_the_papers():
    from r4dyn.eval.results import Results

    rows = [Results("monodepth2", {("all", "All"): {"abs_rel": 0.1162}}, info={"supervision": "M*", "input": "Im"}),
            Results("r4dyn-li", {("all", "All"): {"abs_rel": 0.1028, "d1": 0.9}, ("all", "Cars"): {"abs_rel": 0.2}},
                    info={"supervision": "Mvr", "input": "Im+R"})]
    lines = markdown_rows(rows).splitlines()
    assert lines[0].startswith("| Method | Supervision | Input | AbsRel |")
    assert lines[0].endswith("| Cars AbsRel | AbsRel impr. | Cars impr. |")
    assert lines[2] == "| monodepth2 | M* | Im | 0.1162 | - | - | - | - | - | - | - | baseline | baseline |"
    assert lines[3] == "| r4dyn-li | Mvr | Im+R | 0.1028 | - | - | - | 0.9000 | - | - | 0.2000 | +11.5 % | - |"


def test_parsers():
    assert parse_sweep(["density=0.01%,0.03", "see_through=0,0.1"]) == {"density": [0.01, 0.03],
                                                                        "see-through": [0.0, 0.1]}
    for bad in (["foo=1"], ["ghosts"], ["ghosts=1.5"], ["density=0"], ["ghosts="], ["ghosts=0", "ghosts=0.1"]):
        with pytest.raises(UserError):
            parse_sweep(bad)
    # the knobs are SimConfig fields, checked by simradar's own ranges (density <= 1 %, fractions in [0, 1])
    with pytest.raises(UserError, match="density.density_percent must be in"):
        parse_sweep(["density=2%"])
    assert parse_sweep(["ghosts=1"]) == {"ghosts": [1.0]}
    text = f"{DATE}/{DATE}_drive_0001_sync 0000000005 l\n\n{DATE}/{DATE}_drive_0001_sync 12 l\n"
    assert parse_split_lines(text) == [(f"{DATE}_drive_0001_sync", 5), (f"{DATE}_drive_0001_sync", 12)]
    with pytest.raises(UserError, match="only 'l'"):
        parse_split_lines(f"{DATE}/{DATE}_drive_0001_sync 5 r\n", "x.txt")
    assert setting_name(default_config()) == "density0.03_ghosts0.25_seethrough0.1_seed0"


def test_a_transfer_setting_is_a_simconfig():
    from simradar.config import SimConfig

    cfg = default_config(0.06, 0.1, None, 3)
    assert isinstance(cfg, SimConfig) and cfg.seed == 3 and cfg.density.points_in_view is None
    assert (cfg.density.density_percent, cfg.artefacts.ghost_fraction) == (0.06, 0.1)
    assert cfg.artefacts.see_through_fraction == SimConfig().artefacts.see_through_fraction
    assert {k: knob_value(cfg, k) for k in KNOBS} == {"density": 0.06, "ghosts": 0.1, "see-through": 0.1}
    moved = with_knob(cfg, "see-through", 0.3)
    assert moved.artefacts.see_through_fraction == 0.3 and moved.density == cfg.density
    with pytest.raises(UserError, match="artefacts.ghost_fraction must be in"):
        with_knob(cfg, "ghosts", -0.1)


def test_cli_end_to_end_table_metrics_figure(study, tmp_path, capsys):
    out = tmp_path / "o"
    rc = main(["--kitti-root", str(study["root"]), "--checkpoints", str(study["base"]), str(study["li"]),
               "--out", str(out), "--figure", "2"])
    assert rc == 0
    stdout = capsys.readouterr().out
    fingerprint, table = (out / "table.md").read_text().split("\n", 1)
    assert fingerprint == "<!-- written_by: transfer/eval_kitti.py -->" and table.strip() in stdout
    rows = [ln for ln in table.splitlines() if ln.startswith("| ") and not ln.startswith("| Method")]
    assert len(rows) == 2 and rows[0].startswith("| baseline | Mv | Im |") and "baseline |" in rows[0]
    assert rows[1].startswith("| r4dyn-li | Mvr | Im+R |")
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["format"] == "r4dyn-results-set/1" and doc["baseline"] == "baseline"
    s = doc["settings"]
    assert (s["density"], s["ghosts"], s["see_through"], s["seed"], s["frames"]) == (0.03, 0.25, 0.1, 0, 8)
    assert s["kitti_root"] == str(study["root"].resolve()) and s["radar_generated"] is True
    assert [r["name"] for r in doc["entries"]] == ["baseline", "r4dyn-li"]
    for r in doc["entries"]:
        assert r["info"]["images"] == 8 and r["info"]["median_scaling"] is False
        assert r["info"]["gt_resolution"] == "native"
        assert set(r["results"]["all"]["All"]) == set(METRICS) and "Cars" in r["results"]["all"]
        assert r["counts"]["all"]["All"]["images"] == 8
    a0, a1 = (r["results"]["all"]["All"]["abs_rel"] for r in doc["entries"])
    assert f"| {100 * (a0 - a1) / a0:+.1f} % |" in rows[1]
    assert doc["improvements"]["r4dyn-li"]["all"]["All"]["abs_rel"] == pytest.approx(100 * (a0 - a1) / a0)
    radar = out / "radar" / setting_name(default_config()) / DATE / f"{DATE}_drive_0001_sync" / "radar_sim" / "data"
    assert len(list(radar.glob("*.pcd"))) == 10  # the whole drive, generated on the fly
    assert (out / "qualitative.png").read_bytes().startswith(PNG)
    assert not (out / "sweep.json").exists()


def test_cli_sweep_with_radar_dir_and_files(study, tmp_path, capsys):
    drive = f"{DATE}/{DATE}_drive_0001_sync"
    files = tmp_path / "val_files.txt"
    files.write_text(f"{drive} 0000000003 l\n{drive} 0000000006 l\n{drive} 0000000009 l\n")  # 9: no t+1
    out = tmp_path / "s"
    rc = main(["--kitti-root", str(study["root"]), "--checkpoints", str(study["base"]), str(study["li"]),
               "--files", str(files), "--radar-dir", str(study["root"]), "--out", str(out), "--figure", "0",
               "--sweep", "density=0.03%,0.12%"])
    assert rc == 0
    captured = capsys.readouterr()
    assert "1 listed frame(s) not usable" in captured.err
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["settings"]["frames"] == 2 and doc["settings"]["radar_generated"] is False
    assert doc["settings"]["density"] == pytest.approx(0.03)  # read from the in-tree radar_sim/meta.json
    sweep = json.loads((out / "sweep.json").read_text())
    assert sweep["settings"]["config"]["density"]["density_percent"] == 0.03
    assert sweep["settings"]["name"] == "density0.03_ghosts0.25_seethrough0.1_seed0"
    entries = sweep["sweep"]["r4dyn-li"]["density"]
    assert list(sweep["sweep"]) == ["r4dyn-li"] and [e["value"] for e in entries] == [0.03, 0.12]
    # the in-tree radar (simradar defaults) and the on-the-fly 0.03 % setting are the same pseudo-radar
    li = doc["entries"][1]["results"]["all"]
    assert entries[0]["All"] == pytest.approx(li["All"]["abs_rel"], rel=1e-9)
    assert entries[0]["Cars"] == pytest.approx(li["Cars"]["abs_rel"], rel=1e-9)
    assert all(isinstance(e["All"], float) for e in entries)
    assert (out / "radar" / "density0.12_ghosts0.25_seethrough0.1_seed0").is_dir()
    assert (out / "sweep.png").read_bytes().startswith(PNG)
    assert "### density" in (out / "sweep.md").read_text() and "| 0.12% |" in captured.out
    assert not (out / "qualitative.png").exists()


@pytest.mark.parametrize("case, extra, message", [
    ("missing_root", ["--kitti-root", "/nonexistent/kitti"], "KITTI raw root not found"),
    ("no_drives", ["--kitti-root", "{empty}"], "wrong layout"),
    ("bad_checkpoint", ["--checkpoints", "{garbage}"], "cannot read checkpoint"),
    ("bad_sweep", ["--sweep", "fog=1"], "bad --sweep spec"),
    ("sweep_no_radar", ["--sweep", "ghosts=0,0.1"], "needs at least one radar-input checkpoint"),
    ("split_not_shipped", ["--split", "eigen_zhou_val"], "not shipped"),
    ("right_camera", ["--files", "{right}"], "only 'l'"),
    ("radar_dir_missing", ["--checkpoints", "{li}", "--radar-dir", "/nonexistent/radar"], "radar dir not found"),
])
def test_cli_errors_are_one_line(study, tmp_path, capsys, case, extra, message):
    (tmp_path / "empty").mkdir()
    (tmp_path / "garbage.ckpt").write_bytes(b"not a checkpoint")
    (tmp_path / "right.txt").write_text(f"{DATE}/{DATE}_drive_0001_sync 0000000003 r\n")
    subst = {"{empty}": str(tmp_path / "empty"), "{garbage}": str(tmp_path / "garbage.ckpt"),
             "{right}": str(tmp_path / "right.txt"), "{li}": str(study["li"])}
    args = {"--kitti-root": str(study["root"]), "--checkpoints": str(study["base"]), "--out": str(tmp_path / "o"),
            "--figure": "0"}
    flags = dict(zip(extra[::2], [subst.get(v, v) for v in extra[1::2]], strict=True))
    args.update(flags)
    argv = [x for kv in args.items() for x in kv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("eval_kitti: error:") and message in err[0], err
    assert not Path(tmp_path / "o" / "table.md").exists()


def test_r4dyn_transfer_subcommand_is_the_script(study, tmp_path, capsys):
    from r4dyn.cli import main as r4dyn_main

    common = ["--kitti-root", str(study["root"]), "--checkpoints", str(study["base"]), str(study["li"]),
              "--figure", "0", "--max-frames", "3", "--radar-dir", str(study["root"])]
    assert main([*common, "--out", str(tmp_path / "script")]) == 0
    data_spelling = ["--data", f"kitti:{study['root']}", *common[2:]]
    assert r4dyn_main(["transfer", *data_spelling, "--out", str(tmp_path / "sub")]) == 0
    a, b = (json.loads((tmp_path / d / "metrics.json").read_text()) for d in ("script", "sub"))
    assert a["entries"] == b["entries"] and a["settings"]["frames"] == 3
    assert (tmp_path / "script" / "table.md").read_text() == (tmp_path / "sub" / "table.md").read_text()
    capsys.readouterr()
    assert r4dyn_main(["transfer", "--kitti-root", "/nonexistent/kitti", "--checkpoints", str(study["base"]),
                       "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("r4dyn transfer: error:") and "not found" in err[0], err


def test_supervision_labels_follow_the_paper():
    from r4dyn.train.config import load_preset
    from r4dyn.transfer.run import supervision_label

    assert supervision_label(load_preset("monodepth2"), True) == "M*"
    assert supervision_label(load_preset("baseline"), False) == "Mv"
    assert supervision_label(load_preset("r4dyn-l"), False) == "Mvr"
    assert supervision_label(load_preset("r4dyn-li"), False) == "Mvr"
    assert supervision_label(load_preset("lidar-supervised"), False) == "GT"


def test_script_runs_from_the_repo_root():
    import subprocess
    import sys

    repo = Path(__file__).resolve().parents[1]
    ok = subprocess.run([sys.executable, "transfer/eval_kitti.py", "--help"], cwd=repo, capture_output=True, text=True)
    assert ok.returncode == 0 and "--kitti-root" in ok.stdout and "--sweep" in ok.stdout
    bad = subprocess.run([sys.executable, "transfer/eval_kitti.py", "--kitti-root", "x"], cwd=repo,
                         capture_output=True, text=True)
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines() == ["eval_kitti: error: the following arguments are required: --checkpoints"]


def test_sweep_feeds_each_setting_s_radar(study, tmp_path):
    """A radar-reading fake net: depth = GT / (1 + a), a = radar pixels / 100, so AbsRel = mean a / (1 + a)."""
    from r4dyn.transfer.study import StudyOptions, run_study

    def factory(model):
        def predict(item):
            a = float((item["radar_image"] > 0).sum()) / 100.0 if model.radar_input else 0.0
            return _gt_depth_map(item, 1.0 / (1.0 + a))
        return predict

    opts = StudyOptions(kitti_root=study["root"], checkpoints=[study["base"], study["li"]], out=tmp_path / "f",
                        max_frames=2, figure=0, sweep=parse_sweep(["density=0.01,0.12", "ghosts=0"]))
    with open(tmp_path / "stdout.md", "w") as fh:
        res = run_study(opts, predict_factory=factory, out=fh)
    base_row, li_row = res["rows"]
    assert base_row.value("all", "All", "abs_rel") == 0.0 and li_row.value("all", "All", "abs_rel") > 0.0
    entries = res["sweep"]["r4dyn-li"]["density"]
    low, high = entries[0]["All"], entries[1]["All"]
    assert 0.0 < low < li_row.value("all", "All", "abs_rel") < high  # 0.01 % < 0.03 % (table) < 0.12 %
    assert res["sweep"]["r4dyn-li"]["ghosts"][0]["setting"] == "density0.03_ghosts0_seethrough0.1_seed0"
    assert sorted(p.name for p in (tmp_path / "f" / "radar").iterdir()) == [
        "density0.01_ghosts0.25_seethrough0.1_seed0", "density0.03_ghosts0.25_seethrough0.1_seed0",
        "density0.03_ghosts0_seethrough0.1_seed0", "density0.12_ghosts0.25_seethrough0.1_seed0"]
