"""Stage 8, multipath ghosts.

Mirror ghost: the path radar -> vertical reflector -> target -> back makes the target appear at its
mirror image across the reflector plane (behind the reflector). Double bounce: radar -> target ->
own vehicle -> target -> radar appears at twice the range on the same azimuth with twice the
relative radial velocity. Ghosts are weak (RCS drop) and carry a high false-alarm probability.
"""

from __future__ import annotations

import numpy as np

from simradar.config import ArtefactConfig
from simradar.spec import RadarSpec
from simradar.stages.fov import fov_mask
from simradar.sweep import PROV_GHOST_DOUBLE, PROV_GHOST_MIRROR, RadarPoints


def find_reflectors(points: RadarPoints, cfg: ArtefactConfig) -> RadarPoints:
    """Vertical surfaces usable as mirrors: points with a horizontal-ish unit normal within range."""
    n = points.normal
    ok = (np.linalg.norm(n, axis=1) > 0.5) & (np.abs(n[:, 2]) <= cfg.reflector_max_normal_z)
    ok &= points.range_m <= cfg.reflector_max_range_m
    return points.take(ok)


def mirror_across_planes(xyz_m: np.ndarray, plane_points_m: np.ndarray, plane_normals: np.ndarray) -> np.ndarray:
    """Mirror each point i across the plane through plane_points_m[i] with normal plane_normals[i].

    Normals are made horizontal and unit first (the reflectors are vertical surfaces)."""
    nh = plane_normals.copy()
    nh[:, 2] = 0.0
    nh /= np.maximum(np.linalg.norm(nh, axis=1, keepdims=True), 1e-9)
    d = np.einsum("ij,ij->i", xyz_m - plane_points_m, nh)
    return xyz_m - 2.0 * d[:, None] * nh, nh


def make_ghosts(detections: RadarPoints, reflectors: RadarPoints, spec: RadarSpec, cfg: ArtefactConfig,
                radar_velocity_mps: np.ndarray, rng: np.random.Generator) -> RadarPoints:
    """Ghosts for about cfg.ghost_fraction of the detections (mirror where a reflector allows)."""
    n_det = len(detections)
    n_ghost = int(round(cfg.ghost_fraction * n_det))
    if n_ghost == 0:
        return RadarPoints.empty()
    parents = np.sort(rng.choice(n_det, size=n_ghost, replace=False))
    par = detections.take(parents)
    want_mirror = rng.random(n_ghost) < cfg.ghost_mirror_share
    xyz = par.xyz_m * np.array([2.0, 2.0, 1.0])  # double bounce default
    vel = 2.0 * par.velocity_mps - radar_velocity_mps  # relative velocity doubles
    prov = np.full(n_ghost, PROV_GHOST_DOUBLE, dtype=np.uint8)
    if len(reflectors) and want_mirror.any():
        idx = np.flatnonzero(want_mirror)
        pick = rng.integers(0, len(reflectors), len(idx))
        mxyz, nh = mirror_across_planes(par.xyz_m[idx], reflectors.xyz_m[pick], reflectors.normal[pick])
        # A valid mirror ghost lies behind its reflector, as seen from the radar.
        valid = (np.linalg.norm(mxyz[:, :2], axis=1) > reflectors.range_m[pick] + 0.5)
        valid &= np.abs(np.einsum("ij,ij->i", par.xyz_m[idx] - reflectors.xyz_m[pick], nh)) > 0.5
        v = par.velocity_mps[idx]
        mvel = v - 2.0 * np.einsum("ij,ij->i", v, nh)[:, None] * nh
        sel = idx[valid]
        xyz[sel] = mxyz[valid]
        vel[sel] = mvel[valid]
        prov[sel] = PROV_GHOST_MIRROR
    ghosts = par.with_(
        xyz_m=xyz,
        velocity_mps=vel,
        rcs_dbsm=par.rcs_dbsm - cfg.ghost_rcs_drop_db + rng.normal(0.0, 2.0, n_ghost),
        provenance=prov,
        elevation_m=xyz[:, 2].copy(),
    )
    return ghosts.take(fov_mask(spec, np.column_stack([xyz[:, :2], np.zeros(n_ghost)])))
