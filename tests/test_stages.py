import dataclasses
import math

import numpy as np
import pytest
from scenes import box_points, flat_road_sweep, reference_view, sweep_from, wall

from simradar.config import ArtefactConfig, DetectionConfig, MeasurementConfig
from simradar.spec import ars408
from simradar.stages.clutter import make_clutter
from simradar.stages.density import (
    real_detection_targets,
    subsample_to_targets,
    weighted_sample_without_replacement,
)
from simradar.stages.detect import (
    SurfaceIndex,
    azimuth_cell,
    cell_candidates,
    cell_probes,
    cell_structure_area_m2,
    detect,
    detection_probability,
    estimate_rcs_dbsm,
    merge_clusters,
    normals_at,
    resolution_cells,
    split_object_rcs,
    with_missing_normals,
)
from simradar.stages.doppler import to_records
from simradar.stages.elevation import collapse_elevation
from simradar.stages.fov import FAR, NEAR, OUTSIDE, beam_index, fov_mask, fov_mask_azimuth_range
from simradar.stages.mount import nuscenes_default_T_radar_from_lidar, to_radar_frame
from simradar.stages.multipath import make_ghosts, mirror_across_planes
from simradar.stages.noise import add_position_noise
from simradar.stages.reporting import DYN_MOVING, DYN_ONCOMING, DYN_STATIONARY, field_tables
from simradar.stages.seethrough import make_see_through
from simradar.stages.visibility import radar_visibility_mask
from simradar.sweep import (
    CLASS_ID,
    PROV_CLUTTER,
    PROV_GHOST_DOUBLE,
    PROV_GHOST_MIRROR,
    PROV_REAL,
    PROV_SEE_THROUGH,
    EgoMotion,
    LidarSweep,
    RadarPoints,
)

SPEC = ars408()


def rng(seed=0):
    return np.random.default_rng(seed)


# --- 1. mount -------------------------------------------------------------------------------------
def test_mount_moves_points_and_rotates_velocities():
    T = np.eye(4)
    T[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]  # 90 deg yaw
    T[:3, 3] = [1.0, 2.0, 3.0]
    sw = LidarSweep.from_points(np.array([[1.0, 0, 0]]))
    sw = LidarSweep(sw.points_m, sw.intensity, np.array([[5.0, 0, 0]]), sw.class_id, sw.instance)
    p = to_radar_frame(sw, T)
    np.testing.assert_allclose(p.xyz_m, [[1.0, 3.0, 3.0]])
    np.testing.assert_allclose(p.velocity_mps, [[0.0, 5.0, 0.0]])


def test_nuscenes_default_mount_puts_lidar_behind_and_above_radar():
    # LIDAR_TOP at x 0.986, z 1.840 in ego; RADAR_FRONT at x 3.412, z 0.5: lidar origin in radar frame
    T = nuscenes_default_T_radar_from_lidar()
    np.testing.assert_allclose(T[:3, 3], [0.986 - 3.412, 0.0, 1.840 - 0.5], atol=0.02)


# --- 2. field of view ------------------------------------------------------------------------------
@pytest.mark.parametrize("xy, expected", [
    ((150.0, 0.0), FAR),          # far beam only (near reaches 100 m at boresight)
    ((50.0, 5.0), NEAR),          # both: the near beam wins
    ((100.0, 20.0), OUTSIDE),     # 11.3 deg > 9 deg and 102 m > 92.5 m (100 -> 70 m over 0..45 deg)
    ((10.0, 12.0), NEAR),         # 50.2 deg: near limit 70 - 50 * 5.2 / 15 = 52.7 m > 15.6 m
    ((15.0, 25.0), OUTSIDE),      # 59 deg: near limit 23.3 m < 29.2 m
    ((-5.0, 0.0), OUTSIDE),       # behind
])
def test_beam_membership(xy, expected):
    r = math.hypot(*xy)
    az = math.atan2(xy[1], xy[0])
    assert beam_index(SPEC, np.array([r]), np.array([az]))[0] == expected


def test_the_radars_field_of_view_is_its_widest_beams_and_its_reach_its_farthest():
    # the ARS 408: the near beam is the wide one (+-60 deg, 100 m), the far beam the long one (+-9 deg, 250 m)
    assert math.isclose(math.degrees(SPEC.half_azimuth_rad), 60.0)
    assert SPEC.half_azimuth_rad == SPEC.near.half_azimuth_rad
    assert SPEC.max_range_m == SPEC.far.max_range_m == 250.0


def test_fov_min_range_and_elevation():
    pts = np.array([[0.1, 0, 0], [10, 0, 1.0], [10, 0, 1.5], [200, 0, 0], [260, 0, 0]])
    # 1 m at 10 m is 5.7 deg (inside 7), 1.5 m is 8.5 deg (outside); 260 m beyond the far beam
    assert fov_mask(SPEC, pts).tolist() == [False, True, False, True, False]


