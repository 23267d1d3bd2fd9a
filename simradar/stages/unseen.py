"""Objects the LiDAR misses: annotated boxes with no LiDAR point become radar candidates.

Beyond the LiDAR's reach (nuScenes' 32-beam LIDAR_TOP returns little past 70-100 m) or between its beams, an
annotated object still returns to the radar when the radar equation says it is detectable. Each box with at most
``DetectionConfig.unseen_max_lidar_points`` LiDAR points and a known class (its RCS) gets one pseudo point where
the box is nearest the radar (its surface point closest to the radar origin), with the box's class, instance and
velocity. It then passes the same field-of-view test, radar visibility (a LiDAR surface in front of it hides it),
resolution cell, class RCS and detection draw as any LiDAR point; provenance ``PROV_UNSEEN_OBJECT`` marks it in
the sidecar.
"""

from __future__ import annotations

import numpy as np

from simradar.geometry import apply_transform, rotate_vectors
from simradar.spec import RadarSpec
from simradar.stages.fov import fov_mask
from simradar.sweep import PROV_UNSEEN_OBJECT, UNKNOWN_CLASS, ObjectBoxes, RadarPoints


def nearest_box_points(centers_m: np.ndarray, sizes_lwh_m: np.ndarray, rotations: np.ndarray,
                       origin_m: np.ndarray) -> np.ndarray:
    """(K,3) the point of each solid box nearest ``origin_m`` (the origin itself where it is inside), same frame."""
    local = np.einsum("kji,kj->ki", rotations, origin_m[None, :] - centers_m)  # R^T (o - c)
    half = 0.5 * np.asarray(sizes_lwh_m, float)
    return centers_m + np.einsum("kij,kj->ki", rotations, np.clip(local, -half, half))


def unseen_object_points(boxes: ObjectBoxes | None, T_radar_from_sweep: np.ndarray, spec: RadarSpec,
                         max_lidar_points: int) -> RadarPoints:
    """Radar-frame pseudo points (one per box with <= ``max_lidar_points`` LiDAR points, inside the field of
    view); ``provenance`` PROV_UNSEEN_OBJECT (the pipeline numbers their ``source_index`` past the sweep's points)."""
    if boxes is None or len(boxes) == 0:
        return RadarPoints.empty()
    sel = np.flatnonzero((np.asarray(boxes.lidar_points) <= max_lidar_points) & (boxes.class_id != UNKNOWN_CLASS))
    if len(sel) == 0:
        return RadarPoints.empty()
    T = np.asarray(T_radar_from_sweep, float)
    centers = apply_transform(T, boxes.centers_m[sel])
    rotations = np.einsum("ij,kjl->kil", T[:3, :3], boxes.rotations[sel])
    xyz = nearest_box_points(centers, boxes.sizes_lwh_m[sel], rotations, np.zeros(3))
    ok = (xyz[:, 0] > 0) & fov_mask(spec, xyz) if len(xyz) else np.zeros(0, bool)
    xyz, sel = xyz[ok], sel[ok]
    n = len(sel)
    return RadarPoints.from_arrays(
        xyz, velocity_mps=rotate_vectors(T, boxes.velocity_mps[sel]), class_id=boxes.class_id[sel],
        instance=boxes.instance[sel], provenance=np.full(n, PROV_UNSEEN_OBJECT), source_index=np.full(n, -1))
