"""Surface physics (the road as a weak distributed scatterer) and objects the LiDAR misses, on hand-made scenes."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scenes import ROAD_Z_M, flat_road_sweep, reference_view, sweep_from, wall

from simradar.config import DetectionConfig, SimConfig, with_changes
from simradar.geometry import apply_transform, invert_transform, make_transform
from simradar.pipeline import simulate, sweep_rng
from simradar.spec import ars408
from simradar.stages.detect import cell_footprint_m2, estimate_rcs_dbsm, ground_mask
from simradar.stages.unseen import nearest_box_points, unseen_object_points
from simradar.sweep import CLASS_ID, PROV_REAL, PROV_UNSEEN_OBJECT, EgoMotion, ObjectBoxes, RadarPoints

SPEC = ars408()


def test_ground_mask_keeps_the_road_and_drops_walls_and_far_facades():
    x, y = np.meshgrid(np.arange(2.0, 30.0, 0.25), np.arange(-8.0, 8.0, 0.25))
    road = np.column_stack([x.ravel(), y.ravel(), np.full(x.size, ROAD_Z_M)])
    w = wall(20.0, y_range=(-3, 3), z_range=(ROAD_Z_M, 2.5), step_m=0.1)
    facade = np.column_stack([np.full(20, 80.0), np.linspace(-5, 5, 20), np.full(20, 4.0)])  # one ring, 4 m up
    g = ground_mask(np.concatenate([road, w, facade]), grid_m=1.0, height_m=0.2)
    n_r, n_w = len(road), len(w)
    assert g[:n_r].all()
    wall_z = w[:, 2]
    assert g[n_r:n_r + n_w][wall_z - ROAD_Z_M >= 0.2].sum() == 0  # the wall above its foot is no ground
    assert not g[n_r + n_w:].any()  # the lowest point of a far square is a facade, 4.5 m above the road level
    assert not ground_mask(road, 1.0, 0.0).any()  # height 0: the ground law is off


def test_ground_rcs_is_sigma0_sin2_grazing_times_the_cell_footprint():
    cfg = DetectionConfig(unknown_rcs_model="point")
    pts = RadarPoints.from_arrays(np.array([[10.0, 0.0, ROAD_Z_M], [10.0, 0.0, ROAD_Z_M]]),
                                  normal=[[0, 0, 1.0], [0, 0, 1.0]], intensity=[0.5, 0.5])
    rcs = estimate_rcs_dbsm(pts, cfg, SPEC, ground=np.array([True, False]))
    sin_psi = 0.5 / math.sqrt(10.0**2 + 0.5**2)
    area = 0.39 * 10.0 * math.radians(3.2)  # near beam: 0.39 m range cells, 3.2 deg azimuth cells at boresight
    assert cell_footprint_m2(SPEC, pts)[0] == pytest.approx(area)
    assert rcs[0] == pytest.approx(-28.0 + 10 * math.log10(sin_psi**2) + 10 * math.log10(area))  # about -60 dBsm
    # the same point as a point target (not ground): base + gain * reflectance + incidence, floored at -25
    assert rcs[1] == pytest.approx(max(6.0 + 5.0 + 10 * math.log10(sin_psi**2), -25.0))
    with pytest.raises(ValueError, match="radar spec"):
        estimate_rcs_dbsm(pts, cfg, None, ground=np.array([True, True]))


def _road_shares(cfg: SimConfig, sweeps: int = 12) -> tuple[float, float]:
    """(share of the direct, kept detections on vertical structure and vehicles, direct detections per sweep)."""
    sweep, _ = flat_road_sweep()
    road = vert = 0
    for s in range(sweeps):
        res = simulate(sweep, np.eye(4), EgoMotion(), reference_view(), cfg, sweep_rng(s, "flat-road"))
        p = res.provenance
        direct = p["kept"].astype(bool) & (p["provenance"] == PROV_REAL)
        on_road = (p["class_id"] < 0) & (p["elevation_m"] < ROAD_Z_M + 0.15)
        road += int((direct & on_road).sum())
        vert += int((direct & ~on_road).sum())
    return vert / max(road + vert, 1), (road + vert) / sweeps


def test_on_a_flat_open_road_vertical_structure_and_vehicles_dominate():
    """A wall 40 m ahead, three parked cars, the rest flat road (issue: >= 60 % of the real detections on vertical
    structure and vehicles); without the ground law the road takes about half of them."""
    share, per_sweep = _road_shares(SimConfig())
    assert share >= 0.6 and per_sweep > 30
    auto, _ = _road_shares(with_changes(SimConfig(), density={"density_percent": None}))  # --density auto
    assert auto >= 0.6
    off, _ = _road_shares(with_changes(SimConfig(), detection={"ground_height_m": 0.0}))
    assert off < 0.6 < share


def _boxes(centers, lidar_points, class_name="car", velocity=(0.0, 0.0, 0.0)) -> ObjectBoxes:
    k = len(centers)
    return ObjectBoxes(centers_m=np.asarray(centers, float), sizes_lwh_m=np.tile([4.5, 1.8, 1.5], (k, 1)),
                       rotations=np.tile(np.eye(3), (k, 1, 1)), class_id=np.full(k, CLASS_ID[class_name], np.int16),
                       instance=np.arange(k, dtype=np.int32), velocity_mps=np.tile(velocity, (k, 1)),
                       lidar_points=np.asarray(lidar_points))


def test_nearest_box_point_hand_computed():
    R = np.array([[[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]])  # box x along sensor y
    p = nearest_box_points(np.array([[10.0, 3.0, 0.2]]), np.array([[4.0, 2.0, 1.0]]), R, np.zeros(3))
    # the box spans x 9..11 (its width), y 1..5 (its length), z -0.3..0.7: nearest to the origin (9, 1, 0)
    np.testing.assert_allclose(p, [[9.0, 1.0, 0.0]])


def test_unseen_objects_become_candidates_only_where_the_lidar_has_no_point():
    boxes = _boxes([[82.25, 0.0, 0.0], [50.0, 2.0, 0.0], [-20.0, 0.0, 0.0]], [0, 12, 0], velocity=(-8.0, 0, 0))
    pts = unseen_object_points(boxes, np.eye(4), SPEC, max_lidar_points=0)
    # the far box (no LiDAR point) gets one point on its near face; the seen box and the one behind get none
    assert len(pts) == 1
    np.testing.assert_allclose(pts.xyz_m, [[80.0, 0.0, 0.0]])
    assert pts.provenance[0] == PROV_UNSEEN_OBJECT and pts.class_id[0] == CLASS_ID["car"] and pts.instance[0] == 0
    np.testing.assert_allclose(pts.velocity_mps, [[-8.0, 0.0, 0.0]])
    assert len(unseen_object_points(boxes, np.eye(4), SPEC, max_lidar_points=-1)) == 0


def test_an_unseen_car_is_reported_unless_a_wall_hides_it():
    """A car 80 m ahead the LiDAR has no point on, approaching at 8 m/s: the radar reports it at 80 m with its
    Doppler, marked unseen_object; behind a LiDAR-seen wall at 40 m it is hidden."""
    cfg = with_changes(SimConfig(), density={"density_percent": None}, artefacts={"ghost_fraction": 0.0,
                                                                                    "see_through_fraction": 0.0,
                                                                                    "clutter_per_sweep": 0.0})
    far = [[82.25, 0.0, 0.0]]
    side = wall(30.0, y_range=(6, 9))  # something LiDAR-seen beside, so the sweep is not empty
    seen = 0
    for s in range(20):
        sw = sweep_from([(side, None, None)])
        sw = dataclasses.replace(sw, boxes=_boxes(far, [0], velocity=(-8.0, 0, 0)))
        res = simulate(sw, np.eye(4), EgoMotion(), None, cfg, sweep_rng(s, "unseen"))
        m = res.provenance["provenance"] == PROV_UNSEEN_OBJECT
        if m.any():
            seen += 1
            r = np.hypot(res.records["x"][m], res.records["y"][m])
            assert abs(r[0] - 80.0) < 1.0 and res.records["vx_comp"][m][0] == pytest.approx(-8.0, abs=0.5)
        hidden = sweep_from([(wall(40.0, y_range=(-4, 4), z_range=(-0.6, 2.0)), None, None)])
        hidden = dataclasses.replace(hidden, boxes=_boxes(far, [0]))
        res = simulate(hidden, np.eye(4), EgoMotion(), None, cfg, sweep_rng(s, "hidden"))
        assert not (res.provenance["provenance"] == PROV_UNSEEN_OBJECT).any()
    assert seen >= 15  # a 10 dBsm car at 80 m is far above the radar-equation threshold (Swerling fluctuation aside)


# ------------------------------------------------------------------------------------------------ the static map


def test_voxel_downsample_keeps_the_first_point_of_each_voxel():
    from simradar.stages.static_map import voxel_downsample

    pts = np.array([[0.01, 0, 0], [0.05, 0.1, 0.2], [0.5, 0, 0], [-0.01, 0, 0]])
    assert voxel_downsample(pts, 0.3).tolist() == [0, 2, 3]  # -0.01 lies in the voxel left of 0


def _map_scene():
    """Current sweep: a wall 20 m ahead (azimuth -10..10 deg, 3 m high). Map: a building 90 m ahead over
    -30..30 deg (8 m high) and a pole 15 m ahead (inside the current sweep's coverage)."""
    near = wall(20.0, y_range=(-3.5, 3.5), z_range=(-0.5, 2.5), step_m=0.1)
    y = np.arange(-52.0, 52.0, 0.3)
    z = np.arange(-0.5, 8.0, 0.3)
    Y, Z = np.meshgrid(y, z)
    building = np.column_stack([np.full(Y.size, 90.0), Y.ravel(), Z.ravel()])
    pole = np.column_stack([np.full(10, 15.0), np.zeros(10), np.linspace(-0.5, 2.0, 10)])
    return near, np.concatenate([building, pole])


def test_static_map_points_come_from_beyond_the_sweeps_reach():
    from simradar.stages.static_map import static_map_points

    near, m = _map_scene()
    sw = dataclasses.replace(sweep_from([(near, None, None)]), static_map_m=m, static_map_intensity=np.full(len(m), .4))
    pts = static_map_points(sw, np.eye(4), SPEC, near)
    assert len(pts) > 0 and (pts.provenance == 6).all() and (pts.source_index == -1).all()
    assert np.all(pts.range_m > 21.0)  # the pole at 15 m is inside the current coverage: dropped
    assert np.allclose(pts.xyz_m[:, 0], 90.0) and np.allclose(pts.intensity, 0.4)
    assert not pts.velocity_mps.any()


def test_the_map_keeps_exactly_the_points_whose_hypot_range_is_past_the_reach():
    """The current sweep reaches 20 m at azimuth 0, so its bin's reach is 21 m (the 1 m margin). Map points within a
    few ulps of 21 m in that bin are kept exactly where np.hypot(x, y) > 21 m, the test the simulator's bytes were
    pinned with; sqrt(x*x + y*y), which the stage computes first, decides some of them the other way."""
    from simradar.stages.static_map import static_map_points

    rng = np.random.default_rng(3)
    az = rng.uniform(1e-4, math.radians(0.45), 4000)  # inside the 0.5 deg bin of azimuth 0
    r = 21.0 * (1.0 + rng.integers(-6, 7, len(az)) * 2.0**-52)
    m = np.column_stack([r * np.cos(az), r * np.sin(az), np.zeros(len(az))])
    want = np.hypot(m[:, 0], m[:, 1]) > 21.0
    assert (np.sqrt(m[:, 0] ** 2 + m[:, 1] ** 2) > 21.0).tolist() != want.tolist()  # the ties are there
    near = np.array([[20.0, 0.0, 0.0]])
    sw = dataclasses.replace(sweep_from([(near, None, None)]), static_map_m=m, static_map_intensity=np.zeros(len(m)))
    pts = static_map_points(sw, np.eye(4), SPEC, near)
    assert 0 < len(pts) < len(m)
    assert pts.xyz_m.tobytes() == m[want].tobytes()


def test_a_map_in_its_own_frame_is_moved_by_the_sweeps_transform():
    """The map handed over in another frame (nuScenes: global) with T_sweep_from_map gives the points of the same
    map handed over in the sweep's frame: the building at x = 90 m, whatever the map frame's pose."""
    from simradar.stages.static_map import static_map_points

    near, m = _map_scene()
    yaw = math.radians(30.0)
    T_sweep_from_map = make_transform([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0],
                                       [0, 0, 1]], [400.0, -1200.0, 3.0])
    m_map = apply_transform(invert_transform(T_sweep_from_map), m)
    inten = np.full(len(m), .4)
    here = dataclasses.replace(sweep_from([(near, None, None)]), static_map_m=m, static_map_intensity=inten)
    moved = dataclasses.replace(here, static_map_m=m_map, T_sweep_from_map=T_sweep_from_map)
    a, b = static_map_points(here, np.eye(4), SPEC, near), static_map_points(moved, np.eye(4), SPEC, near)
    assert len(a) == len(b) > 0
    np.testing.assert_allclose(b.xyz_m, a.xyz_m, atol=1e-9)
    assert np.allclose(b.xyz_m[:, 0], 90.0)