def test_fov_mask_hands_over_the_azimuths_and_ranges_of_its_points():
    # 30 deg left at 20 m, 50 deg right at 10 m (inside the near beam), 70 deg (outside), behind, 10 deg at 5 m
    deg = np.radians([30.0, -50.0, 70.0, 180.0, 10.0])
    r = np.array([20.0, 10.0, 10.0, 10.0, 5.0])
    pts = np.column_stack([r * np.cos(deg), r * np.sin(deg), np.zeros(5)])
    mask, az, r_bev = fov_mask_azimuth_range(SPEC, pts)
    assert mask.tolist() == [True, True, False, False, True] == fov_mask(SPEC, pts).tolist()
    np.testing.assert_allclose(np.degrees(az), [30.0, -50.0, 10.0], atol=1e-9)
    assert np.array_equal(az, np.arctan2(pts[mask, 1], pts[mask, 0]))  # the very values a caller would compute
    np.testing.assert_allclose(r_bev, [20.0, 10.0, 5.0], atol=1e-9)
    assert np.array_equal(r_bev, np.sqrt(pts[mask, 0] ** 2 + pts[mask, 1] ** 2))


# --- 3. visibility ---------------------------------------------------------------------------------
def test_visibility_hides_a_wall_behind_a_nearer_wall():
    near = wall(10.0, y_range=(-2, 2), z_range=(-0.4, 0.4))
    far = wall(20.0, y_range=(-2, 2), z_range=(-0.4, 0.4))
    vis = radar_visibility_mask(np.vstack([near, far]), math.radians(0.5), math.radians(1.0), 0.5)
    assert vis[: len(near)].all()
    # the far wall's centre strip sits entirely in the near wall's angular shadow
    far_centre = np.abs(far[:, 1]) < 0.8
    assert not vis[len(near):][far_centre].any()


def test_visibility_keeps_far_points_above_an_occluder():
    near = wall(10.0, y_range=(-2, 2), z_range=(-0.4, 0.2))
    far = wall(20.0, y_range=(-1, 1), z_range=(1.5, 2.0))  # 4.3-5.7 deg up, above the near wall (<1.1 deg)
    vis = radar_visibility_mask(np.vstack([near, far]), math.radians(0.5), math.radians(1.0), 0.5)
    assert vis.all()


# --- 4. detection ----------------------------------------------------------------------------------
def test_azimuth_cells_follow_resolution_table():
    # near beam: 3.2 deg cells around boresight
    cells = azimuth_cell(SPEC.near, np.radians([0.5, 3.1, 3.3, -0.5, -3.3]))
    assert cells.tolist() == [0, 0, 1, -1, -2]


def test_points_within_range_resolution_share_a_cell():
    p = RadarPoints.from_arrays(np.array([[10.0, 0, 0], [10.1, 0, 0], [10.5, 0, 0]]))
    c = resolution_cells(SPEC, p)
    assert c[0] == c[1] != c[2]  # 0.39 m range cells: 10.0 and 10.1 in bin 25, 10.5 in bin 26


def test_cell_probes_pick_the_nearest_labelled_point_and_the_highest_one_per_cell():
    # cell 7: a labelled point at 12 m beats nearer unlabelled ones; cell 3: none labelled, the nearest (ties: the
    # lower index) and the highest (ties: the lower index); -1 (outside the FoV) is never picked
    cell = np.array([7, 3, 7, 3, 3, -1, 7, 3])
    range_m = np.array([5.0, 9.0, 12.0, 8.0, 8.0, 1.0, 14.0, 10.0])
    known = np.array([False, False, True, False, False, True, True, False])
    z_m = np.array([0.1, 0.5, 0.2, 0.7, -0.3, 9.0, 0.2, 0.7])
    rep, high = cell_probes(cell, range_m, known, z_m)
    assert rep.tolist() == [3, 2] and high.tolist() == [3, 2]  # cells ascending: 3 then 7
    # a NaN height or range (never from the pipeline's FoV test) is passed over, as a sort puts it last
    z_m[3], range_m[3] = np.nan, np.nan
    rep, high = cell_probes(cell, range_m, known, z_m)
    assert rep.tolist() == [4, 2] and high.tolist() == [7, 2]


def test_cell_probes_agree_with_a_per_cell_scan_on_random_ties():
    g = np.random.default_rng(4)
    cell = g.integers(-1, 40, 600)
    range_m = g.integers(0, 6, 600).astype(float)  # many equal ranges and heights
    known = g.random(600) < 0.2
    z_m = g.integers(0, 4, 600).astype(float)
    rep, high = cell_probes(cell, range_m, known, z_m)
    want_rep, want_high = [], []
    for c in sorted(set(cell.tolist()) - {-1}):
        idx = np.flatnonzero(cell == c)
        pool = idx[known[idx]] if known[idx].any() else idx
        want_rep.append(int(pool[np.argmin(range_m[pool])]))  # argmin: the first of equal minima
        want_high.append(int(idx[np.argmax(z_m[idx])]))
    assert rep.tolist() == want_rep and high.tolist() == want_high


