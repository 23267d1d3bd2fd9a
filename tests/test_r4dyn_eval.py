"""Hand-computed checks of r4dyn.eval (metrics, class groups, conditions, report)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from r4dyn.eval import (
    GROUPS,
    LIDARSEG_NAMES,
    MetricAccumulator,
    class_bar_chart,
    condition_of,
    depth_metrics,
    eigen_crop_mask,
    group_masks,
)

GT = np.array([2.0, 5.0, 10.0, 30.0])


def test_perfect_prediction() -> None:
    m = depth_metrics(GT, GT.copy())
    for k in ("abs_rel", "sq_rel", "rmse", "rmse_log"):
        assert m[k] == pytest.approx(0.0, abs=1e-12)
    assert m["d1"] == m["d2"] == m["d3"] == 1.0


def test_twice_gt() -> None:
    m = depth_metrics(GT, 2 * GT)
    assert m["abs_rel"] == pytest.approx(1.0)
    assert m["sq_rel"] == pytest.approx(GT.mean())
    assert m["rmse"] == pytest.approx(math.sqrt(np.mean(GT**2)))
    assert m["rmse_log"] == pytest.approx(math.log(2))
    # thresh = 2 exceeds 1.25, 1.25^2 = 1.5625 and 1.25^3 = 1.953125
    assert m["d1"] == m["d2"] == m["d3"] == 0.0
    m = depth_metrics(GT, 1.5 * GT)  # 1.25 < 1.5 < 1.5625
    assert m["d1"] == 0.0 and m["d2"] == 1.0 and m["d3"] == 1.0
    m = depth_metrics(GT, GT / 1.9)  # thresh 1.9 from the gt/pred side: only d3
    assert (m["d1"], m["d2"], m["d3"]) == (0.0, 0.0, 1.0)


def test_median_scaling_fixes_scale() -> None:
    m = depth_metrics(GT, 2 * GT, median_scaling=True)
    assert m["abs_rel"] == pytest.approx(0.0, abs=1e-12)
    assert m["d1"] == 1.0


def test_the_models_own_scale_is_recorded_before_any_scaling() -> None:
    """raw_ratios: median(GT) / median(prediction) per image whether or not the metrics are median-scaled (eval
    prints their median: the prediction's scale, which a median-scaled table hides)."""
    for scaling in (False, True):
        acc = MetricAccumulator(median_scaling=scaling)
        acc.add(GT, GT / 2.0)  # half the depth: a ratio of 2
        acc.add(GT, GT * 4.0)  # four times: 0.25
        assert acc.raw_ratios == pytest.approx([2.0, 0.25])
        assert acc.ratios == (pytest.approx([2.0, 0.25]) if scaling else [1.0, 1.0])


def test_clip_and_gt_range() -> None:
    # gt 0 and 100 are dropped (not in (1e-3, 80)); pred 200 clipped to 80 at gt 40.
    gt = np.array([0.0, 100.0, 40.0, 10.0])
    pred = np.array([5.0, 5.0, 200.0, 10.0])
    m = depth_metrics(gt, pred)
    assert m["abs_rel"] == pytest.approx((40.0 / 40.0 + 0.0) / 2)
    assert m["rmse"] == pytest.approx(math.sqrt(40.0**2 / 2))
    # small predictions clipped to 1e-3
    m = depth_metrics(np.array([1.0]), np.array([-3.0]))
    assert m["abs_rel"] == pytest.approx(1.0 - 1e-3)
    # median scaling happens before clipping: ratio = 10/1 -> pred 1*10 = 10 exact, 100*10 clipped to 80
    m = depth_metrics(np.array([10.0, 10.0, 50.0]), np.array([1.0, 1.0, 100.0]), median_scaling=True)
    assert m["abs_rel"] == pytest.approx((30.0 / 50.0) / 3)
    with pytest.raises(ValueError):
        depth_metrics(np.array([0.0, 90.0]), np.array([1.0, 1.0]))


def test_per_image_average_not_pooled() -> None:
    acc = MetricAccumulator()
    acc.add(np.array([10.0]), np.array([20.0]))  # abs_rel 1
    acc.add(np.full(3, 10.0), np.full(3, 10.0))  # abs_rel 0
    assert acc.metrics("all")["abs_rel"] == pytest.approx(0.5)
    assert acc.count("all") == (2, 4)
    pooled = MetricAccumulator(mode="points")
    pooled.add(np.array([10.0]), np.array([20.0]))
    pooled.add(np.full(3, 10.0), np.full(3, 10.0))
    assert pooled.metrics("all")["abs_rel"] == pytest.approx(0.25)
    assert pooled.metrics("all")["rmse"] == pytest.approx(math.sqrt(100.0 / 4))


def test_groups_average_over_images_having_the_class() -> None:
    acc = MetricAccumulator()
    gt = np.array([10.0, 10.0])
    acc.add(gt, np.array([20.0, 10.0]), {"Cars": np.array([True, False])}, subsets=("all", "night"))
    acc.add(gt, gt.copy(), {"Cars": np.array([False, False])}, subsets=("all", "day-clear"))
    assert acc.metrics("all", "Cars")["abs_rel"] == pytest.approx(1.0)  # only image 1 has cars
    assert acc.count("all", "Cars") == (1, 1)
    assert acc.metrics("all", "All")["abs_rel"] == pytest.approx(0.25)
    assert acc.metrics("day-clear", "All")["abs_rel"] == pytest.approx(0.0)
    assert math.isnan(acc.metrics("rain", "All")["abs_rel"])
    assert set(acc.result("all")) == {"All", "Cars"}


def test_group_ratio_from_whole_image() -> None:
    acc = MetricAccumulator(median_scaling=True)
    gt = np.array([10.0, 10.0, 10.0])
    pred = np.array([5.0, 5.0, 10.0])  # ratio 2 from the whole image -> car point at 20
    ratio = acc.add(gt, pred, {"Cars": np.array([False, False, True])})
    assert ratio == pytest.approx(2.0)
    assert acc.metrics("all", "Cars")["abs_rel"] == pytest.approx(1.0)


def test_eigen_crop_mask() -> None:
    m = eigen_crop_mask(375, 1242)
    assert m.shape == (375, 1242) and m.dtype == bool
    rows = np.flatnonzero(m.any(axis=1))
    cols = np.flatnonzero(m.any(axis=0))
    assert (rows[0], rows[-1] + 1) == (153, 371)
    assert (cols[0], cols[-1] + 1) == (44, 1197)
    assert m.sum() == (371 - 153) * (1197 - 44)


def test_group_masks_by_name() -> None:
    cats = [
        "vehicle.car",
        "vehicle.car",
        "vehicle.bicycle",
        "movable_object.trafficcone",
        "flat.driveable_surface",
        "human.pedestrian.adult",
        "vehicle.ego",
        "vehicle.bus.rigid",
    ]
    attrs = ["vehicle.parked", "vehicle.moving", "cycle.with_rider", "", "", "pedestrian.moving", "", "vehicle.stopped"]
    g = group_masks(np.array(cats), np.array(attrs))
    assert set(g) == set(GROUPS)
    parked, moving, bike, cone, road, ped, ego, bus = range(8)
    assert g["Cars"][parked] and g["Vehicles"][parked] and not g["NP-Cars"][parked]
    assert g["NP-Cars"][moving] and g["NP-Vehicles"][moving]
    assert g["Vehicles"][bike] and not g["Cars"][bike] and not g["NP-Vehicles"][bike]
    assert g["Objects"][cone] and not g["Other"][cone]
    assert g["Other"][road] and g["Other"][ego] and not g["Vehicles"][ego]
    assert g["Pedestrians"][ped]
    assert g["Buses"][bus] and g["NP-Vehicles"][bus] and not g["NP-Cars"][bus]
    # every point is in exactly one of the top-level groups
    top = g["Vehicles"].astype(int) + g["Pedestrians"] + g["Objects"] + g["Other"]
    assert (top == 1).all()


def test_group_masks_by_index() -> None:
    assert len(LIDARSEG_NAMES) == 32
    assert LIDARSEG_NAMES[17] == "vehicle.car" and LIDARSEG_NAMES[13] == "static_object.bicycle_rack"
    g = group_masks(np.array([17, 13, 24, 21], dtype=np.uint8), np.array(["vehicle.stopped", "", "", ""]))
    assert g["NP-Cars"].tolist() == [True, False, False, False]
    assert g["Objects"].tolist() == [False, True, False, False]
    assert g["Motorcycles"].tolist() == [False, False, False, True]
    g = group_masks(np.array([5]), index_table={5: "vehicle.truck"})
    assert g["Trucks"].tolist() == [True]


def test_condition_of() -> None:
    assert condition_of("Night, parking lot") == "night"
    assert condition_of("Rain, intersection") == "rain"
    assert condition_of("Nice day") == "day-clear"


def test_bar_chart_png() -> None:
    results = {"A": {"Cars": {"abs_rel": 0.2}, "Other": {"abs_rel": 0.1}}, "B": {"Cars": {"abs_rel": 0.15}}}
    png = class_bar_chart(results, "abs_rel")
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    with_counts = class_bar_chart(results, "abs_rel", points={"Cars": 1200, "Other": 0})
    assert with_counts[:8] == b"\x89PNG\r\n\x1a\n" and with_counts != png
    from r4dyn.eval.report import tick_labels

    assert tick_labels(["Cars", "Other"], {"Cars": 1200}) == ["Cars\nn=1200", "Other\nn=0"]
    assert tick_labels(["Cars"]) == ["Cars"]


def test_ground_truth_keeps_the_nearest_point_of_a_pixel() -> None:
    """Monodepth2's GT keeps the smallest depth where several LiDAR points fall on one pixel (the surface the camera
    sees); points outside (min, max) depth or the grid are dropped, and equal depths keep the lower index."""
    from r4dyn.eval.groundtruth import project_to_grid

    K = np.array([[10.0, 0.0, 2.0], [0.0, 10.0, 2.0], [0.0, 0.0, 1.0]])  # 5x5 grid, principal point at pixel (2, 2)
    points_cam = np.array([[0.0, 0.0, 20.0],   # 0: pixel (2, 2), behind point 1
                           [0.0, 0.0, 10.0],   # 1: pixel (2, 2), the nearest: kept
                           [1.0, 0.0, 10.0],   # 2: pixel (3, 2)
                           [2.0, 0.0, 20.0],   # 3: pixel (3, 2) too (u = 2 + 10 * 2 / 20), farther than 2
                           [0.0, 1.0, 10.0],   # 4: pixel (2, 3), tie with 5: the lower index is kept
                           [0.0, 1.0, 10.0],   # 5
                           [0.0, 0.0, 90.0],   # 6: beyond max depth 80 m
                           [9.0, 0.0, 10.0]])  # 7: u = 11, outside the grid
    idx, uv = project_to_grid(points_cam, K, (5, 5))
    assert dict(zip(map(tuple, uv.tolist()), idx.tolist(), strict=True)) == {(2, 2): 1, (3, 2): 2, (2, 3): 4}
