"""Known-answer tests of r4dyn.radar (R4Dyn radar supervision and radar input)."""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from r4dyn.losses import radar_loss
from r4dyn.radar import (
    INPUT_SWEEP_OFFSETS,
    NUM_INPUT_SWEEPS,
    NUM_SUPERVISION_SWEEPS,
    SUPERVISION_SWEEP_OFFSETS,
    accumulate_sweeps,
    bilateral_association,
    clutter_removal,
    domain_sigmas,
    duplicate_points,
    filter_radar,
    is_supervision_category,
    minpool_filter,
    nuscenes_radar_sweeps,
    object_focus,
    prepare_supervision,
    project_boxes_2d,
    project_radar,
    radar_input_depth,
    rgb_to_intensity,
    sparse_depth_image,
    window_starts,
)
from r4dyn.radar.expand import box_pixel_ranges
from r4dyn.radar.targets import depth_gradient_target, stack_association_maps
from simradar.geometry import invert_transform, make_transform, transform_from_xyz_yaw
from simradar.io.nuscenes import T_global_from_sensor
from simradar.io.pcd import RADAR_DTYPE

# Radar frame (x forward, y left, z up) to camera frame (x right, y down, z forward), no offset.
R_CAM_FROM_RADAR = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
T_CAM_FROM_RADAR = make_transform(R_CAM_FROM_RADAR, [0.0, 0.0, 0.0])
K576 = np.array([[360.0, 0.0, 288.0], [0.0, 360.0, 160.0], [0.0, 0.0, 1.0]])
SIZE = (576, 320)


def records(xyz, v=None) -> np.ndarray:
    """Radar records that pass the devkit default filters (ambig_state 3)."""
    xyz = np.asarray(xyz, float).reshape(-1, 3)
    r = np.zeros(len(xyz), dtype=RADAR_DTYPE)
    r["x"], r["y"], r["z"] = xyz.T
    r["ambig_state"] = 3
    if v is not None:
        v = np.asarray(v, float).reshape(-1, 2)
        r["vx_comp"], r["vy_comp"] = v.T
    return r


# ----------------------------------------------------------------------------------- accumulation


def test_sweep_constants():
    assert SUPERVISION_SWEEP_OFFSETS == (-3, -2, -1, 0, 1, 2, 3) and NUM_SUPERVISION_SWEEPS == 7
    assert INPUT_SWEEP_OFFSETS == (-3, -2, -1, 0) and NUM_INPUT_SWEEPS == 4


def test_doppler_compensation_static_ego():
    past = records([[10.0, 2.0, 0.5]], [[5.0, -1.0]])
    future = records([[10.0, 2.0, 0.5]], [[5.0, -1.0]])
    acc = accumulate_sweeps([(past, np.eye(4), 0.1), (future, np.eye(4), -0.1)])
    # 0.1 s in the past at 5 m/s: 0.5 m further along x at the reference time; future: 0.5 m back.
    np.testing.assert_allclose(acc.points[0], [10.5, 1.9, 0.5], atol=1e-6)
    np.testing.assert_allclose(acc.points[1], [9.5, 2.1, 0.5], atol=1e-6)
    np.testing.assert_array_equal(acc.sweep_index, [0, 1])
    np.testing.assert_allclose(acc.velocity, [[5.0, -1.0, 0.0], [5.0, -1.0, 0.0]], atol=1e-6)


def test_accumulation_applies_pose_after_compensation():
    T = transform_from_xyz_yaw(1.0, 2.0, 0.3, math.pi / 2)  # sweep frame rotated 90 deg, shifted
    acc = accumulate_sweeps([(records([[1.0, 0.0, 0.0]], [[5.0, 0.0]]), T, 0.1)])
    # compensated (1.5, 0, 0) in the sweep frame -> rotated (0, 1.5, 0) + (1, 2, 0.3)
    np.testing.assert_allclose(acc.points[0], [1.0, 3.5, 0.3], atol=1e-9)
    np.testing.assert_allclose(acc.velocity[0], [0.0, 5.0, 0.0], atol=1e-9)