def test_detection_probability_is_half_at_rcs50():
    rcs = np.array([5.0 + 40 * math.log10(0.5), -2.0 + 40 * math.log10(2.0), 40.0])
    p = detection_probability(SPEC, DetectionConfig(), rcs, np.array([50.0, 200.0, 60.0]), np.zeros(3))
    # near beam at 50 m: rcs50 = 5 - 12.04 dBsm; far beam at 200 m: -2 + 12.04; far above it, p -> 1
    np.testing.assert_allclose(p[:2], [0.5, 0.5], atol=1e-9)
    assert p[2] > 0.999


def test_normals_of_a_plane_point_to_the_sensor():
    pts = wall(10.0, y_range=(-1, 1), z_range=(-1, 1), step_m=0.1)
    n = normals_at(SurfaceIndex.build(pts), pts[np.arange(0, len(pts), 37)])
    np.testing.assert_allclose(n, np.tile([-1.0, 0, 0], (len(n), 1)), atol=1e-6)


def test_missing_normals_are_filled_later_with_the_values_of_one_pass():
    # a wall at 10 m and a floor 1.5 m below: normals (-1, 0, 0) and (0, 0, 1), towards the sensor at the origin
    wall_m = wall(10.0, y_range=(-2, 2), z_range=(-0.5, 2), step_m=0.1)
    fy, fx = np.meshgrid(np.arange(-2, 2, 0.1), np.arange(4, 9, 0.1))
    floor_m = np.column_stack([fx.ravel(), fy.ravel(), np.full(fx.size, -1.5)])
    surface = np.concatenate([wall_m, floor_m])
    query = np.array([120, 500, len(wall_m) + 300, len(wall_m) + 900])
    index = SurfaceIndex.build(surface)
    once = normals_at(index, surface[query])
    np.testing.assert_allclose(once, [[-1, 0, 0], [-1, 0, 0], [0, 0, 1], [0, 0, 1]], atol=1e-6)
    known_normal = np.array([0.6, 0.8, 0.0])  # a normal detection computed: kept as it is
    normal = np.array([known_normal, [np.nan] * 3, known_normal, [np.nan] * 3])
    pts = RadarPoints.from_arrays(surface[query], normal=normal)
    filled = with_missing_normals(pts, index, 12).normal
    assert np.array_equal(filled[[1, 3]], once[[1, 3]])  # bit for bit: each normal its own query's
    assert np.array_equal(filled[[0, 2]], [known_normal, known_normal])
    assert np.array_equal(normals_at(index, surface[query[::-1]]), once[::-1])
    assert with_missing_normals(pts.take(np.array([0, 2])), index, 12).normal.tolist() == [known_normal.tolist()] * 2


def test_rcs_from_class_or_reflectance_and_incidence():
    cfg = DetectionConfig(unknown_rcs_model="point")
    pts = RadarPoints.from_arrays(
        np.array([[10.0, 0, 0], [10.0, 0, 0], [10.0, 0, 0]]),
        class_id=[CLASS_ID["truck"], -1, -1],
        intensity=[0.0, 0.5, 0.5],
        normal=[[0, 0, 0], [-1, 0, 0], [-math.cos(math.radians(60)), math.sin(math.radians(60)), 0]],
    )
    rcs = estimate_rcs_dbsm(pts, cfg)
    # truck: table value; facing plane: 6 + 10 * 0.5 = 11; at 60 deg incidence: 11 + 10 log10(0.25)
    np.testing.assert_allclose(rcs, [18.0, 11.0, 11.0 + 10 * math.log10(0.25)], atol=1e-9)


def test_structure_rcs_is_sigma0_times_the_cells_structure_span_and_cos_incidence():
    """The "extent" law: sigma0 (5 dB) + gain * reflectance + 10 log10(area) + 10 log10(cos incidence)."""
    cfg = DetectionConfig()
    assert cfg.unknown_rcs_model == "extent" and cfg.structure_sigma0_db == 5.0
    pts = RadarPoints.from_arrays(
        np.array([[10.0, 0, 0], [10.0, 0, 0], [10.0, 0, 0]]), class_id=[CLASS_ID["truck"], -1, -1],
        intensity=[0.0, 0.5, 0.0],
        normal=[[0, 0, 0], [-1, 0, 0], [-math.cos(math.radians(60)), math.sin(math.radians(60)), 0]])
    rcs = estimate_rcs_dbsm(pts, cfg, structure_area_m2=np.array([np.nan, 2.0, np.nan]))
    # truck: its table value; a facing 2 m^2 span of reflectance 0.5: 5 + 5 + 3.01; a lone point (no span: s^2 =
    # 0.04 m^2) at 60 deg: 5 - 13.98 - 3.01
    np.testing.assert_allclose(rcs, [18.0, 10.0 + 10 * math.log10(2.0),
                                     5.0 + 10 * math.log10(0.04) + 10 * math.log10(0.5)], atol=1e-9)
    with pytest.raises(ValueError, match="structure span"):
        estimate_rcs_dbsm(pts, cfg)


