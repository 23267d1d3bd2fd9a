"""The wiring of one run, shared by `r4dyn train` and the studies (r4dyn.train.session): known answers."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from r4dyn.train import load_preset
from r4dyn.train.session import run_config, run_validator, training_data
from simradar.errors import UserError

VERSION = "v1.0-synth"
OLD = Path(__file__).parent / "data" / "config-flat-527aef5.yaml"


def test_run_config_from_a_preset_notes_what_the_changes_did():
    cfg = run_config("r4dyn-l", None, {"lr": 1e-4, "loss.radar.weight": 0.02})
    assert cfg.optim.lr == 1e-4 and cfg.loss.radar.weight == 0.02 and cfg.preset == "r4dyn-l"
    assert cfg.notes["overrides"].startswith("optim.lr: 0.0002 -> 0.0001; loss.radar.weight: 0.2 -> 0.02")
    assert run_config().preset == "baseline" and "overrides" not in run_config().notes


def test_run_config_resuming_changes_only_how_long_and_how_it_logs():
    stored = yaml.safe_load(OLD.read_text())  # a checkpoint's config, as written before the tree
    cfg = run_config(None, stored, {"epochs": 12, "run.val_every": 5})
    assert (cfg.schedule.epochs, cfg.run.val_every, cfg.optim.batch_size) == (12, 5, 2)
    with pytest.raises(ValueError, match="optim.lr cannot change"):
        run_config(None, stored, {"optim.lr": 1.0})
    with pytest.raises(ValueError, match="does not match the checkpoint's preset r4dyn-l"):
        run_config("baseline", stored, {})


def test_training_data_is_the_config_s_and_refuses_what_cannot_train(synth_root, tmp_path):
    cfg = load_preset("r4dyn-li").replace({"data.size_wh": (64, 64)})
    ds = training_data("nuscenes", synth_root, VERSION, cfg, split="all")
    assert ds.spec == cfg.data and len(ds) > 0
    with pytest.raises(UserError, match="no training items"):
        training_data("nuscenes", synth_root, VERSION, cfg, split="test")  # one scene, in train
    with pytest.raises(UserError, match="KITTI has no radar or LiDAR supervision"):
        training_data("kitti", tmp_path, None, cfg)
    with pytest.raises(ValueError, match="needs a detector boxes file"):
        training_data("nuscenes", synth_root, VERSION, load_preset("l7"))


def test_run_validator_says_why_there_is_none(synth_root):
    cfg = load_preset("baseline").replace({"data.size_wh": (64, 64)})
    assert run_validator("nuscenes", synth_root, VERSION, cfg) == (None, "no validation")
    on = cfg.replace({"run.val_every": 10, "run.val_samples": 2})
    assert run_validator("kitti", synth_root, None, on)[0] is None
    val, what = run_validator("nuscenes", synth_root, VERSION, on, split="all")
    assert val is not None and len(val) == 2 and what == "validation every 10 steps on 2 all key frames"