def test_accumulation_default_filter_and_nan():
    r = records([[5.0, 0, 0], [6.0, 0, 0], [np.nan, 0, 0]])
    r["ambig_state"][1] = 0  # fails the devkit's default filter
    assert len(accumulate_sweeps([(r, np.eye(4), 0.0)])) == 1
    assert len(accumulate_sweeps([(r, np.eye(4), 0.0)], use_default_filter=False)) == 2
    assert len(accumulate_sweeps([])) == 0


def test_projection():
    pts = np.array([[10.0, 0.0, 0.0], [10.0, 1.0, -0.5], [-5.0, 0.0, 0.0], [10.0, 30.0, 0.0]])
    proj = project_radar(pts, T_CAM_FROM_RADAR, K576, SIZE)
    np.testing.assert_array_equal(proj.index, [0, 1])  # behind the camera / outside the image dropped
    np.testing.assert_allclose(proj.uv, [[288.0, 160.0], [288.0 - 36.0, 160.0 + 18.0]])
    np.testing.assert_allclose(proj.depth, [10.0, 10.0])


# ----------------------------------------------------------------------------------- filtering


def test_clutter_removal_keeps_near_point():
    boxes = np.array([[0.0, 0.0, 100.0, 100.0]])
    uv = np.array([[50.0, 80.0], [60.0, 80.0], [70.0, 90.0], [150.0, 50.0]])
    depth = np.array([10.0, 15.0, 11.9, 5.0])  # 4th is background
    np.testing.assert_array_equal(clutter_removal(uv, depth, boxes, beta_m=2.0), [0, 2])
    np.testing.assert_array_equal(clutter_removal(uv[:2], depth[:2], boxes), [0])


def test_object_focus():
    boxes = np.array([[0.0, 0.0, 100.0, 100.0], [200.0, 0.0, 300.0, 100.0], [250.0, 50.0, 350.0, 150.0]])
    uv = np.array([
        [50.0, 80.0],   # 0 kept: lower half, central, box 0
        [50.0, 20.0],   # 1 upper half
        [10.0, 80.0],   # 2 left 20 %
        [95.0, 80.0],   # 3 right 20 %
        [150.0, 50.0],  # 4 background
        [275.0, 95.0],  # 5 in boxes 1 and 2 (overlap)
        [300.0, 140.0],  # 6 kept: box 2 only, lower half, central
        [250.0, 99.0],  # 7 box 1 central lower half, but also inside box 2 -> overlap
        [20.0, 50.0],   # 8 exactly on the limits (u = u0 + 0.2 w, v = v0 + 0.5 h): kept
    ])
    idx, box = object_focus(uv, boxes)
    np.testing.assert_array_equal(idx, [0, 6, 8])
    np.testing.assert_array_equal(box, [0, 2, 0])


def test_filter_radar_composition():
    boxes = np.array([[0.0, 0.0, 100.0, 100.0]])
    uv = np.array([[50.0, 80.0], [55.0, 85.0], [50.0, 10.0]])
    # the upper-half point sets d_min = 10 m before object focus drops it (paper order), so 12.5 m fails
    # (it would pass with object focus first: d_min = 11 m)
    depth = np.array([11.0, 12.5, 10.0])
    idx, box = filter_radar(uv, depth, boxes)
    np.testing.assert_array_equal(idx, [0])
    np.testing.assert_array_equal(box, [0])


def test_project_boxes_2d():
    K = np.array([[100.0, 0, 50], [0, 100.0, 50], [0, 0, 1]])

    def cube(z0, z1):
        return np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (z0, z1)], float)

    boxes, valid = project_boxes_2d(np.stack([cube(4, 6), cube(-2, 4), cube(-5, -3)]), np.eye(4), K, (100, 100))
    np.testing.assert_allclose(boxes[0], [25, 25, 75, 75])
    np.testing.assert_allclose(boxes[1], [-0.5, -0.5, 99.5, 99.5])  # cut at the near plane, clipped to the image's
    # extent (pixel centres at integers: 100 pixels span [-0.5, 99.5])
    np.testing.assert_array_equal(valid, [True, True, False])
    assert is_supervision_category("vehicle.bus.rigid") and is_supervision_category("human.pedestrian.adult")
    assert not is_supervision_category("movable_object.barrier") and not is_supervision_category("animal")


