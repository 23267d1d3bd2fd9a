"""KittiDepth on a synthetic KITTI raw drive with `simradar kitti` pseudo-radar."""

import numpy as np
import pytest
import torch

from r4dyn.data import sample as S
from r4dyn.data.kitti import KittiDepth
from simradar.cli.main import main
from simradar.geometry import aspect_crop_window
from simradar.synth.dataset import scene_seed, synthesize
from simradar.synth.generate import PRESETS
from simradar.synth.world import generate_scene

SECONDS = 1.0


@pytest.fixture(scope="module")
def kitti_root(tmp_path_factory):
    out = tmp_path_factory.mktemp("kd")
    synthesize(out, "kitti", 1, SECONDS, 0, "tiny", ("clear",))
    assert main(["kitti", str(out / "kitti")]) == 0
    return out / "kitti"


def test_items_keys_shapes_and_cropped_intrinsics(kitti_root):
    ds = KittiDepth(kitti_root, size_wh=(128, 64), radar_input=True)
    assert len(ds) == int(SECONDS * 10) - 2  # frames with both neighbours
    item = ds[3]
    shapes = S.expected_shapes((128, 64))
    for key in S.TENSOR_KEYS:
        assert tuple(item[key].shape) == shapes[key], key
    assert item[S.RADAR_IMAGE].shape == (1, 64, 128) and (item[S.RADAR_IMAGE] > 0).sum() > 3
    # intrinsics: crop the nuScenes-aspect window, then resize (half-pixel convention)
    d = ds.drives[0]
    W0, H0 = d.calib.image_wh
    x0, y0, w, h = aspect_crop_window((W0, H0), 2.0)
    s = 128 / w
    K0 = d.calib.K_cam2
    assert item[S.K][0, 0].item() == pytest.approx(K0[0, 0] * s, rel=1e-5)
    assert item[S.K][0, 2].item() == pytest.approx(s * (K0[0, 2] - x0 + 0.5) - 0.5, abs=1e-4)


def test_translation_is_the_camera_motion(kitti_root):
    ds = KittiDepth(kitti_root, size_wh=(128, 64))
    scene = generate_scene(scene_seed(0, 0), SECONDS, "clear", name="synth-000000",
                           density=PRESETS["tiny"].scene_density)
    item = ds[4]
    frame = ds.items[4][1]
    travelled = np.linalg.norm(scene.ego.pose_at((frame + 1) * 0.1)[:3, 3] - scene.ego.pose_at(frame * 0.1)[:3, 3])
    # the camera moves forward (+z) by the ego's travel (a straight, level road over 0.1 s)
    assert item[S.TRANSLATION_NEXT][2].item() == pytest.approx(travelled, rel=0.02)
    assert torch.linalg.norm(item[S.TRANSLATION_PREV]).item() == pytest.approx(
        np.linalg.norm(scene.ego.pose_at(frame * 0.1)[:3, 3] - scene.ego.pose_at((frame - 1) * 0.1)[:3, 3]), rel=0.02)


def test_radar_input_needs_simradar_output(tmp_path):
    synthesize(tmp_path, "kitti", 1, SECONDS, 1, "tiny", ("clear",))
    with pytest.raises(FileNotFoundError, match="simradar kitti"):
        KittiDepth(tmp_path / "kitti", size_wh=(128, 64), radar_input=True)


def test_r4dyn_train_on_kitti(kitti_root, tmp_path):
    from r4dyn.cli import main as r4dyn_main

    out = tmp_path / "run"
    assert r4dyn_main(["train", "--preset", "baseline", "--data", f"kitti:{kitti_root}", "--max-steps", "2",
                       "--batch-size", "2", "--set", "size_wh=[128,64]", "--out", str(out), "--quiet"]) == 0
    assert (out / "checkpoints" / "last.ckpt").is_file()
    assert r4dyn_main(["train", "--preset", "r4dyn-l", "--data", f"kitti:{kitti_root}", "--max-steps", "1",
                       "--out", str(tmp_path / "r")]) == 2
