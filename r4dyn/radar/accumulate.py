"""Radar measurement accumulation with Doppler motion compensation, and projection into the image.

R4Dyn (section 3.2 "Measurement Accumulation" and supplementary "Radar Accumulation") maps every
detection of a sweep taken at time t - tau to the reference time t:
    x_t = x_{t-tau} + Delta d_x + v_x * tau
    y_t = y_{t-tau} + Delta d_y + v_y * tau
    z_t = z_{t-tau} + Delta d_z

where Delta d is the ego/sensor pose change between the two measurements and (v_x, v_y) is the
ego-motion-compensated Doppler velocity of the target (nuScenes `vx_comp`, `vy_comp`, expressed in
the radar frame of the sweep that measured it). The radar has no elevation, so z gets no target
motion, only the pose change.

Frames: the *sweep frame* is the radar sensor frame of one sweep (nuScenes radar coordinates,
x forward, y left, z up, metres); the *reference frame* is whatever `T_ref_from_sweep` maps into,
normally the radar sensor frame of the reference (key-frame) sweep. `T_ref_from_sweep` is a rigid
4x4 homogeneous transform, ``p_ref = T_ref_from_sweep @ p_sweep``.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from simradar.geometry import (
    apply_transform,
    in_image,
    invert_transform,
    pixel_index,
    project_points,
    rotate_vectors,
)
from simradar.io.nuscenes import T_global_from_sensor
from simradar.io.pcd import RADAR_DTYPE, default_filter_mask, read_radar_pcd

# Sweep offsets relative to the reference (key) sweep, as in the paper's experimental setup:
# 7 sweeps t-3 .. t+3 for the weak supervision, 4 sweeps t-3 .. t0 for the radar input.
SUPERVISION_SWEEP_OFFSETS: tuple[int, ...] = (-3, -2, -1, 0, 1, 2, 3)
INPUT_SWEEP_OFFSETS: tuple[int, ...] = (-3, -2, -1, 0)
NUM_SUPERVISION_SWEEPS: int = len(SUPERVISION_SWEEP_OFFSETS)
NUM_INPUT_SWEEPS: int = len(INPUT_SWEEP_OFFSETS)

# One sweep as accumulate_sweeps takes it: (records of RADAR_DTYPE, T_ref_from_sweep (4,4), dt_s).
Sweep = tuple[np.ndarray, np.ndarray, float]


@dataclass(frozen=True)
class AccumulatedRadar:
    """Radar points of several sweeps, all in the reference frame at the reference time.

    points: (N,3) float64, metres, reference frame, motion-compensated to the reference time.
    velocity: (N,3) float64, m/s, the compensated Doppler velocity (vx_comp, vy_comp, 0) rotated
        into the reference frame.
    sweep_index: (N,) int64, position of the source sweep in the list given to accumulate_sweeps.
    rcs: (N,) float32, radar cross section in dBsm, carried along for consumers.
    """

    points: np.ndarray
    velocity: np.ndarray
    sweep_index: np.ndarray
    rcs: np.ndarray

    def __len__(self) -> int:
        return len(self.points)


def compensate_sweep(records: np.ndarray, dt_s: float) -> np.ndarray:
    """Doppler-compensated positions (N,3) float64 of one sweep, in that sweep's own radar frame.

    dt_s = t_ref - t_sweep in seconds. A sweep from the past (dt_s > 0) has its points moved forward
    along their velocity to the reference time, a sweep from the future (dt_s < 0) has them moved
    back: x += vx_comp * dt_s, y += vy_comp * dt_s, z unchanged (no elevation velocity).
    """
    rec = np.asarray(records)
    if rec.dtype != RADAR_DTYPE:
        raise ValueError(f"records must have RADAR_DTYPE, got {rec.dtype}")
    pts = np.stack([rec["x"], rec["y"], rec["z"]], axis=1).astype(np.float64)
    pts[:, 0] += rec["vx_comp"].astype(np.float64) * dt_s
    pts[:, 1] += rec["vy_comp"].astype(np.float64) * dt_s
    return pts


def accumulate_sweeps(sweeps: Sequence[Sweep], use_default_filter: bool = True, doppler: bool = True
                      ) -> AccumulatedRadar:
    """Accumulate radar sweeps into the reference frame at the reference time.

    sweeps: list of (records, T_ref_from_sweep, dt_s): records a RADAR_DTYPE array of one sweep
        (sweep radar frame, metres), T_ref_from_sweep (4,4) the rigid sweep-to-reference transform,
        dt_s = t_ref - t_sweep in seconds (positive for past sweeps, negative for future ones, 0 for
        the reference sweep).
    use_default_filter: drop records that fail the nuScenes devkit's default radar filters
        (invalid_state 0, dyn_prop 0..6, ambig_state 3), as `RadarPointCloud.from_file` does.
        Points with a non-finite position or velocity are always dropped.

    doppler: target-motion compensation with the Doppler velocity (default, paper I5/I6 and the
        supervision). False (paper ablation I4, "radar accum." without Doppler): only the ego pose
        change is applied, so a moving target stays where the older sweep measured it.

    Each sweep is first motion-compensated in its own frame (compensate_sweep), then mapped with its
    pose, which is the paper's x_t = x_{t-tau} + Delta d + v * tau with v in the sweep's frame.
    """
    pts_all, vel_all, idx_all, rcs_all = [], [], [], []
    for i, (records, T_ref_from_sweep, dt_s) in enumerate(sweeps):
        rec = np.asarray(records)
        if rec.dtype != RADAR_DTYPE:
            raise ValueError(f"sweep {i}: records must have RADAR_DTYPE, got {rec.dtype}")
        keep = np.ones(len(rec), dtype=bool)
        if use_default_filter:
            keep &= default_filter_mask(rec)
        for name in ("x", "y", "z", "vx_comp", "vy_comp"):
            keep &= np.isfinite(rec[name])
        rec = rec[keep]
        T = np.asarray(T_ref_from_sweep, dtype=np.float64).reshape(4, 4)
        pts_all.append(apply_transform(T, compensate_sweep(rec, float(dt_s) if doppler else 0.0)))
        vel = np.zeros((len(rec), 3))
        vel[:, 0], vel[:, 1] = rec["vx_comp"], rec["vy_comp"]
        vel_all.append(rotate_vectors(T, vel))
        idx_all.append(np.full(len(rec), i, dtype=np.int64))
        rcs_all.append(rec["rcs"].astype(np.float32))
    if not pts_all:
        return AccumulatedRadar(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros(0, np.float32))
    return AccumulatedRadar(
        points=np.concatenate(pts_all).reshape(-1, 3),
        velocity=np.concatenate(vel_all).reshape(-1, 3),
        sweep_index=np.concatenate(idx_all),
        rcs=np.concatenate(rcs_all),
    )


@dataclass(frozen=True)
class ProjectedRadar:
    """Radar points that project into the image.

    uv: (N,2) float64 continuous pixel coordinates (u column, v row; pixel (i, j) is centred at (i, j), so its
        integer index is :func:`simradar.geometry.pixel_index` ``floor(uv + 0.5)``).
    depth: (N,) float64 camera z in metres (> min_depth_m).
    index: (N,) int64 row of each point in the array given to project_radar.
    """

    uv: np.ndarray
    depth: np.ndarray
    index: np.ndarray

    def __len__(self) -> int:
        return len(self.depth)


def project_radar(points_ref: np.ndarray, T_cam_from_ref: np.ndarray, K: np.ndarray, size_wh: tuple[int, int],
                  min_depth_m: float = 0.1) -> ProjectedRadar:
    """Project (N,3) reference-frame points (metres) into a size_wh = (W, H) image with intrinsics K (3,3).

    Keeps the points in front of the camera (z > min_depth_m) whose pixel lies in the image.
    """
    pts = np.asarray(points_ref, dtype=np.float64).reshape(-1, 3)
    uv, z, _ = project_points(pts, T_cam_from_ref, K, size_wh, min_depth_m=min_depth_m)
    front = np.flatnonzero(z > min_depth_m)
    idx = front[in_image(pixel_index(uv[front]), size_wh)]
    return ProjectedRadar(uv=uv[idx], depth=z[idx], index=idx.astype(np.int64))


def detection_keep_mask(n_points: int, keep_fraction: float, seed: int, sweep_key: str) -> np.ndarray:
    """(n_points,) bool: which detections of one sweep survive the radar-percentage subsampling.

    Paper table 4 ("Radar %"): a share of the radar detections is excluded from the dataset, both for the
    input and for the weak supervision. Each detection gets a uniform draw u in [0, 1) from a generator
    seeded by ``(seed, crc32(sweep_key))`` (``sweep_key``: the sweep's sample_data token) and is kept when
    u < keep_fraction. The decision of a detection therefore depends only on its sweep, its position in the
    sweep file and the seed: the same detection is dropped for the input, for the supervision and in every
    epoch. keep_fraction 1 keeps all, 0 none.
    """
    if not 0.0 <= keep_fraction <= 1.0:
        raise ValueError(f"keep_fraction must be in [0, 1], got {keep_fraction}")
    if keep_fraction >= 1.0:
        return np.ones(int(n_points), dtype=bool)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, zlib.crc32(sweep_key.encode())]))
    return rng.random(int(n_points)) < keep_fraction


# --------------------------------------------------------------------------------------------
# nuScenes helpers (duck-typed on a nuscenes.nuscenes.NuScenes object; the devkit is not imported).


def nuscenes_radar_sweeps(nusc: Any, ref_sample_data_token: str,
                          offsets: Sequence[int] = SUPERVISION_SWEEP_OFFSETS, keep_fraction: float = 1.0,
                          seed: int = 0) -> list[Sweep]:
    """Sweeps around a reference radar sample_data, ready for accumulate_sweeps.

    Walks the sample_data prev/next links |offset| steps for each offset (the reference radar
    sensor frame at the reference time is the reference frame). Offsets past the start or end of
    the scene are skipped, so fewer sweeps may come back. Reads the PCD files with
    simradar.io.pcd.read_radar_pcd (unfiltered records). dt_s = (t_ref - t_sweep) from the
    microsecond timestamps. keep_fraction < 1 drops detections with :func:`detection_keep_mask`
    (keyed by each sweep's token and ``seed``).
    """
    from pathlib import Path


    ref = nusc.get("sample_data", ref_sample_data_token)
    T_ref_from_global = invert_transform(T_global_from_sensor(nusc, ref_sample_data_token))
    out: list[Sweep] = []
    for off in offsets:
        token = ref_sample_data_token
        key = "next" if off > 0 else "prev"
        for _ in range(abs(int(off))):
            token = nusc.get("sample_data", token)[key] if token else ""
        if not token:
            continue
        sd = nusc.get("sample_data", token)
        records = read_radar_pcd(Path(nusc.dataroot) / sd["filename"])
        if keep_fraction < 1.0:
            records = records[detection_keep_mask(len(records), keep_fraction, seed, str(token))]
        T = T_ref_from_global @ T_global_from_sensor(nusc, token)
        out.append((records, T, (ref["timestamp"] - sd["timestamp"]) * 1e-6))
    return out