# ----------------------------------------------------------------------------------- expansion


def test_duplication_rows():
    boxes = np.array([[0.0, 0.0, 10.0, 10.0], [100.0, 50.0, 200.0, 110.0]])
    uv, d, bi, src = duplicate_points([[150.0, 100.0]], [12.0], [1], boxes)
    np.testing.assert_allclose(uv, [[150.0, 100.0], [150.0, 80.0], [150.0, 90.0]])  # middle 80, lower third 90
    np.testing.assert_allclose(d, [12.0, 12.0, 12.0])
    np.testing.assert_array_equal(bi, [1, 1, 1])
    np.testing.assert_array_equal(src, [0, 0, 0])


def test_domain_sigmas():
    boxes = np.array([[100.0, 20.0, 300.0, 120.0]])  # 200 x 100
    sig = domain_sigmas([[200.0, 100.0], [120.0, 70.0]], [0, 0], boxes)
    # s = 100/100 * 80/100 = 0.8 -> (1.5*0.8*100, 1.5*0.8*50); s = 20/100 * 50/100 = 0.1
    np.testing.assert_allclose(sig, [[120.0, 60.0], [15.0, 7.5]])


def test_bilateral_weights_constant_image():
    H, W = 160, 400
    intensity = np.full((H, W), 0.5, np.float32)
    boxes = np.array([[99.5, 19.5, 299.5, 119.5]])  # edges between pixels (centres at integers)
    maps = bilateral_association([[199.5, 99.5]], [15.0], [0], boxes, intensity)
    assert maps.weight[100, 200] == pytest.approx(1.0)  # own pixel
    # sigma = (120, 60) px: offset (du, dv) = (60, -30) -> exp(-3600/28800 - 900/7200) = exp(-0.25)
    assert maps.weight[70, 260] == pytest.approx(math.exp(-0.25), rel=1e-5)
    assert maps.weight[100, 290] == pytest.approx(math.exp(-90.0**2 / (2 * 120.0**2)), rel=1e-5)
    # clipped to the box: zero outside (columns 100..299, rows 20..119)
    assert maps.weight[100, 99] == 0.0 and maps.weight[100, 300] == 0.0 and maps.weight[19, 200] == 0.0
    assert maps.weight[120, 200] == 0.0 and maps.weight[119, 200] > 0.0
    # binary map: the part of the ellipse du^2/(2 120^2) + dv^2/(2 60^2) < ln 2 inside the box
    rows, cols = np.mgrid[0:H, 0:W]
    ell = (cols - 200.0) ** 2 / (2 * 120.0**2) + (rows - 100.0) ** 2 / (2 * 60.0**2) < math.log(2.0)
    inside = (cols >= 100) & (cols < 300) & (rows >= 20) & (rows < 120)
    np.testing.assert_array_equal(maps.mask, ell & inside)
    assert maps.mask.sum() > 10000
    np.testing.assert_array_equal(np.unique(maps.assoc[maps.mask]), [0])
    assert (maps.assoc[~maps.mask] == -1).all()
    assert (maps.source_pixel[maps.mask] == 100 * W + 200).all()
    assert (maps.radar_depth[maps.mask] == 15.0).all() and (maps.radar_depth[~maps.mask] == 0).all()


