"""Paper ablations (tables 2-4), detector boxes, LiDAR supervision, trainer infrastructure (TensorBoard, AMP, DDP)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from r4dyn import radar as R
from r4dyn.cli import main
from r4dyn.data import NuScenesDepth, sample
from r4dyn.data.nuscenes import LIDAR_DEPTH, RADAR_WEIGHT
from r4dyn.losses import disp_to_depth, lidar_l1_loss, radar_loss
from r4dyn.models import PoseNet
from r4dyn.train import PRESETS, TrainConfig, load_preset, train, train_step
from r4dyn.train.loop import check_dataset, epoch_batches, rank_batches
from simradar.io.pcd import RADAR_DTYPE

SIZE = (128, 64)


@pytest.fixture(scope="module")
def ds(synth_root):
    return NuScenesDepth(synth_root, "v1.0-synth", size_wh=SIZE, radar_supervision=True, radar_input=True)


def _items(ds, **fields):
    """The items of a dataset like ``ds`` built with some spec fields changed (same tables)."""
    other = NuScenesDepth(ds.dataroot, ds.version, ds.split, spec=ds.spec.replace(**fields), nusc=ds.nusc)
    return [other[i] for i in range(len(other))]


# ----------------------------------------------------------------------------------------------- presets


def _core(cfg: TrainConfig) -> dict:
    d = cfg.to_dict()
    d.pop("preset")
    d.pop("notes")
    return d


def test_ablation_presets_match_the_paper_tables():
    for name in PRESETS:
        cfg = load_preset(name)
        assert cfg.preset == name and TrainConfig.from_yaml(cfg.to_yaml()) == cfg
    base, rl, li = load_preset("baseline"), load_preset("r4dyn-l"), load_preset("r4dyn-li")
    assert _core(load_preset("l1")) == _core(base) == _core(load_preset("i1"))
    assert _core(load_preset("l6")) == _core(rl)
    assert _core(load_preset("i6")) == _core(li)
    assert [load_preset(f"l{i}").data.supervision_mode for i in range(2, 7)] == list(R.SUPERVISION_MODES)
    rows = [load_preset(f"l{i}").data for i in range(2, 8)]
    assert all(d.radar_supervision and not d.radar_input for d in rows)
    l7 = load_preset("l7")
    assert _core(l7.replace({"data.box_source": "annotations"})) == _core(rl)
    with pytest.raises(ValueError, match="boxes file"):
        l7.check_runnable()
    inputs = {f"i{i}": load_preset(f"i{i}") for i in range(2, 7)}
    assert [(c.data.input_sweeps, c.data.input_doppler, c.data.input_minpool, c.data.radar_supervision)
            for c in inputs.values()] == [(1, True, False, False), (1, True, False, True), (4, False, False, True),
                                          (4, True, False, True), (4, True, True, True)]
    assert all(c.data.radar_input for c in inputs.values())
    lid = load_preset("lidar-supervised")
    assert lid.data.lidar_supervision and lid.data.radar_input and not lid.data.radar_supervision
    assert not lid.loss.velocity
    # defaults are the full method, so the main presets are unchanged
    assert (rl.data.supervision_mode, rl.data.radar_percentage, rl.data.box_source) == ("gradient", 100.0,
                                                                                        "annotations")
    with pytest.raises(ValueError):
        TrainConfig().replace({"data.supervision_mode": "nope"})
    with pytest.raises(ValueError):
        TrainConfig().replace({"data.radar_percentage": 101})
    with pytest.raises(ValueError):
        TrainConfig().replace({"data.lidar_supervision": True, "data.radar_supervision": True})


# ----------------------------------------------------------------------------------------- radar switches


def _records(xyv: list[tuple[float, float, float]]) -> np.ndarray:
    rec = np.zeros(len(xyv), dtype=RADAR_DTYPE)
    for i, (x, y, vx) in enumerate(xyv):
        rec[i]["x"], rec[i]["y"], rec[i]["vx_comp"] = x, y, vx
        rec[i]["ambig_state"] = 3
    return rec


def test_accumulation_without_doppler_keeps_the_old_position():
    sweep = (_records([(20.0, 1.0, 4.0)]), np.eye(4), 0.5)  # measured 0.5 s before the reference, 4 m/s forward
    assert R.accumulate_sweeps([sweep]).points[0].tolist() == pytest.approx([22.0, 1.0, 0.0])
    assert R.accumulate_sweeps([sweep], doppler=False).points[0].tolist() == pytest.approx([20.0, 1.0, 0.0])
    T = np.eye(4)
    T[0, 3] = -3.0  # the ego pose change is still applied
    assert R.accumulate_sweeps([(sweep[0], T, 0.5)], doppler=False).points[0, 0] == pytest.approx(17.0)


def test_detection_keep_mask_is_seeded_nested_and_has_the_share():
    m25, m50 = (R.detection_keep_mask(20000, f, 7, "tok") for f in (0.25, 0.5))
    assert abs(m25.mean() - 0.25) < 0.01 and abs(m50.mean() - 0.5) < 0.01
    assert not (m25 & ~m50).any()  # the same uniform draw: 25 % is a subset of 50 %
    assert np.array_equal(m50, R.detection_keep_mask(20000, 0.5, 7, "tok"))
    assert not np.array_equal(m50, R.detection_keep_mask(20000, 0.5, 8, "tok"))
    assert not np.array_equal(m50, R.detection_keep_mask(20000, 0.5, 7, "other"))
    assert R.detection_keep_mask(5, 1.0, 0, "t").all() and not R.detection_keep_mask(5, 0.0, 0, "t").any()
    with pytest.raises(ValueError):
        R.detection_keep_mask(5, 1.5, 0, "t")


# camera frame = reference frame; f = 100 px, principal point (64, 32) in a 128x64 image
K_TOY = np.array([[100.0, 0.0, 64.0], [0.0, 100.0, 32.0], [0.0, 0.0, 1.0]])


def _acc(points_cam: list[tuple[float, float, float]]) -> R.AccumulatedRadar:
    p = np.asarray(points_cam, dtype=float)
    n = len(p)
    return R.AccumulatedRadar(p, np.zeros((n, 3)), np.zeros(n, np.int64), np.zeros(n, np.float32))


def test_raw_and_box_modes_supervise_single_pixels():
    # pixels (x/z*100 + 64, y/z*100 + 32), centres at integers: (74, 42) inside the box's lower centre, (10, 5)
    # background, (74, 42) again but 5 m farther (clutter: d >= d_min + 2 m)
    acc = _acc([(1.0, 1.0, 10.0), (-5.4, -2.7, 10.0), (1.5, 1.5, 15.0)])
    box = np.array([[59.5, 19.5, 89.5, 49.5]])  # columns 60..89, rows 20..49
    intensity = np.zeros((64, 128), np.float32)
    raw = R.prepare_supervision(acc, np.eye(4), K_TOY, box, intensity, mode="raw")
    assert raw.mask.sum() == 2  # all three points, two share a pixel: the nearest wins
    assert raw.radar_depth[42, 74] == pytest.approx(10.0) and raw.radar_depth[5, 10] == pytest.approx(10.0)
    assert raw.source_pixel[42, 74] == 42 * 128 + 74 and raw.source_pixel[5, 10] == 5 * 128 + 10
    assert R.prepare_supervision(acc, np.eye(4), K_TOY, np.zeros((0, 4)), intensity, mode="raw").mask.sum() == 2
    boxed = R.prepare_supervision(acc, np.eye(4), K_TOY, box, intensity, mode="box")
    assert np.argwhere(boxed.mask).tolist() == [[42, 74]] and boxed.radar_depth[42, 74] == pytest.approx(10.0)
    binary = R.prepare_supervision(acc, np.eye(4), K_TOY, box, intensity, mode="binary")
    bilateral = R.prepare_supervision(acc, np.eye(4), K_TOY, box, intensity, mode="bilateral")
    # no threshold: every pixel with w > 0 is supervised, the binary map is the w > gamma part of it
    assert binary.mask.sum() > 1 and bilateral.mask.sum() > binary.mask.sum()
    assert np.array_equal(binary.mask, bilateral.weight > R.expand.GAMMA)
    assert np.array_equal(bilateral.mask, bilateral.weight > 0)
    assert not bilateral.mask[:20].any() and not bilateral.mask[:, :60].any()  # clipped to the box
    with pytest.raises(ValueError, match="unknown supervision mode"):
        R.prepare_supervision(acc, np.eye(4), K_TOY, box, intensity, mode="nope")


def test_radar_input_without_minpool_keeps_points_behind_nearer_ones():
    # pixels (64, 32) at 10 m and (65, 32) at 30 m: one 8 px wide window holds both, 30 >= 10 + 2 m
    acc = _acc([(0.0, 0.0, 10.0), (0.3, 0.0, 30.0)])
    filt = R.radar_input_depth(acc, np.eye(4), K_TOY, (128, 64))
    raw = R.radar_input_depth(acc, np.eye(4), K_TOY, (128, 64), minpool=False)
    assert (filt > 0).sum() == 1 and filt[32, 64] == pytest.approx(10.0)
    assert (raw > 0).sum() == 2 and raw[32, 64] == pytest.approx(10.0) and raw[32, 65] == pytest.approx(30.0)


# ----------------------------------------------------------------------------------------------- losses


def test_weighted_radar_loss_and_lidar_loss_hand_values():
    pred = torch.tensor([1.0, 2.0, 3.0, 4.0]).reshape(1, 1, 2, 2)
    target = torch.tensor([2.0, 2.0, 5.0, 0.0]).reshape(1, 1, 2, 2)
    mask = torch.tensor([True, True, True, False]).reshape(1, 1, 2, 2)
    weight = torch.tensor([0.5, 1.0, 0.25, 1.0]).reshape(1, 1, 2, 2)
    assert float(radar_loss(pred, target, mask)) == pytest.approx((1 + 0 + 2) / 3)
    assert float(radar_loss(pred, target, mask, weight)) == pytest.approx((0.5 * 1 + 0 + 0.25 * 2) / 3)
    lidar = torch.tensor([0.0, 3.0, 1.5, 0.0]).reshape(1, 1, 2, 2)
    assert float(lidar_l1_loss(pred, lidar)) == pytest.approx((1.0 + 1.5) / 2)
    p = pred.clone().requires_grad_()
    lidar_l1_loss(p, torch.zeros_like(lidar)).backward()
    assert float(lidar_l1_loss(pred, torch.zeros_like(lidar))) == 0.0 and torch.all(p.grad == 0)


class _ConstDepth(torch.nn.Module):
    """Stand-in depth network: every decoder scale outputs the same constant disparity (plus a bias parameter)."""

    def __init__(self, disp: float, size_wh=(64, 32)) -> None:
        super().__init__()
        self.bias = torch.nn.Parameter(torch.zeros(()))
        self.disp, self.size = disp, size_wh

    def forward(self, image, radar=None):
        b, w, h = image.shape[0], *self.size
        return {("disp", s): torch.full((b, 1, h // 2**s, w // 2**s), self.disp) + self.bias for s in range(4)}


def _batch(w=64, h=32):
    g = torch.Generator().manual_seed(0)
    img = torch.rand(1, 3, h, w, generator=g)
    K = torch.tensor([[[50.0, 0, w / 2], [0, 50.0, h / 2], [0, 0, 1]]])
    t = torch.tensor([[0.0, 0.0, 1.0]])
    return {sample.IMAGE: img, sample.IMAGE_PREV: img.clone(), sample.IMAGE_NEXT: img.clone(),
            sample.IMAGE_AUG: img, sample.K: K, sample.TRANSLATION_PREV: t, sample.TRANSLATION_NEXT: t}


def test_lidar_supervised_step_is_the_hand_computed_l1():
    cfg = load_preset("lidar-supervised")
    net = _ConstDepth(0.5)
    depth = float(disp_to_depth(torch.tensor(0.5), cfg.model.min_depth, cfg.model.max_depth)[1])
    assert depth == pytest.approx(1.0 / (0.01 + 9.99 * 0.5))
    batch = _batch()
    gt = torch.zeros(1, 1, 32, 64)
    gt[0, 0, 3, 4], gt[0, 0, 20, 50] = 5.0, 0.1
    batch[LIDAR_DEPTH] = gt
    batch[sample.RADAR_IMAGE] = torch.zeros(1, 1, 32, 64)
    maps: dict = {}
    loss, comp = train_step(cfg, net, PoseNet(), batch, maps=maps)
    want = (abs(depth - 5.0) + abs(depth - 0.1)) / 2
    assert float(loss.detach()) == pytest.approx(want, rel=1e-5) and comp["lidar"] == pytest.approx(want, rel=1e-5)
    assert comp["photometric"] == 0.0 and set(maps) == {"depth", "lidar_depth"}
    loss.backward()
    assert net.bias.grad is not None and float(net.bias.grad) != 0.0


@pytest.mark.parametrize("mode", ["binary", "bilateral"])
def test_radar_target_without_gradient_preservation(mode):
    cfg = load_preset("r4dyn-l").replace(radar_supervision_mode=mode)
    net = _ConstDepth(0.5)
    depth = 1.0 / (0.01 + 9.99 * 0.5)
    batch = _batch()
    mask = torch.zeros(1, 32, 64, dtype=torch.bool)
    mask[0, 10, 10] = mask[0, 10, 11] = True
    dep = torch.zeros(1, 32, 64)
    dep[0, 10, 10], dep[0, 10, 11] = 3.0, 1.0
    src = torch.full((1, 32, 64), -1, dtype=torch.long)
    src[0, 10, 10] = src[0, 10, 11] = 5 * 64 + 5  # any pixel: the target ignores it outside 'gradient'
    batch.update({sample.RADAR_MASK: mask, sample.RADAR_DEPTH: dep, sample.RADAR_SOURCE_PIXEL: src})
    weight = torch.zeros(1, 32, 64)
    weight[0, 10, 10], weight[0, 10, 11] = 0.5, 0.25
    if mode == "bilateral":
        batch[RADAR_WEIGHT] = weight
        want = (0.5 * abs(depth - 3.0) + 0.25 * abs(depth - 1.0)) / 2
    else:
        want = (abs(depth - 3.0) + abs(depth - 1.0)) / 2
    _, comp = train_step(cfg, net, PoseNet(), batch, use_radar=True)
    assert comp["radar"] == pytest.approx(want, rel=1e-5)
    if mode == "bilateral":
        del batch[RADAR_WEIGHT]
        with pytest.raises(KeyError, match="radar_weight"):
            train_step(cfg, net, PoseNet(), batch, use_radar=True)


# ---------------------------------------------------------------------------------------------- dataset


def test_dataset_supervision_modes(ds):
    raw, box, bil, full = (_items(ds, supervision_mode=m) for m in ("raw", "box", "bilateral", "gradient"))
    w, h = SIZE
    raw_outside = 0
    for r, b, bl, f in zip(raw, box, bil, full, strict=True):
        assert RADAR_WEIGHT in bl and RADAR_WEIGHT not in f
        assert int(b[sample.RADAR_MASK].sum()) <= int(r[sample.RADAR_MASK].sum())
        # raw / box: each supervised pixel is its own radar pixel
        for it in (r, b):
            idx = torch.nonzero(it[sample.RADAR_MASK].reshape(-1)).reshape(-1)
            assert torch.equal(it[sample.RADAR_SOURCE_PIXEL].reshape(-1)[idx], idx)
        # box-filtered points all lie in a box, raw ones need not
        inside = torch.zeros(h, w, dtype=torch.bool)
        for (u0, v0, u1, v1), ok in zip(b[sample.BOXES].tolist(), b[sample.BOXES_VALID].tolist(), strict=True):
            if ok:
                inside[int(v0) : int(np.ceil(v1)), int(u0) : int(np.ceil(u1))] = True
        assert not (b[sample.RADAR_MASK] & ~inside).any()
        raw_outside += int((r[sample.RADAR_MASK] & ~inside).sum())
        # binary map = the w > gamma part of the un-thresholded bilateral map
        wgt = bl[RADAR_WEIGHT]
        assert torch.equal(bl[sample.RADAR_MASK], wgt > 0) and torch.equal(f[sample.RADAR_MASK], wgt > R.expand.GAMMA)
        assert float(wgt.max()) <= 1.0
    assert raw_outside > 0


def test_dataset_input_switches_and_radar_percentage(ds):
    def nonzero(items):
        return [int((it[sample.RADAR_IMAGE] > 0).sum()) for it in items]

    full = nonzero(_items(ds))
    raw4 = nonzero(_items(ds, input_minpool=False))
    one = nonzero(_items(ds, input_minpool=False, input_sweeps=1))
    assert all(a <= b for a, b in zip(full, raw4, strict=True)) and sum(full) < sum(raw4)
    assert all(a <= b for a, b in zip(one, raw4, strict=True)) and sum(one) < sum(raw4)
    none = _items(ds, radar_percentage=0.0)
    assert all(not it[sample.RADAR_IMAGE].any() and not it[sample.RADAR_MASK].any() for it in none)
    half = _items(ds, radar_percentage=50.0, input_minpool=False, supervision_mode="raw")
    all_raw = _items(ds, input_minpool=False, supervision_mode="raw")
    n_half = sum(int(it[sample.RADAR_MASK].sum()) for it in half)
    n_all = sum(int(it[sample.RADAR_MASK].sum()) for it in all_raw)
    assert 0.3 * n_all < n_half < 0.7 * n_all
    again = _items(ds, radar_percentage=50.0, input_minpool=False, supervision_mode="raw")
    assert all(torch.equal(a[sample.RADAR_MASK], b[sample.RADAR_MASK]) for a, b in zip(half, again, strict=True))
    # the config's data spec carries the switches, and a dataset built for other switches is refused
    cfg = load_preset("i4").replace(radar_percentage=25.0, seed=3, size_wh=SIZE)
    spec = cfg.data
    assert (spec.input_sweeps, spec.input_doppler, spec.input_minpool, spec.radar_percentage,
            spec.effective_radar_seed) == (4, False, False, 25.0, 3)
    with pytest.raises(ValueError, match="data.input_doppler, data.input_minpool, data.radar_percentage"):
        check_dataset(ds, cfg)
    check_dataset(NuScenesDepth(ds.dataroot, ds.version, spec=spec, nusc=ds.nusc), cfg)


def test_detector_boxes_file(ds, tmp_path):
    token = ds.items[0][0]
    sd = ds.nusc.get("sample_data", token)
    w0, h0 = ds._image(sd)[1]
    other = ds.nusc.get("sample_data", ds.items[1][0])["sample_token"]  # keyed by sample token
    data = {token: [[0.0, h0 / 2, w0 / 2, float(h0), "car", 0.9], [0, 0, 10, 10, "car", 0.1],
                    [0, 0, w0, h0, "traffic light", 1.0]],
            other: [[w0 / 4, h0 / 4, w0 / 2, h0 / 2, "person", 0.8]]}
    path = tmp_path / "boxes.json"
    path.write_text(json.dumps(data))
    det = NuScenesDepth(ds.dataroot, "v1.0-synth", size_wh=SIZE, nusc=ds.nusc, radar_supervision=True,
                        box_source="detector", boxes_file=path, boxes_min_score=0.5)
    it0, it1, it2 = det[0], det[1], det[2]
    w, h = SIZE
    assert int(it0[sample.BOXES_VALID].sum()) == 1
    # the file's pixel-edge coordinates, scaled, then -0.5 px into the toolkit's convention (centres at integers)
    assert it0[sample.BOXES][0].tolist() == pytest.approx([-0.5, h / 2 - 0.5, w / 2 - 0.5, h - 0.5])
    assert it1[sample.BOXES][0].tolist() == pytest.approx([w / 4 - 0.5, h / 4 - 0.5, w / 2 - 0.5, h / 2 - 0.5])
    assert int(it2[sample.BOXES_VALID].sum()) == 0 and not it2[sample.RADAR_MASK].any()
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({token: [[0, 0, 1, "car", 0.5]]}))
    with pytest.raises(ValueError, match="malformed box"):
        NuScenesDepth(ds.dataroot, "v1.0-synth", size_wh=SIZE, nusc=ds.nusc, radar_supervision=True,
                      box_source="detector", boxes_file=bad)
    with pytest.raises(FileNotFoundError):
        NuScenesDepth(ds.dataroot, "v1.0-synth", size_wh=SIZE, nusc=ds.nusc, box_source="detector",
                      boxes_file=tmp_path / "missing.json")
    cfg = load_preset("l7").replace({"data.boxes_file": str(path), "data.size_wh": SIZE})
    assert cfg.data.boxes_file == str(path)
    with_boxes = NuScenesDepth(ds.dataroot, "v1.0-synth", spec=cfg.data, nusc=ds.nusc)
    assert with_boxes.detector_boxes is not None
    check_dataset(with_boxes, cfg)


def test_lidar_depth_key_matches_ground_truth(ds):
    from r4dyn.eval.groundtruth import lidar_ground_truth

    lid = NuScenesDepth(ds.dataroot, "v1.0-synth", size_wh=SIZE, nusc=ds.nusc, lidar_supervision=True, augment=True)
    token = lid.items[0][0]
    gt = lidar_ground_truth(ds.nusc, token, SIZE)
    img = lid.lidar_depth(token)
    assert img.shape == (1, SIZE[1], SIZE[0]) and int((img > 0).sum()) == len(gt) > 0
    assert img[0, gt.uv[0, 1], gt.uv[0, 0]] == pytest.approx(gt.depth[0])
    flips = 0
    for i in range(len(lid)):
        item = lid[i]
        plain = torch.from_numpy(lid.lidar_depth(lid.items[i][0]))
        flipped = bool(torch.equal(item[LIDAR_DEPTH], plain.flip(-1)) and not torch.equal(plain, plain.flip(-1)))
        assert flipped or torch.equal(item[LIDAR_DEPTH], plain)
        flips += flipped
    assert 0 < flips < len(lid) or len(lid) < 3


# ---------------------------------------------------------------------------------------------- trainer


def test_rank_batches_shard_the_epoch():
    assert rank_batches(10, 2, 5, 3) == epoch_batches(10, 2, 5, 3)
    r0, r1 = (rank_batches(11, 2, 5, 3, world_size=2, rank=r) for r in (0, 1))
    assert len(r0) == len(r1) == 2 and all(len(b) == 2 for b in r0 + r1)
    flat0, flat1 = sum(r0, []), sum(r1, [])
    assert not set(flat0) & set(flat1)
    assert rank_batches(11, 2, 5, 4, 2, 0) != r0  # reshuffled per epoch


def test_tensorboard_images_amp_warning_and_lidar_run(synth_root, ds, tmp_path, capsys):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    cfg = load_preset("r4dyn-l").replace(size_wh=(64, 64), batch_size=1, radar_start_epoch=0, image_every=1,
                                         log_every=1, amp=True, augment=False)
    data = NuScenesDepth(synth_root, "v1.0-synth", spec=cfg.data, nusc=ds.nusc)
    out = train(cfg, data, tmp_path / "tb", max_steps=1, progress=False, device="cpu")
    assert out["step"] == 1 and out["device"] == "cpu" and out["world_size"] == 1
    assert "amp needs CUDA" in capsys.readouterr().err
    acc = EventAccumulator(str(tmp_path / "tb" / "tensorboard"), size_guidance={"images": 0, "scalars": 0})
    acc.Reload()
    tags = acc.Tags()
    assert {"loss/loss", "loss/photometric", "loss/radar", "lr", "samples_per_s"} <= set(tags["scalars"])
    assert {"depth", "automask", "radar_mask"} <= set(tags["images"])
    assert [e.step for e in acc.Scalars("loss/loss")] == [1]
    assert acc.Scalars("loss/radar")[-1].value == pytest.approx(out["components"]["radar"], rel=1e-6)
    log = [json.loads(line) for line in (tmp_path / "tb" / "train_log.jsonl").read_text().splitlines()]
    assert [e.value for e in acc.Scalars("loss/loss")] == pytest.approx([r["loss"] for r in log], rel=1e-6)

    lcfg = load_preset("lidar-supervised").replace(size_wh=(64, 64), batch_size=1, tensorboard=False)
    ldata = NuScenesDepth(synth_root, "v1.0-synth", spec=lcfg.data.replace(augment=True), nusc=ds.nusc)
    lout = train(lcfg, ldata, tmp_path / "lidar", max_steps=1, progress=False)
    assert lout["components"]["lidar"] > 0 and lout["components"]["photometric"] == 0.0
    assert lout["depth_net"].radar_input and not (tmp_path / "lidar" / "tensorboard").exists()


def test_cli_l7_without_boxes_file_exits_2(synth_root, tmp_path, capsys):
    args = ["train", "--preset", "l7", "--data", f"nuscenes:{synth_root}", "--out", str(tmp_path / "x"), "--quiet"]
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("r4dyn: error:") and "boxes file" in err[-1]
    assert main([*args, "--set", f"boxes_file={tmp_path / 'nope.json'}"]) == 2
    assert "boxes file not found" in capsys.readouterr().err
    if not torch.cuda.is_available():
        assert main(["train", "--data", f"nuscenes:{synth_root}", "--out", str(tmp_path / "y"), "--quiet",
                     "--device", "cuda"]) == 2
        assert "CUDA is not available" in capsys.readouterr().err
