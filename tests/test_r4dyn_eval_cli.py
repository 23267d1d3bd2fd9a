"""`r4dyn eval`: LiDAR ground truth by hand through the devkit, crafted predictions, CLI outputs and errors."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from r4dyn.cli import main
from r4dyn.eval.groundtruth import UNLABELLED, lidar_ground_truth, native_ground_truth
from r4dyn.eval.run import GT_KEY, evaluate, upsample_depth

SIZE = (128, 64)
VERSION = "v1.0-synth"


@pytest.fixture(scope="module")
def scene(synth_root, tmp_path_factory):
    from nuscenes.nuscenes import NuScenes

    root = synth_root
    run = tmp_path_factory.mktemp("r4dyn_eval") / "run"
    assert main(["train", "--preset", "baseline", "--data", f"nuscenes:{root}", "--out", str(run), "--max-steps",
                 "1", "--batch-size", "2", "--set", f"size_wh=[{SIZE[0]},{SIZE[1]}]", "--quiet", "--split",
                 "all"]) == 0
    nusc = NuScenes(version=VERSION, dataroot=str(root), verbose=False)
    return root, run, nusc


def _key_cam(nusc, i=1):
    return nusc.get("sample", nusc.sample[i]["token"])["data"]["CAM_FRONT"]


def test_gt_point_matches_devkit_transforms(scene):
    from nuscenes.utils.data_classes import LidarPointCloud
    from nuscenes.utils.geometry_utils import view_points
    from pyquaternion import Quaternion

    _, _, nusc = scene
    cam_token = _key_cam(nusc)
    gt = lidar_ground_truth(nusc, cam_token, SIZE)
    assert len(gt) > 50
    assert gt.uv.dtype.kind == "i" and gt.uv.shape == (len(gt), 2)
    assert (gt.uv[:, 0] >= 0).all() and (gt.uv[:, 0] < SIZE[0]).all()
    assert (gt.uv[:, 1] >= 0).all() and (gt.uv[:, 1] < SIZE[1]).all()
    assert ((gt.depth > 1e-3) & (gt.depth < 80)).all()
    assert len(np.unique(gt.uv[:, 1] * SIZE[0] + gt.uv[:, 0])) == len(gt)  # one point per pixel
    fast = lidar_ground_truth(nusc, cam_token, SIZE, classes=False)  # depth only: same points, no labels
    np.testing.assert_array_equal(fast.uv, gt.uv)
    np.testing.assert_array_equal(fast.depth, gt.depth)
    np.testing.assert_array_equal(fast.index, gt.index)
    assert set(fast.categories) == {UNLABELLED} and set(fast.attributes) == {""}

    # map_pointcloud_to_image, step by step, on one point
    cam = nusc.get("sample_data", cam_token)
    lidar = nusc.get("sample_data", nusc.get("sample", cam["sample_token"])["data"]["LIDAR_TOP"])
    pc = LidarPointCloud.from_file(str(nusc.get_sample_data_path(lidar["token"])))
    k = len(gt) // 2
    pc.points = pc.points[:, gt.index[k]:gt.index[k] + 1].astype(np.float64)  # float64 like lidar_ground_truth
    for sd, inverse in ((lidar, False), (cam, True)):
        cs = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
        ego = nusc.get("ego_pose", sd["ego_pose_token"])
        if not inverse:
            pc.rotate(Quaternion(cs["rotation"]).rotation_matrix)
            pc.translate(np.array(cs["translation"]))
            pc.rotate(Quaternion(ego["rotation"]).rotation_matrix)
            pc.translate(np.array(ego["translation"]))
        else:
            pc.translate(-np.array(ego["translation"]))
            pc.rotate(Quaternion(ego["rotation"]).rotation_matrix.T)
            pc.translate(-np.array(cs["translation"]))
            pc.rotate(Quaternion(cs["rotation"]).rotation_matrix.T)
    assert gt.depth[k] == pytest.approx(pc.points[2, 0], abs=1e-6)
    # pixel: intrinsics scaled to the network size with the half-pixel convention (pixel centres at integers)
    cs = nusc.get("calibrated_sensor", cam["calibrated_sensor_token"])
    K = np.array(cs["camera_intrinsic"], dtype=np.float64)
    s = np.array([SIZE[0] / cam["width"], SIZE[1] / cam["height"]])
    K[0, 0], K[1, 1] = s[0] * K[0, 0], s[1] * K[1, 1]
    K[0, 2], K[1, 2] = s[0] * (K[0, 2] + 0.5) - 0.5, s[1] * (K[1, 2] + 0.5) - 0.5
    uv = view_points(pc.points[:3], K, normalize=True)[:2, 0]
    assert np.abs(gt.uv[k] - uv).max() <= 0.5 + 1e-9


def test_gt_labels_lidarseg_and_box_fallback(scene, monkeypatch):
    _, _, nusc = scene
    cam_token = _key_cam(nusc)
    gt = lidar_ground_truth(nusc, cam_token, SIZE)
    assert "vehicle.car" in set(gt.categories)
    assert set(gt.attributes) <= {"", *(a["name"] for a in nusc.attribute)}
    monkeypatch.setattr(nusc, "lidarseg", [])  # as if the dataroot had no lidarseg
    fb = lidar_ground_truth(nusc, cam_token, SIZE)
    np.testing.assert_array_equal(fb.index, gt.index)
    np.testing.assert_array_equal(fb.attributes, gt.attributes)
    box_names = {nusc.get("category", nusc.get("instance", a["instance_token"])["category_token"])["name"]
                 for a in nusc.sample_annotation}
    assert set(fb.categories) <= box_names | {UNLABELLED}
    # box membership as the devkit computes it (boxes already in the LiDAR frame from get_sample_data)
    from nuscenes.utils.data_classes import LidarPointCloud
    from nuscenes.utils.geometry_utils import points_in_box

    lidar_token = nusc.get("sample", nusc.get("sample_data", cam_token)["sample_token"])["data"]["LIDAR_TOP"]
    path, boxes, _ = nusc.get_sample_data(lidar_token)
    pts = LidarPointCloud.from_file(path).points[:3, gt.index]
    in_box = np.zeros(len(gt), dtype=bool)
    for box in boxes:
        in_box |= points_in_box(box, pts)
    assert in_box.any()
    np.testing.assert_array_equal(fb.categories != UNLABELLED, in_box)
    cars = gt.categories == "vehicle.car"
    assert np.mean(fb.categories[cars] == "vehicle.car") > 0.9  # boxes are padded 5 cm: car points lie in them


def _gt_map(item, scale=1.0):
    gt = item[GT_KEY]
    depth = np.ones(gt.size_wh[::-1])
    depth[gt.uv[:, 1], gt.uv[:, 0]] = scale * gt.depth
    return depth


def test_crafted_predictions(scene, monkeypatch):
    import r4dyn.eval.run as run_mod

    root, run, nusc = scene
    exact = evaluate(run, root, VERSION, split="all", predict_fn=_gt_map, nusc=nusc)
    assert ("all", "All") in exact.metrics and ("all", "Cars") in exact.metrics
    for key, m in exact.metrics.items():
        assert m["abs_rel"] == pytest.approx(0.0, abs=1e-12), key
        assert m["d1"] == 1.0, key
    half = evaluate(run, root, VERSION, split="all", predict_fn=lambda it: _gt_map(it, 0.5), nusc=nusc)
    assert half.value("all", "All", "abs_rel") == pytest.approx(0.5, abs=1e-12)
    assert half.value("all", "All", "d3") == 0.0  # thresh 2 > 1.25**3

    # 2 x GT: keep GT below 40 m so that no doubled prediction is clipped at 80 m
    def near_gt(*args, **kwargs):
        gt = native_ground_truth(*args, **kwargs)
        keep = gt.depth < 40.0
        return dataclasses.replace(gt, uv=gt.uv[keep], depth=gt.depth[keep], categories=gt.categories[keep],
                                   attributes=gt.attributes[keep], index=gt.index[keep])

    monkeypatch.setattr(run_mod, "native_ground_truth", near_gt)
    double = evaluate(run, root, VERSION, split="all", predict_fn=lambda it: _gt_map(it, 2.0), nusc=nusc,
                      median_scaling=False)
    for key, m in double.metrics.items():
        assert m["abs_rel"] == pytest.approx(1.0, abs=1e-12), key
        assert m["d1"] == m["d2"] == m["d3"] == 0.0, key
    scaled = evaluate(run, root, VERSION, split="all", predict_fn=lambda it: _gt_map(it, 2.0), nusc=nusc,
                      median_scaling=True)
    assert scaled.value("all", "All", "abs_rel") == pytest.approx(0.0, abs=1e-9)
    assert scaled.value("all", "All", "d1") == 1.0
    one = evaluate(run, root, VERSION, split="all", max_samples=1, predict_fn=_gt_map, nusc=nusc)
    assert one.info["samples"] == 1 and one.info["images"] == 1 and one.info["median_scaling"] is False
    assert one.value("all", "All", "rmse") == pytest.approx(0.0, abs=1e-9)


def test_upsample_depth_is_bilinear_in_disparity():
    depth = np.array([[1.0, 2.0], [4.0, 8.0]])
    up = upsample_depth(depth, (4, 4))
    assert up.shape == (4, 4)
    # the centre of pixel (1, 1) of the 4x4 grid lies at (0.25, 0.25) in the 2x2 grid's pixel-centre coordinates:
    # bilinear weights 9/16, 3/16, 3/16, 1/16 on the disparities 1, 1/2, 1/4, 1/8
    disp = (9 * 1.0 + 3 * 0.5 + 3 * 0.25 + 1 * 0.125) / 16
    assert up[1, 1] == pytest.approx(1.0 / disp)
    assert up[0, 0] == pytest.approx(1.0)  # the outer half pixel takes the corner value
    assert np.array_equal(upsample_depth(depth, (2, 2)), depth)


def test_gt_and_scores_do_not_depend_on_the_network_size(scene, tmp_path, monkeypatch):
    """The same true depth field (a wall at 20 m), predicted at two input sizes, scores the same native-resolution
    points with AbsRel 0."""
    import torch

    import r4dyn.eval.run as run_mod

    root, run, nusc = scene
    ckpt = torch.load(run / "checkpoints" / "last.ckpt", weights_only=False)
    small = tmp_path / "small.ckpt"
    ckpt["config"] = {**ckpt["config"], "size_wh": [64, 64]}
    torch.save(ckpt, small)

    def wall(*args, **kwargs):
        gt = native_ground_truth(*args, **kwargs)
        return dataclasses.replace(gt, depth=np.full(len(gt), 20.0))

    monkeypatch.setattr(run_mod, "native_ground_truth", wall)
    seen: dict[tuple[int, int], list] = {}

    def predict(item):
        h, w = item["image"].shape[-2:]
        seen.setdefault((w, h), []).append(item[GT_KEY].uv.copy())
        return np.full((h, w), 20.0)

    big = evaluate(run, root, VERSION, split="all", predict_fn=predict, nusc=nusc)
    little = evaluate(small, root, VERSION, split="all", predict_fn=predict, nusc=nusc)
    assert set(seen) == {SIZE, (64, 64)}
    assert len(seen[SIZE]) == len(seen[(64, 64)]) > 0
    for a, b in zip(seen[SIZE], seen[(64, 64)], strict=True):
        np.testing.assert_array_equal(a, b)
    assert big.counts == little.counts and big.info["images"] == little.info["images"] > 0
    for res in (big, little):
        assert res.value("all", "All", "abs_rel") == 0.0 and res.value("all", "All", "d1") == 1.0
    cam = nusc.get("sample_data", _key_cam(nusc))
    gt = native_ground_truth(nusc, cam["token"])
    assert gt.size_wh == (cam["width"], cam["height"])


def test_cli_eval_outputs(scene, tmp_path, capsys):
    root, run, _ = scene
    out = tmp_path / "ev"
    assert main(["eval", str(run), "--data", f"nuscenes:{root}", "--split", "all", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| Method | AbsRel | SqRel | RMSE | RMSElog | δ<1.25 | δ<1.25² | δ<1.25³ |" in printed  # headline row
    assert "| Class | AbsRel | SqRel | RMSE | RMSElog | δ<1.25 | images | points |" in printed  # classes as rows
    assert "\n| Cars | " in printed and "| run |" in printed
    assert "Scale: median(LiDAR) / median(prediction) per image" in printed
    assert sorted(p.name for p in out.iterdir()) == ["classes.png", "metrics.json", "metrics.md"]
    text = (out / "metrics.json").read_text()
    doc = json.loads(text)
    assert doc["info"]["preset"] == "baseline" and doc["info"]["median_scaling"] is False
    assert doc["info"]["gt_resolution"] == "native" and 0.0 <= doc["info"]["structure"]["top_farther_share"] <= 1.0
    for group in ("All", "Cars"):
        assert all(math.isfinite(v) for v in doc["results"]["all"][group].values())
    assert set(doc["results"]) == {"all", "day-clear"}
    assert text == json.dumps(doc, indent=2, sort_keys=True, ensure_ascii=False) + "\n"
    fingerprint, md = (out / "metrics.md").read_text().split("\n", 1)
    assert fingerprint == "<!-- written_by: r4dyn eval -->" and md in printed and doc["written_by"] == "r4dyn eval"
    assert "| Method | all AbsRel | day-clear AbsRel |" in md
    assert (out / "classes.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the metrics.json given where a checkpoint goes: pointed at --compare, not a pickle error
    assert main(["eval", str(out / "metrics.json"), "--data", f"nuscenes:{root}", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.strip().splitlines() == [
        f"r4dyn: error: {out / 'metrics.json'}: a metrics.json is not a checkpoint: compare it with others by r4dyn "
        f"eval {out / 'metrics.json'} --compare ENTRY ..."]


@pytest.mark.parametrize("case", ["checkpoint", "data", "samples", "kitti"])
def test_cli_eval_errors(scene, tmp_path, capsys, case):
    root, run, _ = scene
    args = {
        "checkpoint": [str(tmp_path / "nope.ckpt"), "--data", f"nuscenes:{root}"],
        "data": [str(run), "--data", "nuscenes"],
        "samples": [str(run), "--data", f"nuscenes:{root}", "--split", "val"],  # the only scene is in train
        "kitti": [str(run), "--data", f"kitti:{root}"],
    }[case]
    assert main(["eval", *args, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("r4dyn: error: ")
