"""Known answers of the mesh radar model (simradar.synth.radar_mesh) on tiny hand-built scenes."""

import dataclasses

import numpy as np
import pytest
import trimesh

from simradar.config import SimConfig, with_changes
from simradar.io.pcd import RADAR_DTYPE, write_radar_pcd
from simradar.stages.doppler import PROVENANCE_DTYPE
from simradar.sweep import (
    PROV_GHOST_DOUBLE,
    PROV_GHOST_MIRROR,
    PROV_REAL,
    PROV_SEE_THROUGH,
    CameraView,
    EgoMotion,
)
from simradar.synth.radar_mesh import MeshRadarConfig, ray_fan, simulate_radar_mesh, trace_returns, trihedral_rcs_dbsm
from simradar.synth.scene import Body, FrameGeometry, Scene, Trajectory
from simradar.synth.world import MAT, MATERIALS, generate_scene

RADAR_HEIGHT_M = 0.5
T_WORLD_FROM_RADAR = np.eye(4)
T_WORLD_FROM_RADAR[2, 3] = RADAR_HEIGHT_M
# Known answers: no noise, no quantisation, no fluctuation, no clutter, every detected cell kept.
EXACT = with_changes(SimConfig(), density={"density_percent": None}, detection={"rcs_fluctuation": False},
                     measurement={"position_noise": False, "velocity_noise": False, "quantise": False},
                     artefacts={"clutter_per_sweep": 0.0})


def box(name, center, size, material, category="static.manmade", instance=0, velocity=(0.0, 0.0, 0.0)):
    """A box body; `center` is where it is at t = 0, moving at constant `velocity`; `material` a name of MATERIALS
    or an index into the scene's own material table."""
    mesh = trimesh.creation.box(extents=size)
    c, v = np.asarray(center, float), np.asarray(velocity, float)
    traj = (Trajectory.static(c) if not v.any()
            else Trajectory(np.array([-10.0, 10.0]), np.stack([c - 10 * v, c + 10 * v]), np.zeros(2)))
    return Body(name, category, np.asarray(mesh.vertices), np.asarray(mesh.faces),
                np.full(len(mesh.faces), MAT[material] if isinstance(material, str) else material, np.int16), traj,
                instance, tuple(size))


def frame(*bodies, condition="clear", materials=MATERIALS):
    scene = Scene(name="tiny", seed=0, condition=condition, duration_s=1.0, materials=materials,
                  bodies=tuple(bodies), ego=Trajectory.static((0.0, 0.0, 0.0)))
    return FrameGeometry(scene, 0.0)


def run(fg, ego=None, cfg=EXACT, seed=0, view=None, **mesh):
    return simulate_radar_mesh(fg, T_WORLD_FROM_RADAR, ego or EgoMotion(), view, cfg,
                               np.random.default_rng(seed), config=MeshRadarConfig(**mesh))


def wall_at_10m(material="brick"):
    return box("wall", (10.1, 0.0, 1.5), (0.2, 8.0, 5.0), material)  # face x = 10 m, |y| <= 4 m


def of(res, prov):
    return res.records[res.provenance["provenance"] == prov]


def test_ray_fan_covers_the_beams():
    from simradar.spec import ars408

    spec = ars408()
    dirs, az, el, d_az, d_el = ray_fan(spec, MeshRadarConfig(), None)
    assert np.allclose(np.linalg.norm(dirs, axis=1), 1.0)
    assert abs(np.degrees(az.max()) - 60.0) < 0.25 and abs(np.degrees(az.min()) + 60.0) < 0.25
    assert np.abs(el).max() < spec.elevation_half_fov_rad and len(np.unique(el)) == 9
    assert len(dirs) == 480 * 9


def test_wall_at_10m_gives_direct_returns_at_10m():
    res = run(frame(wall_at_10m()))
    r = res.records
    assert r.dtype == RADAR_DTYPE and res.provenance.dtype == PROVENANCE_DTYPE
    assert len(r) >= 3
    assert (res.provenance["provenance"] == PROV_REAL).all()
    assert np.abs(r["x"] - 10.0).max() < 0.05
    assert np.abs(r["y"]).max() <= 4.0 + 0.05
    assert (r["z"] == 0).all()  # elevation collapsed; the sidecar keeps the true height
    assert np.abs(res.provenance["elevation_m"]).max() < 10.0 * np.tan(np.radians(7.0)) + 1e-6
    assert res.in_view.all() and res.provenance["in_view"].all()


