"""The synthetic world's data model: rigid bodies with materials, trajectories, and one frame's
ray-castable geometry.

Frames: the world frame is z-up with the road at z = 0; each body has its own local frame (x
forward, y left, z up, origin at the centre of its footprint on the ground), placed in the world by
`Trajectory.pose_at(t)` -> T_world_from_body. Units: metres, seconds, radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from simradar.geometry import invert_transform


@dataclass(frozen=True)
class Material:
    """Surface properties for the camera (albedo, procedural texture), LiDAR (reflectance) and
    radar (rcs_dbsm_per_m2: backscatter per square metre at normal incidence; specular: a mirror
    for multipath, e.g. metal, glass, wet road; point_rcs_dbsm: a point target instead, a body whose
    whole echo is this RCS however many rays hit it, e.g. a corner reflector,
    :func:`simradar.synth.radar_mesh.trihedral_rcs_dbsm`)."""

    name: str
    albedo_rgb: tuple[float, float, float]
    texture: str  # procedural pattern name: asphalt, marking, concrete, brick, foliage, bark, paint, skin, cloth, metal
    texture_scale_m: float = 0.5
    lidar_reflectance: float = 0.3
    radar_rcs_dbsm_per_m2: float = -20.0
    radar_specular: bool = False
    emissive_rgb: tuple[float, float, float] = (0.0, 0.0, 0.0)  # headlights, lamps (night)
    radar_point_rcs_dbsm: float | None = None  # None: a distributed surface (radar_rcs_dbsm_per_m2)


@dataclass(frozen=True)
class Trajectory:
    """Pose over time, sampled densely and interpolated linearly (yaw unwrapped).

    times_s (K,) increasing; positions_m (K,3) world position of the body origin; yaws_rad (K,)
    heading about world z. A single sample means a static pose.
    """

    times_s: np.ndarray
    positions_m: np.ndarray
    yaws_rad: np.ndarray

    @staticmethod
    def static(position_m, yaw_rad: float = 0.0) -> Trajectory:
        return Trajectory(np.zeros(1), np.asarray(position_m, float).reshape(1, 3), np.array([float(yaw_rad)]))

    def _interp(self, t_s: float) -> tuple[np.ndarray, float]:
        if len(self.times_s) == 1:
            return self.positions_m[0], float(self.yaws_rad[0])
        p = np.array([np.interp(t_s, self.times_s, self.positions_m[:, i]) for i in range(3)])
        return p, float(np.interp(t_s, self.times_s, self.yaws_rad))

    def pose_at(self, t_s: float) -> np.ndarray:
        """T_world_from_body (4,4) at time t_s."""
        p, yaw = self._interp(t_s)
        c, s = math.cos(yaw), math.sin(yaw)
        T = np.eye(4)
        T[:2, :2] = [[c, -s], [s, c]]
        T[:3, 3] = p
        return T

    def velocity_at(self, t_s: float, dt_s: float = 1e-3) -> np.ndarray:
        """Over-ground velocity (3,) m/s of the body origin, world frame (central difference)."""
        if len(self.times_s) == 1:
            return np.zeros(3)
        return (self._interp(t_s + dt_s)[0] - self._interp(t_s - dt_s)[0]) / (2 * dt_s)

    def yaw_rate_at(self, t_s: float, dt_s: float = 1e-3) -> float:
        if len(self.times_s) == 1:
            return 0.0
        return (self._interp(t_s + dt_s)[1] - self._interp(t_s - dt_s)[1]) / (2 * dt_s)


@dataclass(frozen=True)
class Body:
    """A rigid object: a triangle mesh in its own frame with a material per face.

    category: nuScenes category name ('vehicle.car', 'human.pedestrian.adult', ...) or a static
    class ('static.building', 'flat.driveable_surface', ...); instance_id >= 1 for annotated
    objects (0 for the static world); size_lwh_m the annotation box (length along body x).
    attribute: nuScenes attribute name or '' (e.g. 'vehicle.moving').
    """

    name: str
    category: str
    vertices_m: np.ndarray
    faces: np.ndarray
    face_material: np.ndarray
    trajectory: Trajectory
    instance_id: int = 0
    size_lwh_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    attribute: str = ""

    @property
    def annotated(self) -> bool:
        return self.instance_id > 0


@dataclass(frozen=True)
class Scene:
    """One generated scene: bodies (static and moving), the ego trajectory, materials, condition."""

    name: str
    seed: int
    condition: str  # 'clear' | 'rain' | 'night'
    duration_s: float
    materials: tuple[Material, ...]
    bodies: tuple[Body, ...]
    ego: Trajectory
    sun_direction: tuple[float, float, float] = (0.4, -0.3, 0.87)  # unit vector towards the sun
    lamps_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # street lamp positions
    description: str = ""

    def material_index(self, name: str) -> int:
        for i, m in enumerate(self.materials):
            if m.name == name:
                return i
        raise KeyError(name)


@dataclass
class Hits:
    """Ray-cast results for N rays: distance t_m (inf for a miss), point_world_m (N,3),
    normal_world (N,3) unit (facing the ray), body (N,) index into scene.bodies (-1 miss),
    instance (N,) (0 static / miss), material (N,) (-1 miss), point_body_m (N,3) hit point in the
    hit body's own frame (for textures fixed to the object)."""

    t_m: np.ndarray
    point_world_m: np.ndarray
    normal_world: np.ndarray
    body: np.ndarray
    instance: np.ndarray
    material: np.ndarray
    point_body_m: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        return np.isfinite(self.t_m)