def test_the_map_fills_where_the_lidar_does_not_reach_and_stays_hidden_behind_what_it_sees():
    from simradar.sweep import PROV_STATIC_MAP

    near, m = _map_scene()
    cfg = with_changes(SimConfig(), density={"density_percent": None},
                       artefacts={"ghost_fraction": 0.0, "see_through_fraction": 0.0, "clutter_per_sweep": 0.0})
    sw = dataclasses.replace(sweep_from([(near, None, None)]), static_map_m=m, static_map_intensity=np.full(len(m), .4))
    n_map = 0
    for s in range(5):
        res = simulate(sw, np.eye(4), EgoMotion(), None, cfg, sweep_rng(s, "map"))
        mm = res.provenance["provenance"] == PROV_STATIC_MAP
        az = np.degrees(np.arctan2(res.records["y"][mm], res.records["x"][mm]))
        r = np.hypot(res.records["x"][mm], res.records["y"][mm])
        assert np.all(np.abs(r - 90.0 / np.cos(np.radians(az))) < 2.0)  # on the building's face
        assert np.all(np.abs(az) > 8.0)  # the wall at 20 m hides the building behind it
        src = res.provenance["source_index"][mm]  # numbered past the sweep's LiDAR points, one each
        assert (src >= len(sw)).all() and len(np.unique(src)) == len(src)
        n_map += int(mm.sum())
        off = simulate(sw, np.eye(4), EgoMotion(), None, with_changes(cfg, detection={"static_map_voxel_m": 0.0}),
                       sweep_rng(s, "map"))
        assert not (off.provenance["provenance"] == PROV_STATIC_MAP).any()
    assert n_map >= 5


