"""`r4dyn predict`: checkpoints from one-step `r4dyn train` runs on a tiny synthetic scene; outputs, radar, errors."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from r4dyn.cli import main
from simradar.errors import UserError

FAST = ["--max-steps", "1", "--batch-size", "2", "--set", "size_wh=[128,64]", "--quiet"]


@pytest.fixture(scope="module")
def scene(synth_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("r4dyn_predict")
    root = synth_root
    runs = {}
    for preset in ("baseline", "r4dyn-li"):
        runs[preset] = out / f"run_{preset}"
        assert main(["train", "--preset", preset, "--data", f"nuscenes:{root}", "--out", str(runs[preset]),
                     *FAST]) == 0
    return root, runs, out


def _first_sample(root):
    """(image path, radar pcd path, calib dict) of the scene's first key frame, via the devkit tables."""
    from nuscenes.nuscenes import NuScenes

    from simradar.geometry import transform_from_quaternion

    nusc = NuScenes(version="v1.0-synth", dataroot=str(root), verbose=False)
    sample = nusc.sample[0]
    cam = nusc.get("sample_data", sample["data"]["CAM_FRONT"])
    rad = nusc.get("sample_data", sample["data"]["RADAR_FRONT"])

    def global_from_sensor(sd):
        cs = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
        ego = nusc.get("ego_pose", sd["ego_pose_token"])
        return (transform_from_quaternion(ego["rotation"], ego["translation"])
                @ transform_from_quaternion(cs["rotation"], cs["translation"]))

    T = np.linalg.inv(global_from_sensor(cam)) @ global_from_sensor(rad)
    K = nusc.get("calibrated_sensor", cam["calibrated_sensor_token"])["camera_intrinsic"]
    return root / cam["filename"], root / rad["filename"], {"K": K, "T_cam_from_radar": T.tolist()}


def _outputs(out_dir, stem):
    png = cv2.imread(str(out_dir / f"{stem}_depth.png"), cv2.IMREAD_UNCHANGED)
    npy = np.load(out_dir / f"{stem}_depth.npy")
    preview = cv2.imread(str(out_dir / f"{stem}_preview.png"), cv2.IMREAD_COLOR)
    return png, npy, preview