class FrameGeometry:
    """All bodies at time t as one open3d RaycastingScene (built once per sensor sample)."""

    def __init__(self, scene: Scene, t_s: float):
        import open3d as o3d

        self.scene = scene
        self.t_s = t_s
        verts, faces, tri_body, tri_mat = [], [], [], []
        offset = 0
        self.T_world_from_body = np.zeros((len(scene.bodies), 4, 4))
        for b_i, body in enumerate(scene.bodies):
            T = body.trajectory.pose_at(t_s)
            self.T_world_from_body[b_i] = T
            verts.append(body.vertices_m @ T[:3, :3].T + T[:3, 3])
            faces.append(body.faces + offset)
            offset += len(body.vertices_m)
            tri_body.append(np.full(len(body.faces), b_i, dtype=np.int32))
            tri_mat.append(np.asarray(body.face_material, dtype=np.int16))
        self.vertices = np.concatenate(verts).astype(np.float32)
        self.faces = np.concatenate(faces).astype(np.uint32)
        self.tri_body = np.concatenate(tri_body)
        self.tri_material = np.concatenate(tri_mat)
        self.body_instance = np.array([b.instance_id for b in scene.bodies], dtype=np.int32)
        self.raycaster = o3d.t.geometry.RaycastingScene()
        self.raycaster.add_triangles(o3d.core.Tensor(self.vertices), o3d.core.Tensor(self.faces))
        self.T_body_from_world = np.stack([invert_transform(T) for T in self.T_world_from_body])

    def body_velocity_world(self, body_index: np.ndarray, point_world_m: np.ndarray) -> np.ndarray:
        """Over-ground velocity (N,3) of the given points on the given bodies (translation plus
        yaw rate x lever arm); zeros for misses (body -1)."""
        out = np.zeros((len(body_index), 3))
        for b in np.unique(body_index[body_index >= 0]):
            m = body_index == b
            traj = self.scene.bodies[b].trajectory
            v = traj.velocity_at(self.t_s)
            w = traj.yaw_rate_at(self.t_s)
            r = point_world_m[m] - self.T_world_from_body[b, :3, 3]
            out[m] = v + np.column_stack([-w * r[:, 1], w * r[:, 0], np.zeros(len(r))])
        return out

    def cast(self, origins_world_m: np.ndarray, directions_world: np.ndarray) -> Hits:
        """Cast rays (directions need not be unit; t_m is then in units of |direction|)."""
        import open3d as o3d

        o = np.broadcast_to(np.asarray(origins_world_m, np.float32), directions_world.shape)
        rays = np.hstack([o, np.asarray(directions_world, np.float32)])
        res = self.raycaster.cast_rays(o3d.core.Tensor(np.ascontiguousarray(rays)))
        t = res["t_hit"].numpy().astype(np.float64)
        prim = res["primitive_ids"].numpy().astype(np.int64)
        hit = np.isfinite(t)
        n = len(t)
        body = np.full(n, -1, dtype=np.int32)
        material = np.full(n, -1, dtype=np.int16)
        body[hit] = self.tri_body[prim[hit]]
        material[hit] = self.tri_material[prim[hit]]
        instance = np.where(body >= 0, self.body_instance[np.maximum(body, 0)], 0).astype(np.int32)
        normal = res["primitive_normals"].numpy().astype(np.float64)
        d = np.asarray(directions_world, np.float64)
        flip = np.einsum("ij,ij->i", normal, d) > 0
        normal[flip] *= -1
        point = np.asarray(o, np.float64) + d * np.where(hit, t, 0.0)[:, None]
        # Per-ray gather of the hit body's transform: one pass, however many bodies are in view.
        Tb = self.T_body_from_world[np.maximum(body, 0)]
        point_body = np.einsum("nij,nj->ni", Tb[:, :3, :3], point) + Tb[:, :3, 3]
        point_body[~hit] = 0.0
        return Hits(t_m=np.where(hit, t, np.inf), point_world_m=point, normal_world=normal, body=body,
                    instance=instance, material=material, point_body_m=point_body)
