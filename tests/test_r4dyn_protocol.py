"""The training protocol of "R4Dyn learns": scale-aware initialisation, the paper's schedule in proportion, forks,
periodic validation and the ImageNet path (known answers)."""

from __future__ import annotations

import json
import math
import urllib.error
from pathlib import Path

import numpy as np
import pytest
import torch

from r4dyn.cli import main
from r4dyn.models import DepthNet, PoseNet, disp_to_depth, neighbour_poses
from r4dyn.models.init import depth_to_sigmoid, init_depth_bias, init_forward_translation
from r4dyn.train import TrainConfig, load_checkpoint, load_preset, train
from r4dyn.train.config import RadarLossConfig, paper_schedule
from r4dyn.train.loop import build_models, check_fork, lr_factor

VERSION = "v1.0-synth"


def test_depth_to_sigmoid_inverts_disp_to_depth():
    for d in (0.5, 10.0, 42.0, 99.0):
        s = depth_to_sigmoid(d)
        assert float(disp_to_depth(torch.tensor(s, dtype=torch.float64))[1]) == pytest.approx(d, rel=1e-12)
    with pytest.raises(ValueError):
        depth_to_sigmoid(100.0)


@pytest.mark.parametrize("depth_m", [5.0, 10.0, 30.0])
def test_init_depth_bias_gives_the_asked_depth(depth_m):
    torch.manual_seed(1)
    net = DepthNet().eval()
    image = torch.rand(2, 3, 64, 128)
    with torch.no_grad():
        before = disp_to_depth(net(image)[("disp", 0)])[1]
        init_depth_bias(net.decoder, depth_m)
        out = net(image)
    assert float(before.median()) < 1.0  # Monodepth2's start: a fraction of a metre
    for s in range(4):  # every scale starts near the asked depth; the heads' random weights add a little spread
        depth = disp_to_depth(out[("disp", s)])[1]
        assert float(depth.median()) == pytest.approx(depth_m, rel=0.15), s
    logit = math.log(depth_to_sigmoid(depth_m) / (1 - depth_to_sigmoid(depth_m)))
    assert all(float(c.bias.detach()) == pytest.approx(logit) for c in net.decoder.dispconv.values())


def test_init_forward_translation_gives_the_asked_motion():
    torch.manual_seed(2)
    pose = PoseNet().eval()
    init_forward_translation(pose.decoder, 0.8)
    frames = [torch.rand(2, 3, 64, 128) for _ in range(3)]
    with torch.no_grad():
        T_prev, T_next = neighbour_poses(pose, *frames)
    # the next camera is 0.8 m ahead: a target point is 0.8 m closer in it (z -0.8); the previous one 0.8 m behind
    np.testing.assert_allclose(T_next[:, :3, 3].numpy(), [[0, 0, -0.8]] * 2, atol=0.02)
    np.testing.assert_allclose(T_prev[:, :3, 3].numpy(), [[0, 0, 0.8]] * 2, atol=0.02)
    bias = pose.decoder.out.bias.detach()
    assert float(bias[5]) == pytest.approx(-80.0) and float(bias[:5].abs().max()) == 0


def test_config_fields_and_build_models():
    cfg = TrainConfig().replace({"model.init_depth_m": "10", "model.init_forward_m": 0.5, "data.size_wh": (128, 64)})
    assert cfg.model.init_depth_m == 10.0 and TrainConfig.from_yaml(cfg.to_yaml()) == cfg
    torch.manual_seed(0)
    depth, pose = build_models(cfg)
    assert float(depth.decoder.dispconv["0"].bias.detach()) == pytest.approx(math.log(depth_to_sigmoid(10.0) /
                                                                             (1 - depth_to_sigmoid(10.0))))
    assert float(pose.decoder.out.bias[5].detach()) == pytest.approx(-50.0)
    faithful = build_models(TrainConfig())[1]
    assert abs(float(faithful.decoder.out.bias[5].detach())) < 1.0  # default: Monodepth2's random heads
    for bad in ({"model.init_depth_m": 200.0}, {"model.init_forward_m": -1.0}, {"model.pretrained": "coco"},
                {"model.pretrained": "imagenet", "model.pretrained_path": "x.pth"}, {"run.val_every": -1}):
        with pytest.raises(ValueError):
            TrainConfig().replace(bad)
    assert load_preset("monodepth2").eval.median_scaling and not load_preset("baseline").eval.median_scaling
    # configs stored before the median_scaling field existed keep monodepth2's M* protocol
    old = TrainConfig.load(Path(__file__).parent / "data" / "config-flat-monodepth2-before-median-scaling.yaml")
    assert old.eval.median_scaling and old == load_preset("monodepth2")


