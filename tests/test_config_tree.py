"""The training config as a tree of sections: old flat configs keep loading, dotted and flat keys mean the same,
fork / resume rules are field metadata, presets are the files, and each loss term names the sample keys it reads."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from r4dyn.data import NuScenesDepth
from r4dyn.data import sample as S
from r4dyn.data.spec import DataSpec
from r4dyn.losses.terms import required_keys
from r4dyn.train import TrainConfig, load_preset
from r4dyn.train.config import FORK_FIELDS, LEGACY_KEYS, PRESET_DIR, PRESETS, RESUME_FIELDS
from r4dyn.train.loop import check_fork
from r4dyn.train.model import train_step

VERSION = "v1.0-synth"

DATA = Path(__file__).parent / "data"


def test_a_config_written_before_the_tree_loads_with_every_value():
    """tests/data/config-flat-527aef5.yaml was written by r4dyn at 527aef5 (flat keys); it must give the values it
    was written with, now at their dotted keys, and equal the same config built from the tree."""
    old = TrainConfig.load(DATA / "config-flat-527aef5.yaml")
    want = load_preset("r4dyn-l").replace({
        "data.size_wh": (128, 64), "optim.batch_size": 2, "schedule.epochs": 8, "schedule.lr_step_epochs": 2,
        "schedule.radar_start_epoch": 6, "schedule.radar_lr_step_epochs": 2, "loss.radar.weight": 0.02,
        "loss.radar.scales": "full", "data.use_sweeps": True, "data.target_stride": 4, "model.init_depth_m": 12.0,
        "model.init_forward_m": 0.81, "run.val_every": 50, "run.checkpoint_every": 10**9}, seed=3)
    assert old == want
    assert (old.seed, old.data.seed, old.loss.radar.weight, old.data.size_wh) == (3, 3, 0.02, (128, 64))
    assert TrainConfig.from_yaml(old.to_yaml()) == old  # written back as the tree
    assert "data" in old.to_dict() and "radar_loss_weight" not in old.to_dict()
    # every flat key of that file has a dotted home
    import yaml

    flat = yaml.safe_load((DATA / "config-flat-527aef5.yaml").read_text())
    assert set(flat) - {"preset", "seed", "notes"} <= set(LEGACY_KEYS)
    assert all(old.flat()[LEGACY_KEYS.get(k, k)] == (tuple(v) if isinstance(v, list) else v) or
               old.flat()[LEGACY_KEYS.get(k, k)] == v for k, v in flat.items())


def test_dotted_and_flat_keys_set_the_same_field():
    base = load_preset("baseline")
    a = base.replace({"loss.radar.weight": 0.05, "optim.lr": 1e-4, "data.size_wh": [64, 64]})
    b = base.replace(radar_loss_weight=0.05, lr=1e-4, size_wh=[64, 64])
    assert a == b and a.loss.radar.weight == 0.05 and a.data.size_wh == (64, 64)
    with pytest.raises(ValueError, match="unknown config keys: loss.radar.wieght"):
        base.replace({"loss.radar.wieght": 1})
    with pytest.raises(ValueError, match="unknown config keys: nope"):
        base.replace(nope=1)
    # the data section's seed is the run's
    assert base.replace(seed=7).data.seed == 7 and "seed" not in base.to_dict()["data"]


def test_fork_and_resume_rules_are_field_metadata():
    assert RESUME_FIELDS <= FORK_FIELDS
    assert {"loss.radar.weight", "loss.radar.normalisation", "optim.radar_lr", "data.radar_supervision",
            "data.supervision_mode", "schedule.epochs", "run.val_every", "notes"} <= FORK_FIELDS
    assert not {"optim.lr", "data.radar_input", "data.size_wh", "seed", "model.init_depth_m",
                "schedule.radar_start_epoch"} & FORK_FIELDS
    assert "schedule.epochs" in RESUME_FIELDS and "loss.radar.weight" not in RESUME_FIELDS
    parent = load_preset("baseline")
    check_fork(parent, load_preset("r4dyn-l").replace({"loss.radar.weight": 0.002}), 10, 10)
    with pytest.raises(ValueError, match="differ in model.min_depth"):
        check_fork(parent, load_preset("r4dyn-l").replace({"model.min_depth": 0.5}), 10, 10)


def test_the_presets_are_the_files():
    assert PRESETS == tuple(sorted(p.name[:-5] for p in PRESET_DIR.iterdir() if p.name.endswith(".yaml")))
    assert {"baseline", "r4dyn-l", "r4dyn-li", "monodepth2", "l7", "i6"} <= set(PRESETS)


R = (S.RADAR_SOURCE_PIXEL, S.RADAR_DEPTH, S.RADAR_MASK)
PHOTO = (S.IMAGE_AUG, S.IMAGE, S.IMAGE_PREV, S.IMAGE_NEXT, S.K)


@pytest.mark.parametrize(("preset", "use_radar", "keys"), [
    ("monodepth2", False, PHOTO),
    ("baseline", False, (*PHOTO, S.TRANSLATION_PREV, S.TRANSLATION_NEXT)),
    ("r4dyn-l", False, (*PHOTO, S.TRANSLATION_PREV, S.TRANSLATION_NEXT)),
    ("r4dyn-l", True, (*PHOTO, S.TRANSLATION_PREV, S.TRANSLATION_NEXT, *R)),
    ("l4", True, (*PHOTO, S.TRANSLATION_PREV, S.TRANSLATION_NEXT, *R, S.RADAR_WEIGHT)),
    ("r4dyn-li", True, (S.IMAGE_AUG, S.RADAR_IMAGE, *PHOTO[1:], S.TRANSLATION_PREV, S.TRANSLATION_NEXT, *R)),
    ("lidar-supervised", False, (S.IMAGE_AUG, S.RADAR_IMAGE, S.IMAGE, S.LIDAR_DEPTH)),
])
def test_each_term_names_the_keys_it_reads(preset, use_radar, keys):
    assert required_keys(load_preset(preset), use_radar) == keys


@pytest.mark.parametrize("preset", ["l4", "r4dyn-li", "lidar-supervised"])
def test_a_dataset_built_from_the_data_section_carries_every_key_the_terms_read(synth_root, preset):
    cfg = load_preset(preset).replace({"data.size_wh": (64, 64), "data.use_sweeps": False})
    item = NuScenesDepth(synth_root, VERSION, spec=cfg.data)[0]
    assert set(required_keys(cfg, True)) <= set(item)


def test_a_step_refuses_a_batch_without_a_key_its_terms_read():
    cfg = load_preset("l4").replace({"data.size_wh": (64, 64)})
    h, w = 64, 64
    batch = {S.IMAGE: torch.rand(1, 3, h, w), S.IMAGE_PREV: torch.rand(1, 3, h, w),
             S.IMAGE_NEXT: torch.rand(1, 3, h, w), S.IMAGE_AUG: torch.rand(1, 3, h, w),
             S.K: torch.tensor([[[32.0, 0, 31.5], [0, 32.0, 31.5], [0, 0, 1]]]),
             S.TRANSLATION_PREV: torch.zeros(1, 3), S.TRANSLATION_NEXT: torch.zeros(1, 3),
             S.RADAR_SOURCE_PIXEL: torch.full((1, h, w), -1), S.RADAR_DEPTH: torch.zeros(1, h, w),
             S.RADAR_MASK: torch.zeros(1, h, w, dtype=torch.bool)}
    from r4dyn.train.loop import build_models

    depth, pose = build_models(cfg)
    with pytest.raises(KeyError, match="radar_weight"):  # bilateral (L4) weights L_r by the association value
        train_step(cfg, depth, pose, batch, use_radar=True)
    loss, parts = train_step(cfg, depth, pose, {**batch, S.RADAR_WEIGHT: torch.zeros(1, h, w)}, use_radar=True)
    assert torch.isfinite(loss) and parts["radar"] == 0.0  # an empty mask supervises nothing


def test_a_dataset_spec_says_where_it_cannot_serve_a_run():
    li = load_preset("r4dyn-li").data
    assert li.mismatches(load_preset("baseline").data) == []  # more keys than the run reads: fine
    assert li.mismatches(load_preset("i4").data) == ["input_doppler", "input_minpool"]
    plain = DataSpec(size_wh=li.size_wh)
    assert plain.mismatches(li) == ["radar_input", "radar_supervision"]
    assert plain.replace(size_wh=(64, 64)).mismatches(DataSpec()) == ["size_wh"]