def test_bilateral_range_term_and_argmax():
    H, W = 160, 400
    intensity = np.full((H, W), 0.5, np.float32)
    intensity[:, 250:] = 0.55  # delta I = 0.05 -> range exponent 0.05^2 / (2 * 0.1^2) = 0.125 (defaults)
    intensity[:, 100:120] = 0.9  # delta I = 0.4 -> exponent 8: excluded from W
    boxes = np.array([[99.5, 19.5, 299.5, 119.5], [299.5, 19.5, 399.5, 119.5]])  # edges between pixels
    maps = bilateral_association([[199.5, 99.5]], [15.0], [0], boxes, intensity)
    assert maps.weight[100, 260] == pytest.approx(math.exp(-3600 / 28800 - 0.125), rel=1e-5)
    assert not maps.mask[:, 100:120].any() and maps.weight[100, 110] == pytest.approx(
        math.exp(-90.0**2 / 28800 - 8.0), rel=1e-4)
    # the same with an explicit scale: only sigma_r / intensity_scale matters
    alt = bilateral_association([[199.5, 99.5]], [15.0], [0], boxes, intensity, sigma_r=0.1, intensity_scale=1.0)
    np.testing.assert_allclose(alt.weight, maps.weight, rtol=1e-5)
    # two points in one box: each pixel goes to the larger w; the second box's pixels stay empty
    two = bilateral_association([[149.5, 99.5], [249.5, 99.5]], [15.0, 14.0], [0, 0], boxes,
                                np.full((H, W), 0.5, np.float32))
    assert two.assoc[100, 160] == 0 and two.assoc[100, 240] == 1
    assert two.radar_depth[100, 240] == 14.0 and not two.mask[:, 300:].any()
    # RGB input: squared L2 over the channels
    rgb = np.stack([intensity] * 3, axis=-1)
    col = bilateral_association([[199.5, 99.5]], [15.0], [0], boxes, rgb)
    assert col.weight[100, 260] == pytest.approx(math.exp(-3600 / 28800 - 3 * 0.125), rel=1e-5)


def test_rgb_to_intensity():
    img = np.zeros((2, 2, 3), np.uint8)
    img[0, 0] = 255
    img[1, 1] = (255, 0, 0)
    np.testing.assert_allclose(rgb_to_intensity(img), [[1.0, 0.0], [0.0, 0.299]], atol=1e-6)


# ----------------------------------------------------------------------------------- targets


def toy_maps():
    src = torch.full((1, 4, 4), -1, dtype=torch.long)
    dep = torch.zeros((1, 4, 4))
    msk = torch.zeros((1, 4, 4), dtype=torch.bool)
    msk[0, 1:3, 1:3] = True
    src[0, 1:3, 1:3] = 1 * 4 + 2  # radar pixel (row 1, col 2)
    dep[0, 1:3, 1:3] = 20.0
    msk[0, 3, 0:2] = True
    src[0, 3, 0:2] = 3 * 4 + 0  # radar pixel (row 3, col 0)
    dep[0, 3, 0:2] = 20.0
    return src, dep, msk


def test_gradient_preserving_target_known_answer():
    pred = (torch.arange(16, dtype=torch.float32).reshape(1, 1, 4, 4) + 10.0).requires_grad_(True)
    src, dep, msk = toy_maps()
    target, mask = depth_gradient_target(pred, src, dep, msk)
    # Delta_1 = 20 - pred(1,2) = 20 - 16 = 4; Delta_2 = 20 - pred(3,0) = 20 - 22 = -2
    expected = torch.zeros(1, 1, 4, 4)
    expected[0, 0, 1, 1:3] = torch.tensor([15.0, 16.0]) + 4.0
    expected[0, 0, 2, 1:3] = torch.tensor([19.0, 20.0]) + 4.0
    expected[0, 0, 3, 0:2] = torch.tensor([22.0, 23.0]) - 2.0
    torch.testing.assert_close(target, expected)
    assert not target.requires_grad and mask.shape == (1, 1, 4, 4) and mask.sum() == 6
    # L_r = mean over the 6 pixels of W (r4dyn.losses.radar_loss reads the paper's N that way)
    loss = radar_loss(pred, target, mask)
    assert loss.item() == pytest.approx((4 * 4 + 2 * 2) / 6)
    loss.backward()
    # gradient only through D_hat(p) of |D_hat - D|: -1/6 where D_hat < D, +1/6 where D_hat > D
    grad = torch.zeros(1, 1, 4, 4)
    grad[0, 0, 1:3, 1:3] = -1.0 / 6
    grad[0, 0, 3, 0:2] = 1.0 / 6
    torch.testing.assert_close(pred.grad, grad)