def test_cell_structure_area_is_height_span_times_cross_range_span():
    # two cells: a wall 2 m high and 1 m across at 10 m (points at its corners), a lone post at 20 m; a car point
    # in the wall's cell does not count; a point outside the FoV (cell -1) has none
    xyz = np.array([[10.0, -0.5, 0.0], [10.0, 0.5, 2.0], [10.0, 0.0, 1.0], [20.0, 3.0, 0.5], [10.0, 0.2, 5.0],
                    [-5.0, 0.0, 0.0]])
    cell = np.array([7, 7, 7, 9, 7, -1])
    structure = np.array([True, True, True, True, False, True])
    area = cell_structure_area_m2(xyz, cell, structure, 0.2)
    across = 10.0 * 2 * math.atan2(0.5, 10.0)  # nearest range x azimuth span
    wall_area = (2.0 + 0.2) * (across + 0.2)
    np.testing.assert_allclose(area[[0, 1, 2, 4]], wall_area)  # the car point shares its cell's structure span
    assert area[3] == pytest.approx(0.04)
    assert math.isnan(area[5])


def test_a_wall_filling_its_cells_returns_more_than_a_post():
    """Known answer on the whole detection stage: a 6 m wide, 3 m high wall at 20 m and a 0.1 m post 2 m high in
    beside it at about the same range; the wall's cells get sigma0 + 10 log10((height span + s) (r dAz + s)), the
    post's one cell (2 m + s) x s."""
    cfg = DetectionConfig(cluster_grid_m=0.0, rcs_fluctuation=False)
    w = wall(20.0, y_range=(-3, 3), z_range=(0.0, 3.0), step_m=0.1)
    post = np.column_stack([np.full(21, 20.0), np.full(21, 8.0), np.linspace(0.0, 2.0, 21)])
    sw = sweep_from([(np.concatenate([w, post]), None, None)])
    pts = to_radar_frame(sw, np.eye(4)).with_(visible=np.ones(len(sw), bool))
    cand, _, _ = cell_candidates(pts, SPEC, cfg, rng())
    on_post = np.abs(cand.xyz_m[:, 1] - 8.0) < 0.2
    assert on_post.sum() == 1 and (~on_post).sum() >= 2
    # the post: one cell, height 2 m + 0.2, no azimuth span; reflectance 0.5 (+5 dB); its incidence from its normal
    ray = cand.xyz_m[on_post][0] / np.linalg.norm(cand.xyz_m[on_post][0])
    cos_inc = abs(float(cand.normal[on_post][0] @ ray))
    expect = 5.0 + 5.0 + 10 * math.log10(2.2 * 0.2) + 10 * math.log10(max(cos_inc, 1e-4))
    np.testing.assert_allclose(cand.rcs_dbsm[on_post], expect, atol=1e-6)
    assert cand.rcs_dbsm[~on_post].max() > 10.0 + 10 * math.log10(2.2 * 0.2) + 6.0  # a wall cell: over 4x the post


def test_candidates_carry_normals_where_the_rcs_laws_read_them_and_nan_elsewhere():
    # the flat road: the wall's cells (unlabelled structure) get its normal (-1, 0, 0); the road's (ground) and the
    # cars' (labelled) are NaN, left for the reflectors of multipath ghosts
    sweep, part = flat_road_sweep()
    pts = to_radar_frame(sweep, np.eye(4)).with_(visible=np.ones(len(sweep), bool))
    cand, _, _ = cell_candidates(pts, SPEC, DetectionConfig(), rng())
    what = part[cand.source_index]
    nan = np.isnan(cand.normal).any(axis=1)
    assert {0, 1, 2} <= set(what.tolist())
    assert nan[what == 0].all() and nan[what == 2].all() and not nan[what == 1].any()
    np.testing.assert_allclose(np.median(cand.normal[what == 1], axis=0), [-1, 0, 0], atol=0.05)


def test_detections_of_a_plane_at_10m_have_10m_range():
    sw = sweep_from([(wall(10.0, y_range=(-3, 3)), None, None)])
    pts = to_radar_frame(sw, np.eye(4)).with_(visible=np.ones(len(sw), bool))
    dets = detect(pts, SPEC, DetectionConfig(cluster_grid_m=0.0), rng())
    assert len(dets) > 5
    # a resolution cell's representative is its nearest point: the plane's x = 10 m exactly
    np.testing.assert_allclose(dets.xyz_m[:, 0], 10.0)
    assert len(np.unique(resolution_cells(SPEC, dets))) == len(dets)  # one per cell