def test_paper_schedule_in_proportion():
    assert paper_schedule(40) == {"schedule.epochs": 40, "schedule.lr_step_epochs": 10,
                                  "schedule.radar_start_epoch": 30, "schedule.radar_lr_step_epochs": 8}
    assert paper_schedule(8) == {"schedule.epochs": 8, "schedule.lr_step_epochs": 2, "schedule.radar_start_epoch": 6,
                                 "schedule.radar_lr_step_epochs": 2}
    with pytest.raises(ValueError):
        paper_schedule(6)
    base = load_preset("baseline").replace(paper_schedule(8))
    radar = load_preset("r4dyn-l").replace(paper_schedule(8))
    assert [lr_factor(base, e) for e in range(8)] == [1, 1, 0.5, 0.5, 0.25, 0.25, 0.125, 0.125]
    # radar from 75 %: the paper's 1e-5 (= 0.05 x 2e-4), halved after radar_lr_step_epochs
    assert [lr_factor(radar, e) for e in range(8)] == pytest.approx([1, 1, 0.5, 0.5, 0.25, 0.25, 0.05, 0.05])
    long = load_preset("r4dyn-l").replace(paper_schedule(16))
    assert [lr_factor(long, e) for e in range(12, 16)] == pytest.approx([0.05, 0.05, 0.05, 0.025])
    paper = load_preset("r4dyn-l")
    assert lr_factor(paper, 29) == 0.25 and lr_factor(paper, 30) == pytest.approx(0.05)  # 5e-5, then 1e-5
    assert lr_factor(paper, 38) == pytest.approx(0.025)


def _radar_cfg(**kw):
    return load_preset("r4dyn-l").replace(size_wh=(64, 64), batch_size=2, epochs=2, radar_start_epoch=1,
                                          tensorboard=False, augment=True, **kw)


