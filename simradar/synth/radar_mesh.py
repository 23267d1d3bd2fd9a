"""A radar model that ray-casts the synthetic world's meshes (not the LiDAR-subsampling model).

One sweep: a fan of rays over the beams' field of view (azimuth step x elevation rows, each ray
standing for a solid angle dAz x dEl) is cast from the radar origin into a `FrameGeometry`.

- Direct returns: every first hit within the beam's range gives a ray return of RCS
  sigma0(material) + 10 log10((r dAz)(r dEl)) + 20 log10|cos incidence| (dBsm). A point-target material
  (``Material.radar_point_rcs_dbsm``, e.g. a corner reflector) instead splits its one RCS evenly among the
  rays of one path kind that hit the body, so their cell holds that RCS whatever the ray density, range or
  incidence (a trihedral's response is broad: within about +-20 deg of its axis it stays near its maximum).
- Multipath (PROV_GHOST_MIRROR): a ray whose hit is specular (a `radar_specular` material, or
  asphalt / markings at grazing incidence) is mirrored about the surface normal and cast again
  (up to `max_bounces`). The echo is taken to come back the same way (radar -> mirror -> target ->
  mirror -> radar), so the apparent range is the unfolded one-way path d1 + d2 + ... along the
  ORIGINAL ray direction: exactly the target's mirror image behind the reflector. Its range rate
  is the one-way path-length rate; with the Householder reflections R_k of the mirrors (velocities
  v_mk at the reflection points) and the target's velocity v_t it equals u0 . (v_eff - v_radar) for
  v_eff = v_m1 + R1 (v_m2 - v_m1) + R1 R2 (v_t - v_m2) + ... (Fermat: sliding of the reflection
  points adds nothing), i.e. the over-ground velocity of the mirror image; v_eff is what the
  Doppler stage receives as the ghost's velocity. RCS of the target's surface at the unfolded path
  length, less `reflection_loss_db` per bounce (and a divergence loss off convex vehicle panels).
  Paths whose mirrors are all horizontal (the road) stay PROV_REAL: the image then lies at the
  target's own x, y (only its elevation is mirrored, and that is collapsed), the wall-road dihedral.
- Double bounce (PROV_GHOST_DOUBLE): a specular surface hit near normal incidence sends the echo
  back to the ego's front, which returns it once more: apparent at twice the range on the same ray,
  velocity 2 v_t - v_radar, RCS of the direct return less `double_bounce_loss_db`.
- See-through (PROV_SEE_THROUGH): the radar sits low and its waves pass under and past vehicles.
  For a share of the rays whose first hit is a vehicle ('vehicle.*'), the ray is continued through
  that vehicle (re-cast just past each hit until another body is hit) and the surface behind gives
  a return weaker by `see_through_loss_db`.

The ray returns (of any kind, at their apparent positions) are summed in linear RCS per
range-azimuth resolution cell (`detect.resolution_cells`); the cell's strongest ray gives its
position, velocity, class and provenance. Then as in `simradar.pipeline.simulate`: Swerling-1-like
fluctuation, `detect.detection_probability`, cluster merging, clutter, density subsampling to the
configured target in the reference view, the detection cap, elevation collapse, measurement noise
and `doppler.to_records` (the 18 nuScenes fields + provenance sidecar).

Simplifications: no antenna pattern (uniform gain within the FoV), no energy split between the
direct and the reflected/penetrating parts of a ray, ray-sampled (not integrated) footprints, the
double bounce off the ego with a fixed loss, see-through by a random share of rays rather than
by the actual gap geometry under the vehicle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from simradar.config import SimConfig
from simradar.pipeline import SimResult, report_detections, stopwatch
from simradar.spec import PRESETS, RadarSpec
from simradar.stages.detect import decide_detections, resolution_cells
from simradar.stages.fov import beam_range_limit_m
from simradar.sweep import (
    PROV_GHOST_DOUBLE,
    PROV_GHOST_MIRROR,
    PROV_REAL,
    PROV_SEE_THROUGH,
    CameraView,
    EgoMotion,
    RadarPoints,
    class_id_from_name,
)
from simradar.synth.scene import FrameGeometry


@dataclass(frozen=True)
class MeshRadarConfig:
    """Ray fan and propagation effects of the mesh radar model."""

    azimuth_step_deg: float = 0.25
    elevation_rows: int = 9
    elevation_half_fov_deg: float | None = None  # None: the spec's elevation acceptance
    jitter: bool = True  # stratified: each ray at a random spot of its azimuth x elevation cell
    multipath: bool = True
    max_bounces: int = 1
    reflection_loss_db: float = 6.0  # per bounce (the echo passes the mirror twice)
    # Vehicle panels are convex (flat boxes in the meshes): a mirror of radius rho spreads the beam by
    # 1 + 2 d / rho in one dimension after a leg d, each way: 20 log10(1 + 2 d / rho) extra loss. 0: off.
    vehicle_mirror_radius_m: float = 3.0
    grazing_specular_materials: tuple[str, ...] = ("asphalt", "marking")
    grazing_specular_deg: float = 10.0  # those materials are mirrors below this grazing angle
    wet_grazing_specular_deg: float = 25.0  # ... on a wet road (scene condition 'rain')
    horizontal_mirror_min_nz: float = 0.9  # |normal z| from which a mirror counts as horizontal (no ghost)
    double_bounce: bool = True
    double_bounce_min_cos: float = 0.95  # |cos incidence| on a specular surface for an echo back to the ego
    double_bounce_loss_db: float = 20.0
    see_through: bool = True
    see_through_share: float = 0.3  # of the rays whose first hit is a vehicle
    see_through_loss_db: float = 15.0
    see_through_max_steps: int = 10
    surface_offset_m: float = 1e-3  # re-cast origins leave the surface by this much


def ray_fan(spec: RadarSpec, config: MeshRadarConfig, rng: np.random.Generator | None
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
    """(directions (N,3) unit radar frame, azimuth (N,), elevation (N,), dAz, dEl) of one sweep's rays:
    the cells of an azimuth x elevation grid over the widest beam, at their centres or jittered."""
    half_az = spec.half_azimuth_rad
    d_az = math.radians(config.azimuth_step_deg)
    n_az = max(int(math.ceil(2.0 * half_az / d_az - 1e-9)), 1)
    half_el = (spec.elevation_half_fov_rad if config.elevation_half_fov_deg is None
               else math.radians(config.elevation_half_fov_deg))
    n_el = max(int(config.elevation_rows), 1)
    d_el = 2.0 * half_el / n_el
    az0 = -0.5 * n_az * d_az + (np.arange(n_az) + 0.5) * d_az
    el0 = -half_el + (np.arange(n_el) + 0.5) * d_el
    az, el = (a.ravel() for a in np.meshgrid(az0, el0, indexing="ij"))
    if config.jitter and rng is not None:
        az = az + rng.uniform(-0.5, 0.5, len(az)) * d_az
        el = el + rng.uniform(-0.5, 0.5, len(el)) * d_el
    az = np.clip(az, -half_az, half_az)
    ce = np.cos(el)
    dirs = np.column_stack([ce * np.cos(az), ce * np.sin(az), np.sin(el)])
    return dirs, az, el, d_az, d_el


SPEED_OF_LIGHT_MPS = 299_792_458.0
ARS408_CARRIER_HZ = 76.5e9  # the ARS 408-21 transmits in the 76-77 GHz band


def trihedral_rcs_dbsm(edge_m: float, frequency_hz: float = ARS408_CARRIER_HZ) -> float:
    """Peak RCS (dBsm) of a triangular trihedral corner reflector of inner edge length ``edge_m`` (metres) along its
    symmetry axis, the physical-optics result sigma = 4 pi a^4 / (3 lambda^2) (Knott, Shaeffer and Tuley, "Radar
    Cross Section", table of canonical targets); lambda = c / ``frequency_hz``. A 10 cm reflector at 76.5 GHz:
    14.4 dBsm."""
    if edge_m <= 0 or frequency_hz <= 0:
        raise ValueError(f"a corner reflector needs a positive edge and frequency, got {edge_m} m, {frequency_hz} Hz")
    wavelength_m = SPEED_OF_LIGHT_MPS / frequency_hz
    return 10.0 * math.log10(4.0 * math.pi * edge_m**4 / (3.0 * wavelength_m**2))


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)


class _Returns:
    """Ray returns collected in the radar frame (apparent positions), concatenated at the end."""

    def __init__(self):
        self.parts: list[dict[str, np.ndarray]] = []

    def add(self, ray: np.ndarray, xyz: np.ndarray, vel: np.ndarray, rcs: np.ndarray, normal: np.ndarray,
            body: np.ndarray, material: np.ndarray, provenance, tables: dict) -> None:
        if len(ray) == 0:
            return
        self.parts.append(dict(
            xyz_m=xyz, velocity_mps=vel, rcs_dbsm=rcs, normal=normal,
            intensity=tables["reflectance"][material], class_id=tables["class_id"][body],
            instance=tables["instance"][body],
            provenance=np.broadcast_to(np.asarray(provenance, np.uint8), len(ray)).copy(),
            source_index=ray.astype(np.int32), elevation_m=xyz[:, 2]))

    def points(self) -> RadarPoints:
        if not self.parts:
            return RadarPoints.empty()
        cols = {k: np.concatenate([p[k] for p in self.parts]) for k in self.parts[0]}
        return RadarPoints.from_arrays(cols.pop("xyz_m"), **cols)


def _tables(fg: FrameGeometry, config: MeshRadarConfig) -> dict:
    scene = fg.scene
    mats = scene.materials
    grazing_deg = config.wet_grazing_specular_deg if scene.condition == "rain" else config.grazing_specular_deg
    return dict(
        sigma0=np.array([m.radar_rcs_dbsm_per_m2 for m in mats], float),
        point_rcs=np.array([np.nan if m.radar_point_rcs_dbsm is None else m.radar_point_rcs_dbsm for m in mats],
                           float),
        specular=np.array([m.radar_specular for m in mats], bool),
        grazing=np.array([m.name in config.grazing_specular_materials for m in mats], bool),
        sin_grazing=math.sin(math.radians(grazing_deg)),
        reflectance=np.array([m.lidar_reflectance for m in mats], float),
        class_id=np.array([class_id_from_name(b.category) for b in scene.bodies], np.int16),
        instance=np.where(fg.body_instance > 0, fg.body_instance, -1).astype(np.int32),
        vehicle=np.array([b.category.startswith("vehicle.") for b in scene.bodies], bool),
    )


def trace_returns(fg: FrameGeometry, T_world_from_radar: np.ndarray, ego: EgoMotion, spec: RadarSpec,
                  config: MeshRadarConfig, rng: np.random.Generator, times: dict[str, float] | None = None
                  ) -> RadarPoints:
    """All ray returns of one sweep (direct, ghosts, see-through) in the radar frame at their apparent
    positions; `rcs_dbsm` per ray, `velocity_mps` the (effective) over-ground velocity, radar frame."""
    lap = stopwatch(times if times is not None else {})

    tab = _tables(fg, config)
    R_wr = np.asarray(T_world_from_radar, float)[:3, :3]
    origin = np.asarray(T_world_from_radar, float)[:3, 3]
    dirs_r, az, el, d_az, d_el = ray_fan(spec, config, rng)
    dirs_w = dirs_r @ R_wr.T
    # Slant range limit per ray: the beams' horizontal limit at its azimuth.
    r_lim = np.maximum(beam_range_limit_m(spec.near, az), beam_range_limit_m(spec.far, az)) / np.cos(el)
    footprint_db = 10.0 * math.log10(d_az * d_el)

    def rcs_db(material, path_m, cos_inc, body):
        out = (tab["sigma0"][material] + footprint_db + 20.0 * np.log10(np.maximum(path_m, 1e-3))
               + 20.0 * np.log10(np.maximum(np.abs(cos_inc), 1e-3)))
        point = np.flatnonzero(np.isfinite(tab["point_rcs"][material]))
        if len(point):  # one RCS per point-target body, shared by the rays (of this path kind) on it
            _, inv, n_rays = np.unique(body[point], return_inverse=True, return_counts=True)
            out[point] = tab["point_rcs"][material[point]] - 10.0 * np.log10(n_rays[inv])
        return out

    def to_radar(v_world):
        return v_world @ R_wr  # rows: R_wr^T v

    out = _Returns()
    h = fg.cast(origin, dirs_w)
    lap("cast")
    ok = h.hit & (h.t_m <= r_lim)
    ray = np.flatnonzero(ok)
    t1, p1, n1 = h.t_m[ray], h.point_world_m[ray], _unit(h.normal_world[ray])
    b1, m1 = h.body[ray], h.material[ray]
    d1 = dirs_w[ray]
    cos1 = -np.einsum("ij,ij->i", d1, n1)  # normals face the ray
    v1_w = fg.body_velocity_world(b1, p1)
    v1 = to_radar(v1_w)
    rcs1 = rcs_db(m1, t1, cos1, b1)
    out.add(ray, dirs_r[ray] * t1[:, None], v1, rcs1, to_radar(n1), b1, m1, PROV_REAL, tab)
    lap("direct")

    def is_mirror(material, cos_inc):
        return tab["specular"][material] | (tab["grazing"][material] & (np.abs(cos_inc) < tab["sin_grazing"]))

    mirror1 = is_mirror(m1, cos1)
    if config.double_bounce:
        db = mirror1 & (np.abs(cos1) >= config.double_bounce_min_cos) & (2.0 * t1 <= r_lim[ray])
        v_radar = np.asarray(ego.radar_velocity_mps(), float)
        out.add(ray[db], dirs_r[ray[db]] * (2.0 * t1[db])[:, None], 2.0 * v1[db] - v_radar,
                rcs1[db] - config.double_bounce_loss_db, to_radar(n1[db]), b1[db], m1[db], PROV_GHOST_DOUBLE, tab)

    if config.multipath and config.max_bounces > 0:
        sel = np.flatnonzero(mirror1)
        g_ray, path = ray[sel], t1[sel].copy()
        pos, nrm, d, v_m = p1[sel], n1[sel], d1[sel], v1_w[sel]
        M = np.broadcast_to(np.eye(3), (len(sel), 3, 3)).copy()
        acc = v_m.copy()  # v_eff so far: velocity of the first reflection point
        loss = np.zeros(len(sel))  # dB accumulated over the bounces so far
        curved = tab["vehicle"][b1[sel]]
        # Mirrors with a horizontal normal (the road) keep the image's horizontal position: after the
        # elevation collapse such returns are the target's own (the wall-road dihedral), not ghosts.
        displaced = np.abs(nrm[:, 2]) < config.horizontal_mirror_min_nz
        for bounce in range(config.max_bounces):
            if len(g_ray) == 0:
                break
            dn = np.einsum("ij,ij->i", d, nrm)
            d = _unit(d - 2.0 * dn[:, None] * nrm)
            M = M - 2.0 * np.einsum("kij,kj,kl->kil", M, nrm, nrm)  # M R, R = I - 2 n n^T
            h2 = fg.cast(pos + nrm * config.surface_offset_m, d)
            path2 = path + np.where(h2.hit, h2.t_m, np.inf)
            ok2 = h2.hit & (path2 <= r_lim[g_ray])
            loss = loss + config.reflection_loss_db
            if config.vehicle_mirror_radius_m > 0:
                spread = 1.0 + 2.0 * np.where(h2.hit, h2.t_m, 0.0) / config.vehicle_mirror_radius_m
                loss = loss + np.where(curved, 20.0 * np.log10(spread), 0.0)
            k = np.flatnonzero(ok2)
            n2 = _unit(h2.normal_world[k])
            cos2 = -np.einsum("ij,ij->i", d[k], n2)
            v_t = fg.body_velocity_world(h2.body[k], h2.point_world_m[k])
            v_eff = acc[k] + np.einsum("kij,kj->ki", M[k], v_t - v_m[k])
            # The apparent normal: the target's, mirrored back into the original ray's frame.
            n_app = np.einsum("kij,kj->ki", M[k], n2)
            out.add(g_ray[k], dirs_r[g_ray[k]] * path2[k][:, None], to_radar(v_eff),
                    rcs_db(h2.material[k], path2[k], cos2, h2.body[k]) - loss[k],
                    to_radar(n_app), h2.body[k], h2.material[k],
                    np.where(displaced[k], PROV_GHOST_MIRROR, PROV_REAL), tab)
            # Chain: targets that are mirrors themselves reflect once more.
            nxt = k[is_mirror(h2.material[k], cos2)]
            if bounce + 1 >= config.max_bounces or len(nxt) == 0:
                break
            n_next = _unit(h2.normal_world[nxt])
            v_next = fg.body_velocity_world(h2.body[nxt], h2.point_world_m[nxt])
            acc = acc[nxt] + np.einsum("kij,kj->ki", M[nxt], v_next - v_m[nxt])
            g_ray, path, pos, nrm, d, v_m, M = (g_ray[nxt], path2[nxt], h2.point_world_m[nxt], n_next, d[nxt],
                                                v_next, M[nxt])
            loss, curved = loss[nxt], tab["vehicle"][h2.body[nxt]]
            displaced = displaced[nxt] | (np.abs(n_next[:, 2]) < config.horizontal_mirror_min_nz)
        lap("multipath")

    # Drawn for every first hit, so the random stream does not depend on the scene's vehicles.
    through = rng.random(len(ray)) < config.see_through_share
    if config.see_through and config.see_through_share > 0:
        sel = np.flatnonzero(through & tab["vehicle"][b1])
        s_ray, skip, pos, d = ray[sel], b1[sel], p1[sel], d1[sel]
        for _ in range(config.see_through_max_steps):
            if len(s_ray) == 0:
                break
            h3 = fg.cast(pos + d * (10.0 * config.surface_offset_m), d)
            path3 = np.linalg.norm(h3.point_world_m - origin, axis=1)
            inside = h3.hit & (h3.body == skip) & (path3 <= r_lim[s_ray])
            ok3 = h3.hit & ~inside & (path3 <= r_lim[s_ray])
            k = np.flatnonzero(ok3)
            n3 = _unit(h3.normal_world[k])
            cos3 = -np.einsum("ij,ij->i", d[k], n3)
            v3 = fg.body_velocity_world(h3.body[k], h3.point_world_m[k])
            out.add(s_ray[k], dirs_r[s_ray[k]] * path3[k][:, None], to_radar(v3),
                    rcs_db(h3.material[k], path3[k], cos3, h3.body[k]) - config.see_through_loss_db, to_radar(n3),
                    h3.body[k], h3.material[k], PROV_SEE_THROUGH, tab)
            s_ray, skip, pos, d = s_ray[inside], skip[inside], h3.point_world_m[inside], d[inside]
        lap("seethrough")
    return out.points()


def cells_from_returns(returns: RadarPoints, spec: RadarSpec, cfg: SimConfig, rng: np.random.Generator
                       ) -> tuple[RadarPoints, np.ndarray, np.ndarray]:
    """One candidate per occupied resolution cell (linear RCS summed over its rays; the strongest
    ray's position, velocity and provenance), with (detected (M,) bool, p_detect (M,))."""
    det_cfg = cfg.detection
    pts = returns.take(returns.range_m >= spec.min_range_m)
    cell = resolution_cells(spec, pts)
    pts, cell = pts.take(cell >= 0), cell[cell >= 0]
    if len(pts) == 0:
        return pts, np.zeros(0, dtype=bool), np.zeros(0)
    lin = 10.0 ** (pts.rcs_dbsm / 10.0)
    _, inv = np.unique(cell, return_inverse=True)
    total = np.bincount(inv, weights=lin)
    order = np.lexsort((pts.source_index, -lin, inv))  # strongest first, ties by ray
    first = np.ones(len(order), dtype=bool)
    first[1:] = inv[order][1:] != inv[order][:-1]
    rep = order[first]
    rcs = 10.0 * np.log10(np.maximum(total[inv[rep]], 1e-30))
    return decide_detections(pts.take(rep), rcs, spec, det_cfg, rng)


def simulate_radar_mesh(fg: FrameGeometry, T_world_from_radar: np.ndarray, ego: EgoMotion, view: CameraView | None,
                        cfg: SimConfig, rng: np.random.Generator, spec: RadarSpec | None = None,
                        config: MeshRadarConfig | None = None) -> SimResult:
    """One radar sweep from the meshes of `fg`, the radar at T_world_from_radar (x forward, y left,
    z up); `ego` in the radar frame. Output as `simradar.pipeline.simulate` (records RADAR_DTYPE in
    the radar frame, provenance sidecar with in_view, per-stage milliseconds). `view` is the
    reference camera the density target refers to (None: every point counts as in view)."""
    spec = spec or PRESETS[cfg.spec]()
    config = config or MeshRadarConfig()
    times: dict[str, float] = {}
    returns = trace_returns(fg, T_world_from_radar, ego, spec, config, rng, times)
    lap = stopwatch(times)

    cands, detected, p_detect = cells_from_returns(returns, spec, cfg, rng)
    lap("detect")
    # Ghosts and see-through returns are already among the candidates: no shares to reserve, nothing to add.
    return report_detections(cands, detected, p_detect, spec, cfg, ego, view, rng, lap, times=times)