def test_cluster_merge_keeps_the_strongest_cell_per_grid_square():
    xyz = np.array([[10.1, 0.2, 0], [10.9, 0.8, 0], [11.2, 0.3, 0], [30.0, 5.0, 0]])
    rcs = np.array([1.0, 7.0, 3.0, -5.0])
    out = merge_clusters(xyz, rcs, np.array([True, True, True, True]), 1.0)
    # squares (10,0): cells 0 and 1 -> 1 wins; (11,0): cell 2; (30,5): cell 3
    assert out.tolist() == [False, True, True, True]
    assert merge_clusters(xyz, rcs, np.array([True, False, True, False]), 5.0).tolist() == [False, False, True, False]


# --- 5. elevation ----------------------------------------------------------------------------------
def test_elevation_collapse_keeps_true_height_in_provenance():
    p = RadarPoints.from_arrays(np.array([[10.0, 1.0, 1.3]]))
    c = collapse_elevation(p)
    assert c.xyz_m[0, 2] == 0.0 and c.elevation_m[0] == pytest.approx(1.3)
    assert collapse_elevation(p, keep=True).xyz_m[0, 2] == pytest.approx(1.3)


# --- 6. density ------------------------------------------------------------------------------------
def test_real_detection_targets_hand_computed():
    r_in, r_out = real_detection_targets(55.0, 0.16, 0.12, 0.10, 1.0, 0.0)
    assert r_in == pytest.approx(54 * 0.9 / 1.12)
    assert r_out == pytest.approx(8.8 / 1.12)


def test_weighted_sampling_distinct_and_prefers_heavy_items():
    w = np.array([1.0] * 99 + [1000.0])
    hits = sum(99 in weighted_sample_without_replacement(w, 5, rng(s)) for s in range(50))
    assert hits == 50
    idx = weighted_sample_without_replacement(np.ones(20), 7, rng())
    assert len(np.unique(idx)) == 7


def test_subsample_hits_in_and_out_of_view_targets():
    n = 400
    p = RadarPoints.from_arrays(np.zeros((n, 3)))
    in_view = np.arange(n) < 300
    kept = [subsample_to_targets(p, in_view, 55.0, 9.0, rng(s)) for s in range(3)]
    for k in kept:
        assert (k.source_index < 300).sum() == 55 and (k.source_index >= 300).sum() == 9


# --- 7. noise --------------------------------------------------------------------------------------
def test_position_noise_matches_spec_sigmas():
    n = 20000
    az = math.radians(45.0)
    p = RadarPoints.from_arrays(np.tile([30 * math.cos(az), 30 * math.sin(az), 0.0], (n, 1)))
    noisy = add_position_noise(p, SPEC, rng())
    assert np.std(noisy.range_m) == pytest.approx(0.10, rel=0.05)  # near beam range accuracy
    assert np.degrees(np.std(noisy.azimuth_rad)) == pytest.approx(1.0, rel=0.05)  # 1 deg at 45 deg


# --- 8. multipath ----------------------------------------------------------------------------------
def test_mirror_across_a_wall():
    ghost, _ = mirror_across_planes(np.array([[10.0, 0, 0]]), np.array([[8.0, 5.0, 0]]),
                                    np.array([[0.0, -1.0, 0.2]]))
    np.testing.assert_allclose(ghost, [[10.0, 10.0, 0.0]])


def test_ghosts_mirror_or_double_bounce():
    det = RadarPoints.from_arrays(np.array([[10.0, 0, 0]] * 10), velocity_mps=[[3.0, 0, 0]] * 10,
                                  rcs_dbsm=np.full(10, 10.0))
    refl = RadarPoints.from_arrays(np.array([[8.0, 5.0, 0]]), normal=[[0.0, -1.0, 0.0]])
    cfg = ArtefactConfig(ghost_fraction=1.0, ghost_mirror_share=1.0)
    g = make_ghosts(det, refl, SPEC, cfg, np.zeros(3), rng())
    assert (g.provenance == PROV_GHOST_MIRROR).all() and len(g) == 10
    np.testing.assert_allclose(g.xyz_m, np.tile([10.0, 10.0, 0.0], (10, 1)))
    assert (g.rcs_dbsm < 10.0 - 4).all()
    cfg = ArtefactConfig(ghost_fraction=0.5, ghost_mirror_share=0.0)
    g = make_ghosts(det, refl, SPEC, cfg, np.array([10.0, 0, 0]), rng())
    assert len(g) == 5 and (g.provenance == PROV_GHOST_DOUBLE).all()
    np.testing.assert_allclose(g.xyz_m, np.tile([20.0, 0.0, 0.0], (5, 1)))
    # relative velocity 3 - 10 = -7 m/s doubles to -14: over ground 2*3 - 10 = -4 m/s
    np.testing.assert_allclose(g.velocity_mps[:, 0], -4.0)


