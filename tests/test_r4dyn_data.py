"""NuScenesDepth on one tiny synthetic scene (and the real scene-0523 excerpt when R4DYN_REAL_DATA is set)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from r4dyn.data import NuScenesDepth, sample
from r4dyn.data.transforms import adjust_hue, color_jitter, hsv_to_rgb, rgb_to_hsv, sample_jitter

SIZE = (128, 64)


@pytest.fixture(scope="module")
def plain(synth_root):
    return NuScenesDepth(synth_root, "v1.0-synth", split="train", size_wh=SIZE)


def test_items_have_documented_keys_and_shapes(plain):
    assert len(plain) == plain.counts["items"] > 0
    assert plain.counts["scenes"] == 1
    shapes = sample.expected_shapes(SIZE)
    item = plain[0]
    assert set(item) == set(sample.ALL_KEYS)
    for key, shape in shapes.items():
        assert tuple(item[key].shape) == shape, key
        assert item[key].dtype == torch.float32
    for key in (sample.IMAGE, sample.IMAGE_PREV, sample.IMAGE_NEXT, sample.IMAGE_AUG):
        assert 0.0 <= float(item[key].min()) and float(item[key].max()) <= 1.0
    assert torch.equal(item[sample.IMAGE], item[sample.IMAGE_AUG])
    assert item[sample.CONDITION] == "day-clear"
    assert item[sample.SAMPLE_TOKEN] == plain.items[0][0]
    # neighbours are the linked CAM_FRONT records; key frames only by default
    sd = plain.nusc.get("sample_data", item[sample.SAMPLE_TOKEN])
    assert sd["is_key_frame"] and sd["channel"] == "CAM_FRONT" and sd["prev"] and sd["next"]


def test_sweeps_and_val_split(synth_root, plain):
    with_sweeps = NuScenesDepth(synth_root, "v1.0-synth", size_wh=SIZE, use_sweeps=True, nusc=plain.nusc)
    assert len(with_sweeps) > len(plain)
    val = NuScenesDepth(synth_root, "v1.0-synth", split="val", size_wh=SIZE, nusc=plain.nusc)
    assert len(val) == 0 and val.counts["scenes_other_split"] == 1
    test = NuScenesDepth(synth_root, "v1.0-synth", split="test", size_wh=SIZE, nusc=plain.nusc)
    assert len(test) == 0 and test.counts["scenes_other_split"] == 1  # a world without test scenes
    with pytest.raises(ValueError):
        NuScenesDepth(synth_root, "v1.0-synth", split="holdout", nusc=plain.nusc)


@pytest.mark.parametrize("half_pixel", [True, False])
def test_intrinsics_scale_exactly_with_resize(synth_root, plain, half_pixel):
    ds = NuScenesDepth(synth_root, "v1.0-synth", size_wh=SIZE, half_pixel=half_pixel, nusc=plain.nusc)
    item = ds[1]
    sd = ds.nusc.get("sample_data", item[sample.SAMPLE_TOKEN])
    K0 = np.array(ds.nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])["camera_intrinsic"])
    sx, sy = SIZE[0] / sd["width"], SIZE[1] / sd["height"]
    off = 0.5 if half_pixel else 0.0
    expect = np.array(
        [
            [sx * K0[0, 0], 0.0, sx * (K0[0, 2] + off) - off],
            [0.0, sy * K0[1, 1], sy * (K0[1, 2] + off) - off],
            [0.0, 0.0, 1.0],
        ]
    )
    np.testing.assert_allclose(item[sample.K].numpy(), expect, rtol=1e-6, atol=1e-5)


def test_flip_mirrors_images_and_cx_and_is_reproducible(synth_root, plain):
    aug = NuScenesDepth(synth_root, "v1.0-synth", size_wh=SIZE, augment=True, seed=3, nusc=plain.nusc)
    flipped = kept = 0
    for epoch in range(4):
        aug.set_epoch(epoch)
        for i in range(len(aug)):
            a, p = aug[i], plain[i]
            again = aug[i]
            for key in sample.TENSOR_KEYS:
                assert torch.equal(a[key], again[key]), key
            is_flipped = not torch.allclose(a[sample.IMAGE], p[sample.IMAGE])
            if is_flipped:
                flipped += 1
                for key in (sample.IMAGE, sample.IMAGE_PREV, sample.IMAGE_NEXT):
                    assert torch.equal(a[key], p[key].flip(-1))
                assert a[sample.K][0, 2].item() == pytest.approx(SIZE[0] - 1 - p[sample.K][0, 2].item(), abs=1e-5)
                sign = torch.tensor([-1.0, 1.0, 1.0])
                assert torch.allclose(a[sample.TRANSLATION_NEXT], p[sample.TRANSLATION_NEXT] * sign)
            else:
                kept += 1
                assert torch.equal(a[sample.K], p[sample.K])
            assert not torch.equal(a[sample.IMAGE_AUG], a[sample.IMAGE])  # jittered
            assert torch.equal(a[sample.K][1], p[sample.K][1])
    assert flipped > 0 and kept > 0


def test_translations_equal_camera_displacement_from_tables(plain):
    from pyquaternion import Quaternion

    nusc = plain.nusc

    def cam_pose(token):
        sd = nusc.get("sample_data", token)
        ego = nusc.get("ego_pose", sd["ego_pose_token"])
        cal = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
        r_ego = Quaternion(ego["rotation"]).rotation_matrix
        r_cam = r_ego @ Quaternion(cal["rotation"]).rotation_matrix
        return r_cam, np.array(ego["translation"]) + r_ego @ np.array(cal["translation"]), np.array(ego["translation"])

    for i in range(len(plain)):
        item = plain[i]
        sd = nusc.get("sample_data", item[sample.SAMPLE_TOKEN])
        r_t, p_t, e_t = cam_pose(sd["token"])
        for key, nb in ((sample.TRANSLATION_PREV, sd["prev"]), (sample.TRANSLATION_NEXT, sd["next"])):
            _, p_n, e_n = cam_pose(nb)
            t = item[key].double().numpy()
            np.testing.assert_allclose(t, r_t.T @ (p_n - p_t), atol=1e-4)
            assert abs(np.linalg.norm(t) - np.linalg.norm(p_n - p_t)) < 1e-4
            # the camera displacement is the ego displacement up to the lever arm of the (small) yaw change
            assert abs(np.linalg.norm(t) - np.linalg.norm(e_n - e_t)) < 0.05
            assert np.linalg.norm(t) > 0.1  # the synthetic ego car moves


def test_color_ops():
    g = torch.Generator().manual_seed(0)
    img = torch.rand(3, 8, 9, generator=g)
    torch.testing.assert_close(hsv_to_rgb(rgb_to_hsv(img)), img, atol=1e-5, rtol=0)
    torch.testing.assert_close(adjust_hue(img, 0.0), img, atol=1e-5, rtol=0)
    p = sample_jitter(g)
    order, b, c, s, h = p
    assert sorted(order) == [0, 1, 2, 3] and 0.8 <= b <= 1.2 and 0.8 <= c <= 1.2 and 0.8 <= s <= 1.2
    assert -0.05 <= h <= 0.05
    out = color_jitter(img, p)
    assert out.shape == img.shape and 0.0 <= float(out.min()) and float(out.max()) <= 1.0


def test_condition_of():
    assert sample.condition_of("Night, rain, parking lot") == "night"
    assert sample.condition_of("Heavy RAIN") == "rain"
    assert sample.condition_of("Day, clear") == "day-clear"


def test_real_scene_loads_one_item(real_data):
    root = real_data / "nuscenes-scene-0523"
    ds = NuScenesDepth(root, "v1.0-mini", split="val", size_wh=(576, 320))
    assert len(ds) > 0 and ds.counts["scenes"] == 1
    item = ds[0]
    assert tuple(item[sample.IMAGE].shape) == (3, 320, 576)
    sd = ds.nusc.get("sample_data", item[sample.SAMPLE_TOKEN])
    assert sd["width"] == 1600 and sd["height"] == 900
    assert item[sample.K][0, 0].item() == pytest.approx(
        ds.nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])["camera_intrinsic"][0][0] * 0.36, rel=1e-5
    )
    assert 0.0 < float(item[sample.TRANSLATION_NEXT].norm()) < 20.0  # key frame to key frame, 0.5 s


def test_hsv_to_rgb_picks_each_sectors_channels_as_the_textbook_table_does():
    """The gather implementation against the six-sector table written out (masked writes, the previous code): the
    same values bit for bit, for hues in every sector and at the sector edges (the augmentation's bytes are kept)."""
    g = torch.Generator().manual_seed(4)
    hsv = torch.rand(3, 40, 60, generator=g)
    hsv[0, 0, :7] = torch.tensor([0.0, 1 / 6, 2 / 6, 3 / 6, 4 / 6, 5 / 6, 0.999999])
    h, s, v = hsv.unbind(-3)
    i = torch.floor(h * 6.0)
    f = h * 6.0 - i
    i = i.long() % 6
    p, q, t = v * (1.0 - s), v * (1.0 - s * f), v * (1.0 - s * (1.0 - f))
    want = torch.zeros_like(hsv)
    for k, rgb in enumerate([(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)]):
        want = torch.where((i == k).unsqueeze(-3), torch.stack(rgb), want)
    assert torch.equal(hsv_to_rgb(hsv), want)
    assert torch.equal(hsv_to_rgb(torch.tensor([[[0.5]], [[1.0]], [[0.8]]])), torch.tensor([[[0.0]], [[0.8]], [[0.8]]]))
