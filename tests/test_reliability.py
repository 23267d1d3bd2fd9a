"""The reliability table of the issue "Reliability": every numbered case of bad input, interruption and output
fault, each run the way a user would and held to one answer: exit code 2, one line naming the file or option, no
traceback, and no mixed or partial output (or, for the cases that must work, the right output)."""

from __future__ import annotations

import contextlib
import errno
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from kitti_fixtures import DATE, DRIVE_DIR, make_raw_tree

from r4dyn.cli import main as r4dyn_main
from simradar.cli.main import main as simradar_main

PCD_GLOB = "**/radar_sim/data/*.pcd"


def one_error(capsys, tool: str) -> str:
    """The one error line of a failed command (exactly one, from ``tool``; no traceback; progress lines such as a
    dataset summary may precede it)."""
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    lines = [ln for ln in err.strip().splitlines() if "error:" in ln]
    assert len(lines) == 1 and lines[0].startswith(tool), err
    return lines[0]


@pytest.fixture(scope="module")
def tree(tmp_path_factory) -> Path:
    return make_raw_tree(tmp_path_factory.mktemp("rel_kitti") / "kitti", n_frames=3)


def _copy(tree: Path, tmp_path: Path) -> Path:
    return Path(shutil.copytree(tree, tmp_path / "kitti"))