# --- 9. see-through --------------------------------------------------------------------------------
def test_see_through_returns_sit_behind_the_foreground_object_in_the_image():
    car = box_points((10.0, 0.0, 0.3), (4.0, 1.8, 1.4))  # face at x = 8 m, z -0.4..1.0 (radar frame)
    back = wall(25.0, y_range=(-6, 6), z_range=(-0.4, 4.0))
    sw = sweep_from([(car, "car", None), (back, None, None)])
    pts = to_radar_frame(sw, np.eye(4))
    view = reference_view()
    no_dets = RadarPoints.empty()
    st = make_see_through(pts, pts.xyz_m, no_dets, view, 20, True, 1.5, 2, rng())
    assert len(st) == 20 and (st.provenance == PROV_SEE_THROUGH).all()
    # all are wall points (true range 25 m) whose collapsed position projects onto the car
    np.testing.assert_allclose(st.xyz_m[:, 0], 25.0)
    collapsed = st.xyz_m.copy()
    collapsed[:, 2] = 0.0
    uv, depth, inside = view.project(collapsed)
    car_uv, _, _ = view.project(car)
    assert inside.all() and (depth > 20).all()
    assert (uv[:, 0] >= car_uv[:, 0].min() - 3).all() and (uv[:, 0] <= car_uv[:, 0].max() + 3).all()


# --- 10. clutter -----------------------------------------------------------------------------------
def test_clutter_counts_and_fov():
    assert len(make_clutter(SPEC, 0.0, rng())) == 0
    c = make_clutter(SPEC, 200.0, rng())
    assert 150 < len(c) < 250 and (c.provenance == PROV_CLUTTER).all()
    assert fov_mask(SPEC, c.xyz_m).all() and (c.source_index == -1).all()


# --- 11. doppler and fields ------------------------------------------------------------------------
def _records(xyz, vel, ego, **meas):
    p = RadarPoints.from_arrays(np.array(xyz, float), velocity_mps=np.array(vel, float))
    cfg = MeasurementConfig(velocity_noise=False, stationary_candidate_share=0.0, **meas)
    return to_records(p, p.xyz_m, ego, SPEC, cfg, rng())[0]


def test_box_moving_away_at_5mps_with_static_ego():
    r = _records([[20.0, 0, 0]], [[5.0, 0, 0]], EgoMotion())
    assert r["vx"][0] == 5.0 and r["vy"][0] == 0.0
    assert r["vx_comp"][0] == pytest.approx(5.0) and r["dyn_prop"][0] == DYN_MOVING


def test_static_world_seen_from_a_moving_ego():
    az = math.radians(30.0)
    r = _records([[20 * math.cos(az), 20 * math.sin(az), 0]], [[0, 0, 0]],
                 EgoMotion(velocity_mps=np.array([10.0, 0, 0])))
    # Doppler -10 cos 30 = -8.66 m/s, resolved along x: vx = -10; compensated radial velocity 0
    assert r["vx"][0] == -10.0 and r["vy"][0] == 0.0
    assert abs(r["vx_comp"][0]) < 1e-5 and abs(r["vy_comp"][0]) < 1e-5
    assert r["dyn_prop"][0] == 1


def test_oncoming_and_crossing_objects():
    ego = EgoMotion(velocity_mps=np.array([10.0, 0, 0]))
    r = _records([[30.0, 0, 0], [30.0, 0.0, 0]], [[-5.0, 0, 0], [0, 4.0, 0]], ego)
    order = np.argsort(r["vx"])
    oncoming, crossing = r[order[0]], r[order[1]]
    assert oncoming["vx"] == -15.0 and oncoming["dyn_prop"] == DYN_ONCOMING
    assert oncoming["vx_comp"] == pytest.approx(-5.0)
    # as on the sensor: a crossing target has no radial speed, so one cycle's Doppler calls it stationary
    assert crossing["dyn_prop"] == DYN_STATIONARY


def test_dyn_prop_follows_the_measured_compensated_doppler():
    """A static post seen through 0.8 m/s of velocity noise: the sensor's rule reads the noisy Doppler, so some
    readings cross the 0.5 m/s threshold; without noise none do."""
    p = RadarPoints.from_arrays(np.tile([[25.0, 3.0, 0.0]], (4000, 1)))
    ego = EgoMotion(velocity_mps=np.array([10.0, 0, 0]))
    spec = dataclasses.replace(SPEC, velocity_accuracy_mps=0.8)
    noisy = to_records(p, p.xyz_m, ego, spec, MeasurementConfig(stationary_candidate_share=0.0), rng())[0]
    clean = to_records(p, p.xyz_m, ego, spec, MeasurementConfig(velocity_noise=False,
                                                                 stationary_candidate_share=0.0), rng())[0]
    assert (clean["dyn_prop"] == DYN_STATIONARY).all()
    moving = np.isin(noisy["dyn_prop"], (DYN_MOVING, DYN_ONCOMING)).mean()
    assert moving == pytest.approx(2 * (1 - 0.7340), abs=0.03)  # P(|N(0, 0.8)| > 0.5) = 2 (1 - Phi(0.625))


