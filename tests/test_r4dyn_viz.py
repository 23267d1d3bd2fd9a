"""`r4dyn viz`: panel makers against hand-computed answers, the automask on frames with known motion, the PNG
grid written by the CLI (panels match the dataset item) and the CLI error cases."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from r4dyn.cli import main
from r4dyn.viz import (
    ERROR_MAX,
    GREEN,
    LEGEND_BAR_ROW,
    LEGEND_ROWS,
    RADAR_MAX_DEPTH_M,
    RED,
    abs_rel_map,
    automask_map,
    error_panel,
    grid,
    image_panel,
    inverse_depth_range_m,
    jet_colors,
    legend_band,
    mask_panel,
    na_panel,
    panel_scale,
    pose_net_from_checkpoint,
    predict_poses,
    radar_overlay_panel,
    radar_points,
)

SIZE = (128, 64)
VERSION = "v1.0-synth"
LABEL_ROWS = 14  # labels are drawn inside the top rows of each panel; panel comparisons skip them
SCALE = 3  # panel_scale(SIZE): 128 px panels upscaled to >= 384 px


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """Tiny synthetic nuScenes (2 evaluable key frames), an r4dyn-li checkpoint and the dataset items.

    The checkpoint holds untrained networks in the layout of ``r4dyn.train`` (``config``, ``depth_net``,
    ``pose_net``): a 1-step ``r4dyn train`` would cost ~5 s more and its weights are just as arbitrary here.
    """
    from nuscenes.nuscenes import NuScenes

    from r4dyn.data import NuScenesDepth
    from r4dyn.train import load_preset
    from r4dyn.train.checkpoint import save_checkpoint
    from r4dyn.train.loop import build_models
    from simradar.synth.dataset import synthesize

    out = tmp_path_factory.mktemp("r4dyn_viz")
    synthesize(out, "nuscenes", 1, 1.5, 0, "tiny", ("clear",))
    root = out / "nuscenes"
    run = out / "run"
    cfg = load_preset("r4dyn-li").replace(size_wh=SIZE, radar_start_epoch=0)
    torch.manual_seed(0)
    depth_net, pose_net = build_models(cfg)
    save_checkpoint(run, {"step": 0, "depth_net": depth_net.state_dict(), "pose_net": pose_net.state_dict(),
                          "config": cfg.to_dict()})
    nusc = NuScenes(version=VERSION, dataroot=str(root), verbose=False)
    ds = NuScenesDepth(root, VERSION, split="all", size_wh=SIZE, day_clear_only=False, augment=False,
                       radar_supervision=True, radar_input=True, nusc=nusc)
    return root, run, nusc, [ds[i] for i in range(len(ds))]


def test_error_panel_known_answers():
    depth = np.full((8, 12), 5.0)
    uv = np.array([[2, 1], [8, 5], [10, 2]])  # (column, row)
    gt = np.array([10.0, 20.0, 50.0])
    depth[1, 2], depth[5, 8], depth[2, 10] = 20.0, 25.0, 200.0  # 2 x GT, 1.25 x GT, clipped at 80 m
    err = abs_rel_map(depth, uv, gt)
    assert err[1, 2] == pytest.approx(1.0) and err[5, 8] == pytest.approx(0.25)
    assert err[2, 10] == pytest.approx(0.6)  # (80 - 50) / 50: the eval's clipping
    assert np.isnan(err).sum() == 8 * 12 - 3
    lut = jet_colors(np.linspace(0.0, 1.0, 256))
    top, mid = lut[255], lut[128]  # 0.25 / 0.5 -> index round(127.5) = 128
    assert tuple(top) == (0, 0, 128)  # JET's top colour (dark red, BGR)

    sharp = error_panel(err, dilate_px=0)
    assert sharp.dtype == np.uint8 and sharp.shape == (8, 12, 3)
    assert (sharp[1, 2] == top).all() and (sharp[5, 8] == mid).all() and (sharp[2, 10] == top).all()
    others = np.ones((8, 12), dtype=bool)
    others[[1, 5, 2], [2, 8, 10]] = False
    assert (sharp[others] == 0).all()  # black where no GT

    wide = error_panel(err, dilate_px=1)
    expect = np.zeros((8, 12, 3), dtype=np.uint8)
    expect[0:3, 1:4] = top
    expect[4:7, 7:10] = mid
    expect[1:4, 9:12] = top
    np.testing.assert_array_equal(wide, expect)
    # with median scaling a uniformly doubled prediction has zero error: JET's bottom colour (not black)
    scaled = abs_rel_map(np.full((8, 12), 40.0), uv[:1], gt[:1] * 2, median_scaling=True)
    assert scaled[1, 2] == pytest.approx(0.0, abs=1e-12)
    assert (error_panel(scaled, dilate_px=0)[1, 2] == lut[0]).all() and lut[0].any()


def test_mask_and_radar_points_match_item(scene):
    *_, items = scene
    item = next(it for it in items if it["radar_mask"].any())
    mask = item["radar_mask"].numpy()
    panel = mask_panel(mask)
    assert panel.shape == (SIZE[1], SIZE[0], 3)
    assert (panel[mask] == GREEN).all() and (panel[~mask] == 0).all()
    in_uv, in_d, sup_uv, sup_d = radar_points(item["radar_image"].numpy(), item["radar_source_pixel"].numpy(),
                                              item["radar_depth"].numpy(), mask)
    rimg = item["radar_image"].numpy()[0]
    assert len(in_uv) == np.count_nonzero(rimg) > 0
    np.testing.assert_array_equal(in_d, rimg[in_uv[:, 1], in_uv[:, 0]])
    src = item["radar_source_pixel"].numpy()
    assert sorted(sup_uv[:, 1] * SIZE[0] + sup_uv[:, 0]) == sorted(np.unique(src[mask]))
    dep = item["radar_depth"].numpy()
    for (u, v), d in zip(sup_uv, sup_d, strict=True):  # the depth of the first pixel fed by that radar pixel
        fed = mask & (src == v * SIZE[0] + u)
        assert d == dep[fed][0] and d > 0


def test_radar_overlay_colours_by_depth():
    img = np.full((20, 30, 3), 100, np.uint8)
    lut = jet_colors(np.linspace(0.0, 1.0, 256))
    out = radar_overlay_panel(img, np.array([[5, 5], [20, 10]]), np.array([0.0, 60.0]), np.array([[12, 14]]),
                              np.array([30.0]), max_depth_m=60.0, radius=1)
    assert (img == 100).all()  # input untouched
    plus = [(0, 0), (-1, 0), (1, 0), (0, -1), (0, 1)]  # cv2's filled circle of radius 1
    assert all((out[5 + dr, 5 + dc] == lut[255]).all() for dr, dc in plus)  # 0 m: red end
    assert (out[4, 4] == 100).all()
    assert all((out[10 + dr, 20 + dc] == lut[0]).all() for dr, dc in plus)  # 60 m: blue end
    assert (out[14, 15] == lut[128]).all() and (out[14, 12] == 100).all()  # 30 m ring of radius 3, hollow
    assert (out[0, 29] == 100).all()


def _texture(h, w, seed=0):
    return torch.from_numpy(np.random.default_rng(seed).random((1, 3, h, w))).float()


def test_automask_known_motion():
    h, w, z = 32, 64, 10.0
    K = torch.tensor([[32.0, 0.0, 31.5], [0.0, 32.0, 15.5], [0.0, 0.0, 1.0]])
    target = _texture(h, w)
    depth = torch.full((1, 1, h, w), z)
    eye = torch.eye(4)[None]
    # identical frames, no motion: identity error is exactly 0, so nothing is kept
    assert not automask_map(target, [target, target], [eye, eye], depth, K).any()
    # the source camera sits 1 px to the right (t_x = z / f_x): target pixel u shows at source u + 1
    source = torch.roll(target, shifts=1, dims=-1)  # source(u) = target(u - 1)
    shift = eye.clone()
    shift[0, 0, 3] = z / 32.0
    kept = automask_map(target, [source, source], [shift, shift], depth, K)
    assert kept.shape == (h, w) and kept[:, : w - 2].all()  # warped source reproduces the target there
    # a wrong (identity) pose gives the warped error = the identity error: ties are masked out
    assert not automask_map(target, [source, source], [eye, eye], depth, K).any()


def test_automask_identical_frames_with_checkpoint(scene):
    from r4dyn.models.depth_decoder import disp_to_depth
    from r4dyn.predict import load_depth_model
    from r4dyn.train import load_checkpoint

    _, run, _, items = scene
    net, cfg = load_depth_model(run)
    pose_net = pose_net_from_checkpoint(load_checkpoint(run))
    assert pose_net is not None and not pose_net.training
    item = items[0]
    img = item["image"][None]
    with torch.no_grad():
        _, depth = disp_to_depth(net(img, item["radar_image"][None])[("disp", 0)], cfg.model.min_depth,
                                 cfg.model.max_depth)
    poses = predict_poses(pose_net, img, img, img)
    assert all(T.shape == (1, 4, 4) for T in poses)
    assert not automask_map(img, [img, img], poses, depth, item["K"]).any()  # t-1 = t = t+1: all masked out
    assert pose_net_from_checkpoint({"config": {}}) is None
    assert pose_net_from_checkpoint({"pose_net": {"nope": torch.zeros(1)}}) is None


def test_grid_layout():
    a, b = np.full((4, 6, 3), 10, np.uint8), np.full((4, 6, 3), 20, np.uint8)
    g = grid([a, b, a, b], cols=3)
    assert g.shape == (8, 18, 3)
    assert (g[:4, :6] == 10).all() and (g[:4, 6:12] == 20).all() and (g[:4, 12:] == 10).all()
    assert (g[4:, :6] == 20).all() and (g[4:, 6:] == 0).all()  # row-major; empty cells black
    with pytest.raises(ValueError):
        grid([a, np.zeros((5, 6, 3), np.uint8)])


def _panel(png, index, scale=SCALE):
    """Panel ``index`` of a written grid, back at network size (the upscale repeats pixels)."""
    r, c = divmod(index, 3)
    h, w = SIZE[1], SIZE[0]
    small = png[:2 * h * scale:scale, :3 * w * scale:scale]
    return small[r * h:(r + 1) * h, c * w:(c + 1) * w]


def test_grid_upscale_repeats_pixels_and_the_scale_reaches_the_minimum_width():
    rng = np.random.default_rng(0)
    panels = [rng.integers(0, 255, (4, 6, 3), dtype=np.uint8) for _ in range(5)]
    g1, g3 = grid(panels, cols=3), grid(panels, cols=3, scale=3)
    assert g3.shape == (24, 54, 3)
    np.testing.assert_array_equal(g3[::3, ::3], g1)
    np.testing.assert_array_equal(g3[1::3, 2::3], g1)  # every pixel a 3x3 block
    assert panel_scale(SIZE) == SCALE and panel_scale((384, 192)) == 1 and panel_scale((100, 50), 384) == 4


def test_legend_band_shows_the_colour_scales_and_the_depth_range():
    import cv2

    assert inverse_depth_range_m(np.full((4, 4), 10.0)) == pytest.approx((10.0, 10.0))
    d = np.linspace(2.0, 50.0, 10001)
    near, far = inverse_depth_range_m(d)
    assert near == pytest.approx(1 / np.percentile(1 / d, 99)) and far == pytest.approx(1 / np.percentile(1 / d, 1))
    band = legend_band(1152, 2.0, 50.0, scale=3)
    assert band.shape == (LEGEND_ROWS * 3, 1152, 3)
    cell, row, a, b = 1152 // 4, LEGEND_BAR_ROW * 3 + 1, 6, 1152 // 4 - 25  # a bar's first and last column
    magma = cv2.applyColorMap(np.array([[0], [255]], np.uint8), cv2.COLORMAP_MAGMA)[:, 0]
    jet = jet_colors(np.array([0.0, 1.0]))
    np.testing.assert_array_equal(band[row, a], magma[0])  # depth bar: far (dark) on the left ...
    np.testing.assert_array_equal(band[row, b], magma[1])  # ... near (bright) on the right
    np.testing.assert_array_equal(band[row, cell + a], jet[0])  # abs rel 0: dark blue
    np.testing.assert_array_equal(band[row, cell + b], jet[1])  # abs rel ERROR_MAX: dark red
    np.testing.assert_array_equal(band[row, 2 * cell + a], jet[1])  # radar 0 m: red, as the overlay draws it
    np.testing.assert_array_equal(band[row, 2 * cell + b], jet[0])  # radar RADAR_MAX_DEPTH_M: blue
    assert (band[row, 3 * cell + a + 1] == GREEN).all()
    assert (band[row + 12 * 3, 3 * cell + a + 1] == RED).all()
    assert ERROR_MAX == 0.5 and RADAR_MAX_DEPTH_M == 60.0  # the numbers printed at the bar ends


def test_cli_viz_outputs(scene, capsys):
    import cv2

    from r4dyn.eval.groundtruth import lidar_ground_truth

    root, run, nusc, items = scene
    assert main(["viz", str(run), "--data", f"nuscenes:{root}", "--split", "all"]) == 0
    assert "2 frames" in capsys.readouterr().out
    out = run / "viz"  # default: the run directory / viz
    assert sorted(p.name for p in out.iterdir()) == sorted(f"{it['sample_token']}.png" for it in items)
    for item in items:
        png = cv2.imread(str(out / f"{item['sample_token']}.png"), cv2.IMREAD_COLOR)
        assert png.shape == (2 * SIZE[1] * SCALE + LEGEND_ROWS * SCALE, 3 * SIZE[0] * SCALE, 3)
        below = slice(LABEL_ROWS, None)
        np.testing.assert_array_equal(_panel(png, 0)[below], image_panel(item["image"].numpy())[below])
        np.testing.assert_array_equal(_panel(png, 4)[below], mask_panel(item["radar_mask"].numpy())[below])
        gt = lidar_ground_truth(nusc, item["sample_token"], SIZE)
        near = np.zeros((SIZE[1], SIZE[0]), dtype=np.uint8)
        near[gt.uv[:, 1], gt.uv[:, 0]] = 1
        near = cv2.dilate(near, np.ones((3, 3), np.uint8)).astype(bool)
        err = _panel(png, 2)
        assert (err[below][~near[below]] == 0).all()  # black farther than 1 px from every GT pixel
        on_gt = np.zeros_like(near)
        on_gt[gt.uv[:, 1], gt.uv[:, 0]] = True
        assert err[below][on_gt[below]].any(axis=-1).all()  # GT pixels are coloured
        auto = _panel(png, 5)[below].reshape(-1, 3)
        assert ((auto == 0).all(axis=1) | (auto == RED).all(axis=1)).all()
    other = run / "viz1"
    assert main(["viz", str(run), "--data", f"nuscenes:{root}", "--split", "all", "--max-samples", "1", "--out",
                 str(other)]) == 0
    assert [p.name for p in other.iterdir()] == [f"{items[0]['sample_token']}.png"]
    small = run / "viz2"
    assert main(["viz", str(run), "--data", f"nuscenes:{root}", "--split", "all", "--max-samples", "1", "--out",
                 str(small), "--panel-scale", "1"]) == 0
    png1 = cv2.imread(str(small / f"{items[0]['sample_token']}.png"), cv2.IMREAD_COLOR)
    assert png1.shape == (2 * SIZE[1] + LEGEND_ROWS, 3 * SIZE[0], 3)
    big = cv2.imread(str(out / f"{items[0]['sample_token']}.png"), cv2.IMREAD_COLOR)
    np.testing.assert_array_equal(_panel(png1, 4, scale=1)[LABEL_ROWS:], _panel(big, 4)[LABEL_ROWS:])


def test_viz_without_pose_net(scene, tmp_path, monkeypatch):
    import cv2

    import r4dyn.viz as viz_mod

    root, run, nusc, items = scene
    monkeypatch.setattr(viz_mod, "pose_net_from_checkpoint", lambda ckpt: None)
    warnings: list[str] = []
    paths = viz_mod.visualize(run, root, VERSION, split="all", max_samples=1, out_dir=tmp_path, nusc=nusc,
                              warn=warnings.append)
    assert len(paths) == 1 and len(warnings) == 1 and "automask panel n/a" in warnings[0]
    png = cv2.imread(str(paths[0]), cv2.IMREAD_COLOR)
    np.testing.assert_array_equal(_panel(png, 5)[LABEL_ROWS:], na_panel(SIZE)[LABEL_ROWS:])


@pytest.mark.parametrize("case", ["checkpoint", "no-data", "data", "kitti", "samples", "max-samples",
                                  "panel-scale"])
def test_cli_viz_errors(scene, tmp_path, capsys, case):
    root, run, _, _ = scene
    args = {
        "checkpoint": [str(tmp_path / "nope.ckpt"), "--data", f"nuscenes:{root}"],
        "no-data": [str(run)],
        "data": [str(run), "--data", "nuscenes"],
        "kitti": [str(run), "--data", f"kitti:{root}"],
        "samples": [str(run), "--data", f"nuscenes:{root}", "--split", "val"],  # the only scene is in train
        "max-samples": [str(run), "--data", f"nuscenes:{root}", "--max-samples", "0"],
        "panel-scale": [str(run), "--data", f"nuscenes:{root}", "--panel-scale", "0"],
    }[case]
    assert main(["viz", *args, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("r4dyn: error: "), err
    assert not (tmp_path / "o").exists()


def test_the_legend_names_a_sub_metre_depth_range_as_it_is(monkeypatch):
    """A map spanning 0.200-0.201 m (an untrained model) was keyed "far 0 m"."""
    import cv2

    from r4dyn import viz

    said = []
    real = cv2.putText
    monkeypatch.setattr(cv2, "putText", lambda img, text, *a, **k: (said.append(text), real(img, text, *a, **k))[1])
    viz.legend_band(800, near_m=0.2, far_m=0.201)
    assert "far 0.201 m" in said and "near 0.2 m" in said