@pytest.fixture(scope="module")
def ckpt(synth_root, tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("rel_run") / "run"
    assert r4dyn_main(["train", "--preset", "r4dyn-li", "--data", f"nuscenes:{synth_root}", "--out", str(run),
                       "--max-steps", "1", "--batch-size", "1", "--set", "size_wh=[64,64]", "--quiet",
                       "--split", "all"]) == 0
    return run / "checkpoints" / "last.ckpt"


# ---------------------------------------------------------------------------------- 1-3: no silent mixing


def test_1_rerun_with_other_options_is_refused(tree, tmp_path, capsys):
    out = tmp_path / "out"
    assert simradar_main(["kitti", str(tree), "--out", str(out), "--density", "0.03%", "--seed", "0"]) == 0
    pcds = sorted(out.glob(PCD_GLOB))
    pcds[0].unlink()  # half a run: a frame missing
    before = {p: p.read_bytes() for p in out.glob(PCD_GLOB)}
    capsys.readouterr()
    assert simradar_main(["kitti", str(tree), "--out", str(out), "--density", "0.12%", "--seed", "7"]) == 2
    line = one_error(capsys, "simradar kitti")
    assert "density_percent: 0.03 -> 0.12" in line and "seed: 0 -> 7" in line and "--overwrite" in line
    assert {p: p.read_bytes() for p in out.glob(PCD_GLOB)} == before  # nothing mixed in
    assert simradar_main(["kitti", str(tree), "--out", str(out), "--density", "0.03%", "--seed", "0"]) == 0  # resume
    assert sorted(out.glob(PCD_GLOB)) == pcds
    assert simradar_main(["kitti", str(tree), "--out", str(out), "--density", "0.12%", "--seed", "7",
                          "--overwrite"]) == 0
    meta = json.loads(next(out.glob("**/radar_sim/meta.json")).read_text())
    assert meta["seed"] == 7 and meta["summary"]["skipped"] == 0


def test_2_synth_rerun_with_other_options_is_refused(tmp_path, capsys):
    args = ["synth", str(tmp_path / "s"), "--format", "kitti", "--scenes", "1", "--seconds", "1", "--preset", "tiny",
            "--conditions", "clear"]
    assert simradar_main(args) == 0
    capsys.readouterr()
    assert simradar_main([*args[:-1], "night"]) == 2
    line = one_error(capsys, "simradar synth")
    assert "condition: clear -> night" in line and "--overwrite" in line
    assert simradar_main([*args[:7], "2", *args[8:]]) == 2  # --seconds 2
    assert "seconds: 1.0 -> 2.0" in one_error(capsys, "simradar synth")


def test_3_an_interrupted_scene_leaves_nothing_behind(tmp_path):
    from simradar.synth.dataset import make_jobs

    out = tmp_path / "s"
    args = ["synth", str(out), "--format", "kitti", "--scenes", "1", "--seconds", "1", "--preset", "tiny",
            "--conditions", "clear"]
    assert simradar_main(args) == 0
    drive = next((out / "kitti").glob("*/*_sync"))
    frames = sorted(p.name for p in (drive / "velodyne_points" / "data").iterdir())
    # a killed longer render: frames past the end, and no manifest
    for k in range(len(frames), len(frames) + 8):
        (drive / "velodyne_points" / "data" / f"{k:010d}.bin").write_bytes(b"\0" * 16)
    make_jobs(out, "kitti", 1, 1.0, 0, "tiny", ("clear",))[0].manifest.unlink()
    assert simradar_main(args) == 0
    assert sorted(p.name for p in (drive / "velodyne_points" / "data").iterdir()) == frames


# ------------------------------------------------------------------------- 4: degenerate input accepted


def _edit(path: Path, key: str, value: str) -> None:
    lines = [f"{key}: {value}" if ln.startswith(f"{key}:") else ln for ln in path.read_text().splitlines()]
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("case, edit, args, expect", [
    ("zero_P_rect_02", ("calib_cam_to_cam.txt", "P_rect_02", " ".join(["0"] * 12)), [], "P_rect_02"),
    ("R_1e30", ("calib_velo_to_cam.txt", "R", " ".join(["1e30"] * 9)), [], "calib_velo_to_cam.txt"),
    ("S_rect_1e12", ("calib_cam_to_cam.txt", "S_rect_02", "1e12 375"), ["--depth-png"], "S_rect_02"),
    ("P_rect_abc", ("calib_cam_to_cam.txt", "P_rect_02", "abc"), [], "non-number"),
    ("mount_nan", None, ["--mount", "nan,0,0"], "mount"),
    ("density_inf", None, ["--density", "inf"], "density"),
    ("density_200", None, ["--density", "200%"], "density"),
    ("density_negative", None, ["--density", "-1%"], "density must be in"),
])
def test_4_12_bad_calibration_and_options(tree, tmp_path, capsys, case, edit, args, expect):
    root = _copy(tree, tmp_path)
    if edit is not None:
        _edit(root / DATE / edit[0], edit[1], edit[2])
    try:
        rc = simradar_main(["kitti", str(root), "--out", str(tmp_path / "o"), *args])
    except SystemExit as exc:  # argparse rejects a bad option value itself (usage line + one error line)
        rc = exc.code
    assert rc == 2
    assert expect in one_error(capsys, "simradar kitti")  # argparse puts its usage lines before the error line
    assert not list((tmp_path / "o").glob("**/*.pcd"))


def test_4_bad_config_file_and_absurd_lidar(tree, tmp_path, capsys):
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("density:\n  density_percent: -5\n")
    assert simradar_main(["kitti", str(tree), "--out", str(tmp_path / "o"), "--config", str(cfg)]) == 2
    assert "density_percent" in one_error(capsys, "simradar kitti")
    root = _copy(tree, tmp_path)
    scan = root / DATE / DRIVE_DIR / "velodyne_points" / "data" / "0000000001.bin"
    a = np.fromfile(scan, "<f4")
    a[0] = 1e30
    a.tofile(scan)
    assert simradar_main(["kitti", str(root), "--out", str(tmp_path / "o2")]) == 2
    line = one_error(capsys, "simradar kitti")
    assert "0000000001.bin" in line and "beyond" in line


def test_4_max_steps_0(synth_root, tmp_path, capsys):
    assert r4dyn_main(["train", "--data", f"nuscenes:{synth_root}", "--out", str(tmp_path / "r"), "--max-steps",
                       "0"]) == 2
    assert "--max-steps" in one_error(capsys, "r4dyn") and not (tmp_path / "r").exists()


# ------------------------------------------------------------------------------- 5-6: NaN and truncation


def _nan_pcd(src: Path, dst: Path) -> Path:
    from simradar.io.pcd import read_radar_pcd, write_radar_pcd

    rec = read_radar_pcd(src)
    rec["x"][0] = np.nan
    write_radar_pcd(dst, rec)
    return dst


def test_5_nan_radar_points(synth_root, ckpt, tmp_path, capsys):
    pcd = _nan_pcd(next((synth_root / "samples" / "RADAR_FRONT").glob("*.pcd")), tmp_path / "nan.pcd")
    assert simradar_main(["stats", str(pcd), str(pcd)]) == 2
    assert "nan.pcd" in one_error(capsys, "simradar stats")
    image = next((synth_root / "samples" / "CAM_FRONT").glob("*.jpg"))
    calib = tmp_path / "calib.json"
    calib.write_text(json.dumps({"K": [[100, 0, 50], [0, 100, 28], [0, 0, 1]], "T_cam_from_radar": np.eye(4).tolist()}))
    assert r4dyn_main(["predict", str(ckpt), str(image), "--radar", str(pcd), "--calib", str(calib), "--out",
                       str(tmp_path / "p")]) == 2
    assert "nan.pcd" in one_error(capsys, "r4dyn") and not (tmp_path / "p").exists()


def test_6_truncated_pcd_is_redone(tree, tmp_path):
    out = tmp_path / "out"
    assert simradar_main(["kitti", str(tree), "--out", str(out)]) == 0
    pcd = sorted(out.glob(PCD_GLOB))[1]
    good = pcd.read_bytes()
    pcd.write_bytes(good[: len(good) // 2])
    assert simradar_main(["kitti", str(tree), "--out", str(out)]) == 0
    assert pcd.read_bytes() == good


def test_6_truncated_jpeg_and_tiny_image(synth_root, ckpt, tmp_path, capsys):
    jpg = next((synth_root / "samples" / "CAM_FRONT").glob("*.jpg")).read_bytes()
    cut = tmp_path / "cut.jpg"
    cut.write_bytes(jpg[: len(jpg) // 2])
    assert r4dyn_main(["predict", str(ckpt), str(cut), "--out", str(tmp_path / "p")]) == 2
    assert "truncated JPEG" in one_error(capsys, "r4dyn")
    import cv2

    tiny = tmp_path / "tiny.png"
    cv2.imwrite(str(tiny), np.zeros((1, 1, 3), np.uint8))
    assert r4dyn_main(["predict", str(ckpt), str(tiny), "--out", str(tmp_path / "p")]) == 2
    assert "too small" in one_error(capsys, "r4dyn") and not (tmp_path / "p").exists()


@pytest.mark.parametrize("command", ["eval", "viz"])
def test_6_truncated_lidar_top_in_eval_and_viz(synth_root, ckpt, tmp_path, capsys, command):
    # the devkit's LidarPointCloud.from_file raised 'cannot reshape array' from the ground truth's LiDAR read
    root = Path(shutil.copytree(synth_root, tmp_path / "nusc"))
    for p in (root / "samples" / "LIDAR_TOP").glob("*.pcd.bin"):
        p.write_bytes(p.read_bytes()[:-4])
    out = tmp_path / "o"
    assert r4dyn_main([command, str(ckpt), "--data", f"nuscenes:{root}", "--split", "all", "--max-frames", "1",
                       "--out", str(out)]) == 2
    line = one_error(capsys, "r4dyn")
    assert f"{root}/samples/LIDAR_TOP/" in line and "size is not a multiple of 20 bytes" in line, line
    assert not out.exists()


# ------------------------------------------------------------------------------ 7: output problems


def _fail_writes(monkeypatch, code: int) -> None:
    """Every atomic write raises the OSError of ``code`` (a full disk, a read-only folder) naming its file."""
    import importlib
    import pkgutil
    import sys

    import simradar.io.atomic as atomic

    # every project module first: one imported while the patch is on would keep `refuse` for the later tests
    for pkg in ("simradar", "r4dyn", "transfer"):
        root = importlib.import_module(pkg)
        for info in pkgutil.walk_packages(root.__path__, pkg + "."):
            if not info.name.endswith("__main__"):
                importlib.import_module(info.name)

    original = atomic.atomic_write_bytes

    def refuse(path, data):
        raise OSError(code, f"{errno.errorcode[code]} (injected)", str(path))

    for m in list(sys.modules.values()):
        if getattr(m, "atomic_write_bytes", None) is original:
            monkeypatch.setattr(m, "atomic_write_bytes", refuse)


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EACCES])
@pytest.mark.parametrize("command", ["kitti", "stats", "synth", "predict", "eval"])
def test_7_output_faults_are_one_line(tree, synth_root, ckpt, tmp_path, capsys, monkeypatch, command, code):
    _fail_writes(monkeypatch, code)
    pcd = next((synth_root / "samples" / "RADAR_FRONT").glob("*.pcd"))
    image = next((synth_root / "samples" / "CAM_FRONT").glob("*.jpg"))
    run = {
        "kitti": lambda: simradar_main(["kitti", str(tree), "--out", str(tmp_path / "o")]),
        "stats": lambda: simradar_main(["stats", str(pcd), str(pcd), "--json", str(tmp_path / "s.json"), "--plot",
                                        str(tmp_path / "s.png")]),
        "synth": lambda: simradar_main(["synth", str(tmp_path / "s"), "--format", "kitti", "--scenes", "1",
                                        "--seconds", "1"]),
        "predict": lambda: r4dyn_main(["predict", str(ckpt), str(image), "--out", str(tmp_path / "p")]),
        "eval": lambda: r4dyn_main(["eval", str(ckpt), "--data", f"nuscenes:{synth_root}", "--split", "all",
                                    "--max-samples", "1", "--out", str(tmp_path / "e")]),
    }[command]
    assert run() == 2
    tool = "r4dyn" if command in ("predict", "eval") else f"simradar {command}"
    line = one_error(capsys, tool)
    assert "(injected)" in line and str(tmp_path) in line


def test_7_output_path_inside_a_file(tree, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert simradar_main(["kitti", str(tree), "--out", str(blocker / "sub")]) == 2
    assert "file" in one_error(capsys, "simradar kitti")


@pytest.mark.parametrize("command", [["stats", "--no-plot", "A", "A", "--json", "DIR"],
                                     ["stats", "A", "A", "--plot", "DIR"], ["synth", "--preview", "DIR"]])
def test_7_output_file_path_that_is_a_directory(synth_root, tmp_path, capsys, command):
    # the rename of the atomic write's temp file used to be reported: ".DIR.x1y2.tmp -> DIR: Is a directory"
    folder = tmp_path / "dir"
    folder.mkdir()
    radar = synth_root / "samples" / "RADAR_FRONT"
    argv = [str(folder) if a == "DIR" else str(radar) if a == "A" else a for a in command]
    assert simradar_main(argv) == 2
    assert one_error(capsys, f"simradar {command[0]}").endswith(f": error: {folder}: is a directory, expected a "
                                                                f"file path")
    assert list(folder.iterdir()) == [] and [p.name for p in tmp_path.iterdir()] == ["dir"]  # no temp file left


def test_7_r4dyn_out_that_is_a_file_is_refused_before_any_work(synth_root, ckpt, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("mine\n")
    data = ["--data", f"nuscenes:{synth_root}", "--split", "all"]
    image = next((synth_root / "samples" / "CAM_FRONT").glob("*.jpg"))
    for out, named in ((blocker, blocker), (blocker / "sub", blocker), (Path("/dev/null/x"), Path("/dev/null"))):
        for args in (["train", *data, "--max-steps", "1"], ["predict", str(ckpt), str(image)],
                     ["eval", str(ckpt), *data], ["eval", str(ckpt), "--compare", str(ckpt), *data],
                     ["eval", "--pred-dir", str(tmp_path), *data], ["viz", str(ckpt), *data],
                     ["transfer", "--kitti-root", str(tmp_path), "--checkpoints", str(ckpt)]):
            assert r4dyn_main([*args, "--out", str(out)]) == 2
            tool = "r4dyn transfer" if args[0] == "transfer" else "r4dyn"
            assert one_error(capsys, tool) == f"{tool}: error: {named}: exists and is not a directory"
    assert blocker.read_text() == "mine\n"


def test_7_viz_panel_scale_is_bounded(synth_root, tmp_path, capsys):
    for scale in ("0", "17", "100000"):
        assert r4dyn_main(["viz", str(tmp_path / "run"), "--data", f"nuscenes:{synth_root}", "--panel-scale", scale,
                           "--out", str(tmp_path / "v")]) == 2
        assert one_error(capsys, "r4dyn") == (f"r4dyn: error: --panel-scale must be between 1 and 16 (an integer "
                                              f"upscale of the network-size panels), got {scale}")
    assert not (tmp_path / "v").exists()


# ---------------------------------------------------------------------------------- 8-10: checkpoints


def test_8_export_never_replaces_its_input_and_needs_a_pose_net_for_with_pose(ckpt, tmp_path, capsys):
    import hashlib

    digest = hashlib.sha256(ckpt.read_bytes()).hexdigest()
    for out in (ckpt, ckpt.resolve(), ckpt.parent):  # last.ckpt, the step file it links to, a folder
        assert r4dyn_main(["export", str(ckpt), "--out", str(out)]) == 2
        line = one_error(capsys, "r4dyn")
        assert line.startswith(f"r4dyn: error: {out}: ") and ("being exported" in line or "is a folder" in line)
    assert hashlib.sha256(ckpt.read_bytes()).hexdigest() == digest and "optimizer" in torch.load(
        ckpt, map_location="cpu", weights_only=False)
    weights = tmp_path / "w.pt"
    assert r4dyn_main(["export", str(ckpt), "--out", str(weights)]) == 0
    assert r4dyn_main(["export", str(weights), "--with-pose", "--out", str(tmp_path / "x.pt")]) == 2
    assert one_error(capsys, "r4dyn") == f"r4dyn: error: {weights}: has no pose network (exported without " \
                                          "--with-pose): --with-pose cannot add one"
    assert not (tmp_path / "x.pt").exists()


@pytest.mark.parametrize("kind", ["random", "empty", "text", "truncated", "no_config"])
@pytest.mark.parametrize("command", ["resume", "predict", "eval", "viz"])
def test_8_corrupt_checkpoints(synth_root, tmp_path, capsys, kind, command):
    bad = tmp_path / "bad.ckpt"
    if kind == "random":
        bad.write_bytes(np.random.default_rng(0).bytes(4096))
    elif kind == "empty":
        bad.write_bytes(b"")
    elif kind == "text":
        bad.write_text("not a checkpoint\n")
    elif kind == "truncated":
        torch.save({"step": 3, "config": {}, "depth_net": {"w": torch.zeros(1000)}}, bad)
        bad.write_bytes(bad.read_bytes()[:2000])
    else:
        torch.save({"step": 3, "depth_net": {}}, bad)
    why = {"random": "not a torch file", "empty": "empty file", "text": "not a torch file",
           "truncated": "truncated or corrupt torch file", "no_config": "a torch file without config / depth_net"}
    image = next((synth_root / "samples" / "CAM_FRONT").glob("*.jpg"))
    args = {"resume": ["train", "--data", f"nuscenes:{synth_root}", "--resume", str(bad), "--out", str(tmp_path / "r")],
            "predict": ["predict", str(bad), str(image), "--out", str(tmp_path / "p")],
            "eval": ["eval", str(bad), "--data", f"nuscenes:{synth_root}", "--out", str(tmp_path / "e")],
            "viz": ["viz", str(bad), "--data", f"nuscenes:{synth_root}", "--out", str(tmp_path / "v")]}[command]
    assert r4dyn_main(args) == 2
    line = one_error(capsys, "r4dyn")
    assert line.startswith(f"r4dyn: error: {bad}: ") and f"not an r4dyn checkpoint ({why[kind]})" in line


@pytest.mark.parametrize("field", ["pretrained_path", "init_from"])
@pytest.mark.parametrize("kind", ["random", "text", "not_a_dict"])
def test_8_corrupt_weight_files(synth_root, tmp_path, capsys, field, kind):
    """A bad ImageNet .pth (pretrained_path) or Monodepth2 folder (init_from) is one line naming the file."""
    folder = tmp_path / "md2"
    folder.mkdir()
    bad = folder / "encoder.pth"
    if kind == "random":
        bad.write_bytes(np.random.default_rng(0).bytes(4096))
    elif kind == "text":
        bad.write_text("not weights\n")
    else:
        torch.save([torch.zeros(1)], bad)
    for name in ("depth.pth", "pose_encoder.pth", "pose.pth"):
        shutil.copy(bad, folder / name)
    value = str(bad) if field == "pretrained_path" else f"monodepth2:{folder}"
    assert r4dyn_main(["train", "--data", f"nuscenes:{synth_root}", "--out", str(tmp_path / "r"), "--quiet",
                       "--max-steps", "1", "--set", "size_wh=[64,64]", "--set", f"{field}={value}"]) == 2
    assert "encoder.pth" in one_error(capsys, "r4dyn")
    assert not (tmp_path / "r" / "checkpoints").exists() or not any((tmp_path / "r" / "checkpoints").iterdir())


def test_9_corrupt_radar_pcd_in_a_nuscenes_root(synth_root, ckpt, tmp_path, capsys):
    root = Path(shutil.copytree(synth_root, tmp_path / "nusc"))
    for pcd in (root / "samples" / "RADAR_FRONT").glob("*.pcd"):
        pcd.write_bytes(b"# .PCD v0.7 garbage\n")
    for args in (["eval", str(ckpt), "--data", f"nuscenes:{root}", "--split", "all", "--out", str(tmp_path / "e")],
                 ["viz", str(ckpt), "--data", f"nuscenes:{root}", "--split", "all", "--out", str(tmp_path / "v")],
                 ["train", "--preset", "r4dyn-l", "--data", f"nuscenes:{root}", "--split", "all", "--out",
                  str(tmp_path / "t"), "--max-steps", "1", "--set", "size_wh=[64,64]", "--quiet"]):
        assert r4dyn_main(args) == 2
        assert "RADAR_FRONT" in one_error(capsys, "r4dyn")


def test_10_torn_log_line_and_architecture_change_on_resume(synth_root, tmp_path, capsys):
    run = tmp_path / "run"
    base = ["train", "--data", f"nuscenes:{synth_root}", "--out", str(run), "--quiet", "--split", "all"]
    assert r4dyn_main([*base, "--max-steps", "1", "--batch-size", "1", "--set", "size_wh=[64,64]"]) == 0
    log = run / "train_log.jsonl"
    log.write_text(log.read_text() + '{"step": 2, "lo')  # killed mid-write
    assert r4dyn_main([*base, "--max-steps", "2", "--resume", str(run)]) == 0
    assert [json.loads(x)["step"] for x in log.read_text().splitlines()] == [1, 2]
    capsys.readouterr()
    assert r4dyn_main([*base, "--max-steps", "3", "--resume", str(run), "--set", "radar_input=true"]) == 2
    assert "radar_input cannot change" in one_error(capsys, "r4dyn")


# --------------------------------------------------------------------------------- 11-12: bad values


@pytest.mark.parametrize("item, expect", [("size_wh=[1,", "not YAML"), ("size_wh=[64,32]", "between 64"),
                                          ("size_wh=5", "two numbers")])
def test_11_12_bad_set_values(synth_root, tmp_path, capsys, item, expect):
    assert r4dyn_main(["train", "--data", f"nuscenes:{synth_root}", "--out", str(tmp_path / "r"), "--set",
                       item]) == 2
    assert expect in one_error(capsys, "r4dyn")


@pytest.mark.parametrize("seconds", ["nan", "inf"])
def test_11_synth_seconds_not_finite(tmp_path, capsys, seconds):
    assert simradar_main(["synth", str(tmp_path / "s"), "--seconds", seconds]) == 2
    assert "--seconds" in one_error(capsys, "simradar synth") and not (tmp_path / "s").exists()


@pytest.mark.parametrize("tool", ["simradar", "r4dyn"])
def test_11_wrong_nuscenes_version_lists_the_versions_found(synth_root, ckpt, tmp_path, capsys, tool):
    if tool == "simradar":
        code = simradar_main(["nuscenes", str(synth_root), "--version", "v1.0-mini", "--out", str(tmp_path / "o")])
    else:
        code = r4dyn_main(["eval", str(ckpt), "--data", f"nuscenes:{synth_root}", "--version", "v1.0-mini",
                           "--out", str(tmp_path / "e")])
    assert code == 2
    line = one_error(capsys, tool)
    assert "'v1.0-mini'" in line and "found: v1.0-synth" in line
    assert not (tmp_path / "o").exists() and not (tmp_path / "e").exists()


@pytest.mark.parametrize("damage, expect", [("type", "JSON list"), ("truncate", "not a readable JSON")])
def test_11_12_broken_nuscenes_table_names_the_file(synth_root, tmp_path, capsys, damage, expect):
    root = Path(shutil.copytree(synth_root, tmp_path / "nusc"))
    table = root / "v1.0-synth" / "sample_data.json"
    text = table.read_text()
    table.write_text('{"not": "a list"}' if damage == "type" else text[: len(text) // 2])
    assert simradar_main(["nuscenes", str(root), "--version", "v1.0-synth", "--out", str(tmp_path / "o")]) == 2
    line = one_error(capsys, "simradar nuscenes")
    assert "sample_data.json" in line and expect in line


@pytest.fixture(scope="module")
def kitti_world(tmp_path_factory) -> Path:
    from simradar.synth.dataset import synthesize

    out = tmp_path_factory.mktemp("rel_world")
    synthesize(out, "kitti", 1, 1.0, 0, "tiny", ("clear",))
    return out / "kitti"


def test_11_transfer_on_a_drive_without_camera_images(tree, ckpt, tmp_path, capsys):
    """A LiDAR-only KITTI tree (velodyne, OXTS, calibration) is one line saying that images are needed."""
    from r4dyn.transfer.eval_kitti import main as transfer_main

    assert not list(tree.glob("**/image_02"))
    assert transfer_main(["--kitti-root", str(tree), "--checkpoints", str(ckpt), "--out", str(tmp_path / "t"),
                          "--figure", "0"]) == 2
    assert "image_02/data" in one_error(capsys, "eval_kitti")
    assert not (tmp_path / "t").exists() or not any((tmp_path / "t").rglob("*.json"))


@pytest.mark.parametrize("damage", ["missing", "unreadable", "tiny"])
def test_11_transfer_on_bad_images(kitti_world, ckpt, tmp_path, capsys, damage):
    import cv2

    from r4dyn.transfer.eval_kitti import main as transfer_main

    root = Path(shutil.copytree(kitti_world, tmp_path / "kitti"))
    img = next(root.glob("*/*_sync")) / "image_02" / "data" / "0000000001.png"
    if damage == "missing":
        img.unlink()
    elif damage == "unreadable":
        img.write_bytes(b"not an image")
    else:
        cv2.imwrite(str(img), np.zeros((1, 1, 3), np.uint8))
    base_ckpt = tmp_path / "base.ckpt"
    c = torch.load(ckpt, weights_only=False)
    c["config"] = {**c["config"], "radar_input": False, "preset": "baseline", "radar_supervision": False}
    from r4dyn.models import DepthNet

    c["depth_net"] = DepthNet().state_dict()
    torch.save(c, base_ckpt)
    assert transfer_main(["--kitti-root", str(root), "--checkpoints", str(base_ckpt), "--out", str(tmp_path / "t"),
                          "--figure", "0"]) == 2
    assert "0000000001.png" in one_error(capsys, "eval_kitti")


# ------------------------------------------------------------------- not atomic: temps, fsync, partial writes


def test_stale_temporaries_are_removed_at_start_and_fresh_ones_kept(tree, tmp_path):
    import os
    import time

    out = tmp_path / "out"
    assert simradar_main(["kitti", str(tree), "--out", str(out)]) == 0
    data = next(out.glob("**/radar_sim/data"))
    stale, fresh = data / ".0000000001.pcd.abc.tmp.pcd", data / ".0000000002.pcd.def.tmp.pcd"
    stale.write_bytes(b"half a file")
    fresh.write_bytes(b"a concurrent shard's write")
    old = time.time() - 3600
    os.utime(stale, (old, old))
    assert simradar_main(["kitti", str(tree), "--out", str(out)]) == 0
    assert not stale.exists() and fresh.exists()


def test_checkpoints_are_fsynced_and_killed_saves_leave_no_temp(tmp_path, monkeypatch):
    import os

    from r4dyn.train import checkpoint as C

    ckdir = tmp_path / "checkpoints"
    ckdir.mkdir()
    (ckdir / ".step_0000001.ckpt.999.tmp").write_bytes(b"killed save")
    synced = []
    real_fsync = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (synced.append(fd), real_fsync(fd)))
    C.save_checkpoint(tmp_path, {"step": 1, "w": torch.ones(2)})
    assert len(synced) >= 2  # the file, then its folder
    assert sorted(p.name for p in ckdir.iterdir()) == ["last.ckpt", "step_0000001.ckpt"]

    def killed(*_a, **_k):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", killed)
    with pytest.raises(KeyboardInterrupt):
        C.save_checkpoint(tmp_path, {"step": 2, "w": torch.zeros(2)})
    assert sorted(p.name for p in ckdir.iterdir()) == ["last.ckpt", "step_0000001.ckpt"]
    assert torch.equal(torch.load(ckdir / "last.ckpt")["w"], torch.ones(2))


def test_a_failed_config_write_keeps_the_old_file(tmp_path, monkeypatch):
    import os

    from simradar.io.atomic import atomic_write_text

    target = tmp_path / "config.yaml"
    target.write_text("old: 1\n")

    def disk_full(*_a, **_k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "replace", disk_full)
    with pytest.raises(OSError):
        atomic_write_text(target, "new: 2\n")
    assert target.read_text() == "old: 1\n" and [p.name for p in tmp_path.iterdir()] == ["config.yaml"]


def test_every_promise_in_the_readme_names_a_test_that_exists():
    import re

    repo = Path(__file__).resolve().parents[1]
    readme = "\n".join(p.read_text() for p in [repo / "README.md", *sorted((repo / "docs").glob("*.md"))])
    named = set(re.findall(r"`(test_[a-z0-9_]+\*?)`", readme))
    defined = set(re.findall(r"^def (test_[a-z0-9_]+)", "\n".join(
        p.read_text() for p in (repo / "tests").glob("test_*.py")), flags=re.M))
    assert len(named) >= 10
    for name in named:
        if name.endswith("*"):
            assert any(d.startswith(name[:-1]) for d in defined), f"README / docs name {name}, no such test"
        else:
            assert name in defined, f"README / docs name {name}, which no test defines"


def test_cuda_on_a_cpu_only_torch_names_the_build(synth_root, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    monkeypatch.setattr(torch.version, "cuda", None)
    assert r4dyn_main(["train", "--data", f"nuscenes:{synth_root}", "--out", str(tmp_path / "r"), "--quiet",
                       "--max-steps", "1", "--split", "all", "--device", "cuda"]) == 2
    assert "CPU-only build" in one_error(capsys, "r4dyn")


class _WritesAFile:
    """A pickle payload: unpickling it calls ``Path.write_text`` (what a crafted checkpoint could do)."""

    def __init__(self, target: Path) -> None:
        self.target = target

    def __reduce__(self):
        return (Path.write_text, (self.target, "pwned"))


def test_E_a_checkpoint_carrying_a_pickle_payload_is_refused_and_runs_nothing(ckpt, tmp_path, capsys):
    state = torch.load(ckpt, map_location="cpu", weights_only=True)  # ours load safely
    assert isinstance(state["rng"]["numpy"]["keys"], torch.Tensor)
    target = tmp_path / "written-on-load"
    bad = tmp_path / "bad.ckpt"
    torch.save({**state, "extra": _WritesAFile(target)}, bad)
    for argv in (["predict", str(bad), str(tmp_path / "none.png"), "--out", str(tmp_path / "p")],
                 ["export", str(bad), "--out", str(tmp_path / "w.pt")]):
        assert r4dyn_main(argv) == 2
        assert "refused: the checkpoint holds pickled objects" in one_error(capsys, "r4dyn")
        assert not target.exists()


def test_E_an_exported_weights_file_is_a_safe_load_for_whoever_downloads_it(ckpt, tmp_path):
    """`r4dyn export` is meant for sharing: its file holds tensors and plain values only, so torch's weights_only
    loader reads it (the loader every r4dyn command uses) and nothing in it can run on load."""
    from r4dyn.train.checkpoint import EXPORT_FORMAT

    out = tmp_path / "w.pt"
    assert r4dyn_main(["export", str(ckpt), "--out", str(out), "--with-pose"]) == 0
    doc = torch.load(out, map_location="cpu", weights_only=True)
    assert doc["format"] == EXPORT_FORMAT and set(doc) == {"format", "step", "config", "depth_net", "pose_net"}
    assert all(isinstance(v, torch.Tensor) for v in doc["depth_net"].values())


def test_E_an_old_checkpoint_loads_after_one_named_conversion(ckpt, tmp_path, capsys):
    """A checkpoint of the old layout (numpy / Python RNG state pickled) is refused with the command that converts
    it; `r4dyn upgrade-checkpoint OLD --out NEW` writes a new file (the old one untouched, an existing --out refused),
    and resuming from it restores the same RNG states."""
    import random

    from r4dyn.train.checkpoint import load_checkpoint, restore_rng_state

    state = torch.load(ckpt, map_location="cpu", weights_only=True)
    restore_rng_state(state["rng"])
    want = (np.random.random(), random.random(), torch.rand(1).item())  # noqa: NPY002
    restore_rng_state(state["rng"])
    old = tmp_path / "old.ckpt"
    torch.save({**state, "rng": {"torch": state["rng"]["torch"], "numpy": np.random.get_state(),  # noqa: NPY002
                                 "python": random.getstate()}}, old)
    assert r4dyn_main(["export", str(old), "--out", str(tmp_path / "w.pt")]) == 2
    assert f"r4dyn upgrade-checkpoint {old} --out NEW.ckpt" in one_error(capsys, "r4dyn")
    before = old.read_bytes()
    new = tmp_path / "new.ckpt"
    assert r4dyn_main(["upgrade-checkpoint", str(old), "--out", str(new)]) == 0
    assert "written in the safe layout" in capsys.readouterr().out
    assert old.read_bytes() == before  # the old file is not touched
    restore_rng_state(load_checkpoint(new)["rng"])
    assert (np.random.random(), random.random(), torch.rand(1).item()) == want  # noqa: NPY002
    assert r4dyn_main(["upgrade-checkpoint", str(old), "--out", str(new)]) == 2  # never over an existing file
    assert "exists: --out names a new file" in one_error(capsys, "r4dyn")
    assert r4dyn_main(["upgrade-checkpoint", str(new), "--out", str(tmp_path / "again.ckpt")]) == 0
    assert "already loads safely, nothing written" in capsys.readouterr().out
    assert not (tmp_path / "again.ckpt").exists()


# ------------------------------------------------------------------ A: no output over what the user has


def test_A_stats_never_writes_over_an_input_or_a_users_file(synth_root, tmp_path, capsys):
    """`simradar stats A.pcd DIR --json A.pcd` replaced the input PCD with JSON; --plot likewise. Now: an output that
    is an input, lies inside an input folder, or is an existing file stats did not write is refused before any
    work; its own earlier outputs (fingerprinted) are rewritten on a rerun."""
    from simradar.io.owned import written_by

    src = next((synth_root / "samples" / "RADAR_FRONT").glob("*.pcd"))
    a = Path(shutil.copy(src, tmp_path / "a.pcd"))
    folder = tmp_path / "d"
    folder.mkdir()
    shutil.copy(src, folder / "b.pcd")
    mine = tmp_path / "mine.png"
    mine.write_bytes(b"\x89PNG\r\n\x1a\nnot stats'")
    before = {p: p.read_bytes() for p in (a, folder / "b.pcd", mine)}
    for extra, needle in ((["--json", str(a)], "is an input of this command"),
                          (["--plot", str(a)], "is an input of this command"),
                          (["--plot", str(folder / "x.png")], "lies inside the input"),
                          (["--json", str(folder / "s.json")], "lies inside the input"),
                          (["--plot", str(mine)], "was not written by simradar stats")):
        assert simradar_main(["stats", str(a), str(folder), *extra]) == 2, extra
        assert needle in one_error(capsys, "simradar stats"), extra
    assert {p: p.read_bytes() for p in before} == before
    assert not (tmp_path / "radar_stats.png").exists()  # refused before the default plot was written either
    out = [str(a), str(folder), "--json", str(tmp_path / "s.json"), "--plot", str(tmp_path / "s.png")]
    for _ in range(2):  # the rerun rewrites its own outputs
        assert simradar_main(["stats", *out]) == 0
    assert written_by(tmp_path / "s.json") == written_by(tmp_path / "s.png") == "simradar stats"


def test_A_predict_never_writes_over_a_users_file_nor_reads_its_own_outputs(ckpt, synth_root, tmp_path, capsys):
    """`r4dyn predict CKPT DIR --out DIR` overwrote a user's frame_depth.png and a rerun predicted on its own
    outputs. Now --out may not be (or lie inside) an input folder, and a user's file of an output's name is
    refused before the first image is predicted; predict's own outputs (fingerprinted PNGs) are rewritten."""
    images = tmp_path / "images"
    images.mkdir()
    for jpg in sorted((synth_root / "samples" / "CAM_FRONT").glob("*.jpg"))[:2]:
        shutil.copy(jpg, images / jpg.name)
    first = sorted(images.iterdir())[0]
    assert r4dyn_main(["predict", str(ckpt), str(images), "--out", str(images)]) == 2
    assert "is an input of this command" in one_error(capsys, "r4dyn")
    assert r4dyn_main(["predict", str(ckpt), str(images), "--out", str(images / "depth")]) == 2
    assert "lies inside the input" in one_error(capsys, "r4dyn")
    out = tmp_path / "out"
    out.mkdir()
    users = out / f"{first.stem}_depth.png"
    users.write_bytes(b"the user's own depth map")
    assert r4dyn_main(["predict", str(ckpt), str(images), "--out", str(out)]) == 2
    assert "was not written by r4dyn predict" in one_error(capsys, "r4dyn")
    assert users.read_bytes() == b"the user's own depth map" and len(list(out.iterdir())) == 1
    users.unlink()
    (out / f"{first.stem}_depth.npy").write_bytes(b"the user's array")  # a .npy is predict's only beside its PNG
    assert r4dyn_main(["predict", str(ckpt), str(images), "--out", str(out)]) == 2
    assert "was not written by r4dyn predict" in one_error(capsys, "r4dyn")
    (out / f"{first.stem}_depth.npy").unlink()
    for _ in range(2):
        assert r4dyn_main(["predict", str(ckpt), str(images), "--out", str(out)]) == 0
    assert len(list(out.glob("*_depth.png"))) == 2 and len(list(images.iterdir())) == 2


def test_A_synth_kitti_does_not_replace_a_users_drive(tree, tmp_path, capsys):
    """`simradar synth ROOT --format kitti` into a ROOT whose kitti/ holds the user's own drive replaced its scans,
    OXTS, tracklets and calib and deleted its radar_sim/. Now a format folder synth has no record of is refused
    before anything is rendered; synth's own folder resumes."""
    root = tmp_path / "root"
    users = Path(shutil.copytree(tree, root / "kitti"))
    (next(users.glob("*/*_sync")) / "radar_sim").mkdir()
    before = {p: p.read_bytes() for p in users.rglob("*") if p.is_file()}
    dirs = sorted(p for p in users.rglob("*") if p.is_dir())
    args = ["synth", str(root), "--format", "kitti", "--scenes", "1", "--seconds", "1"]
    assert simradar_main(args) == 2
    assert "holds files simradar synth did not write" in one_error(capsys, "simradar synth")
    assert {p: p.read_bytes() for p in users.rglob("*") if p.is_file()} == before
    assert sorted(p for p in users.rglob("*") if p.is_dir()) == dirs and not (root / ".synth").exists()
    fresh = tmp_path / "fresh"
    for _ in range(2):  # its own folder: made, then resumed
        assert simradar_main(["synth", str(fresh), *args[2:]]) == 0


def test_A_demo_does_not_rewrite_another_demo_or_a_users_tree(tmp_path, capsys):
    """`simradar demo --out D --frames 3` after a 6-frame demo rewrote the drive, then failed. Now the demo records
    its options before its first file: other options, or a folder of files it did not write, are refused before
    any write; the same options resume."""
    out = tmp_path / "demo"
    assert simradar_main(["demo", "--out", str(out), "--frames", "2"]) == 0
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert simradar_main(["demo", "--out", str(out), "--frames", "3"]) == 2
    assert "holds a 2-frame demo (seed 0)" in one_error(capsys, "simradar demo")
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert simradar_main(["demo", "--out", str(out), "--frames", "2"]) == 0  # the same: resumes
    users = tmp_path / "users" / "kitti_raw"
    users.mkdir(parents=True)
    (users / "notes.txt").write_text("mine")
    assert simradar_main(["demo", "--out", str(users.parent), "--frames", "2"]) == 2
    assert "holds files simradar demo did not write" in one_error(capsys, "simradar demo")
    assert sorted(p.name for p in users.iterdir()) == ["notes.txt"]


@pytest.mark.parametrize("name", ["metrics.json", "metrics.md", "classes.png"])
def test_A_eval_does_not_write_over_a_users_file_in_its_out_folder(ckpt, synth_root, tmp_path, capsys, name):
    """The same promise for the commands writing fixed names into a folder (eval here; compare, viz and the transfer
    study check theirs the same way): a user's file of an output's name is refused before the evaluation, the
    command's own files are rewritten by a rerun."""
    from simradar.io.owned import written_by

    out = tmp_path / "e"
    out.mkdir()
    (out / name).write_bytes(b"the user's")
    args = ["eval", str(ckpt), "--data", f"nuscenes:{synth_root}", "--split", "all", "--max-samples", "1"]
    assert r4dyn_main([*args, "--out", str(out)]) == 2
    assert "was not written by r4dyn eval" in one_error(capsys, "r4dyn")
    assert (out / name).read_bytes() == b"the user's" and len(list(out.iterdir())) == 1
    for _ in range(2):
        assert r4dyn_main([*args, "--out", str(tmp_path / "mine")]) == 0
    assert {written_by(p) for p in (tmp_path / "mine").iterdir()} == {"r4dyn eval"}


# ------------------------------------------------------------------ C: tracebacks and unclear lines


def test_C_a_negative_seed_and_a_looping_preset_are_one_clear_line(synth_root, tree, ckpt, tmp_path, capsys):
    """`--set seed=-3` was a numpy ValueError traceback mid-run; a preset whose base is itself repeated its chain
    four times in the line. Now both are one line, before any data is read."""
    args = ["train", "--data", f"nuscenes:{synth_root}", "--out", str(tmp_path / "r"), "--max-steps", "1"]
    assert r4dyn_main([*args, "--set", "seed=-3"]) == 2
    assert one_error(capsys, "r4dyn").endswith("seed must be an integer >= 0, got -3")
    from r4dyn.transfer.eval_kitti import main as transfer_main  # `--seed -1` of the transfer study was a traceback too

    with pytest.raises(SystemExit) as exc:  # argparse's usage line, before any work
        transfer_main(["--kitti-root", str(tree), "--checkpoints", str(ckpt), "--seed", "-1", "--out",
                       str(tmp_path / "t")])
    assert exc.value.code == 2 and "seed must be a non-negative integer, got '-1'" in capsys.readouterr().err
    me = tmp_path / "me.yaml"
    me.write_text("base: me\n")
    assert r4dyn_main([*args, "--preset", str(me)]) == 2
    assert one_error(capsys, "r4dyn").endswith(f"preset {me}: its base chain loops ({me} -> {me})")
    assert not (tmp_path / "r").exists()


def test_C_the_study_command_exits_2_on_a_bad_path_and_checks_the_report_first(tmp_path):
    """run_study.py exited 1 on bad paths and made its work folder before finding --report unusable."""
    import subprocess
    import sys

    script = Path(__file__).resolve().parents[1] / "studies" / "synthetic" / "run_study.py"
    a_file = tmp_path / "a-file"
    a_file.write_text("x")
    for extra, needle in ((["--out", str(a_file)], "exists and is not a directory"),
                          (["--out", str(tmp_path / "w"), "--report", str(a_file / "r.md")], "report's folder")):
        res = subprocess.run([sys.executable, str(script), "--quick", *extra], capture_output=True, text=True)
        assert res.returncode == 2 and needle in res.stderr and "Traceback" not in res.stderr, res.stderr
    assert not (tmp_path / "w").exists()


def test_C_write_faults_name_the_file_asked_for_and_a_full_disk_under_torch_save_is_one_line(ckpt, synth_root,
                                                                                              tmp_path, capsys,
                                                                                              monkeypatch):
    """A read-only output folder named the internal temp file; a real ENOSPC said "No space left on device" without
    the file; torch.save on a full disk (export, checkpoints) was a RuntimeError traceback."""
    import os
    import tempfile

    import r4dyn.train.checkpoint as checkpoint

    pcd = next((synth_root / "samples" / "RADAR_FRONT").glob("*.pcd"))
    target = tmp_path / "s.json"

    def read_only(*args, **kwargs):
        raise PermissionError(errno.EACCES, "Permission denied", str(tmp_path / ".s.json.x1y2.tmp.json"))

    with monkeypatch.context() as m:
        m.setattr(tempfile, "mkstemp", read_only)
        assert simradar_main(["stats", str(pcd), str(pcd), "--no-plot", "--json", str(target)]) == 2
    line = one_error(capsys, "simradar stats")
    assert str(target) in line and ".tmp" not in line

    real_fsync = os.fsync

    def full(fd):  # the kernel reports a full disk at the flush, on the descriptor: no file name
        raise OSError(errno.ENOSPC, "No space left on device")

    with monkeypatch.context() as m:
        m.setattr(os, "fsync", full)
        assert simradar_main(["stats", str(pcd), str(pcd), "--no-plot", "--json", str(target)]) == 2
    line = one_error(capsys, "simradar stats")
    assert str(target) in line and "No space left" in line and not target.exists()
    assert os.fsync is real_fsync

    def torch_full(obj, f):
        raise RuntimeError("[enforce fail at inline_container.cc:603] . PytorchStreamWriter failed writing file "
                           "data/0: file write failed")

    monkeypatch.setattr(checkpoint.torch, "save", torch_full)
    out = tmp_path / "w.pt"
    assert r4dyn_main(["export", str(ckpt), "--out", str(out)]) == 2
    line = one_error(capsys, "r4dyn")
    assert f"cannot write {out}" in line and "is the disk full?" in line
    assert not out.exists() and not list(tmp_path.glob(".w.pt.*"))


def test_C_weights_of_another_network_are_one_line_naming_what_does_not_fit(ckpt, tmp_path, capsys):
    """A state_dict mismatch stopped at "Error(s) in loading state_dict for DepthNet:" (the first of torch's
    lines). Now the line counts the missing, unexpected and reshaped tensors and names the first of each."""
    from r4dyn.models import DepthNet

    c = torch.load(ckpt, weights_only=True)
    c["depth_net"] = DepthNet().state_dict()  # an RGB-only network under a radar-input config
    bad = tmp_path / "bad.ckpt"
    torch.save(c, bad)
    assert r4dyn_main(["predict", str(bad), str(tmp_path / "x.png"), "--out", str(tmp_path / "p")]) == 2
    line = one_error(capsys, "r4dyn")
    assert "the weights do not fit DepthNet:" in line and "missing (e.g. " in line and "Error(s)" not in line


def test_C_two_trainings_into_one_folder_at_once_the_second_is_one_line(synth_root, tmp_path, capsys):
    """Two `r4dyn train` into one --out at once: the second failed on a temp file. Now the folder is locked while a
    run writes it (an OS lock: it goes with the process, so a killed run leaves none), and the second stops with one
    line before touching anything; once the first ends, the same command continues the run."""
    import subprocess
    import sys

    run = tmp_path / "run"
    args = ["train", "--data", f"nuscenes:{synth_root}", "--out", str(run), "--quiet", "--split", "all",
            "--max-steps", "1", "--batch-size", "1", "--set", "data.size_wh=[64,64]"]
    holder = subprocess.Popen([sys.executable, "-c", (
        "import sys, time; from simradar.io.atomic import folder_lock\n"
        f"with folder_lock({str(run)!r}, 'a training run'):\n    print('locked', flush=True); time.sleep(60)")],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        assert r4dyn_main(args) == 2
        line = one_error(capsys, "r4dyn")
        assert f"{run} is being written by process {holder.pid}" in line
        assert sorted(p.name for p in run.iterdir()) == [".lock"]
    finally:
        holder.kill()
        holder.wait()
    assert r4dyn_main(args) == 0 and (run / "checkpoints" / "last.ckpt").exists()


# ------------------------------------------------------------------ B: silent wrong answers


def _pcd_with_layout(records, size_xyz: int = 4, dyn_prop_type: tuple[str, int] = ("I", 1), count: str = "1"):
    """A radar PCD whose header declares x/y/z as float of ``size_xyz`` bytes and dyn_prop as ``dyn_prop_type``,
    its data written in that layout (what another tool may write, and the devkit reads by its header)."""
    from simradar.io import pcd

    types = {("F", 4): "<f4", ("F", 8): "<f8", ("I", 1): "i1", ("I", 4): "<i4"}
    layout = []
    sizes, kinds = [], []
    for name, t in zip(pcd.FIELD_NAMES, pcd._TYPES, strict=True):
        kind, size = ("F", size_xyz) if name in "xyz" else (dyn_prop_type if name == "dyn_prop" else
                                                            ("F" if t == "<f4" else "I", np.dtype(t).itemsize))
        layout.append((name, types.get((kind, size), t)))
        sizes.append(str(size))
        kinds.append(kind)
    raw = np.zeros(len(records), np.dtype(layout))
    for name in pcd.FIELD_NAMES:
        raw[name] = records[name]
    n = len(records)
    header = (f"# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS {' '.join(pcd.FIELD_NAMES)}\n"
              f"SIZE {' '.join(sizes)}\nTYPE {' '.join(kinds)}\nCOUNT {' '.join([count] * 18)}\nWIDTH {n}\n"
              f"HEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n")
    return header.encode() + raw.tobytes() + b"\n"  # the trailing byte real files (and the devkit) have


def test_B_a_pcd_is_read_by_its_header_as_the_devkit_reads_it(tmp_path, capsys):
    """A valid PCD with float64 x/y/z was read with the fixed float32 layout (x up to 2e34); wrong SIZE / TYPE /
    COUNT lines were accepted. Now the file is read by its header, like the devkit; layouts that cannot be a radar
    sweep, and integer values that would wrap, are one line naming the file."""
    from nuscenes.utils.data_classes import RadarPointCloud

    from simradar.io import pcd

    rec = pcd.empty_records(4)
    rec["x"], rec["y"], rec["z"] = [10.25, 20.5, 30.75, 45.0], [-1.5, 0.0, 1.5, 3.0], [0.25, 0.5, 0.75, 1.0]
    rec["dyn_prop"], rec["rcs"], rec["invalid_state"] = [0, 1, 2, 3], [5.0, 7.5, -2.0, 11.0], 0
    f64 = tmp_path / "f64.pcd"
    f64.write_bytes(_pcd_with_layout(rec, size_xyz=8))
    got = pcd.read_radar_pcd(f64)
    np.testing.assert_array_equal(got["x"], rec["x"])
    RadarPointCloud.disable_filters()
    try:
        devkit = RadarPointCloud.from_file(str(f64)).points
    finally:
        RadarPointCloud.default_filters()
    np.testing.assert_allclose(devkit[0], got["x"])
    np.testing.assert_allclose(devkit[3], got["dyn_prop"])
    wide = tmp_path / "i4.pcd"
    wide.write_bytes(_pcd_with_layout(rec, dyn_prop_type=("I", 4)))
    assert pcd.read_radar_pcd(wide)["dyn_prop"].tolist() == [0, 1, 2, 3]
    rec["dyn_prop"][2] = 7
    big = _pcd_with_layout(rec, dyn_prop_type=("I", 4))
    big_raw = bytearray(big)
    off = big.index(b"DATA binary\n") + len(b"DATA binary\n")
    rowsize = (len(big) - off - 1) // 4
    dyn_at = off + 2 * rowsize + 12  # row 2, after x y z (float32)
    big_raw[dyn_at:dyn_at + 4] = (300).to_bytes(4, "little", signed=True)
    cases = {"count.pcd": (_pcd_with_layout(rec, count="2"), "COUNT must be 1 for every field"),
             "f2.pcd": (_pcd_with_layout(rec).replace(b"SIZE 4 4 4", b"SIZE 2 4 4"), "field x has TYPE F SIZE 2"),
             "short.pcd": (_pcd_with_layout(rec).replace(b"COUNT 1 1", b"COUNT 1", 1), "one entry per field"),
             "wrap.pcd": (bytes(big_raw), "field dyn_prop: value 300 is not an integer in [-128, 127]")}
    for name, (data, needle) in cases.items():
        (tmp_path / name).write_bytes(data)
        assert simradar_main(["stats", str(tmp_path / name), str(f64), "--no-plot"]) == 2, name
        line = one_error(capsys, "simradar stats")
        assert needle in line and name in line, (name, line)


def test_B_a_checkpoint_with_nan_weights_is_refused_by_predict_and_eval(ckpt, synth_root, tmp_path, capsys):
    """A checkpoint with NaN weights: predict wrote all-zero PNGs and eval reported "structure 100 %", exit 0."""
    c = torch.load(ckpt, weights_only=True)
    key = next(k for k, v in c["depth_net"].items() if v.is_floating_point())
    c["depth_net"][key] = torch.full_like(c["depth_net"][key], float("nan"))
    bad = tmp_path / "nan.ckpt"
    torch.save(c, bad)
    image = next((synth_root / "samples" / "CAM_FRONT").glob("*.jpg"))
    for argv in (["predict", str(bad), str(image), "--out", str(tmp_path / "p")],
                 ["eval", str(bad), "--data", f"nuscenes:{synth_root}", "--split", "all", "--max-samples", "1",
                  "--out", str(tmp_path / "e")]):
        assert r4dyn_main(argv) == 2
        line = one_error(capsys, "r4dyn")
        assert "weight tensors hold NaN or inf" in line and key in line
    assert not (tmp_path / "p").exists() or not list((tmp_path / "p").iterdir())


def test_B_absurd_values_and_ambiguous_order_lists_are_refused(synth_root, ckpt, tmp_path, capsys):
    """`--mount 1e9,0,0` gave clutter only; `simradar demo --frames 100000000` had no bound (9.5 GB in 500 s);
    `--pred-order` with a name twice misattributed maps. Each is now one line, before any work."""
    for argv, needle in ((["kitti", str(tmp_path), "--mount", "1e9,0,0"], "within 10 m"),
                         (["nuscenes", str(tmp_path), "--mount", "nan,0,0"], "--mount needs x,y,z"),
                         (["demo", "--out", str(tmp_path / "d"), "--frames", "100000000"], "--frames must be in")):
        with pytest.raises(SystemExit) if "--mount" in argv else contextlib.nullcontext():  # argparse: exit 2
            assert simradar_main(argv) == 2
        assert needle in capsys.readouterr().err, argv
    assert not (tmp_path / "d").exists()
    maps = tmp_path / "maps.npy"
    np.save(maps, np.ones((2, 90, 160), np.float32))
    order = tmp_path / "order.txt"
    order.write_text("frame_a\nframe_a\n")
    assert r4dyn_main(["eval", "--pred-dir", str(maps), "--pred-order", str(order), "--data",
                       f"nuscenes:{synth_root}", "--split", "all", "--out", str(tmp_path / "e")]) == 2
    assert "line 2 names frame_a again (first on line 1)" in one_error(capsys, "r4dyn")


def test_B_kitti_inputs_that_were_read_silently_wrong(tree, tmp_path, capsys):
    """A calib key given twice took the last value; a tracklet file that is a directory was ignored; a frame
    without its OXTS packet was computed with the ego at rest, without a word. Now the first three are one line
    naming the file; a drive with no OXTS at all is converted at rest with a warning saying so."""
    drive = next(_copy(tree, tmp_path / "a").glob("*/*_sync"))
    root = drive.parents[1]
    calib = drive.parent / "calib_velo_to_cam.txt"
    text = calib.read_text()
    calib.write_text(text + next(ln for ln in text.splitlines() if ln.startswith("T:")) + "\n")
    assert simradar_main(["kitti", str(root), "--out", str(tmp_path / "o1")]) == 2
    assert "calib key 'T' appears twice" in one_error(capsys, "simradar kitti")
    calib.write_text(text)
    tracklets = drive / "tracklet_labels.xml"
    saved = tracklets.read_bytes()
    tracklets.unlink()
    tracklets.mkdir()
    assert simradar_main(["kitti", str(root), "--out", str(tmp_path / "o2")]) == 2
    assert "tracklet_labels.xml is not a file" in one_error(capsys, "simradar kitti")
    tracklets.rmdir()
    tracklets.write_bytes(saved)
    missing = sorted((drive / "oxts" / "data").glob("*.txt"))[1]
    missing.unlink()
    assert simradar_main(["kitti", str(root), "--out", str(tmp_path / "o3")]) == 2
    assert f"no OXTS packet for scan {missing.stem}" in one_error(capsys, "simradar kitti")
    shutil.rmtree(drive / "oxts")
    assert simradar_main(["kitti", str(root), "--out", str(tmp_path / "o4")]) == 0
    assert "no OXTS packets in oxts/data/: the ego is taken at rest" in capsys.readouterr().err


@pytest.mark.parametrize("damage, needle", [
    ("duplicate", "appears twice (the devkit keeps one record)"),
    ("nan_pose", "translation and rotation must be 3 + 4 finite numbers"),
    ("zero_quaternion", "the rotation quaternion is zero"),
    ("dangling", "ego_pose_token deadbeef is not in ego_pose.json"),
    ("string_timestamp", "is not an integer (microseconds)"),
    ("no_filename", "no filename"),
])
def test_B_C_broken_nuscenes_tables_are_one_line_naming_table_and_record(synth_root, tmp_path, capsys, damage,
                                                                         needle):
    """A NaN ego pose gave PCDs with NaN velocities, a duplicated sample_data token dropped a sweep (41 reported, 39
    written); dangling tokens, a zero quaternion, a missing filename or a string timestamp were tracebacks or
    "devkit could not load the tables: 'deadbeef...'". Each is now one line naming the table file and the record,
    before anything is written."""
    root = tmp_path / "nuscenes"
    root.mkdir()
    for entry in synth_root.iterdir():  # the sensor files linked, the tables copied to be broken
        if entry.name == "v1.0-synth":
            shutil.copytree(entry, root / entry.name)
        else:
            (root / entry.name).symlink_to(entry)
    tables = root / "v1.0-synth"
    table = "ego_pose" if damage in ("nan_pose", "zero_quaternion") else "sample_data"
    records = json.loads((tables / f"{table}.json").read_text())
    r = records[3]
    if damage == "duplicate":
        records.append(dict(r))
    elif damage == "nan_pose":
        r["translation"][0] = float("nan")
    elif damage == "zero_quaternion":
        r["rotation"] = [0.0, 0.0, 0.0, 0.0]
    elif damage == "dangling":
        r["ego_pose_token"] = "deadbeef"
    elif damage == "string_timestamp":
        r["timestamp"] = str(r["timestamp"])
    else:
        del r["filename"]
    (tables / f"{table}.json").write_text(json.dumps(records))
    out = tmp_path / "out"
    assert simradar_main(["nuscenes", str(root), "--version", "v1.0-synth", "--out", str(out)]) == 2
    line = one_error(capsys, "simradar nuscenes")
    assert needle in line and f"{table}.json" in line, line
    assert not out.exists() or not any(out.rglob("*.pcd"))


def test_C_a_killed_synth_leaves_no_temp_file_after_the_rerun(tmp_path):
    """After kill -9, a synth run left a `.tmp.png` (an atomic write's temp file) that the rerun kept."""
    from simradar.synth.dataset import make_jobs

    out = tmp_path / "s"
    args = ["synth", str(out), "--format", "nuscenes", "--scenes", "1", "--seconds", "1", "--preset", "tiny",
            "--conditions", "clear"]
    assert simradar_main(args) == 0
    cam = out / "nuscenes" / "samples" / "CAM_FRONT"
    first = sorted(cam.iterdir())[0]
    temp = cam / f".{first.name}.k3x9q.tmp.png"  # what a kill -9 in the middle of atomic_write_bytes leaves
    temp.write_bytes(b"half a png")
    make_jobs(out, "nuscenes", 1, 1.0, 0, "tiny", ("clear",))[0].manifest.unlink()  # the scene was not finished
    assert simradar_main(args) == 0
    assert not temp.exists() and not list(out.rglob("*.tmp*"))


def test_C_a_resumed_run_ends_with_the_checkpoint_of_an_uninterrupted_one_rng_state_included(synth_root, tmp_path):
    """A resumed run's last.ckpt differed from an uninterrupted one's in the torch RNG state only: each DataLoader
    iterator drew its base seed from the global RNG, and a resume makes one more. Now the loader has its own
    generator, and weights, optimiser and every RNG state are equal."""
    from r4dyn.data import NuScenesDepth
    from r4dyn.train import TrainConfig, load_checkpoint, train

    cfg = TrainConfig().replace({"data.size_wh": (64, 64), "optim.batch_size": 1, "schedule.epochs": 1,
                                 "run.tensorboard": False, "data.augment": True})
    data = NuScenesDepth(synth_root, "v1.0-synth", split="all", spec=cfg.data)
    whole = train(cfg, data, tmp_path / "whole", max_steps=4, progress=False)
    train(cfg, data, tmp_path / "split", max_steps=2, progress=False)
    split = train(cfg, data, tmp_path / "split", max_steps=4, progress=False,
                  resume=tmp_path / "split" / "checkpoints" / "last.ckpt")
    a, b = load_checkpoint(whole["checkpoint"]), load_checkpoint(split["checkpoint"])
    assert torch.equal(a["rng"]["torch"], b["rng"]["torch"])
    assert torch.equal(a["rng"]["numpy"]["keys"], b["rng"]["numpy"]["keys"])
    for net in ("depth_net", "pose_net"):
        assert all(torch.equal(v, b[net][k]) for k, v in a[net].items())


def test_C_sigterm_with_two_workers_is_one_line_and_the_rerun_gives_the_same_bytes(tmp_path):
    """SIGTERM to `simradar kitti --workers 2` printed four BrokenPipeError tracebacks. Now the command ends with
    one line and exit 143, its workers finish the frame they write (no temp file), and the rerun's PCDs are the
    bytes of an uninterrupted run."""
    import hashlib
    import signal
    import subprocess
    import sys

    root = make_raw_tree(tmp_path / "k", n_frames=400)
    cmd = [sys.executable, "-m", "simradar", "kitti", str(root), "--workers", "2"]
    proc = subprocess.Popen([*cmd, "--out", str(tmp_path / "a")], stderr=subprocess.PIPE, text=True)
    first = proc.stderr.readline()  # the first progress line: the workers are converting
    proc.send_signal(signal.SIGTERM)
    err = first + proc.stderr.read()
    assert proc.wait(timeout=120) == 143, err
    assert "Traceback" not in err and "BrokenPipeError" not in err and "terminated (SIGTERM)" in err
    assert not list((tmp_path / "a").rglob(".*.tmp*"))
    assert subprocess.run([*cmd, "--out", str(tmp_path / "a")], capture_output=True).returncode == 0
    assert subprocess.run([*cmd, "--out", str(tmp_path / "b")], capture_output=True).returncode == 0

    def digest(out):
        return {p.relative_to(out): hashlib.sha1(p.read_bytes()).hexdigest() for p in sorted(out.rglob("*.pcd"))}

    assert digest(tmp_path / "a") == digest(tmp_path / "b") and len(digest(tmp_path / "a")) == 400


def _vector_features_of_this_cpu() -> list[str]:
    """numpy's dispatched (non-baseline) SIMD features this CPU has: the ones NPY_DISABLE_CPU_FEATURES can switch off,
    so the process computes as on a CPU without them (AVX-512, AVX2, FMA3, ...)."""
    from numpy.core import _multiarray_umath as umath

    return [f for f in umath.__cpu_dispatch__ if umath.__cpu_features__.get(f)]


def test_D_pinned_bytes_and_figures_hold_with_the_cpus_vector_paths_off(real_data, tmp_path):
    """The cross-machine promises, checked on this CPU as if it lacked its vector extensions: the KITTI and
    scene-0523 conversions keep their pinned hashes, the synthetic world's radar keeps its figures, with every numpy
    SIMD path this CPU dispatches switched off (an AMD EPYC without AVX-512 failed 2 of 678 on hashes recorded on an
    Intel Xeon) and OpenBLAS on its oldest x86-64 kernel (the scene-0523 hash failed there while its points went
    through sgemm). Embree's ray casting keeps its own ISA: open3d creates its Embree device without reading Embree's
    config files (a ``.embree4`` with ``verbose=2`` beside the interpreter or in $HOME printed nothing), so the
    synthetic world is held to figures, not bytes."""
    import os
    import subprocess
    import sys

    here = Path(__file__).parent
    # OpenBLAS's SSE3 kernel (no AVX, no FMA), whatever this CPU would pick: the simulator keeps its products off the
    # BLAS (geometry.affine_rows / matmul_portable), and this holds it to that.
    env = {**os.environ, "NPY_DISABLE_CPU_FEATURES": " ".join(_vector_features_of_this_cpu()),
           "OPENBLAS_CORETYPE": "Prescott", "R4DYN_REAL_DATA": str(real_data.resolve()), "PYTHONPATH": str(here)}
    tests = [f"{here / 'test_simulator_bytes.py'}::{name}" for name in (
        "test_kitti_conversion_bytes", "test_nuscenes_conversion_bytes",
        "test_synthetic_world_radar_is_the_same_bytes_on_a_machine_and_the_same_figures_on_every_cpu")]
    check = subprocess.run([sys.executable, "-c", "import numpy.core._multiarray_umath as u; "
                            "print(sorted(f for f, on in u.__cpu_features__.items() if on))"],
                           env=env, capture_output=True, text=True)
    assert check.returncode == 0, check.stderr
    assert not set(_vector_features_of_this_cpu()) & set(eval(check.stdout))  # the switch took effect
    blas = subprocess.run([sys.executable, "-c", "import numpy, threadpoolctl; print([i.get('architecture') for i in "
                           "threadpoolctl.threadpool_info() if i['internal_api'] == 'openblas'])"],
                          env=env, capture_output=True, text=True)  # threadpoolctl: a scikit-learn (devkit) dependency
    assert blas.returncode == 0 and eval(blas.stdout) == ["Prescott"], blas.stdout + blas.stderr
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:randomly", "-p", "no:cacheprovider",
                          "-p", "no:xdist", "--basetemp", str(tmp_path / "t"), *tests],
                         env=env, capture_output=True, text=True, cwd=tmp_path)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-2000:]
    assert "3 passed" in run.stdout


def test_D_the_cross_cpu_figures_catch_a_real_change_of_the_radar(synth_root):
    """The synthetic world's radar is pinned by figures with tolerances (no hash across CPUs); each tolerance still
    fails a change a radar-model edit makes: every point 0.1 m farther, 1 % of detections lost, RCS 0.1 dB up,
    1 % of static points reported moving, radial velocities 1 % larger."""
    from test_simulator_bytes import SYNTH_RADAR_FIGURES, figures_mismatch, synth_radar_figures

    from simradar.io.pcd import read_radar_pcd

    recs = np.concatenate([read_radar_pcd(p) for p in sorted(synth_root.glob("s*/RADAR_FRONT/*.pcd"))])
    assert not figures_mismatch(synth_radar_figures(synth_root, recs), SYNTH_RADAR_FIGURES)

    def changed(edit):
        r = recs.copy()
        edit(r)
        return [m.split(":")[0] for m in figures_mismatch(synth_radar_figures(synth_root, r), SYNTH_RADAR_FIGURES)]

    def farther(r):
        rng = np.hypot(r["x"], r["y"])
        r["x"] *= (rng + 0.1) / rng
        r["y"] *= (rng + 0.1) / rng

    static = np.flatnonzero(recs["dyn_prop"] != 0)
    assert changed(farther) == ["range_m"]
    lost = recs[np.arange(len(recs)) % 100 != 0]
    assert "points" in [m.split(":")[0] for m in
                        figures_mismatch(synth_radar_figures(synth_root, lost), SYNTH_RADAR_FIGURES)]
    assert changed(lambda r: r.__setitem__("rcs", r["rcs"] + 0.1)) == ["rcs_dbsm"]
    assert changed(lambda r: r["dyn_prop"].__setitem__(static[: len(recs) // 100], 0)) == ["moving"]
    assert changed(lambda r: r.__setitem__("vx_comp", r["vx_comp"] * 1.01)) == ["abs_vx_comp_mps"]


def test_E_onnx_export_gives_the_depth_of_predict_within_1e_4_and_is_refused_over_a_file(ckpt, tmp_path, capsys):
    """`r4dyn export --format onnx`: ONNX Runtime's depth equals the torch network's within 1e-4 m (r4dyn-li: image
    and radar image in); the reflection-padded convolutions are exported as explicit pads (as they were, the
    disparity was up to 0.04 off); an existing --out is not written over."""
    ort = pytest.importorskip("onnxruntime")
    from r4dyn.predict import load_depth_model, run_depth_net

    out = tmp_path / "li.onnx"
    assert r4dyn_main(["export", str(ckpt), "--format", "onnx", "--out", str(out)]) == 0
    net, cfg = load_depth_model(ckpt)
    w, h = cfg.data.size_wh
    g = torch.Generator().manual_seed(3)
    image, radar = torch.rand(2, 3, h, w, generator=g), torch.rand(2, 1, h, w, generator=g) * 40.0
    session = ort.InferenceSession(str(out))
    assert [i.name for i in session.get_inputs()] == ["image", "radar_image"]
    got = session.run(["depth"], {"image": image.numpy(), "radar_image": radar.numpy()})[0]
    want = run_depth_net(net, cfg, image, radar).numpy()
    assert got.shape == want.shape == (2, 1, h, w)  # a batch of two: the batch axis is dynamic
    assert np.abs(got - want).max() < 1e-4
    capsys.readouterr()
    assert r4dyn_main(["export", str(ckpt), "--format", "onnx", "--out", str(out)]) == 2
    assert "exists: it is not overwritten" in one_error(capsys, "r4dyn")
    from r4dyn.onnx_export import check_graph  # the export's own check refuses a graph that is off

    feeds = {"image": image.numpy(), "radar_image": radar.numpy()}
    assert check_graph(out.read_bytes(), feeds, want)
    with pytest.raises(RuntimeError, match="m off torch's"):
        check_graph(out.read_bytes(), feeds, want + 1e-3)