def test_yaw_rate_times_lever_arm_moves_the_radar():
    # pure yaw 0.5 rad/s, radar 3.4 m ahead of the ego origin: radar velocity (0, 1.7, 0) m/s
    ego = EgoMotion(angular_velocity_rps=np.array([0, 0, 0.5]), lever_arm_m=np.array([3.4, 0, 0]))
    np.testing.assert_allclose(ego.radar_velocity_mps(), [0, 1.7, 0])
    r = _records([[10.0, 10.0, 0]], [[0, 0, 0]], ego, quantise=False)
    los = np.array([1, 1, 0]) / math.sqrt(2)
    v_d = -1.7 * los[1]
    assert r["vx"][0] * los[0] + r["vy"][0] * los[1] == pytest.approx(v_d, abs=1e-5)
    assert abs(r["vx_comp"][0]) < 1e-5


def test_quantisation_and_constant_fields():
    r = _records([[12.345, -3.21, 0]], [[0.3, 0, 0]], EgoMotion())
    assert r["x"][0] == pytest.approx(12.4) and r["y"][0] == pytest.approx(-3.2)
    assert r["rcs"][0] % 0.5 == 0
    assert (r["ambig_state"] == 3).all() and (r["invalid_state"] == 0).all()


def test_reporting_fields_follow_the_measured_tables_whatever_the_provenance():
    """pdh0 and rms codes: the measured kept-cluster table of the range bin, for real returns and artefacts alike."""
    n = 6000
    xyz = np.column_stack([np.full(n, 30.0), np.zeros(n), np.zeros(n)])  # all in the 20-40 m bin
    prov = np.where(np.arange(n) % 2 == 0, PROV_REAL, PROV_CLUTTER).astype(np.uint8)
    p = RadarPoints.from_arrays(xyz, provenance=prov)
    r, pv = to_records(p, p.xyz_m, EgoMotion(), SPEC, MeasurementConfig(), rng())
    lo, hi, (codes, probs) = field_tables()["valid_by_range"][1]
    assert (lo, hi) == (20.0, 40.0)
    keys = field_tables()["valid_keys"]
    for j, key in enumerate(keys):
        values = np.unique(codes[:, j])
        want = np.array([probs[codes[:, j] == v].sum() for v in values])
        for half in (r[pv["provenance"] == PROV_REAL], r[pv["provenance"] == PROV_CLUTTER]):
            got = np.array([(half[key] == v).mean() for v in values])
            assert 0.5 * np.abs(got - want).sum() < 0.03, (key, got, want)
    assert set(np.unique(r["pdh0"])) <= {1, 3}  # kept clusters on the real sensor: pdh0 1 (99.4 %) or 3


def test_records_sorted_by_range_with_sequential_ids():
    r = _records([[30.0, 0, 0], [5.0, 0, 0], [12.0, 1, 0]], np.zeros((3, 3)), EgoMotion())
    assert np.all(np.diff(np.hypot(r["x"], r["y"])) >= 0) and r["id"].tolist() == [0, 1, 2]


def test_valid_probability_is_the_fitted_logistic_model():
    """sigmoid(logit of the range and RCS bin + per-neighbour x stronger + edge / outside terms), hand-computed from
    the package's tables; the terms have the signs of the ARS's documented flags."""
    from simradar.stages.reporting import valid_probability

    m = field_tables()["valid_model"]
    L, b, e, o = m["logit"], m["per_neighbour"], m["edge"], m["outside"]

    def sig(z):
        return 1.0 / (1.0 + math.exp(-z))

    p = valid_probability(np.array([5.0, 30.0, 30.0, 30.0, 30.0, 30.0, 1000.0]),
                          np.array([12.0, 2.0, 2.0, 2.0, 2.0, 2.0, 99.0]),
                          np.array([0, 0, 2, 9, 0, 0, 0]), np.array([0.0, 10.0, -10.0, 0.0, 50.0, -70.0, 0.0]))
    want = [sig(L[0, 3]), sig(L[1, 1]), sig(L[1, 1] + 2 * b), sig(L[1, 1] + m["cap"] * b), sig(L[1, 1] + e),
            sig(L[1, 1] + o), sig(L[-1, -1])]
    np.testing.assert_allclose(p, want, rtol=1e-12)
    assert b < 0 and o < e < 0  # a stronger neighbour (child / no local maximum), the beam's edge, outside the FoV
    assert p[3] < p[2] < p[1] and p[5] < 0.05
    # scene-0523: no cluster below 0 dBsm beyond 40 m is kept (the sensor's "low RCS" flag)
    assert valid_probability(np.array([50.0, 85.0]), np.array([-3.0, -1.0])).max() < 1e-3


