import numpy as np
import pytest

from simradar.synth import sensors
from simradar.synth.scene import Body, FrameGeometry, Scene, Trajectory
from simradar.synth.world import LANE_W, MAT, MATERIALS, generate_scene, speed_profile, vehicle_mesh


def wall_scene(x_m=10.0):
    import trimesh

    T = np.eye(4)
    T[:3, 3] = (x_m + 0.5, 0.0, 5.0)
    m = trimesh.creation.box(extents=(1.0, 40.0, 10.0), transform=T)
    body = Body("wall", "static.manmade", np.asarray(m.vertices), np.asarray(m.faces),
                np.full(len(m.faces), MAT["brick"], np.int16), Trajectory.static((0, 0, 0)))
    return Scene("t", 0, "clear", 1.0, MATERIALS, (body,), Trajectory.static((0, 0, 0)))


def test_scene_is_deterministic_and_has_the_paper_traffic():
    a, b = generate_scene(7, 10.0), generate_scene(7, 10.0)
    assert len(a.bodies) == len(b.bodies)
    assert all(np.array_equal(x.vertices_m, y.vertices_m) for x, y in zip(a.bodies, b.bodies, strict=True))
    names = {body.name for body in a.bodies}
    assert {"lead", "oncoming", "road", "building", "parked"} <= names
    assert names & {"pedestrian", "cyclist"}
    # the leading vehicle moves at about ego speed; oncoming traffic against it
    lead = next(body for body in a.bodies if body.name == "lead")
    on = next(body for body in a.bodies if body.name == "oncoming")
    v_ego = a.ego.velocity_at(5.0)
    assert np.linalg.norm(lead.trajectory.velocity_at(5.0) - v_ego) < 4.0
    assert np.dot(on.trajectory.velocity_at(5.0), v_ego) <= 0.0


def test_speed_profile_is_smooth_and_bounded():
    t, v = speed_profile(20.0, np.random.default_rng(0), with_stop=True)
    assert v.min() >= 0 and v.max() <= 15.0
    assert np.abs(np.diff(v) / np.diff(t)).max() <= 2.0 + 1e-9
    assert (v < 0.01).any()  # the stop


def test_trajectory_velocity_is_the_motion_between_times():
    traj = Trajectory(np.array([0.0, 10.0]), np.array([[0.0, 0, 0], [50.0, 20.0, 0]]), np.zeros(2))
    np.testing.assert_allclose(traj.velocity_at(3.0), [5.0, 2.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(traj.pose_at(5.0)[:3, 3], [25.0, 10.0, 0.0])


def test_lidar_range_equals_the_ray_cast_distance_to_the_mesh():
    fg = FrameGeometry(wall_scene(10.0), 0.0)
    pattern = sensors.LidarPattern("t", np.radians([0.0, -5.0]), 360, 100.0, range_sigma_m=0.0)
    T = np.eye(4)
    T[2, 3] = 1.5
    scan = sensors.cast_lidar(fg, T, pattern, "x", np.random.default_rng(0))
    # a vertical wall at x = 10 m: every hit has x = 10 and range = 10 / cos(az) / cos(el)
    np.testing.assert_allclose(scan.points_sensor_m[:, 0], 10.0, atol=1e-4)
    np.testing.assert_allclose(np.linalg.norm(scan.points_sensor_m, axis=1), scan.range_m, rtol=1e-6)
    assert len(scan.range_m) > 100 and (scan.body == 0).all()


def test_lidar_sees_moving_bodies_with_their_velocity():
    sc = generate_scene(3, 10.0)
    fg = FrameGeometry(sc, 4.0)
    T = sc.ego.pose_at(4.0) @ sensors.NUSCENES_T_EGO_FROM_LIDAR_TOP
    scan = sensors.cast_lidar(fg, T, sensors.hdl32e(), "y", np.random.default_rng(0))
    assert 15_000 < len(scan.range_m) < 36_000
    lead = next(i for i, b in enumerate(sc.bodies) if b.name == "lead")
    m = scan.body == lead
    assert m.sum() > 20
    np.testing.assert_allclose(scan.velocity_world[m].mean(axis=0), sc.bodies[lead].trajectory.velocity_at(4.0),
                               atol=0.05)
    # the road is 1.84 m below LIDAR_TOP (nuScenes mount height)
    road = scan.body == 0
    assert np.median(scan.points_sensor_m[road, 2]) == pytest.approx(-1.84, abs=0.1)


def test_vehicle_mesh_fits_its_box():
    v, f, m = vehicle_mesh("car", (4.5, 1.85, 1.5), "paint_red")
    assert v[:, 0].max() <= 2.25 + 0.05 and v[:, 2].max() <= 1.5 + 1e-6 and v[:, 2].min() >= 0
    assert len(f) == len(m) and LANE_W > 3
