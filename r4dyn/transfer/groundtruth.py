"""KITTI ground truth for the transfer study: the velodyne scan of the target frame, projected into the crop.

Per frame: the raw velodyne scan (velodyne frame, metres) goes to the rectified camera-2 frame with
``calib.T_cam2_from_velo`` (R_rect_00 and the stereo baseline included, pykitti's ``T_cam2_velo``); points with
``1e-3 < z < 80`` m are kept and projected with the intrinsics at the network resolution: ``K_cam2`` (full
image, pixels) shifted by the nuScenes-aspect crop window (`simradar.geometry.aspect_crop_window`) and resized
with the half-pixel convention, exactly as :class:`r4dyn.data.kitti.KittiDepth` builds ``item["K"]``. Point
``(u, v)`` then falls in pixel ``(floor(u + 0.5), floor(v + 0.5))``; points outside the network grid are
outside the crop window. Per pixel only the nearest point is kept (ties: lower point index).

Classes: the KITTI tracklet box containing a point gives its class, mapped to nuScenes category names
(`KITTI_TO_NUSCENES`) so that :func:`r4dyn.eval.classes.group_masks` applies; points in no box are
'static.other'. KITTI has no attributes (moving / parked), so every attribute is '' and the NP-* groups stay
empty. Note that 'Cars' on KITTI includes vans (KITTI 'Van' -> vehicle.car).
"""

from __future__ import annotations

import numpy as np

from r4dyn.data.transforms import resize_intrinsics
from r4dyn.eval.groundtruth import UNLABELLED, GroundTruth, project_to_grid
from r4dyn.eval.metrics import MAX_DEPTH, MIN_DEPTH
from simradar.geometry import apply_transform, aspect_crop_window
from simradar.io.kitti import points_in_boxes
from simradar.sources.kitti import load_raw_frame

__all__ = ["KITTI_TO_NUSCENES", "kitti_categories", "kitti_ground_truth", "native_crop_intrinsics",
           "network_intrinsics", "project_to_grid"]

KITTI_TO_NUSCENES: dict[str, str] = {
    "Car": "vehicle.car",
    "Van": "vehicle.car",
    "Truck": "vehicle.truck",
    "Tram": "vehicle.bus.rigid",
    "Pedestrian": "human.pedestrian.adult",
    "Person_sitting": "human.pedestrian.adult",
    "Cyclist": "vehicle.bicycle",
    "Misc": "movable_object.pushable_pullable",
}


def network_intrinsics(K_cam2: np.ndarray, image_wh: tuple[int, int], size_wh: tuple[int, int],
                       half_pixel: bool = True) -> np.ndarray:
    """K (3,3) float64 pixels at the network size: full-image ``K_cam2`` cropped to the nuScenes aspect, resized.

    The crop window is the centred ``aspect_crop_window(image_wh, W/H)``; the principal point moves by the window
    origin, then ``r4dyn.data.transforms.resize_intrinsics`` scales it (half-pixel convention by default).
    """
    import torch


    x0, y0, w, h = aspect_crop_window(tuple(image_wh), size_wh[0] / size_wh[1])
    K = torch.tensor(np.asarray(K_cam2, dtype=np.float64)).clone()
    K[0, 2] -= x0
    K[1, 2] -= y0
    return resize_intrinsics(K, (w, h), tuple(size_wh), half_pixel=half_pixel).numpy().astype(np.float64)


def kitti_categories(points_velo_m: np.ndarray, boxes) -> np.ndarray:
    """(N,) nuScenes category names of velodyne-frame points from the tracklet boxes (`BoxState`s) holding them.

    KITTI types map through `KITTI_TO_NUSCENES` (an unknown type, e.g. 'DontCare', and points in no box give
    'static.other').
    """

    pts = np.asarray(points_velo_m, dtype=np.float64).reshape(-1, 3)
    cats = np.full(len(pts), UNLABELLED, dtype=object)
    if len(pts) and boxes:
        box_of = points_in_boxes(pts, boxes)
        names = np.array([KITTI_TO_NUSCENES.get(b.object_type, UNLABELLED) for b in boxes], dtype=object)
        hit = box_of >= 0
        cats[hit] = names[box_of[hit]]
    return cats.astype(str)


def native_crop_intrinsics(K_cam2: np.ndarray, image_wh: tuple[int, int], aspect: float
                           ) -> tuple[np.ndarray, tuple[int, int]]:
    """(K (3,3) float64, (w, h)) of the nuScenes-aspect crop window of image_02 at its native pixel size."""

    x0, y0, w, h = aspect_crop_window(tuple(image_wh), aspect)
    K = np.asarray(K_cam2, dtype=np.float64).copy()
    K[0, 2] -= x0
    K[1, 2] -= y0
    return K, (int(w), int(h))


def kitti_ground_truth(drive, frame: int, size_wh: tuple[int, int], min_depth: float = MIN_DEPTH,
                       max_depth: float = MAX_DEPTH, half_pixel: bool = True, native: bool = False) -> GroundTruth:
    """The velodyne ground truth of frame ``frame`` of a `simradar.sources.kitti.RawDrive` (module docstring).

    ``GroundTruth.uv`` pixels at the network size ``size_wh`` or, with ``native``, at the native resolution of the
    crop window of that aspect (the evaluation protocol; ``GroundTruth.size_wh`` is then the window size);
    ``depth`` camera-2 z in metres, ``categories`` nuScenes names, ``attributes`` all '', ``index`` into the scan.
    """

    kf = load_raw_frame(drive, int(frame))
    calib = kf.calib
    pts_velo = np.asarray(kf.lidar.points_m, dtype=np.float64)
    pts_cam = apply_transform(calib.T_cam2_from_velo, pts_velo)
    if native:
        K, size_wh = native_crop_intrinsics(calib.K_cam2, calib.image_wh, size_wh[0] / size_wh[1])
    else:
        K = network_intrinsics(calib.K_cam2, calib.image_wh, size_wh, half_pixel=half_pixel)
    idx, uv = project_to_grid(pts_cam, K, size_wh, min_depth, max_depth)
    cats = kitti_categories(pts_velo[idx], kf.boxes)
    return GroundTruth(uv=uv, depth=pts_cam[idx, 2].astype(np.float64), categories=cats,
                       attributes=np.full(len(idx), "", dtype=str), index=idx.astype(np.int64),
                       size_wh=(int(size_wh[0]), int(size_wh[1])))
