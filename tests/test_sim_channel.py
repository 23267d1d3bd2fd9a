"""Simulated radar inside the nuScenes training path: `simradar nuscenes` writes a derived table set with
RADAR_FRONT_SIM as a sensor, the devkit loads it, and r4dyn trains on one radar channel and evaluates on another."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from r4dyn.cli import main as r4dyn_main
from simradar.cli.main import main as simradar_main

VERSION = "v1.0-synth"
SIM = "RADAR_FRONT_SIM"


def _hashes(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha1(p.read_bytes()).hexdigest() for p in sorted(folder.glob("*.json"))}


@pytest.fixture(scope="module")
def sim_root(synth_root, tmp_path_factory) -> Path:
    root = Path(shutil.copytree(synth_root, tmp_path_factory.mktemp("sim_channel") / "nuscenes"))
    before = _hashes(root / VERSION)
    assert simradar_main(["nuscenes", str(root), "--version", VERSION]) == 0
    assert _hashes(root / VERSION) == before  # the original tables are never touched
    return root


def test_derived_tables_load_with_the_devkit_and_chain_the_lidar_sweeps(sim_root):
    from nuscenes.nuscenes import NuScenes
    from nuscenes.utils.data_classes import RadarPointCloud

    nusc = NuScenes(f"{VERSION}-simradar", str(sim_root), verbose=False)
    lidar = sorted((sd for sd in nusc.sample_data if sd["channel"] == "LIDAR_TOP"), key=lambda sd: sd["timestamp"])
    sim = [sd for sd in nusc.sample_data if sd["channel"] == SIM]
    assert len(sim) == len(lidar) > 0
    assert sorted(sd["timestamp"] for sd in sim) == [sd["timestamp"] for sd in lidar]
    assert sum(sd["is_key_frame"] for sd in sim) == sum(sd["is_key_frame"] for sd in lidar) == len(nusc.sample)
    first = next(sd for sd in sim if not sd["prev"])
    chain, cur = [], first["token"]
    while cur:
        rec = nusc.get("sample_data", cur)
        chain.append(rec["timestamp"])
        assert (sim_root / rec["filename"]).is_file()
        cur = rec["next"]
    assert chain == [sd["timestamp"] for sd in lidar]  # one scene: one chain, in time order
    by_sample = {s["token"]: s for s in nusc.sample}
    for sd in sim:
        lid = next(x for x in lidar if x["timestamp"] == sd["timestamp"])
        assert sd["ego_pose_token"] == lid["ego_pose_token"] and sd["sample_token"] == lid["sample_token"]
        if sd["is_key_frame"]:
            assert by_sample[sd["sample_token"]]["data"][SIM] == sd["token"]
    radar_cs = nusc.get("calibrated_sensor", nusc.get("sample_data", nusc.sample[0]["data"]["RADAR_FRONT"])[
        "calibrated_sensor_token"])
    sim_cs = nusc.get("calibrated_sensor", first["calibrated_sensor_token"])
    assert sim_cs["translation"] == radar_cs["translation"] and sim_cs["rotation"] == radar_cs["rotation"]
    pc, times = RadarPointCloud.from_file_multisweep(nusc, nusc.sample[1], SIM, "LIDAR_TOP", nsweeps=3)
    assert pc.points.shape[0] == 18 and pc.points.shape[1] > 0 and times.shape[1] == pc.points.shape[1]
    assert json.loads((sim_root / f"{VERSION}-simradar" / f"{SIM}_tables.json").read_text())["sample_data_rows"] == \
        len(sim)


def test_rerun_writes_the_same_tables(sim_root):
    derived = sim_root / f"{VERSION}-simradar"
    before = _hashes(derived)
    assert simradar_main(["nuscenes", str(sim_root), "--version", VERSION]) == 0
    assert _hashes(derived) == before


def test_r4dyn_reads_the_chosen_radar_channel(sim_root):
    from r4dyn.data import NuScenesDepth
    from r4dyn.data import sample as S

    kw = dict(split="all", size_wh=(128, 64), day_clear_only=False, radar_input=True, radar_supervision=True)
    real = NuScenesDepth(sim_root, f"{VERSION}-simradar", **kw)
    sim = NuScenesDepth(sim_root, f"{VERSION}-simradar", radar_input_channel=SIM, radar_supervision_channel=SIM,
                        nusc=real.nusc, **kw)
    a, b = real[2], sim[2]
    assert a[S.SAMPLE_TOKEN] == b[S.SAMPLE_TOKEN]
    assert (b[S.RADAR_IMAGE] > 0).any() and not np.array_equal(a[S.RADAR_IMAGE].numpy(), b[S.RADAR_IMAGE].numpy())
    assert sim.radar_reference(b[S.SAMPLE_TOKEN], SIM) != real.radar_reference(a[S.SAMPLE_TOKEN])


def test_train_on_simulated_radar_and_evaluate_on_the_real_channel(sim_root, tmp_path, capsys):
    from r4dyn.eval.results import read_results
    from r4dyn.train import TrainConfig

    data = ["--data", f"nuscenes:{sim_root}", "--version", f"{VERSION}-simradar", "--split", "all"]
    run = tmp_path / "li"
    assert r4dyn_main(["train", "--preset", "r4dyn-li", *data, "--radar-channel", SIM, "--max-steps", "2",
                       "--batch-size", "1", "--set", "size_wh=[64,64]", "--set", "radar_start_epoch=0", "--quiet",
                       "--out", str(run)]) == 0
    cfg = TrainConfig.load(run / "config.yaml")
    assert cfg.data.radar_input_channel == cfg.data.radar_supervision_channel == SIM
    assert "radar_input_channel: RADAR_FRONT -> RADAR_FRONT_SIM" in cfg.notes["overrides"]
    log = [json.loads(x) for x in (run / "train_log.jsonl").read_text().splitlines()]
    assert all(r["radar"] > 0 for r in log)  # the simulated radar supervises
    for channel in ("RADAR_FRONT", SIM):
        out = tmp_path / f"eval_{channel}"
        assert r4dyn_main(["eval", str(run), *data, "--radar-channel", channel, "--out", str(out)]) == 0
    real, simulated = (read_results(tmp_path / f"eval_{c}" / "metrics.json") for c in ("RADAR_FRONT", SIM))
    assert real.counts == simulated.counts and real.value("all") != simulated.value("all")  # other input, same GT
    # predict one key frame from the dataset: the radar input is the training item's, per channel
    import torch

    from r4dyn.data import NuScenesDepth
    from r4dyn.data import sample as S
    from r4dyn.data.spec import eval_spec
    from r4dyn.predict import load_depth_model, run_depth_net

    net, cfg = load_depth_model(run)
    ds = NuScenesDepth(sim_root, f"{VERSION}-simradar", split="all", spec=eval_spec(cfg, "RADAR_FRONT"))
    item = ds[1]
    token = ds.nusc.get("sample_data", item[S.SAMPLE_TOKEN])["sample_token"]
    for channel in ("RADAR_FRONT", SIM):
        assert r4dyn_main(["predict", str(run), *data[:4], "--sample", token, "--radar-channel", channel,
                           "--resolution", "network", "--out", str(tmp_path / f"p_{channel}")]) == 0
    got = {c: np.load(next((tmp_path / f"p_{c}").glob("*_depth.npy"))) for c in ("RADAR_FRONT", SIM)}
    with torch.no_grad():
        want = run_depth_net(net, cfg, item[S.IMAGE][None], item[S.RADAR_IMAGE][None])[0, 0].numpy()
    np.testing.assert_allclose(got["RADAR_FRONT"], want, rtol=1e-6)
    assert not np.array_equal(got["RADAR_FRONT"], got[SIM])  # another radar input (2-step net: tiny effect)
    capsys.readouterr()
    assert r4dyn_main(["predict", str(run), *data[:4], "--sample", "nope", "--out", str(tmp_path / "q")]) == 2
    assert "neither a sample nor a sample_data token" in capsys.readouterr().err
    assert r4dyn_main(["train", "--preset", "r4dyn-l", "--data", f"nuscenes:{sim_root}", "--version", VERSION,
                       "--radar-channel", SIM, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert f"no radar channel {SIM} in {VERSION}" in err and f"--version {VERSION}-simradar" in err
    assert "Traceback" not in err


def test_the_real_scene_gets_a_simulated_channel(real_data, tmp_path, capsys):
    from nuscenes.nuscenes import NuScenes

    root = Path(shutil.copytree(real_data / "nuscenes-scene-0523", tmp_path / "scene"))
    assert simradar_main(["nuscenes", str(root), "--version", "v1.0-mini", "--out", str(tmp_path / "elsewhere")]) == 0
    assert "no derived table set: OUT is not the dataroot" in capsys.readouterr().err
    assert not (root / "v1.0-mini-simradar").exists()
    assert simradar_main(["nuscenes", str(root), "--version", "v1.0-mini"]) == 0
    nusc = NuScenes("v1.0-mini-simradar", str(root), verbose=False)
    sim = [sd for sd in nusc.sample_data if sd["channel"] == SIM]
    lidar = [sd for sd in nusc.sample_data if sd["channel"] == "LIDAR_TOP"]
    assert len(sim) == len(lidar) == len(nusc.sample)
    assert all(SIM in s["data"] for s in nusc.sample)
    # the same experiment as on the synthetic world: r4dyn-li trains on the simulated channel of the real scene and
    # is evaluated with the real RADAR_FRONT as its input (and with the simulated one: same GT, other input)
    from r4dyn.eval.results import read_results

    data = ["--data", f"nuscenes:{root}", "--version", "v1.0-mini-simradar", "--split", "all"]
    run = tmp_path / "li"
    assert r4dyn_main(["train", "--preset", "r4dyn-li", *data, "--radar-channel", SIM, "--max-steps", "2",
                       "--batch-size", "1", "--set", "size_wh=[64,64]", "--set", "radar_start_epoch=0", "--quiet",
                       "--out", str(run)]) == 0
    log = [json.loads(x) for x in (run / "train_log.jsonl").read_text().splitlines()]
    assert len(log) == 2 and all(r["radar"] > 0 for r in log)
    for channel in ("RADAR_FRONT", SIM):
        assert r4dyn_main(["eval", str(run), *data, "--radar-channel", channel, "--max-samples", "4",
                           "--out", str(tmp_path / f"eval_{channel}")]) == 0
    real, simulated = (read_results(tmp_path / f"eval_{c}" / "metrics.json") for c in ("RADAR_FRONT", SIM))
    assert real.counts == simulated.counts and real.value("all") != simulated.value("all")