def test_fork_continues_exactly_like_a_run_from_scratch(synth_root, tmp_path):
    """baseline until the radar start, then forked into r4dyn-l == r4dyn-l trained from step 0."""
    from r4dyn.data import NuScenesDepth

    def data():  # one spec for both runs: the radar keys are there from step 1 in each
        return NuScenesDepth(synth_root, VERSION, spec=_radar_cfg().data)

    whole = train(_radar_cfg(), data(), tmp_path / "whole", progress=False)
    spe = whole["steps_per_epoch"]
    assert whole["step"] == 2 * spe and spe >= 1
    parent_cfg = _radar_cfg(radar_supervision=False, preset="baseline")
    parent = train(parent_cfg, data(), tmp_path / "parent", max_steps=spe, progress=False)
    fork = train(_radar_cfg(), data(), tmp_path / "fork", progress=False, fork_from=parent["checkpoint"])
    assert fork["losses"] == whole["losses"][spe:]
    a, b = load_checkpoint(tmp_path / "whole"), load_checkpoint(tmp_path / "fork")
    for net in ("depth_net", "pose_net"):
        for k, v in a[net].items():
            assert torch.equal(v, b[net][k]), (net, k)
    assert b["config"] == a["config"]
    log = [json.loads(x) for x in (tmp_path / "fork" / "train_log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in log] == list(range(1, 2 * spe + 1))  # the parent's steps are carried over
    assert [r["radar_weight"] > 0 for r in log] == [False] * spe + [True] * spe
    with pytest.raises(ValueError, match="differ in optim.lr"):
        check_fork(parent_cfg, _radar_cfg(lr=1e-3), spe, spe)
    with pytest.raises(ValueError, match="radar supervision starts"):
        check_fork(parent_cfg, _radar_cfg(), 2 * spe, spe)
    # another radar channel: free for the supervision (it starts after the fork) and for an input no run has
    sim = {"radar_supervision_channel": "RADAR_FRONT_SIM", "radar_input_channel": "RADAR_FRONT_SIM"}
    check_fork(parent_cfg, _radar_cfg(**sim), spe, spe)
    with pytest.raises(ValueError, match="differ in data.radar_input, data.radar_input_channel"):
        check_fork(parent_cfg.replace(radar_input=True), _radar_cfg(**sim), spe, spe)


class _ConstantDepth(torch.nn.Module):
    """Depth net stand-in: the disparity that decodes to ``depth_m`` everywhere."""

    def __init__(self, depth_m: float) -> None:
        super().__init__()
        self.s = torch.nn.Parameter(torch.tensor(depth_to_sigmoid(depth_m)), requires_grad=False)

    def forward(self, image, radar=None):
        b, _, h, w = image.shape
        return {("disp", 0): self.s.expand(b, 1, h, w)}


class _ForwardPose(torch.nn.Module):
    def __init__(self, t_m: float) -> None:
        super().__init__()
        self.t = torch.nn.Parameter(torch.tensor([0.0, 0.0, -t_m]), requires_grad=False)

    def forward(self, a, b):
        return torch.zeros(a.shape[0], 1, 3), self.t.expand(a.shape[0], 1, 3)


def test_validator_known_answers(synth_root):
    from r4dyn.data import sample as S
    from r4dyn.train.validate import VAL_KEYS, Validator

    cfg = TrainConfig().replace({"data.size_wh": (128, 64), "run.val_samples": 3})
    val = Validator.from_nuscenes(synth_root, VERSION, cfg, split="all")
    assert val is not None and len(val) == 3
    out = val(_ConstantDepth(12.0), _ForwardPose(0.7))
    assert set(out) == set(VAL_KEYS)
    ratios, rels = [], []
    for gt in val.gts:  # by hand, on the native-resolution GT points (GT range (1e-3, 80))
        g = gt.depth[(gt.depth > 1e-3) & (gt.depth < 80)]
        ratios.append(12.0 / np.median(g))
        rels.append(np.mean(np.abs(12.0 - g) / g))
    assert out["median_ratio"] == pytest.approx(np.median(ratios), rel=1e-5)
    assert out["abs_rel"] == pytest.approx(np.mean(rels), rel=1e-5)
    assert out["top_farther_share"] == 0.0 and out["top_over_road_median"] == pytest.approx(1.0)
    ego = np.mean([float(torch.linalg.vector_norm(it[S.TRANSLATION_NEXT])) for it in val.items])
    assert out["t_pred_m"] == pytest.approx(0.7) and out["t_ego_m"] == pytest.approx(ego)
    assert out["t_ratio"] == pytest.approx(0.7 / ego)


def test_cli_train_validates_while_it_runs(synth_root, tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", "--preset", "baseline", "--data", f"nuscenes:{synth_root}", "--out", str(run),
                 "--max-steps", "2", "--batch-size", "2", "--set", "size_wh=[64,64]", "--set", "val_samples=2",
                 "--set", "init_depth_m=10", "--set", "init_forward_m=0.5", "--val-every", "1", "--val-split", "all",
                 "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "validation every 1 steps on 2 all key frames" in err and err.count("r4dyn: val step ") == 2
    recs = [json.loads(x) for x in (run / "val_log.jsonl").read_text().splitlines()]
    assert [r["step"] for r in recs] == [1, 2]
    assert 0.2 < recs[0]["median_ratio"] < 5.0  # scale-aware start: metres, not centimetres
    assert TrainConfig.load(run / "config.yaml").run.val_every == 1


def test_imagenet_download_failure_is_one_line(synth_root, tmp_path, monkeypatch, capsys):
    def offline(*args, **kwargs):
        raise urllib.error.URLError("[Errno -3] Temporary failure in name resolution")

    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path / "hub"))
    monkeypatch.setattr(torch.hub, "download_url_to_file", offline)
    assert main(["train", "--preset", "baseline", "--data", f"nuscenes:{synth_root}", "--out", str(tmp_path / "r"),
                 "--max-steps", "1", "--set", "pretrained=imagenet", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "ImageNet ResNet-18" in err[0] and "pretrained_path" in err[0]
    assert not (tmp_path / "r").exists()


def test_cached_items_equal_the_dataset_s_items(synth_root):
    from r4dyn.data import NuScenesDepth
    from r4dyn.data.cache import CachedItems

    kw = dict(size_wh=(64, 64), augment=True, radar_supervision=True, radar_input=True, use_sweeps=True)
    ref = NuScenesDepth(synth_root, VERSION, seed=3, **kw)
    base = NuScenesDepth(synth_root, VERSION, seed=0, nusc=ref.nusc, **kw)
    calls = []
    original = base.base_item
    base.base_item = lambda j: calls.append(j) or original(j)
    cache = CachedItems(base, indices=[1, 4, 7]).with_seed(3)
    for epoch in (0, 1, 2):
        ref.set_epoch(epoch)
        cache.set_epoch(epoch)
        for i, j in enumerate([1, 4, 7]):
            got, want = cache[i], ref[j]
            assert set(got) == set(want)
            for k, v in want.items():
                assert torch.equal(got[k], v) if torch.is_tensor(v) else got[k] == v, (epoch, j, k)
    assert sorted(calls) == [1, 4, 7]  # each base item read once, whatever the epochs and seeds
    assert len(cache) == 3 and "3 of them used" in cache.summary()


def test_true_warp_explains_every_band(synth_root):
    """Warping a neighbour with the true depth and pose leaves well below the unwarped error in every band, the
    near road included (the synthetic textures give the photometric loss something to learn from)."""
    from r4dyn.data import NuScenesDepth
    from r4dyn.eval.photometric_check import BANDS, band_warp_errors, true_warp_check
    from r4dyn.eval.structure import band_rows

    ds = NuScenesDepth(synth_root, VERSION, size_wh=(128, 64), use_sweeps=True)
    out = true_warp_check(ds, range(0, len(ds), 6))
    for band in BANDS:  # a wrong warp (pose, K or depth) leaves ratios near or above 1
        assert out["pixels"][band] > 500
        assert out["warped"][band] < 0.85 * out["unwarped"][band], (band, out)
    assert out["ratio"]["road"] < 0.6, out  # the near road, where aliasing textures would hide the signal
    # known answer: a wall at 10 m seen after a sideways move of 0.5 m with f = 40 px shifts by f t / Z = 2 px, so
    # the true warp reproduces the target (up to SSIM's 3x3 window at the edge of the valid region)
    torch.manual_seed(0)
    target = torch.rand(3, 32, 48)
    source = torch.zeros_like(target)
    source[:, :, 2:] = target[:, :, :-2]
    K = torch.tensor([[40.0, 0, 23.5], [0, 40.0, 15.5], [0, 0, 1]])
    T = torch.eye(4)
    T[0, 3] = 0.5
    res = band_warp_errors(target, [source], torch.full((32, 48), 10.0), [T], K)
    for band in BANDS:
        assert res.pixels[band] == len(range(*band_rows(32)[band].indices(32))) * 46  # 2 columns leave the image
        assert res.warped[band] < 0.05 * res.unwarped[band] and res.ratio(band) < 0.05


def test_radar_loss_readings_known_answers():
    from r4dyn.losses import radar_loss, total_loss

    pred = torch.full((1, 1, 4, 5), 10.0)
    target = torch.full((1, 1, 4, 5), 8.0)
    mask = torch.zeros(1, 1, 4, 5, dtype=torch.bool)
    mask[0, 0, 1, 1:3] = True  # 2 of 20 pixels, each 2 m off
    assert float(radar_loss(pred, target, mask)) == pytest.approx(2.0)
    assert float(radar_loss(pred, target, mask, normalisation="image")) == pytest.approx(2.0 * 2 / 20)
    with pytest.raises(ValueError):
        radar_loss(pred, target, mask, normalisation="bogus")
    # scales: the full-resolution one only, against the mean over every decoder scale
    img = torch.rand(1, 3, 32, 64)
    K = torch.tensor([[[40.0, 0, 31.5], [0, 40.0, 15.5], [0, 0, 1]]])
    eye = torch.eye(4)[None]
    disps = [torch.full((1, 1, 32 >> s, 64 >> s), 0.05 * (s + 1)) for s in range(4)]
    tgt = torch.full((1, 1, 32, 64), 5.0)
    m = torch.ones(1, 1, 32, 64, dtype=torch.bool)
    depths = [float(disp_to_depth(torch.tensor(0.05 * (s + 1)))[1]) for s in range(4)]
    _, every = total_loss(img, [img], [eye], disps, K, radar_depth=tgt, radar_mask=m, automask=False)
    _, full = total_loss(img, [img], [eye], disps, K, radar_depth=tgt, radar_mask=m, automask=False,
                         radar=RadarLossConfig(scales="full"))
    assert float(every["radar"]) == pytest.approx(np.mean([abs(d - 5.0) for d in depths]), rel=1e-5)
    assert float(full["radar"]) == pytest.approx(abs(depths[0] - 5.0), rel=1e-5)


def test_radar_reset_optimizer_starts_a_fresh_adam(synth_root, tmp_path):
    from r4dyn.data import NuScenesDepth

    cfg = _radar_cfg(radar_reset_optimizer=True)
    ds = NuScenesDepth(synth_root, VERSION, spec=cfg.data)
    out = train(cfg, ds, tmp_path / "r", progress=False)
    spe = out["steps_per_epoch"]
    state = load_checkpoint(tmp_path / "r")["optimizer"]["state"]
    assert {float(s["step"]) for s in state.values()} == {float(spe)}  # counted from the radar start, not step 0
    plain = load_checkpoint(train(_radar_cfg(), ds, tmp_path / "p", progress=False)["checkpoint"])
    assert {float(s["step"]) for s in plain["optimizer"]["state"].values()} == {float(2 * spe)}


def _assert_loads_as(folder: Path, src_depth, src_pose) -> None:
    """Networks built with ``model.init_from=monodepth2:folder`` compute what ``src_depth`` / ``src_pose`` do."""
    depth, pose = build_models(TrainConfig().replace({"data.size_wh": (64, 64),
                                                         "model.init_from": f"monodepth2:{folder}"}))
    image = torch.rand(1, 3, 64, 64)
    for net in (src_depth, depth, src_pose, pose):
        net.eval()
    with torch.no_grad():
        assert torch.equal(src_depth(image)[("disp", 0)], depth(image)[("disp", 0)])
        assert torch.equal(src_pose(image, image)[1], pose(image, image)[1])


def test_init_from_monodepth2_gives_the_same_networks(tmp_path):
    from r4dyn.models.monodepth2 import FILES, monodepth2_state_dicts

    torch.manual_seed(5)
    src_depth, src_pose = build_models(TrainConfig().replace({"data.size_wh": (64, 64)}))
    folder = tmp_path / "mono_640x192"
    folder.mkdir()
    for name, state in monodepth2_state_dicts(src_depth, src_pose).items():
        torch.save(state, folder / name)
    assert sorted(p.name for p in folder.iterdir()) == sorted(FILES)
    assert "decoder.0.conv.conv.weight" in torch.load(folder / "depth.pth") and "net.3.bias" in torch.load(
        folder / "pose.pth")
    torch.manual_seed(6)  # another random start: everything must come from the files
    _assert_loads_as(folder, src_depth, src_pose)
    (folder / "pose.pth").unlink()
    with pytest.raises(Exception, match="pose.pth"):
        build_models(TrainConfig().replace({"model.init_from": f"monodepth2:{folder}"}))
    with pytest.raises(ValueError, match="monodepth2:DIR"):
        TrainConfig().replace({"model.init_from": "mono"})


def _published_monodepth2_folder(folder: Path, depth: DepthNet, pose: PoseNet) -> Path:
    """A folder with the tensors of Monodepth2's published mono_640x192 layout: torchvision's fc in both encoders,
    the encoder's height / width / use_stereo entries, and the two-frame pose decoder (12 outputs in net.3; the
    first 6 are ours, the other 6 random)."""
    from r4dyn.models.monodepth2 import monodepth2_state_dicts

    folder.mkdir()
    files = monodepth2_state_dicts(depth, pose)
    for name in ("encoder.pth", "pose_encoder.pth"):
        files[name].update({"encoder.fc.weight": torch.randn(1000, 512), "encoder.fc.bias": torch.randn(1000)})
    files["encoder.pth"].update(height=192, width=640, use_stereo=False)
    w, b = files["pose.pth"]["net.3.weight"], files["pose.pth"]["net.3.bias"]
    files["pose.pth"]["net.3.weight"] = torch.cat([w, torch.randn_like(w)])
    files["pose.pth"]["net.3.bias"] = torch.cat([b, torch.randn_like(b)])
    for name, state in files.items():
        torch.save(state, folder / name)
    return folder


def test_a_published_monodepth2_folder_loads_for_training_predict_and_eval(synth_root, tmp_path, capsys):
    from r4dyn.train.checkpoint import monodepth2_checkpoint

    torch.manual_seed(7)
    src_depth, src_pose = DepthNet(), PoseNet()
    folder = _published_monodepth2_folder(tmp_path / "mono_640x192", src_depth, src_pose)
    assert torch.load(folder / "pose.pth")["net.3.weight"].shape == (12, 256, 1, 1)
    _assert_loads_as(folder, src_depth, src_pose)  # the pose: the first frame's transform of the 12 outputs
    ckpt = load_checkpoint(folder)  # predict / eval / viz / export read a folder through this
    cfg = TrainConfig.from_dict(ckpt["config"])
    assert cfg.data.size_wh == (640, 192) and cfg.eval.median_scaling and cfg.preset == "monodepth2"
    assert all(torch.equal(v, src_depth.state_dict()[k]) for k, v in ckpt["depth_net"].items())
    for name in ("pose.pth", "pose_encoder.pth"):  # how most released models ship: depth only
        (folder / name).unlink()
    assert "pose_net" not in monodepth2_checkpoint(folder)
    frame = next((synth_root / "samples" / "CAM_FRONT").glob("*.jpg"))
    assert main(["predict", str(folder), str(frame), "--out", str(tmp_path / "pred")]) == 0
    assert (tmp_path / "pred" / f"{frame.stem}_depth.npy").is_file()
    assert main(["eval", str(folder), "--data", f"nuscenes:{synth_root}", "--split", "all", "--out",
                 str(tmp_path / "ev")]) == 0
    assert (tmp_path / "ev" / "metrics.json").is_file()
    assert main(["export", str(folder), "--out", str(tmp_path / "w.pt")]) == 0
    capsys.readouterr()
    bad = torch.load(folder / "depth.pth")
    bad["decoder.10.conv.weight"] = torch.zeros(1, 8, 3, 3)  # one tensor of another shape (16 input channels)
    torch.save(bad, folder / "depth.pth")
    assert main(["predict", str(folder), str(frame), "--out", str(tmp_path / "pred2")]) == 2
    err = capsys.readouterr().err
    assert "dispconv.0.weight [1, 8, 3, 3] vs [1, 16, 3, 3]" in err and "depth.pth" in err
    assert len(err.strip().splitlines()) == 1


def test_checkpoints_keep_last_link_and_export(synth_root, tmp_path, capsys):
    import os

    run = tmp_path / "run"
    assert main(["train", "--preset", "r4dyn-li", "--data", f"nuscenes:{synth_root}", "--out", str(run),
                 "--max-steps", "5", "--batch-size", "1", "--set", "size_wh=[64,64]", "--set", "checkpoint_every=1",
                 "--set", "keep_last=2", "--quiet", "--split", "all"]) == 0
    ckpts = run / "checkpoints"
    assert sorted(p.name for p in ckpts.glob("step_*.ckpt")) == ["step_0000004.ckpt", "step_0000005.ckpt"]
    assert os.path.islink(ckpts / "last.ckpt") and os.readlink(ckpts / "last.ckpt") == "step_0000005.ckpt"
    out = tmp_path / "li.weights.pt"
    assert main(["export", str(run), "--out", str(out)]) == 0
    assert out.stat().st_size < 0.6 * (ckpts / "step_0000005.ckpt").stat().st_size
    image = next((synth_root / "samples" / "CAM_FRONT").glob("*.jpg"))
    assert main(["predict", str(run), str(image), "--out", str(tmp_path / "a")]) == 0
    assert main(["predict", str(out), str(image), "--out", str(tmp_path / "b")]) == 0
    name = f"{image.stem}_depth.npy"
    assert np.array_equal(np.load(tmp_path / "a" / name), np.load(tmp_path / "b" / name))
    capsys.readouterr()
    assert main(["train", "--data", f"nuscenes:{synth_root}", "--resume", str(out), "--out", str(run)]) == 2
    assert "exported weights" in capsys.readouterr().err