def test_wall_range_with_default_noise_and_quantisation():
    cfg = with_changes(SimConfig(), density={"density_percent": None}, artefacts={"clutter_per_sweep": 0.0})
    res = run(frame(wall_at_10m()), cfg=cfg)
    r = res.records
    assert len(r) >= 3
    rng_m = np.hypot(r["x"], r["y"])
    slack = 3 * 0.1 + 0.2  # 3 sigma of the near beam's range accuracy + quantisation
    assert rng_m.min() > 10.0 - slack
    assert rng_m.max() < np.hypot(10.0, 4.0) + slack


def test_box_moving_away_at_5mps_seen_from_a_static_ego():
    fg = frame(box("car", (15.0, 0.0, 1.0), (2.0, 2.0, 3.0), "brick", "vehicle.car", 1, velocity=(5.0, 0, 0)))
    res = run(fg)
    r = of(res, PROV_REAL)
    assert len(r) >= 1
    assert (res.provenance["instance"][res.provenance["provenance"] == PROV_REAL] == 1).all()
    # Doppler along the 3-D line of sight: cos(elevation) <= 1 % below 5 m/s within the fan.
    assert np.abs(r["vx"] - 5.0).max() < 0.1 and np.abs(r["vy"]).max() < 1e-6
    assert np.abs(r["vx_comp"] - 5.0).max() < 0.1
    assert set(r["dyn_prop"].tolist()) == {0}  # moving


def test_static_wall_seen_from_an_ego_at_10mps():
    res = run(frame(wall_at_10m()), ego=EgoMotion(velocity_mps=np.array([10.0, 0.0, 0.0])))
    r = of(res, PROV_REAL)
    assert len(r) >= 3
    assert np.abs(r["vx"] + 10.0).max() < 0.1
    assert np.abs(r["vx_comp"]).max() < 1e-6 and np.abs(r["vy_comp"]).max() < 1e-6
    assert set(r["dyn_prop"].tolist()) <= {1, 3}  # stationary (candidate)


def _point_to_rect_m(x, y, x0, x1, y0, y1):
    return np.hypot(np.maximum(np.maximum(x0 - x, x - x1), 0), np.maximum(np.maximum(y0 - y, y - y1), 0))


def test_metal_wall_beside_the_road_mirrors_a_target():
    # Mirror: the plane y = 3 m (metal), parallel to boresight; target: a post, face x = 10 m, |y| <= 0.3,
    # moving towards the mirror at 2 m/s. Its mirror image: x in [10, 10.6], y in [5.7, 6.3], moving -y.
    mirror = box("mirror", (16.0, 3.1, 1.0), (28.0, 0.2, 4.0), "metal")
    target = box("post", (10.3, 0.0, 1.0), (0.6, 0.6, 4.0), "brick", "movable_object.barrier", 1,
                 velocity=(0.0, 2.0, 0.0))
    res = run(frame(mirror, target))
    prov = res.provenance
    g = of(res, PROV_GHOST_MIRROR)
    assert len(g) >= 1
    assert _point_to_rect_m(g["x"], g["y"], 10.0, 10.6, 5.7, 6.3).max() < 0.7  # within a resolution cell
    assert (prov["instance"][prov["provenance"] == PROV_GHOST_MIRROR] == 1).all()
    # The image's range rate: line of sight . its over-ground velocity (0, -2) (static ego: v_comp = v_d).
    u = np.column_stack([g["x"], g["y"]]) / np.hypot(g["x"], g["y"])[:, None]
    v_d = np.hypot(g["vx_comp"], g["vy_comp"]) * np.sign(np.einsum("ij,ij->i", u, np.column_stack(
        [g["vx_comp"], g["vy_comp"]])))
    assert np.abs(v_d - u @ np.array([0.0, -2.0])).max() < 0.05
    # Without multipath: no ghosts, the same direct returns of the target.
    assert not (run(frame(mirror, target), multipath=False).provenance["provenance"] == PROV_GHOST_MIRROR).any()


