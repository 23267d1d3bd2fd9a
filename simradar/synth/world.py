"""Procedural driving scenes: a gently curving two-way street and traffic that breaks the
static-world assumption. Deterministic by seed.

Road coordinates: arc length s (m) along the centreline and lateral offset d (m, positive to the
left of the driving direction). Right-hand traffic: the ego lane is d = -LANE_W/2, the oncoming
lane d = +LANE_W/2, parking lanes beyond, then kerb, sidewalk and buildings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from simradar.synth.scene import Body, Material, Scene, Trajectory

LANE_W = 3.5
PARK_W = 2.5
SIDEWALK_W = 3.0
KERB_H = 0.15
ROAD_HALF = LANE_W + PARK_W  # from the centreline to the kerb

MATERIALS: tuple[Material, ...] = (
    Material("asphalt", (0.22, 0.22, 0.23), "asphalt", 0.15, 0.10, -28.0),
    Material("marking", (0.85, 0.85, 0.80), "marking", 0.3, 0.55, -25.0),
    Material("concrete", (0.55, 0.54, 0.50), "concrete", 0.4, 0.25, -18.0),
    Material("brick", (0.55, 0.30, 0.22), "brick", 0.25, 0.30, -8.0),
    Material("plaster", (0.75, 0.72, 0.65), "concrete", 0.6, 0.35, -10.0),
    Material("glass", (0.20, 0.26, 0.30), "metal", 1.0, 0.05, -5.0, True),
    Material("metal", (0.55, 0.56, 0.58), "metal", 0.3, 0.40, 5.0, True),
    Material("foliage", (0.18, 0.36, 0.12), "foliage", 0.2, 0.30, -15.0),
    Material("bark", (0.30, 0.22, 0.15), "bark", 0.1, 0.20, -12.0),
    Material("paint_red", (0.60, 0.08, 0.07), "paint", 0.5, 0.50, 5.0, True),
    Material("paint_blue", (0.10, 0.18, 0.55), "paint", 0.5, 0.50, 5.0, True),
    Material("paint_white", (0.85, 0.85, 0.85), "paint", 0.5, 0.60, 5.0, True),
    Material("paint_black", (0.06, 0.06, 0.07), "paint", 0.5, 0.20, 5.0, True),
    Material("paint_yellow", (0.80, 0.62, 0.10), "paint", 0.5, 0.55, 5.0, True),
    Material("tyre", (0.05, 0.05, 0.05), "asphalt", 0.05, 0.05, -5.0),
    Material("skin", (0.70, 0.52, 0.42), "skin", 0.1, 0.30, -12.0),
    Material("cloth", (0.25, 0.28, 0.40), "cloth", 0.05, 0.25, -12.0),
    Material("orange", (0.90, 0.40, 0.05), "paint", 0.2, 0.60, -3.0),
    Material("headlight", (0.9, 0.9, 0.8), "metal", 1.0, 0.7, 0.0, True, (1.0, 0.95, 0.8)),
    Material("lamp", (0.9, 0.9, 0.7), "metal", 1.0, 0.7, 0.0, False, (1.0, 0.85, 0.55)),
)
MAT = {m.name: i for i, m in enumerate(MATERIALS)}
PAINTS = ("paint_red", "paint_blue", "paint_white", "paint_black", "paint_yellow")

# nuScenes category, (length, width, height) m, typical sizes
VEHICLE_TYPES = {
    "car": ("vehicle.car", (4.5, 1.85, 1.5)),
    "truck": ("vehicle.truck", (7.5, 2.5, 3.2)),
    "bus": ("vehicle.bus.rigid", (11.0, 2.6, 3.2)),
    "motorcycle": ("vehicle.motorcycle", (2.1, 0.8, 1.5)),
}


@dataclass(frozen=True)
class Road:
    """Centreline sampled every ds_m: s (K,), xy (K,2), heading (K,) radians."""

    s: np.ndarray
    xy: np.ndarray
    heading: np.ndarray

    @staticmethod
    def generate(length_m: float, rng: np.random.Generator, ds_m: float = 0.5) -> Road:
        s = np.arange(-60.0, length_m + ds_m, ds_m)
        amp = rng.uniform(0.02, 0.08)  # heading swing: gentle curves (radius > ~400 m)
        wavelength = rng.uniform(250.0, 450.0)
        phase = rng.uniform(0, 2 * np.pi)
        heading = amp * (np.sin(2 * np.pi * s / wavelength + phase) - math.sin(phase))
        dx, dy = np.cos(heading) * ds_m, np.sin(heading) * ds_m
        x = np.concatenate([[0.0], np.cumsum(dx[:-1])])
        y = np.concatenate([[0.0], np.cumsum(dy[:-1])])
        x -= np.interp(0.0, s, x)
        y -= np.interp(0.0, s, y)
        return Road(s=s, xy=np.column_stack([x, y]), heading=heading)

    def frame(self, s: np.ndarray, d: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """World xy (N,2) and heading (N,) of the points at (s, d)."""
        s = np.atleast_1d(np.asarray(s, float))
        h = np.interp(s, self.s, self.heading)
        x = np.interp(s, self.s, self.xy[:, 0]) - np.sin(h) * d
        y = np.interp(s, self.s, self.xy[:, 1]) + np.cos(h) * d
        return np.column_stack([x, y]), h


# ----------------------------------------------------------------------------------------------
# Meshes (body frame: x forward, y left, z up, origin at the footprint centre on the ground)


def _box(center, size, material: str):
    import trimesh

    T = np.eye(4)
    T[:3, 3] = center
    m = trimesh.creation.box(extents=size, transform=T)
    return np.asarray(m.vertices), np.asarray(m.faces), np.full(len(m.faces), MAT[material], np.int16)


def _cylinder(center, radius, height, material: str, sections: int = 10):
    import trimesh

    T = np.eye(4)
    T[:3, 3] = center
    m = trimesh.creation.cylinder(radius=radius, height=height, sections=sections, transform=T)
    return np.asarray(m.vertices), np.asarray(m.faces), np.full(len(m.faces), MAT[material], np.int16)


def _sphere(center, radius, material: str):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=1, radius=radius)
    return np.asarray(m.vertices) + center, np.asarray(m.faces), np.full(len(m.faces), MAT[material], np.int16)


def _merge(parts):
    verts, faces, mats, off = [], [], [], 0
    for v, f, m in parts:
        verts.append(v)
        faces.append(f + off)
        mats.append(m)
        off += len(v)
    return np.concatenate(verts), np.concatenate(faces), np.concatenate(mats)


def vehicle_mesh(kind: str, size, paint: str):
    L, W, H = size
    if kind == "motorcycle":
        parts = [_box((0, 0, 0.55), (L, 0.35, 0.5), paint), _box((-0.1, 0, 1.15), (0.5, 0.45, 0.7), "cloth"),
                 _sphere((-0.05, 0, 1.6), 0.15, paint)]
        return _merge(parts)
    body_h = H * (0.55 if kind == "car" else 0.85)
    parts = [_box((0, 0, 0.3 + (body_h - 0.3) / 2), (L, W, body_h - 0.3), paint)]
    if kind == "car":
        parts.append(_box((-0.2, 0, body_h + (H - body_h) / 2), (L * 0.55, W * 0.9, H - body_h), "glass"))
    else:
        parts.append(_box((L / 2 - 0.05, 0, body_h * 0.75), (0.12, W * 0.9, body_h * 0.4), "glass"))
    for x in (L * 0.32, -L * 0.32):
        for y in (W / 2 - 0.16, -W / 2 + 0.16):  # 1 cm inside the body sides: no coplanar faces
            parts.append(_box((x, y, 0.33), (0.66, 0.3, 0.66), "tyre"))
    for y in (W / 2 - 0.3, -W / 2 + 0.3):
        parts.append(_box((L / 2 + 0.01, y, 0.7), (0.04, 0.3, 0.15), "headlight"))
    return _merge(parts)


def pedestrian_mesh(height: float):
    return _merge([_box((0, 0, height * 0.27), (0.25, 0.35, height * 0.54), "cloth"),
                   _box((0, 0, height * 0.7), (0.3, 0.5, height * 0.33), "cloth"),
                   _sphere((0, 0, height * 0.92), 0.11, "skin")])


def cyclist_mesh():
    return _merge([_box((0, 0, 0.45), (1.7, 0.08, 0.6), "metal"), _box((-0.1, 0, 1.15), (0.35, 0.45, 0.7), "cloth"),
                   _sphere((0.0, 0, 1.6), 0.12, "skin")])


# ----------------------------------------------------------------------------------------------
# Motion


def speed_profile(duration_s: float, rng: np.random.Generator, dt_s: float = 0.01,
                  with_stop: bool | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(times (K,), speeds (K,)) m/s: smooth (|a| <= 2 m/s^2) between targets in [6, 15] m/s,
    optionally a stop of 2-4 s."""
    t = np.arange(0.0, duration_s + 2.0 + dt_s, dt_s)
    stop = rng.random() < 0.5 if with_stop is None else with_stop
    edges = np.sort(rng.uniform(0, duration_s, 3))
    seg_speed = rng.uniform(6.0, 15.0, 4)
    if stop:
        seg_speed[int(rng.integers(1, 3))] = 0.0
    target = seg_speed[np.searchsorted(edges, t)]
    v = np.empty_like(t)
    v[0] = rng.uniform(5.0, 12.0)
    for i in range(1, len(t)):
        dv = np.clip(target[i] - v[i - 1], -2.0 * dt_s, 1.5 * dt_s)
        v[i] = max(v[i - 1] + dv, 0.0)
    return t, v