def test_targets_from_association_maps():
    H, W = 160, 400
    boxes = np.array([[100.0, 20.0, 300.0, 120.0]])
    maps = bilateral_association([[200.0, 100.0]], [15.0], [0], boxes, np.full((H, W), 0.5, np.float32))
    src, dep, msk = stack_association_maps([maps, maps])
    pred = torch.rand(2, 1, H, W) * 5 + 10
    target, mask = depth_gradient_target(pred, src, dep, msk)
    delta = 15.0 - pred[:, :, 100, 200]
    m = mask[:, 0]
    torch.testing.assert_close(target[:, 0][m], (pred[:, 0] + delta[:, :, None])[m])
    assert (target[~mask] == 0).all() and torch.allclose(target[:, 0, 100, 200], torch.tensor([15.0, 15.0]))
    with pytest.raises(ValueError):
        depth_gradient_target(torch.zeros(2, 1, 8, 8), src, dep, msk)


# ----------------------------------------------------------------------------------- radar input


def test_window_starts():
    s = window_starts(576, 8, 3)
    assert s[0] == 0 and s[1] == 3 and s[-1] == 568 and s[-2] == 567
    np.testing.assert_array_equal(window_starts(320, 320, 3), [0])
    np.testing.assert_array_equal(window_starts(200, 320, 3), [0])  # taller than the image: cut


def test_minpool_filter_depth_tolerance():
    uv = np.array([[100.5, 150.0], [103.5, 200.0], [104.5, 250.0], [300.0, 100.0]])
    depth = np.array([10.0, 13.0, 11.0, 30.0])  # 3 m behind -> noise; 1 m behind -> kept; alone -> kept
    np.testing.assert_array_equal(minpool_filter(uv, depth, SIZE), [True, False, True, True])


def test_minpool_filter_any_window_flags():
    # col 7 lies in windows starting at 0, 3 and 6; only the one at 0 also holds the near point at col 0:
    # that single window flags it, so it is removed (ANY rule). Col 9 (windows 3, 6, 9) never meets it.
    uv = np.array([[0.0, 9.5], [7.0, 299.5], [9.0, 199.5]])  # pixels (0, 10), (7, 300), (9, 200): floor(uv + 0.5)
    depth = np.array([10.0, 14.0, 14.0])
    np.testing.assert_array_equal(minpool_filter(uv, depth, SIZE), [True, False, True])
    # with a 4 px wide window the near point at col 0 and col 7 never share one
    np.testing.assert_array_equal(minpool_filter(uv, depth, SIZE, window_hw=(320, 4)), [True, True, True])
    # images taller than the window: rows slide too; 400 rows apart never share a 320-row window
    uv2 = np.array([[5.0, 9.5], [5.0, 409.5], [5.0, 299.5]])
    np.testing.assert_array_equal(minpool_filter(uv2, [10.0, 14.0, 14.0], (576, 500)), [True, True, False])


def test_sparse_depth_image():
    # pixel floor(uv + 0.5): (10, 5) twice (the nearer wins), (0, 0), (575, 319); 575.5 and -0.6 fall outside
    uv = np.array([[9.7, 5.2], [10.4, 4.6], [-0.5, -0.5], [575.4, 319.4], [575.5, 10.0], [-0.6, 3.0]])
    img = sparse_depth_image(uv, [12.0, 9.0, 3.0, 40.0, 5.0, 6.0], SIZE)
    assert img.shape == (320, 576) and img.dtype == np.float32
    assert img[5, 10] == 9.0 and img[0, 0] == 3.0 and img[319, 575] == 40.0
    assert np.count_nonzero(img) == 3