def test_road_bounce_adds_to_the_target_instead_of_making_ghosts():
    from simradar.spec import ars408

    road = box("road", (50.0, 0.0, -0.05), (200.0, 30.0, 0.1), "asphalt", "flat.driveable_surface")
    fg = frame(road, wall_at_10m())
    rays = trace_returns(fg, T_WORLD_FROM_RADAR, EgoMotion(), ars408(), MeshRadarConfig(), np.random.default_rng(0))
    # Rays that met the road at grazing incidence and then the wall: images below the road, at x = 10.
    bounced = (rays.provenance == PROV_REAL) & (rays.xyz_m[:, 2] < -RADAR_HEIGHT_M - 1e-3)
    assert bounced.sum() > 50
    assert np.abs(rays.xyz_m[bounced, 0] - 10.0).max() < 1e-3
    assert not (rays.provenance == PROV_GHOST_MIRROR).any()
    res = run(fg)
    wall = res.records[res.provenance["instance"] == -1]
    assert (res.provenance["provenance"] == PROV_REAL).all()
    assert np.abs(wall["x"][wall["x"] > 9.0] - 10.0).max() < 0.05


def test_metal_plate_facing_the_radar_gives_a_double_bounce_at_twice_the_range():
    res = run(frame(wall_at_10m("metal")), ego=EgoMotion(velocity_mps=np.array([10.0, 0.0, 0.0])))
    d = of(res, PROV_GHOST_DOUBLE)
    assert len(d) >= 1
    assert np.abs(d["x"] - 20.0).max() < 0.1
    assert np.abs(d["vx"] + 20.0).max() < 0.2  # twice the relative radial velocity
    assert np.abs(of(res, PROV_REAL)["x"] - 10.0).max() < 0.05


def test_see_through_a_truck_to_the_wall_behind():
    truck = box("truck", (11.0, 0.0, 1.25), (2.0, 2.5, 4.5), "paint_white", "vehicle.truck", 1)
    wall = box("wall", (20.1, 0.0, 2.0), (0.2, 12.0, 6.0), "brick")
    fg = frame(truck, wall)
    res = run(fg, see_through_share=1.0, see_through_loss_db=10.0, double_bounce=False)
    st = of(res, PROV_SEE_THROUGH)
    assert len(st) >= 1
    assert np.abs(st["x"] - 20.0).max() < 0.05
    assert np.abs(st["y"]).max() <= 20.0 * 1.25 / 10.0 + 0.05  # inside the truck's shadow
    assert (res.provenance["instance"][res.provenance["provenance"] == PROV_SEE_THROUGH] == -1).all()
    assert np.abs(of(res, PROV_REAL)["x"][res.provenance["instance"][res.provenance["provenance"] == PROV_REAL]
                                          == 1] - 10.0).max() < 0.05
    assert not (run(fg, see_through=False, double_bounce=False).provenance["provenance"] == PROV_SEE_THROUGH).any()


def street_sweep(seed, t_s=2.0, view=True, scene=None, fg=None):
    scene = scene or generate_scene(0, 10.0)
    fg = fg or FrameGeometry(scene, t_s)
    T_ego_from_radar = np.eye(4)
    T_ego_from_radar[:3, 3] = (3.4, 0.0, RADAR_HEIGHT_M)
    T = scene.ego.pose_at(t_s) @ T_ego_from_radar
    ego = EgoMotion(velocity_mps=T[:3, :3].T @ scene.ego.velocity_at(t_s),
                    angular_velocity_rps=np.array([0.0, 0.0, scene.ego.yaw_rate_at(t_s)]),
                    lever_arm_m=T_ego_from_radar[:3, 3].copy())
    cam = None
    if view:  # a forward camera at the radar, 576x320, ~70 deg wide
        cam = CameraView(K=np.array([[411.0, 0, 288], [0, 411.0, 160], [0, 0, 1]]), size_wh=(576, 320),
                         T_cam_from_radar=np.array([[0, -1.0, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]]))
    res = simulate_radar_mesh(fg, T, ego, cam, SimConfig(), np.random.default_rng(seed))
    return res, fg, scene


@pytest.fixture(scope="module")
def street():
    return street_sweep(7)


