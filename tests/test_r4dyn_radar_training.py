"""Radar wired into NuScenesDepth and the trainer, on one tiny synthetic nuScenes scene."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from r4dyn.data import NuScenesDepth, sample
from r4dyn.losses import LossWeights, combine_losses
from r4dyn.train import load_checkpoint, load_preset, train
from r4dyn.train.loop import lr_factor

SIZE = (192, 96)
TRAIN_SIZE = (128, 64)


@pytest.fixture(scope="module")
def radar_ds(synth_root):
    return NuScenesDepth(synth_root, "v1.0-synth", size_wh=SIZE, radar_supervision=True, radar_input=True)


@pytest.fixture(scope="module")
def items(radar_ds):
    return [radar_ds[i] for i in range(len(radar_ds))]


def _log(run):
    return [json.loads(line) for line in (run / "train_log.jsonl").read_text().splitlines()]


def test_radar_keys_shapes_and_dtypes(radar_ds, items):
    expected = sample.radar_expected(SIZE)
    assert set(expected) == set(sample.RADAR_SUPERVISION_KEYS + sample.RADAR_INPUT_KEYS)
    for item in items:
        assert set(item) == set(sample.ALL_KEYS) | set(expected)
        for key, (shape, dtype) in expected.items():
            assert tuple(item[key].shape) == shape, key
            assert item[key].dtype == getattr(torch, dtype), key
    # radar keys only when asked for
    plain = NuScenesDepth(radar_ds.dataroot, "v1.0-synth", size_wh=SIZE, nusc=radar_ds.nusc)
    assert set(plain[0]) == set(sample.ALL_KEYS)
    only_input = NuScenesDepth(radar_ds.dataroot, "v1.0-synth", size_wh=SIZE, nusc=radar_ds.nusc, radar_input=True)
    assert set(only_input[0]) == set(sample.ALL_KEYS) | {sample.RADAR_IMAGE}


def test_radar_mask_nonempty_consistent_and_inside_boxes(radar_ds, items):
    w, h = SIZE
    assert any(int(it[sample.RADAR_MASK].sum()) > 0 for it in items)
    assert any(float(it[sample.RADAR_IMAGE].max()) > 0 for it in items)
    for it in items:
        m = it[sample.RADAR_MASK]
        src, dep = it[sample.RADAR_SOURCE_PIXEL], it[sample.RADAR_DEPTH]
        assert bool((src[m] >= 0).all()) and bool((src[m] < w * h).all()) and bool((src[~m] == -1).all())
        assert bool((dep[m] > 0).all()) and bool((dep[~m] == 0).all())
        assert float(it[sample.RADAR_IMAGE].min()) >= 0.0
        boxes = it[sample.BOXES][it[sample.BOXES_VALID]].numpy()
        assert not it[sample.BOXES][~it[sample.BOXES_VALID]].any()
        if not m.any():
            continue
        assert len(boxes) > 0
        # pixel centres at integers: the image spans [-0.5, W - 0.5], a box covers the pixels it overlaps
        assert (boxes[:, 0] >= -0.5).all() and (boxes[:, 2] <= w - 0.5).all() and (boxes[:, 1] >= -0.5).all()
        assert (boxes[:, 3] <= h - 0.5).all() and (boxes[:, 2] > boxes[:, 0]).all()
        rows, cols = np.nonzero(m.numpy())
        c0, r0 = np.floor(boxes[:, 0] + 0.5), np.floor(boxes[:, 1] + 0.5)
        c1, r1 = np.ceil(boxes[:, 2] + 0.5), np.ceil(boxes[:, 3] + 0.5)
        inside = ((cols[:, None] >= c0) & (cols[:, None] < c1) & (rows[:, None] >= r0) & (rows[:, None] < r1))
        assert inside.any(axis=1).all()
        # the source radar pixels lie inside a box too
        sr, sc = np.divmod(src[m].numpy(), w)
        assert ((sc[:, None] >= c0) & (sc[:, None] < c1) & (sr[:, None] >= r0) & (sr[:, None] < r1)).any(1).all()


def test_radar_reference_is_the_key_frame_radar_record(radar_ds):
    token = radar_ds.items[0][0]
    sd = radar_ds.nusc.get("sample_data", token)
    ref = radar_ds.radar_reference(token)
    assert ref == radar_ds.nusc.get("sample", sd["sample_token"])["data"]["RADAR_FRONT"]


def test_flip_mirrors_radar_maps_and_boxes(radar_ds, items):
    w = SIZE[0]
    aug = NuScenesDepth(radar_ds.dataroot, "v1.0-synth", size_wh=SIZE, augment=True, seed=3, nusc=radar_ds.nusc,
                        radar_supervision=True, radar_input=True)
    flipped = 0
    for epoch in range(4):
        aug.set_epoch(epoch)
        for i, ref in enumerate(items):
            it = aug[i]
            if not torch.equal(it[sample.IMAGE], ref[sample.IMAGE].flip(-1)):
                assert torch.equal(it[sample.RADAR_MASK], ref[sample.RADAR_MASK])
                continue
            flipped += 1
            assert torch.equal(it[sample.RADAR_MASK], ref[sample.RADAR_MASK].flip(-1))
            assert torch.equal(it[sample.RADAR_IMAGE], ref[sample.RADAR_IMAGE].flip(-1))
            assert torch.equal(it[sample.RADAR_DEPTH], ref[sample.RADAR_DEPTH].flip(-1))
            src_ref = ref[sample.RADAR_SOURCE_PIXEL].flip(-1)
            r, c = src_ref // w, src_ref % w
            assert torch.equal(it[sample.RADAR_SOURCE_PIXEL], torch.where(src_ref >= 0, r * w + (w - 1 - c), -1))
            v = ref[sample.BOXES_VALID]
            assert torch.equal(it[sample.BOXES_VALID], v)
            b, b_ref = it[sample.BOXES][v], ref[sample.BOXES][v]
            torch.testing.assert_close(b[:, [0, 2]], (w - 1) - b_ref[:, [2, 0]])  # u -> W - 1 - u
            torch.testing.assert_close(b[:, [1, 3]], b_ref[:, [1, 3]])
        if flipped:
            break
    assert flipped > 0


def test_lr_schedule_follows_the_paper():
    cfg = load_preset("r4dyn-l")
    lrs = [cfg.optim.lr * lr_factor(cfg, e) for e in range(40)]
    assert lrs[0] == pytest.approx(2e-4) and lrs[10] == pytest.approx(1e-4) and lrs[29] == pytest.approx(5e-5)
    assert lrs[30] == pytest.approx(1e-5) and lrs[37] == pytest.approx(1e-5) and lrs[38] == pytest.approx(5e-6)


def _cfg(preset, **kw):
    return load_preset(preset).replace(size_wh=TRAIN_SIZE, batch_size=2, radar_start_epoch=0, **kw)


def test_r4dyn_l_logs_radar_loss_and_resume_is_exact(synth_root, radar_ds, tmp_path):
    cfg = _cfg("r4dyn-l", checkpoint_every=2)
    ds = NuScenesDepth(synth_root, "v1.0-synth", spec=cfg.data.replace(augment=True), nusc=radar_ds.nusc)
    out = train(cfg, ds, tmp_path / "a", max_steps=4, progress=False)
    assert ds.spec.radar_supervision and not ds.spec.radar_input
    log = _log(tmp_path / "a")
    assert len(log) == 4
    assert all(r["radar"] > 0 and r["radar_weight"] == 0.2 and r["lr"] == pytest.approx(1e-5) for r in log)
    w = LossWeights(cfg.loss.smoothness_weight, cfg.loss.velocity_weight, 0.2)
    for r in log:
        assert r["loss"] == pytest.approx(
            combine_losses(r["photometric"], r["smoothness"], r["velocity"], r["radar"], w), rel=1e-5)
        without = combine_losses(r["photometric"], r["smoothness"], r["velocity"], 0.0, w)
        assert r["loss"] - without == pytest.approx(0.2 * r["radar"], rel=1e-4)
    ds_b = NuScenesDepth(synth_root, "v1.0-synth", spec=cfg.data.replace(augment=True), nusc=radar_ds.nusc)
    train(cfg, ds_b, tmp_path / "b", max_steps=2, progress=False)
    ds_c = NuScenesDepth(synth_root, "v1.0-synth", spec=cfg.data.replace(augment=True), nusc=radar_ds.nusc)
    train(None, ds_c, tmp_path / "b", max_steps=4, progress=False,
          resume=tmp_path / "b" / "checkpoints" / "step_0000002.ckpt")
    assert [r["loss"] for r in _log(tmp_path / "b")] == pytest.approx([r["loss"] for r in log], abs=1e-6)
    assert out["step"] == 4


def test_a_sitting_that_ends_mid_run_checkpoints_there_and_the_rerun_is_the_same_run(synth_root, radar_ds, tmp_path):
    """stop_after_s=0 stops after one step with a checkpoint at it (no periodic checkpoint would fall there); each
    rerun continues one step; the steps' losses are those of one uninterrupted run."""
    cfg = _cfg("r4dyn-l", checkpoint_every=10**6)

    def data():
        return NuScenesDepth(synth_root, "v1.0-synth", spec=cfg.data.replace(augment=True), nusc=radar_ds.nusc)

    whole = train(cfg, data(), tmp_path / "whole", max_steps=3, progress=False)
    assert not whole["stopped"]
    for step in (1, 2):
        part = train(cfg, data(), tmp_path / "sat", max_steps=3, progress=False, stop_after_s=0.0)
        assert part["stopped"] and part["step"] == step
        assert load_checkpoint(tmp_path / "sat" / "checkpoints" / "last.ckpt")["step"] == step
    last = train(cfg, data(), tmp_path / "sat", max_steps=3, progress=False, stop_after_s=0.0)
    assert not last["stopped"] and last["step"] == 3  # the last step ends the run, not the sitting
    assert [r["loss"] for r in _log(tmp_path / "sat")] == pytest.approx([r["loss"] for r in _log(tmp_path / "whole")],
                                                                     abs=1e-6)
    again = train(cfg, data(), tmp_path / "sat", max_steps=3, progress=False, stop_after_s=0.0)
    assert not again["stopped"] and again["step"] == 3 and again["losses"] == []


