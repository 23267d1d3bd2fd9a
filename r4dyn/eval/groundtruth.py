"""Ground-truth depth of a nuScenes CAM_FRONT key frame: one raw LIDAR_TOP sweep projected into the camera.

For the camera ``sample_data`` record of a key frame, the sample's LIDAR_TOP record (one raw sweep, no
accumulation) is read and transformed as the devkit's ``map_pointcloud_to_image`` does: lidar -> ego (lidar
calibrated_sensor) -> global (the LiDAR's ego pose) -> ego (the camera's ego pose) -> camera (camera
calibrated_sensor). Points are projected with the intrinsics at the network resolution ``size_wh``, scaled as
:class:`r4dyn.data.NuScenesDepth` does (:func:`r4dyn.data.transforms.resize_intrinsics`, half-pixel convention,
pixel centres at integer coordinates, so point ``(u, v)`` falls in pixel ``(floor(u + 0.5), floor(v + 0.5))``).
Points with ``min_depth < z < max_depth`` (1e-3, 80 m) inside the image are kept, and per pixel only the nearest.

Per point class: the lidarseg label when the LiDAR record has one (``nusc.lidarseg``; the ``.bin`` holds one
uint8 per point, mapped to names through category.json ``index``). Without lidarseg: the category of the
annotated box (``nusc.get_boxes`` on the LiDAR record, tested with ``points_in_box`` in the LiDAR frame)
containing the point, else ``'static.other'`` (an unlabelled point counts in the 'Other' group). The attribute
is that of the box containing the point (first annotation attribute, e.g. 'vehicle.moving'), '' when none.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from r4dyn.eval.metrics import MAX_DEPTH, MIN_DEPTH
from r4dyn.geometry import resize_intrinsics
from simradar.geometry import in_image, pixel_index
from simradar.io.nuscenes import T_global_from_sensor, read_lidar_top

__all__ = ["UNLABELLED", "GroundTruth", "lidar_ground_truth", "native_ground_truth", "project_to_grid"]

UNLABELLED = "static.other"
LIDAR_CHANNEL = "LIDAR_TOP"


@dataclass(frozen=True)
class GroundTruth:
    uv: np.ndarray  # (N, 2) int64 pixel (column, row) at the network resolution
    depth: np.ndarray  # (N,) float64 camera-frame z, metres
    categories: np.ndarray  # (N,) str category names
    attributes: np.ndarray  # (N,) str attribute names ('' for none)
    index: np.ndarray  # (N,) int64 index of each point in the raw LiDAR sweep
    size_wh: tuple[int, int]

    def __len__(self) -> int:
        return int(self.depth.shape[0])


def _orig_wh(nusc, sd: dict) -> tuple[int, int]:
    w, h = int(sd.get("width") or 0), int(sd.get("height") or 0)
    if w > 0 and h > 0:
        return w, h
    import cv2

    img = cv2.imread(os.path.join(nusc.dataroot, sd["filename"]), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FileNotFoundError(f"cannot read image {sd['filename']}")
    return int(img.shape[1]), int(img.shape[0])


def _lidarseg_names(nusc, lidar_token: str, n_points: int) -> np.ndarray | None:
    table = getattr(nusc, "lidarseg", None)
    if not table:
        return None
    try:
        rec = nusc.get("lidarseg", lidar_token)  # the devkit looks lidarseg up by the LiDAR sample_data token
    except KeyError:
        rec = next((r for r in table if r.get("sample_data_token") == lidar_token), None)
    if rec is None:
        return None
    labels = np.fromfile(os.path.join(nusc.dataroot, rec["filename"]), dtype=np.uint8)
    if labels.shape[0] != n_points:
        raise ValueError(f"lidarseg {rec['filename']}: {labels.shape[0]} labels for {n_points} points")
    lookup = {int(c["index"]): c["name"] for c in nusc.category if "index" in c}
    names = np.array([lookup.get(i, "noise") for i in range(256)], dtype=object)
    return names[labels].astype(str)


def _box_labels(nusc, lidar_token: str, points_lidar: np.ndarray, T_lidar_from_global: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """(categories, attributes) (N,) from the annotated boxes containing each point ('' where none)."""
    from nuscenes.utils.geometry_utils import points_in_box
    from pyquaternion import Quaternion

    n = points_lidar.shape[1]
    cats = np.full(n, "", dtype=object)
    attrs = np.full(n, "", dtype=object)
    R = T_lidar_from_global[:3, :3]
    t = T_lidar_from_global[:3, 3]
    for box in nusc.get_boxes(lidar_token):
        box.rotate(Quaternion(matrix=R, atol=1e-6))
        box.translate(t)
        inside = points_in_box(box, points_lidar[:3]) & (cats == "")
        if not inside.any():
            continue
        cats[inside] = box.name
        attr = ""
        if box.token:
            try:
                ann = nusc.get("sample_annotation", box.token)
                if ann["attribute_tokens"]:
                    attr = nusc.get("attribute", ann["attribute_tokens"][0])["name"]
            except KeyError:
                attr = ""
        attrs[inside] = attr
    return cats.astype(str), attrs.astype(str)


def project_to_grid(points_cam: np.ndarray, K: np.ndarray, size_wh: tuple[int, int],
                    min_depth: float = MIN_DEPTH, max_depth: float = MAX_DEPTH) -> tuple[np.ndarray, np.ndarray]:
    """(index (M,) int64 into ``points_cam``, uv (M,2) int64 pixel column, row): the nearest point per pixel.

    ``points_cam`` (N,3) metres in the camera frame (z forward), ``K`` (3,3) at the grid size ``size_wh`` (W,H).
    Keeps ``min_depth < z < max_depth`` and pixels ``floor(u + 0.5), floor(v + 0.5)`` inside the grid; one point
    per pixel (smallest z, ties: lower index), returned in row-major pixel order.
    """
    pts = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
    w, h = int(size_wh[0]), int(size_wh[1])
    z = pts[:, 2]
    idx = np.flatnonzero(np.isfinite(z) & (z > min_depth) & (z < max_depth))
    proj = pts[idx] @ np.asarray(K, dtype=np.float64).T
    pix = pixel_index(proj[:, :2] / proj[:, 2:3])
    inside = in_image(pix, (w, h))
    idx, u, v = idx[inside], pix[inside, 0], pix[inside, 1]
    order = np.lexsort((idx, z[idx]))  # nearest first, ties by lower point index
    idx, u, v = idx[order], u[order], v[order]
    _, first = np.unique(v * w + u, return_index=True)
    return idx[first], np.stack([u[first], v[first]], axis=1)


def lidar_ground_truth(nusc, cam_token: str, size_wh: tuple[int, int], min_depth: float = MIN_DEPTH,
                       max_depth: float = MAX_DEPTH, half_pixel: bool = True, classes: bool = True) -> GroundTruth:
    """Projected LiDAR ground truth of one CAM_FRONT key-frame ``sample_data`` (see the module docstring).

    ``classes=False`` skips the per-point classes (lidarseg read and box tests; categories are then all
    'static.other', attributes ''), for users that need only the depths, such as LiDAR-supervised training.
    """
    import torch


    cam = nusc.get("sample_data", cam_token)
    sample = nusc.get("sample", cam["sample_token"])
    lidar_token = sample["data"].get(LIDAR_CHANNEL)
    w, h = int(size_wh[0]), int(size_wh[1])
    empty = GroundTruth(np.zeros((0, 2), np.int64), np.zeros(0), np.zeros(0, dtype=str), np.zeros(0, dtype=str),
                        np.zeros(0, np.int64), (w, h))
    if not lidar_token:
        return empty
    lidar = nusc.get("sample_data", lidar_token)
    # validated read (size, NaN): the devkit's LidarPointCloud raised 'cannot reshape array' on a truncated file
    pts = read_lidar_top(os.path.join(nusc.dataroot, lidar["filename"]))[:, :3].T.astype(np.float64)  # (3, N)
    n = pts.shape[1]
    T_global_from_lidar = T_global_from_sensor(nusc, lidar)
    T_cam_from_lidar = np.linalg.inv(T_global_from_sensor(nusc, cam)) @ T_global_from_lidar
    p_cam = T_cam_from_lidar[:3, :3] @ pts + T_cam_from_lidar[:3, 3:4]

    cs = nusc.get("calibrated_sensor", cam["calibrated_sensor_token"])
    K0 = torch.tensor(cs["camera_intrinsic"], dtype=torch.float64)
    K = resize_intrinsics(K0, _orig_wh(nusc, cam), (w, h), half_pixel=half_pixel).numpy()
    z = p_cam[2]
    idx, uv = project_to_grid(p_cam.T, K, (w, h), min_depth, max_depth)
    u, v = uv[:, 0], uv[:, 1]

    if not classes:
        return GroundTruth(uv=np.stack([u, v], axis=1), depth=z[idx].astype(np.float64),
                           categories=np.full(len(idx), UNLABELLED), attributes=np.full(len(idx), ""),
                           index=idx.astype(np.int64), size_wh=(w, h))
    seg = _lidarseg_names(nusc, lidar_token, n)
    box_cats, box_attrs = _box_labels(nusc, lidar_token, pts[:, idx], np.linalg.inv(T_global_from_lidar))
    if seg is not None:
        cats = seg[idx]
    else:
        cats = np.where(box_cats == "", UNLABELLED, box_cats)
    return GroundTruth(
        uv=np.stack([u, v], axis=1),
        depth=z[idx].astype(np.float64),
        categories=np.asarray(cats, dtype=str),
        attributes=np.asarray(box_attrs, dtype=str),
        index=idx.astype(np.int64),
        size_wh=(w, h),
    )


def native_ground_truth(nusc, cam_token: str, min_depth: float = MIN_DEPTH, max_depth: float = MAX_DEPTH,
                        classes: bool = True) -> GroundTruth:
    """:func:`lidar_ground_truth` at the camera image's own (original) resolution: the evaluation ground truth of the
    Monodepth2 protocol, independent of any network input size."""
    cam = nusc.get("sample_data", cam_token)
    return lidar_ground_truth(nusc, cam_token, _orig_wh(nusc, cam), min_depth, max_depth, classes=classes)