def test_radar_input_depth_end_to_end():
    # three sweeps: a target at 20 m moving 10 m/s away, seen 0.2 s and 0.1 s in the past and now; a
    # see-through point 5 m behind it in the same column is min-pooled away.
    s0 = records([[18.0, 0.0, 0.0]], [[10.0, 0.0]])
    s1 = records([[19.0, 0.0, 0.0]], [[10.0, 0.0]])
    s2 = records([[20.0, 0.0, 0.0], [25.0, -0.5, 0.0]], [[10.0, 0.0], [0.0, 0.0]])
    img = radar_input_depth([(s0, np.eye(4), 0.2), (s1, np.eye(4), 0.1), (s2, np.eye(4), 0.0)], T_CAM_FROM_RADAR,
                            K576, SIZE)
    assert np.count_nonzero(img) == 1 and img[160, 288] == pytest.approx(20.0)


# ----------------------------------------------------------------------------------- pipeline + timing


def synthetic_sample(seed: int = 0, n_boxes: int = 10):
    """~400 accumulated points from 7 sweeps, n_boxes object boxes around some of them, textured image."""
    rng = np.random.default_rng(seed)
    H, W = SIZE[1], SIZE[0]
    objects = np.column_stack([rng.uniform(8, 50, n_boxes), rng.uniform(-8, 8, n_boxes)])
    sweeps = []
    for k in range(7):
        xyz = np.column_stack([rng.uniform(5, 70, 37), rng.uniform(-20, 20, 37), rng.uniform(-0.3, 0.3, 37)])
        obj = np.repeat(objects, 2, axis=0) + rng.normal(0, [0.5, 0.4], (2 * n_boxes, 2))
        xyz = np.vstack([xyz, np.column_stack([obj, rng.uniform(-0.3, 0.3, len(obj))])])
        r = records(xyz, rng.normal(0, 2.0, (len(xyz), 2)))
        sweeps.append((r, transform_from_xyz_yaw((k - 3) * 0.4, 0.0, 0.0, 0.0), (3 - k) * 0.077))
    boxes = []
    for x, y in objects:
        u = 288.0 - 360.0 * y / x
        bw, bh = 360.0 * 2.0 / x, 360.0 * 1.6 / x
        boxes.append([u - bw / 2, 160.0 - bh * 0.6, u + bw / 2, 160.0 + bh * 0.4])
    boxes = np.clip(np.array(boxes), 0, [W, H, W, H])
    rows, cols = np.mgrid[0:H, 0:W]
    intensity = (0.45 + 0.05 * np.sin(cols / 7.0) * np.cos(rows / 5.0) + rng.normal(0, 0.02, (H, W))).astype(np.float32)
    return sweeps, boxes, intensity


def test_prepare_supervision_timing():
    sweeps, boxes, intensity = synthetic_sample()
    n_acc = len(accumulate_sweeps(sweeps))
    assert 350 <= n_acc <= 450
    maps = prepare_supervision(sweeps, T_CAM_FROM_RADAR, K576, boxes, intensity)
    assert maps.mask.any() and len(maps.depth) >= 9
    times = []
    for _ in range(15):
        t0 = time.perf_counter()
        prepare_supervision(sweeps, T_CAM_FROM_RADAR, K576, boxes, intensity)
        times.append(time.perf_counter() - t0)
    ms = 1e3 * float(np.median(times))
    print(f"prepare_supervision: {ms:.2f} ms/sample ({n_acc} points, {len(boxes)} boxes, {len(maps.depth)} R_df+dup)")
    assert ms < 30.0  # 10 ms target on one idle core; loose here for loaded CI machines


# ----------------------------------------------------------------------------------- real nuScenes data