def _road_trajectory(road: Road, t: np.ndarray, s: np.ndarray, d: float | np.ndarray, reverse: bool = False
                     ) -> Trajectory:
    xy, h = road.frame(s, d)
    yaw = np.unwrap(h + (np.pi if reverse else 0.0))
    return Trajectory(t, np.column_stack([xy, np.zeros(len(t))]), yaw)


# ----------------------------------------------------------------------------------------------
# Scene


def generate_scene(seed: int, duration_s: float = 20.0, condition: str = "clear", name: str | None = None,
                   density: float = 1.0) -> Scene:
    """A street scene of `duration_s` seconds. `density` scales the amount of static clutter
    (buildings, trees, parked cars) and traffic (1.0 = default; the tiny preset uses less)."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5EED]))
    t, v = speed_profile(duration_s, rng)
    s_ego = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    length = float(s_ego[-1]) + 180.0
    road = Road.generate(length, rng)
    bodies: list[Body] = []
    instance = [0]

    def add(name_, category, mesh, traj, size=(0.0, 0.0, 0.0), attribute="", annotated=True):
        iid = 0
        if annotated:
            instance[0] += 1
            iid = instance[0]
            # Annotators draw boxes a little larger than the object: 5 cm on every side keeps the
            # LiDAR returns (2 cm range noise) of an object's faces inside its box.
            size = tuple(float(v) + 0.1 for v in size)
        bodies.append(Body(name_, category, mesh[0], mesh[1], mesh[2], traj, iid, tuple(size), attribute))

    # Road surface, markings, kerbs and sidewalks as strips along the centreline (world frame).
    s_grid = np.arange(-50.0, length, 2.0)
    add("road", "flat.driveable_surface", _strip(road, s_grid, -ROAD_HALF, ROAD_HALF, 0.0, "asphalt"),
        Trajectory.static((0, 0, 0)), annotated=False)
    for side in (-1, 1):
        add(f"sidewalk{side}", "flat.sidewalk",
            _strip(road, s_grid, side * ROAD_HALF, side * (ROAD_HALF + SIDEWALK_W), KERB_H, "concrete", kerb=True),
            Trajectory.static((0, 0, 0)), annotated=False)
        add(f"edge{side}", "flat.driveable_surface",
            _strip(road, s_grid, side * LANE_W - 0.06, side * LANE_W + 0.06, 0.01, "marking"),
            Trajectory.static((0, 0, 0)), annotated=False)
    dash = np.arange(-50.0, length, 6.0)
    parts = [_strip(road, np.array([a, a + 3.0]), -0.07, 0.07, 0.01, "marking") for a in dash]
    add("centre_line", "flat.driveable_surface", _merge(parts), Trajectory.static((0, 0, 0)), annotated=False)

    # Buildings, lamps, trees, parked cars and barriers/cones along both sides.
    for side in (-1, 1):
        s0 = -40.0
        while s0 < length:
            w = rng.uniform(10, 30) / max(density, 0.3)
            if rng.random() < 0.85:
                depth, height = rng.uniform(8, 15), rng.uniform(6, 20)
                setback = ROAD_HALF + SIDEWALK_W + rng.uniform(0.5, 3.0) + depth / 2
                xy, h = road.frame(s0 + w / 2, side * setback)
                mat = ("brick", "plaster", "concrete")[int(rng.integers(0, 3))]
                add("building", "static.manmade", _box((0, 0, height / 2), (w * 0.95, depth, height), mat),
                    Trajectory.static((xy[0, 0], xy[0, 1], 0.0), h[0]), annotated=False)
            s0 += w
        for s_l in np.arange(rng.uniform(0, 25), length, 25.0):
            xy, h = road.frame(s_l, side * (ROAD_HALF + 0.5))
            add("lamp", "static.manmade", _merge([_cylinder((0, 0, 3.0), 0.1, 6.0, "metal"),
                                                  _box((0, -side * 0.6, 6.0), (0.4, 1.3, 0.15), "lamp")]),
                Trajectory.static((xy[0, 0], xy[0, 1], KERB_H), h[0]), annotated=False)
        for s_tr in np.arange(rng.uniform(0, 15), length, 15.0 / density):
            if rng.random() < 0.6:
                xy, h = road.frame(s_tr, side * (ROAD_HALF + SIDEWALK_W - 0.8))
                r = rng.uniform(1.2, 2.2)
                add("tree", "static.vegetation", _merge([_cylinder((0, 0, 1.5), 0.15, 3.0, "bark"),
                                                         _sphere((0, 0, 3.0 + r * 0.8), r, "foliage")]),
                    Trajectory.static((xy[0, 0], xy[0, 1], KERB_H), h[0]), annotated=False)
        for s_p in np.arange(rng.uniform(5, 15), length, 7.0 / density):
            if rng.random() < 0.45:
                kind = "car" if rng.random() < 0.85 else "truck"
                cat, size = VEHICLE_TYPES[kind]
                xy, h = road.frame(s_p, side * (LANE_W + PARK_W / 2))
                paint = PAINTS[int(rng.integers(0, len(PAINTS)))]
                add("parked", cat, vehicle_mesh(kind, size, paint),
                    Trajectory.static((xy[0, 0], xy[0, 1], 0.0), h[0] + (np.pi if side > 0 else 0.0)),
                    size, "vehicle.parked")
        if rng.random() < 0.6:  # a few cones and a barrier by the kerb
            s_c = rng.uniform(10, length - 10)
            for k in range(4):
                xy, h = road.frame(s_c + 1.5 * k, side * (ROAD_HALF - 0.4))
                add("cone", "movable_object.trafficcone", _cylinder((0, 0, 0.35), 0.15, 0.7, "orange", 8),
                    Trajectory.static((xy[0, 0], xy[0, 1], 0.0), h[0]), (0.3, 0.3, 0.7))
            xy, h = road.frame(s_c + 7.0, side * (ROAD_HALF - 0.5))
            add("barrier", "movable_object.barrier",
                _merge([_box((0, 0, 0.75), (2.0, 0.4, 0.5), "paint_white"),
                        _box((0.8, 0, 0.25), (0.2, 0.4, 0.5), "metal"),
                        _box((-0.8, 0, 0.25), (0.2, 0.4, 0.5), "metal")]),
                Trajectory.static((xy[0, 0], xy[0, 1], 0.0), h[0]), (2.0, 0.4, 1.0))

    # Ego: right lane.
    ego = _road_trajectory(road, t, s_ego, -LANE_W / 2)

    # Leading vehicle at about ego speed (the "infinite depth" case).
    # It replays the ego's speed profile `lag` seconds later; its rear stays at least 6 m ahead of
    # the ego's front bumper (3.9 m ahead of the ego origin, the rear axle).
    kind = "car" if rng.random() < 0.75 else ("truck" if rng.random() < 0.5 else "bus")
    cat, size = VEHICLE_TYPES[kind]
    gap = 3.9 + size[0] / 2 + rng.uniform(8.0, 20.0)
    lag = rng.uniform(0.2, 0.8)
    s_lead = np.interp(t - lag, t, s_ego, left=s_ego[0] - lag * v[0]) + gap + lag * v[0]
    s_lead = np.maximum(s_lead, s_ego + 3.9 + size[0] / 2 + 6.0)
    add("lead", cat, vehicle_mesh(kind, size, PAINTS[int(rng.integers(0, len(PAINTS)))]),
        _road_trajectory(road, t, s_lead, -LANE_W / 2), size)

    # Oncoming traffic (the underestimation case), some of it starting and stopping.
    n_on = max(1, int(round(rng.uniform(2, 5) * density * duration_s / 20.0)))
    for _ in range(n_on):
        kind = ("car", "car", "car", "truck", "bus", "motorcycle")[int(rng.integers(0, 6))]
        cat, size = VEHICLE_TYPES[kind]
        t0 = rng.uniform(-5.0, duration_s)
        _, v_on = speed_profile(duration_s, rng, with_stop=rng.random() < 0.3)
        s_start = float(np.interp(max(t0, 0.0), t, s_ego)) + rng.uniform(60.0, 120.0)
        travelled = np.concatenate([[0.0], np.cumsum(0.5 * (v_on[1:] + v_on[:-1]) * np.diff(t))])
        s_on = s_start - (travelled - np.interp(max(t0, 0.0), t, travelled)) + min(t0, 0.0) * v_on[0]
        add("oncoming", cat, vehicle_mesh(kind, size, PAINTS[int(rng.integers(0, len(PAINTS)))]),
            _road_trajectory(road, t, s_on, LANE_W / 2, reverse=True), size)

    # Crossing pedestrians and cyclists ahead of the ego.
    n_cross = max(1, int(round(rng.uniform(1, 4) * density * duration_s / 20.0)))
    for _ in range(n_cross):
        t_c = rng.uniform(0.0, max(duration_s - 4.0, 0.5))
        s_c = float(np.interp(t_c, t, s_ego)) + rng.uniform(15.0, 40.0)
        cyclist = rng.random() < 0.3
        speed = rng.uniform(3.0, 5.0) if cyclist else rng.uniform(1.0, 1.6)
        direction = 1.0 if rng.random() < 0.5 else -1.0
        d0 = -direction * (ROAD_HALF + 1.5)
        d = np.clip(d0 + direction * speed * (t - t_c), -(ROAD_HALF + 1.5), ROAD_HALF + 1.5)
        xy, h = road.frame(np.full(len(t), s_c), d)
        yaw = h + direction * np.pi / 2 * (1 if cyclist else 1)
        traj = Trajectory(t, np.column_stack([xy, np.where(np.abs(d) > ROAD_HALF, KERB_H, 0.0)]), yaw)
        if cyclist:
            add("cyclist", "vehicle.bicycle", cyclist_mesh(), traj, (1.7, 0.6, 1.75), "cycle.with_rider")
        else:
            hgt = rng.uniform(1.55, 1.9)
            add("pedestrian", "human.pedestrian.adult", pedestrian_mesh(hgt), traj, (0.5, 0.6, hgt))

    lamps = np.array([b.trajectory.positions_m[0] + [0, 0, 6.0] for b in bodies if b.name == "lamp"])
    sun = rng.normal(size=3) * [1, 1, 0] + [0, 0, 2.0]
    words = {"clear": "Day, clear", "rain": "Rain, wet road", "night": "Night, street lamps"}
    return Scene(
        name=name or f"synth-{seed:04d}",
        seed=int(seed),
        condition=condition,
        duration_s=float(duration_s),
        materials=MATERIALS,
        bodies=tuple(bodies),
        ego=ego,
        sun_direction=tuple(sun / np.linalg.norm(sun)),
        lamps_m=lamps.reshape(-1, 3),
        description=f"{words[condition]}, leading {kind}, oncoming traffic, crossing pedestrians",
    )


def _strip(road: Road, s: np.ndarray, d_left: float, d_right: float, z: float, material: str, kerb: bool = False):
    """A flat ribbon between lateral offsets d_left..d_right at height z (world frame), with a
    vertical kerb face at d_left when kerb is set."""
    a, _ = road.frame(s, d_left)
    b, _ = road.frame(s, d_right)
    n = len(s)
    top = np.vstack([np.column_stack([a, np.full(n, z)]), np.column_stack([b, np.full(n, z)])])
    idx = np.arange(n - 1)
    faces = np.vstack([np.column_stack([idx, idx + n, idx + 1]), np.column_stack([idx + 1, idx + n, idx + n + 1])])
    verts = [top]
    if kerb:
        bottom = np.column_stack([a, np.zeros(n)])
        verts.append(bottom)
        k = 2 * n
        faces = np.vstack([faces, np.column_stack([idx, idx + 1, idx + k]),
                           np.column_stack([idx + 1, idx + k + 1, idx + k])])
    return np.vstack(verts), faces, np.full(len(faces), MAT[material], np.int16)