def test_radar_off_before_start_epoch(synth_root, radar_ds, tmp_path):
    cfg = _cfg("r4dyn-l").replace(radar_start_epoch=30)
    ds = NuScenesDepth(synth_root, "v1.0-synth", spec=cfg.data, nusc=radar_ds.nusc)
    train(cfg, ds, tmp_path / "off", max_steps=1, progress=False)
    (rec,) = _log(tmp_path / "off")
    assert rec["radar"] == 0.0 and rec["radar_weight"] == 0.0 and rec["lr"] == pytest.approx(2e-4)
    assert ds.spec.radar_supervision  # the keys are there from step 1; the loss waits for the start epoch


def test_r4dyn_li_feeds_the_radar_image(synth_root, radar_ds, tmp_path, monkeypatch):
    from r4dyn.models import DepthNet

    seen = []
    forward = DepthNet.forward

    def spy(self, image, radar=None):
        seen.append(radar.detach().clone())
        return forward(self, image, radar)

    monkeypatch.setattr(DepthNet, "forward", spy)
    cfg = _cfg("r4dyn-li")
    ds = NuScenesDepth(synth_root, "v1.0-synth", spec=cfg.data, nusc=radar_ds.nusc)
    out = train(cfg, ds, tmp_path / "li", max_steps=2, progress=False)
    assert out["depth_net"].radar_input and ds.spec.radar_input
    assert seen and all(r.shape == (2, 1, *cfg.data.size_wh[::-1]) for r in seen)
    assert any(float(r.max()) > 0 for r in seen)
    assert all(r["radar"] > 0 for r in _log(tmp_path / "li"))