def test_predict_baseline_outputs(scene, tmp_path, capsys):
    root, runs, _ = scene
    image, _, _ = _first_sample(root)
    out = tmp_path / "pred"
    assert main(["predict", str(runs["baseline"]), str(image), "--out", str(out)]) == 0
    png, npy, preview = _outputs(out, image.stem)
    h0, w0 = cv2.imread(str(image)).shape[:2]  # written at the image's own resolution
    assert png.dtype == np.uint16 and png.shape == (h0, w0)
    assert png.min() >= 0.1 * 256 - 1 and png.max() <= 100 * 256
    assert npy.dtype == np.float32 and npy.shape == (h0, w0)
    assert np.abs(npy - png / 256.0).max() <= 1 / 256
    from r4dyn.colormap import KEY_ROWS_PX

    assert preview.shape == (h0 + KEY_ROWS_PX, w0, 3)  # the map, and its colour key in metres underneath
    assert (preview[h0 + 4:h0 + 12, w0 // 2] > 0).any()  # the bar is drawn
    assert sorted(p.name for p in out.iterdir()) == sorted(
        f"{image.stem}_{s}" for s in ("depth.png", "depth.npy", "preview.png"))  # no temp files left
    assert f"r4dyn: depth {w0}x{h0}" in capsys.readouterr().out


def test_predict_radar_input_uses_radar(scene, tmp_path, capsys):
    root, runs, _ = scene
    image, pcd, calib = _first_sample(root)
    calib_path = tmp_path / "calib.json"
    calib_path.write_text(json.dumps(calib))
    ckpt = str(runs["r4dyn-li"] / "checkpoints" / "last.ckpt")

    assert main(["predict", ckpt, str(image), "--out", str(tmp_path / "zero"), "--resolution", "network"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("r4dyn: warning:") and "all-zero" in err[0]
    assert main(["predict", ckpt, str(image), "--radar", str(pcd), "--calib", str(calib_path),
                 "--out", str(tmp_path / "radar"), "--resolution", "network"]) == 0
    assert capsys.readouterr().err == ""
    _, zero, _ = _outputs(tmp_path / "zero", image.stem)
    png, radar, _ = _outputs(tmp_path / "radar", image.stem)
    assert radar.shape == (64, 128) and png.dtype == np.uint16
    # after one training step the radar branch moves the depth only slightly (~1e-7 m), but the run is
    # deterministic, so any difference comes from the radar input
    assert not np.array_equal(zero, radar)
    from r4dyn.predict import predict

    again = predict(ckpt, image, tmp_path / "zero2", warn=lambda msg: None, resolution="network")
    np.testing.assert_array_equal(again.depth, zero)
    assert again.radar_points == 0
    with_radar = predict(ckpt, image, tmp_path / "radar2", radar=[pcd], calib=calib_path, resolution="network")
    assert with_radar.radar_points > 0
    np.testing.assert_array_equal(with_radar.depth, radar)

    from r4dyn.predict import load_calib, radar_image_from_pcds

    K, T = load_calib(calib_path)
    w0, h0 = cv2.imread(str(image)).shape[1::-1]
    rimg = radar_image_from_pcds([pcd], K, T, (w0, h0), (128, 64))
    assert rimg.shape == (64, 128) and np.count_nonzero(rimg) > 0 and rimg.min() >= 0


@pytest.mark.parametrize(
    "case, needle",
    [
        ("no_ckpt", "no checkpoint at"),
        ("no_image", "image not found"),
        ("bad_image", "not a readable image"),
        ("no_calib", "calib file not found"),
        ("bad_json", "bad calib"),
        ("bad_K", "K must be a finite 3x3"),
        ("bad_T", "rigid transform"),
        ("radar_no_calib", "needs --calib"),
        ("no_pcd", "radar PCD not found"),
    ],
)
def test_predict_user_errors_exit_2(scene, tmp_path, capsys, case, needle):
    root, runs, _ = scene
    image, pcd, calib = _first_sample(root)
    ckpt, img, extra = str(runs["r4dyn-li"]), str(image), []
    calib_path = tmp_path / "calib.json"
    if case == "no_ckpt":
        ckpt = str(tmp_path / "nope.ckpt")
    elif case == "no_image":
        img = str(tmp_path / "nope.jpg")
    elif case == "bad_image":
        img = str(tmp_path / "junk.jpg")
        (tmp_path / "junk.jpg").write_bytes(b"not a jpeg")
    elif case == "no_calib":
        extra = ["--radar", str(pcd), "--calib", str(tmp_path / "none.json")]
    elif case in ("bad_json", "bad_K", "bad_T"):
        text = {"bad_json": "{", "bad_K": json.dumps({**calib, "K": [[1, 0], [0, 1]]}),
                "bad_T": json.dumps({**calib, "T_cam_from_radar": (2 * np.eye(4)).tolist()})}[case]
        calib_path.write_text(text)
        extra = ["--radar", str(pcd), "--calib", str(calib_path)]
    elif case == "radar_no_calib":
        extra = ["--radar", str(pcd)]
    elif case == "no_pcd":
        extra = ["--radar", str(tmp_path / "none.pcd")]
    assert main(["predict", ckpt, img, *extra, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("r4dyn: error:") and needle in err[0], err
    assert not (tmp_path / "o").exists()


def test_radar_poses_align_a_static_and_a_moving_target():
    """Hand-computed: the car drove 5 m forward in the 0.5 s between two sweeps; a static target 10 m ahead now was
    15 m ahead then; a target moving forward at 2 m/s (vx_comp) 15 m ahead now was 19 m ahead then (1 m behind
    where it is now, from a sensor 5 m behind)."""
    from r4dyn.predict import sweep_alignment
    from r4dyn.radar.accumulate import accumulate_sweeps
    from simradar.io.pcd import empty_records

    now, then = empty_records(2), empty_records(2)
    for rec in (now, then):
        rec["dyn_prop"], rec["ambig_state"], rec["invalid_state"] = 1, 3, 0
    now["x"], then["x"] = (10.0, 15.0), (15.0, 19.0)
    now["vx_comp"], then["vx_comp"] = (0.0, 2.0), (0.0, 2.0)
    T_then = np.eye(4)
    T_now = np.eye(4)
    T_now[0, 3] = 5.0  # world frame: x forward; the sensor is 5 m further on now
    align = sweep_alignment([(T_now, 1_000_500_000), (T_then, 1_000_000_000)])
    np.testing.assert_allclose(align[0][0], np.eye(4))
    np.testing.assert_allclose(align[1][0][:3, 3], (-5.0, 0.0, 0.0))
    assert align[1][1] == pytest.approx(0.5)
    acc = accumulate_sweeps([(now, *align[0]), (then, *align[1])])
    np.testing.assert_allclose(np.sort(acc.points[:, 0]), (10.0, 10.0, 15.0, 15.0), atol=1e-9)
    # without poses (taken as aligned) the old sweep stays where it was measured
    unaligned = accumulate_sweeps([(now, np.eye(4), 0.0), (then, np.eye(4), 0.0)])
    np.testing.assert_allclose(np.sort(unaligned.points[:, 0]), (10.0, 15.0, 15.0, 19.0), atol=1e-9)


def test_predict_with_radar_poses_builds_the_training_radar_input(scene, tmp_path, capsys):
    """Four sweeps t-3..t0 with their poses and timestamps give exactly the radar image the dataset builds for the
    same key frame in training / evaluation."""
    from nuscenes.nuscenes import NuScenes

    from r4dyn.data import NuScenesDepth
    from r4dyn.data import sample as S
    from r4dyn.data.spec import eval_spec
    from r4dyn.predict import load_calib, load_depth_model, load_radar_poses, radar_image_from_pcds
    from simradar.io.nuscenes import T_global_from_sensor

    root, runs, _ = scene
    _, cfg = load_depth_model(runs["r4dyn-li"])
    nusc = NuScenes(version="v1.0-synth", dataroot=str(root), verbose=False)
    ds = NuScenesDepth(root, "v1.0-synth", split="all", spec=eval_spec(cfg), nusc=nusc)
    cam_token = ds.items[len(ds) // 2][0]
    ref = ds.radar_reference(cam_token, "RADAR_FRONT")
    chain = [ref]
    for _ in range(3):
        chain.append(nusc.get("sample_data", chain[-1])["prev"])
    assert all(chain)
    pcds = [root / nusc.get("sample_data", t)["filename"] for t in chain]
    poses = [{"T_world_from_radar": T_global_from_sensor(nusc, t).tolist(),
              "timestamp_us": nusc.get("sample_data", t)["timestamp"]} for t in chain]
    (tmp_path / "poses.json").write_text(json.dumps(poses))
    cam = nusc.get("sample_data", cam_token)
    T_cam_from_radar = np.linalg.inv(T_global_from_sensor(nusc, cam_token)) @ T_global_from_sensor(nusc, ref)
    K = nusc.get("calibrated_sensor", cam["calibrated_sensor_token"])["camera_intrinsic"]
    (tmp_path / "calib.json").write_text(json.dumps({"K": K, "T_cam_from_radar": T_cam_from_radar.tolist()}))
    K, T = load_calib(tmp_path / "calib.json")
    wh = (int(cam["width"]), int(cam["height"]))
    expected = ds[ds.items.index(next(i for i in ds.items if i[0] == cam_token))][S.RADAR_IMAGE][0].numpy()
    got = radar_image_from_pcds(pcds, K, T, wh, cfg.data.size_wh, load_radar_poses(tmp_path / "poses.json", 4))
    assert np.count_nonzero(expected) > 0
    np.testing.assert_allclose(got, expected, atol=1e-5)
    # the unaligned stack differs (the ego moved between the sweeps)
    assert not np.allclose(radar_image_from_pcds(pcds, K, T, wh, cfg.data.size_wh), expected, atol=1e-5)
    # the CLI: with poses no warning; without, one warning line; a pose count mismatch is one error line
    image = root / cam["filename"]
    base = ["predict", str(runs["r4dyn-li"]), str(image), "--radar", *map(str, pcds), "--calib",
            str(tmp_path / "calib.json")]
    assert main([*base, "--radar-poses", str(tmp_path / "poses.json"), "--out", str(tmp_path / "a")]) == 0
    assert capsys.readouterr().err == ""
    assert main([*base, "--out", str(tmp_path / "b")]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "without --radar-poses" in err[0]
    (tmp_path / "three.json").write_text(json.dumps(poses[:3]))
    assert main([*base, "--radar-poses", str(tmp_path / "three.json"), "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "3 poses for 4 --radar files" in err[0] and "three.json" in err[0]
    assert not (tmp_path / "c").exists()


def test_bad_radar_poses_are_named_as_radar_poses_not_calib(tmp_path):
    from r4dyn.predict import load_radar_poses

    for matrix, needle in (([[1, 0, 0], [0, 1, 0], [0, 0, 1]], "must be a finite 4x4 matrix"),
                           ([["a", "b"]], "is not a numeric matrix")):
        bad = tmp_path / "poses.json"
        bad.write_text(json.dumps([{"T_world_from_radar": matrix, "timestamp_us": 0}]))
        with pytest.raises(UserError) as exc:
            load_radar_poses(bad, 1)
        assert str(exc.value) == f"bad radar poses {bad}: entry 0 T_world_from_radar {needle}"


def test_preview_key_labels_are_the_ends_and_middle_of_the_inverse_depth_scale():
    from r4dyn.colormap import key_labels

    depth = np.array([2.0] * 50 + [8.0] * 50)  # inverse 0.5 and 0.125: far 8 m, near 2 m, middle 1 / 0.3125
    assert key_labels(depth) == ["far 8 m", "3.2 m", "near 2 m"]
    assert key_labels(np.linspace(0.2, 0.201, 100)) == ["far 0.201 m", "0.2 m", "near 0.2 m"]
