"""Split files and ``gt_depths.npz`` for a KITTI-raw tree, so Monodepth2-style tools train and evaluate on it.

Written under ``ROOT/splits/<name>/`` (the layout of Monodepth2's ``splits/`` folder):

- ``train_files.txt``, ``val_files.txt``, ``test_files.txt``: one line per frame, ``DATE/DRIVE FRAME l``
  (``2011_09_26/2011_09_26_drive_0001_sync 12 l``: camera 2, the left colour camera), every frame of a drive but
  its first and last (they lack a neighbour for the photometric loss). Drives go to train, val or test by the
  synthetic world's rule (:func:`simradar.synth.dataset.split_of`); without test drives test is val, or every
  drive when there is no val drive.
- ``gt_depths.npz``: array ``data`` ``(N, H, W)`` float32, the velodyne scan of each test frame projected into
  image_02 (camera-2 z in metres, 0 = no point; pixel centres at integer coordinates, the nearest point per pixel),
  in ``test_files.txt`` order. Monodepth2's ``export_gt_depth.py`` stores the velodyne x instead of the camera z
  (``vel_depth``); the two differ by the camera's offset from the velodyne (about 0.27 m on the KITTI rig).

Bytes are a function of the tree (the zip entry has a fixed date), like every other simradar output.
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import numpy as np

from simradar.geometry import apply_transform
from simradar.io.atomic import atomic_write_bytes, atomic_write_text
from simradar.sources.kitti import find_raw_drives, load_raw_frame

__all__ = ["SPLIT_NAME", "frame_lines", "projected_depth_map", "write_kitti_splits"]

SPLIT_NAME = "synth"


def projected_depth_map(points_velo_m: np.ndarray, T_cam2_from_velo: np.ndarray, K_cam2: np.ndarray,
                        image_wh: tuple[int, int]) -> np.ndarray:
    """(H, W) float32 camera-2 z in metres of the points that land in the image (nearest point per pixel, 0 where
    none); ``points_velo_m`` (N, 3) metres in the velodyne frame."""

    w, h = int(image_wh[0]), int(image_wh[1])
    pts = apply_transform(np.asarray(T_cam2_from_velo, float), np.asarray(points_velo_m, float)[:, :3])
    z = pts[:, 2]
    front = z > 1e-3
    pts, z = pts[front], z[front]
    uvw = pts @ np.asarray(K_cam2, float).T
    col = np.floor(uvw[:, 0] / z + 0.5).astype(np.int64)  # pixel centres at integers
    row = np.floor(uvw[:, 1] / z + 0.5).astype(np.int64)
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    col, row, z = col[inside], row[inside], z[inside]
    order = np.argsort(-z, kind="stable")  # far first, so the nearest point of a pixel is written last
    depth = np.zeros((h, w), np.float32)
    depth[row[order], col[order]] = z[order]
    return depth


def frame_lines(drive) -> list[str]:
    """Split-file lines of a :class:`simradar.sources.kitti.RawDrive` (every frame but the first and last)."""
    return [f"{drive.date}/{drive.name} {int(n)} l" for n in drive.frame_names[1:-1]]


def _npz_bytes(data: np.ndarray) -> bytes:
    arr = io.BytesIO()
    np.lib.format.write_array(arr, np.ascontiguousarray(data), allow_pickle=False)
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as z:
        info = zipfile.ZipInfo("data.npy", date_time=(1980, 1, 1, 0, 0, 0))
        info.compress_type = zipfile.ZIP_DEFLATED
        z.writestr(info, arr.getvalue())
    return out.getvalue()


def write_kitti_splits(root: str | Path, split: dict[str, str], name: str = SPLIT_NAME) -> dict[str, int]:
    """Write the split files and ``gt_depths.npz`` of the raw tree ``root``; ``split`` maps drive folder names to
    'train', 'val' or 'test'. Returns the line count per file."""

    root = Path(root)
    drives = sorted(find_raw_drives(root), key=lambda d: d.name)
    lines: dict[str, list[str]] = {"train": [], "val": [], "test": []}
    by_line = {}
    for d in drives:
        for line in frame_lines(d):
            lines[split.get(d.name, "train")].append(line)
            by_line[line] = d
    if not lines["test"]:
        lines["test"] = list(lines["val"] or [ln for d in drives for ln in frame_lines(d)])
    folder = root / "splits" / name
    for key in ("train", "val", "test"):
        atomic_write_text(folder / f"{key}_files.txt", "".join(f"{ln}\n" for ln in lines[key]))
    maps = []
    for line in lines["test"]:
        d = by_line[line]
        kf = load_raw_frame(d, int(line.split()[1]))
        maps.append(projected_depth_map(kf.lidar.points_m, kf.calib.T_cam2_from_velo, kf.calib.K_cam2,
                                        kf.calib.image_wh))
    if maps:
        atomic_write_bytes(folder / "gt_depths.npz", _npz_bytes(np.stack(maps)))
    return {k: len(v) for k, v in lines.items()}