def test_street_sweep_is_deterministic_and_meets_the_density_target(street):
    res, fg, scene = street
    again, _, _ = street_sweep(7, fg=fg, scene=scene)
    assert res.records.tobytes() == again.records.tobytes()
    assert res.provenance.tobytes() == again.provenance.tobytes()
    other, _, _ = street_sweep(8, fg=fg, scene=scene)
    assert res.records.tobytes() != other.records.tobytes()
    target = SimConfig().density.target_in_view()
    assert abs(res.points_in_view - target) <= 2
    assert (res.provenance["in_view"] == res.in_view).all()
    assert np.isfinite(res.records["vx_comp"]).all()
    assert {"cast", "detect", "measure+fields"} <= set(res.stage_ms)
    assert np.isin(res.provenance["provenance"], [PROV_REAL]).sum() >= 0.3 * len(res.records)


def test_devkit_reads_a_written_sweep(street, tmp_path):
    from nuscenes.utils.data_classes import RadarPointCloud

    res = street[0]
    path = tmp_path / "RADAR_FRONT.pcd"
    write_radar_pcd(path, res.records)
    RadarPointCloud.disable_filters()
    pc = RadarPointCloud.from_file(str(path))
    assert pc.points.shape == (18, len(res.records))
    assert np.allclose(pc.points[0], res.records["x"]) and np.allclose(pc.points[8], res.records["vx_comp"])


def test_config_is_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        MeshRadarConfig().max_bounces = 2  # type: ignore[misc]


def test_trihedral_corner_reflector_rcs_is_the_physical_optics_value():
    # sigma = 4 pi a^4 / (3 lambda^2), lambda = c / f: a 10 cm reflector at 76.5 GHz, by hand
    lam = 299_792_458.0 / 76.5e9  # 3.919 mm
    assert trihedral_rcs_dbsm(0.1) == pytest.approx(10 * np.log10(4 * np.pi * 0.1**4 / (3 * lam**2)), abs=1e-9)
    assert trihedral_rcs_dbsm(0.1) == pytest.approx(14.36, abs=0.01)
    assert trihedral_rcs_dbsm(0.2) - trihedral_rcs_dbsm(0.1) == pytest.approx(40 * np.log10(2), abs=1e-9)  # a^4
    with pytest.raises(ValueError, match="positive edge"):
        trihedral_rcs_dbsm(0.0)


def reflector_frame(distance_m, edge_m=0.1, size_m=0.3):
    """A corner reflector at the radar's height, ``distance_m`` ahead, in an otherwise empty world: a small box of a
    point-target material whose RCS is the trihedral's (its mount left out)."""
    reflector = dataclasses.replace(MATERIALS[MAT["metal"]], name="reflector", radar_specular=False,
                                    radar_point_rcs_dbsm=trihedral_rcs_dbsm(edge_m))
    return frame(box("reflector", (distance_m, 0.0, RADAR_HEIGHT_M), (size_m,) * 3, len(MATERIALS)),
                 materials=MATERIALS + (reflector,))


def cell_rcs_dbsm(fg, **mesh):
    from simradar.spec import ars408
    from simradar.synth.radar_mesh import cells_from_returns

    cfg = MeshRadarConfig(jitter=False, multipath=False, double_bounce=False, see_through=False, **mesh)
    ret = trace_returns(fg, T_WORLD_FROM_RADAR, EgoMotion(), ars408(), cfg, np.random.default_rng(0))
    cand, _, _ = cells_from_returns(ret, ars408(), EXACT, np.random.default_rng(0))
    return len(ret), 10 * np.log10(np.sum(10 ** (cand.rcs_dbsm / 10)))


def test_a_corner_reflector_returns_its_rcs_whatever_the_range_and_ray_density():
    """A point target's echo is its RCS, not sigma0 x the area its rays sample: the same 14.36 dBsm at 10 m and 30 m
    and with four times the rays (more rays hit it nearer and with the finer fan)."""
    want = trihedral_rcs_dbsm(0.1)
    got = [cell_rcs_dbsm(reflector_frame(d), **kw) for d, kw in
           ((10.0, {}), (30.0, {}), (10.0, {"azimuth_step_deg": 0.0625}))]
    assert all(n > 0 for n, _ in got)
    assert got[2][0] > 3 * got[0][0] and got[0][0] > got[1][0]
    for _, rcs in got:
        assert rcs == pytest.approx(want, abs=1e-6)