def test_real_nuscenes_scene_0523():
    root = os.environ.get("R4DYN_REAL_DATA")
    if not root:
        pytest.skip("R4DYN_REAL_DATA not set")
    dataroot = Path(root) / "nuscenes-scene-0523"
    if not dataroot.is_dir():
        pytest.skip(f"{dataroot} missing")
    from nuscenes.nuscenes import NuScenes
    from PIL import Image

    nusc = NuScenes(version="v1.0-mini", dataroot=str(dataroot), verbose=False)
    sample = nusc.sample[20]  # mid-scene: 3 key frames on either side
    rtok, ctok = sample["data"]["RADAR_FRONT"], sample["data"]["CAM_FRONT"]
    sweeps = nuscenes_radar_sweeps(nusc, rtok, SUPERVISION_SWEEP_OFFSETS)
    assert len(sweeps) == 7
    dts = [dt for _, _, dt in sweeps]
    assert dts[3] == 0.0 and all(a > b for a, b in zip(dts, dts[1:], strict=False)) and 1.0 < dts[0] < 2.0
    acc = accumulate_sweeps(sweeps)

    W, H = SIZE
    cam = nusc.get("sample_data", ctok)
    cs = nusc.get("calibrated_sensor", cam["calibrated_sensor_token"])
    K = np.array(cs["camera_intrinsic"], float)
    K[0] *= W / cam["width"]
    K[1] *= H / cam["height"]
    T_cam_from_global = invert_transform(T_global_from_sensor(nusc, ctok))
    T_cam_from_ref = T_cam_from_global @ T_global_from_sensor(nusc, rtok)
    rgb = np.asarray(Image.open(dataroot / cam["filename"]).convert("RGB").resize((W, H), Image.BILINEAR))
    intensity = rgb_to_intensity(rgb)

    anns = [nusc.get("sample_annotation", a) for a in sample["anns"]]
    corners = [nusc.get_box(a["token"]).corners().T for a in anns if is_supervision_category(a["category_name"])]
    boxes, valid = project_boxes_2d(np.stack(corners), T_cam_from_global, K, (W, H))
    boxes = boxes[valid]
    assert len(boxes) >= 3

    maps = prepare_supervision(acc, T_cam_from_ref, K, boxes, intensity)
    box_area = np.zeros((H, W), bool)
    for c0, r0, c1, r1 in box_pixel_ranges(boxes, (W, H)):
        box_area[r0:r1, c0:c1] = True
    share = float((maps.mask & box_area).sum() / box_area.sum())
    proj = project_radar(acc.points, T_cam_from_ref, K, (W, H))
    print(f"scene-0523 sample 20: {len(acc)} accumulated radar points, {len(proj)} in CAM_FRONT, {len(boxes)} boxes,"
          f" {len(maps.depth)} supervising points (with copies); W covers {maps.mask.sum()} px = {100 * share:.1f} %"
          " of the box pixels")
    assert 0.01 < share < 0.90
    assert not (maps.mask & ~box_area).any()
    d = maps.radar_depth[maps.mask]
    assert d.min() > 1.0 and d.max() < 100.0

    inp = radar_input_depth(nuscenes_radar_sweeps(nusc, rtok, INPUT_SWEEP_OFFSETS), T_cam_from_ref, K, (W, H))
    assert 10 < np.count_nonzero(inp) <= len(proj)


def test_empty_inputs():
    no_pts, no_boxes = np.zeros((0, 2)), np.zeros((0, 4))
    box = np.array([[0.0, 0.0, 10.0, 10.0]])
    assert len(clutter_removal(no_pts, np.zeros(0), box)) == 0
    assert len(clutter_removal([[5.0, 5.0]], [3.0], no_boxes)) == 0
    assert len(object_focus([[5.0, 5.0]], no_boxes)[0]) == 0
    assert len(duplicate_points(no_pts, np.zeros(0), np.zeros(0, np.int64), box)[0]) == 0
    maps = bilateral_association(no_pts, np.zeros(0), np.zeros(0, np.int64), box, np.zeros((20, 30), np.float32))
    assert not maps.mask.any() and (maps.assoc == -1).all() and maps.weight.max() == 0.0
    assert project_boxes_2d(np.zeros((0, 8, 3)), np.eye(4), K576, SIZE)[0].shape == (0, 4)
    assert len(minpool_filter(no_pts, np.zeros(0), SIZE)) == 0
    assert not sparse_depth_image(no_pts, np.zeros(0), SIZE).any()
    sweeps, _, intensity = synthetic_sample()
    assert not prepare_supervision(sweeps, T_CAM_FROM_RADAR, K576, no_boxes, intensity).mask.any()