def test_scene_static_map_matches_each_key_frame_in_its_own_frame(synth_root):
    """The map (global frame) brought into a key frame's LiDAR frame lies on that frame's own unlabelled points."""
    from scipy.spatial import cKDTree

    from simradar.io.nuscenes import open_nuscenes
    from simradar.sources.nuscenes import load_frame, scene_static_map

    nusc = open_nuscenes(synth_root, "v1.0-synth")
    scene = nusc.scene[0]
    g_xyz, g_refl = scene_static_map(nusc, scene["token"], 0.3)
    assert len(g_xyz) == len(g_refl) > 1000
    sample = nusc.get("sample", scene["first_sample_token"])
    fr = load_frame(nusc, sample["data"]["LIDAR_TOP"], (576, 320), static_map_voxel_m=0.3)
    own = fr.lidar.points_m[(fr.lidar.class_id < 0) & (np.linalg.norm(fr.lidar.points_m, axis=1) < 20.0)]
    assert fr.lidar.static_map_m is g_xyz  # the map stays global; the sweep carries its transform
    assert not g_xyz.flags.writeable and not g_refl.flags.writeable  # the cache its sweeps share
    map_lidar = apply_transform(fr.lidar.T_sweep_from_map, fr.lidar.static_map_m)
    d, _ = cKDTree(map_lidar).query(own)
    assert np.percentile(d, 99) <= 0.3 * math.sqrt(3) + 1e-6  # every own point has its voxel's representative
    labelled = fr.lidar.points_m[fr.lidar.class_id >= 0]
    if len(labelled):  # annotated objects are not in the map: their points have no map point on them
        d_obj, _ = cKDTree(map_lidar).query(labelled)
        assert np.median(d_obj) > 0.1