def test_stronger_neighbours_counts_stronger_clusters_within_the_radius():
    from simradar.stages.reporting import stronger_neighbours

    xy = np.array([[10.0, 0.0], [12.0, 0.0], [13.0, 0.0], [30.0, 0.0], [10.0, 3.9]])
    rcs = np.array([5.0, 10.0, 10.0, 20.0, 0.0])
    # 0: 1 and 2 are stronger within 4 m (4 is weaker); 1 and 2: equal, not stronger; 3: alone; 4: 0 at 3.9 m,
    # 1 at 4.4 m (outside)
    assert stronger_neighbours(xy, rcs, 4.0, 9).tolist() == [2, 0, 0, 0, 1]
    assert stronger_neighbours(xy, rcs, 4.0, 1).tolist() == [1, 0, 0, 0, 1]
    assert stronger_neighbours(xy[:1], rcs[:1], 4.0, 9).tolist() == [0]
    assert stronger_neighbours(np.zeros((0, 2)), np.zeros(0), 4.0, 9).tolist() == []


def test_flagged_codes_follow_their_kind():
    """A flagged cluster beside a stronger one takes the measured codes of that kind (scene-0523: mostly 'high child
    probability' 9 and 'no local maximum' 11), one alone those of the lone ones ('low RCS' 4, 'outside the FoV' 7,
    'multi-target' 16)."""
    from simradar.stages.reporting import sample_filtered_fields

    n = 6000
    for kind, beside in (("invalid_beside_stronger", np.ones(n, bool)), ("invalid_alone", np.zeros(n, bool))):
        codes, probs = field_tables()[kind]
        got = sample_filtered_fields(beside, rng())["invalid_state"]
        for v in np.unique(codes[:, 0]):
            assert abs((got == v).mean() - probs[codes[:, 0] == v].sum()) < 0.02, (kind, v)
    beside = sample_filtered_fields(np.ones(n, bool), rng())["invalid_state"]
    alone = sample_filtered_fields(np.zeros(n, bool), rng())["invalid_state"]
    assert np.isin(beside, (9, 11)).mean() > 0.5 > np.isin(alone, (9, 11)).mean()
    assert np.isin(alone, (4, 7, 16)).mean() > 0.5 > np.isin(beside, (4, 7, 16)).mean()


def test_an_objects_rcs_is_shared_by_the_clusters_it_makes():
    """A car (10 dBsm, the whole object's) whose cells cover 4 of the 2.5 m cluster squares: each cell 10 - 10 log10 4
    = 3.98 dBsm, the total power kept (4 x 2.5 = 10 m^2). A one-square object, an unlabelled cell and a labelled
    cell without an instance keep their value; grid 0 switches the split off."""
    from simradar.sweep import CLASS_ID

    car = CLASS_ID["car"]
    xyz = np.array([[10.1, 0.1, 0], [10.2, 0.3, 0], [12.6, 0.1, 0], [10.1, 2.6, 0], [12.6, 2.6, 0],  # car 7, 4 squares
                    [30.1, 0.1, 0], [31.0, 1.0, 0],  # car 8, one square
                    [40.0, 5.0, 0], [45.0, 5.0, 0]])  # unlabelled; labelled without instance
    cls = np.array([car] * 7 + [-1, car], dtype=np.int16)
    inst = np.array([7] * 5 + [8, 8, -1, -1], dtype=np.int32)
    cand = RadarPoints.from_arrays(xyz, class_id=cls, instance=inst)
    rcs = np.full(9, 10.0)
    got = split_object_rcs(cand, rcs, 2.5)
    np.testing.assert_allclose(got, [10 - 10 * math.log10(4)] * 5 + [10.0] * 4, atol=1e-12)
    assert abs(4 * 10 ** (got[0] / 10) - 10.0) < 1e-9  # the object's power is kept
    np.testing.assert_array_equal(split_object_rcs(cand, rcs, 0.0), rcs)
    assert rcs.tolist() == [10.0] * 9  # the input is not modified


def test_radar_points_take_by_mask_index_or_nothing():
    """take: a boolean mask gives the same set as its integer positions (in order), an empty list an empty set, and
    a mask of another length is refused (not read as positions)."""
    g = np.random.default_rng(0)
    p = RadarPoints.from_arrays(g.normal(size=(50, 3)), rcs_dbsm=g.normal(size=50), instance=np.arange(50))
    mask = g.random(50) < 0.4
    a, b = p.take(mask), p.take(np.flatnonzero(mask))
    for f in dataclasses.fields(RadarPoints):
        np.testing.assert_array_equal(getattr(a, f.name), getattr(b, f.name))
    assert a.instance.tolist() == np.flatnonzero(mask).tolist()
    assert p.take(np.array([3, 1])).instance.tolist() == [3, 1] and len(p.take([])) == 0
    with pytest.raises(IndexError):
        p.take(mask[:-1])
