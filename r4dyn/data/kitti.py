"""KITTI raw as an R4Dyn dataset (through simradar's KITTI source, which uses pykitti's conventions).

Images: image_02, cropped to the nuScenes aspect (the centred window of SPEC.md section 4, e.g.
675x375 of a 1242x375 frame) and resized to the network size with cv2.INTER_AREA; intrinsics follow
(crop: c -= window origin; resize: the half-pixel convention of `r4dyn.data.transforms`).
Neighbours are frames t-1 and t+1 of the same drive; translations are the neighbour camera-2
positions in the target camera-2 frame from the OXTS poses. Radar is input only (the paper's
transfer study): the pseudo-radar that `simradar kitti` wrote under DRIVE/radar_sim/ (or, with
radar_root, under the mirror tree that `simradar kitti ROOT --out RADAR_ROOT` writes), sweeps
t-3..t0 accumulated with their Doppler and min-pool filtered like the nuScenes radar input.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch
from torch import Tensor

from r4dyn.data import sample as S
from r4dyn.data.base import DepthDataset
from r4dyn.data.spec import DataSpec
from r4dyn.data.transforms import read_bgr, resize_intrinsics
from r4dyn.radar import radar_input_depth
from simradar.geometry import aspect_crop_window, invert_transform
from simradar.io.kitti import read_calib_file, rigid_from_calib
from simradar.io.pcd import read_radar_pcd
from simradar.sources.kitti import drive_world_poses, find_raw_drives

RADAR_DIR = "radar_sim"


def _read_calib_radar_to_velo(path: Path) -> np.ndarray:
    return rigid_from_calib(read_calib_file(path), path)


def radar_dir_for(root: str | Path, drive_path: Path, radar_root: str | Path | None = None) -> Path:
    """DRIVE/radar_sim, or its mirror RADAR_ROOT/<drive relative to root>/radar_sim (`simradar kitti --out`)."""
    if radar_root is None:
        return drive_path / RADAR_DIR
    root = Path(root)
    rel = drive_path.relative_to(root) if drive_path.is_relative_to(root) else Path(drive_path.name)
    return Path(radar_root) / rel / RADAR_DIR


def usable_items(drives, poses: list[dict[int, np.ndarray]]) -> list[tuple[int, int]]:
    """``(drive index, frame)`` of every frame whose t-1 and t+1 exist with OXTS poses, in drive then frame order."""
    out = []
    for d_i, d in enumerate(drives):
        have = {int(n) for n in d.frame_names}
        for f in sorted(have):
            if {f - 1, f, f + 1} <= have and {f - 1, f, f + 1} <= poses[d_i].keys():
                out.append((d_i, f))
    return out


class KittiDepth(DepthDataset):
    """Items are (drive, frame) pairs that have frames t-1 and t+1 and an OXTS pose for each.

    Keys as `r4dyn.data.sample` documents (condition is always 'day-clear'; sample_token is
    'DRIVE/NNNNNNNNNN'), plus radar_image (1,H,W) metres when radar_input is set. radar_root: read
    the pseudo-radar from that mirror tree instead of DRIVE/radar_sim (see `radar_dir_for`).
    """

    def __init__(self, root: str | Path, spec: DataSpec | None = None, date: str | None = None,
                 drive: str | int | None = None, radar_root: str | Path | None = None, **spec_fields):

        self.spec = (spec or DataSpec()).replace(**spec_fields) if spec_fields else (spec or DataSpec())
        if self.spec.radar_supervision or self.spec.lidar_supervision:
            raise ValueError("KITTI raw has no radar or LiDAR supervision keys (radar input only)")
        self.epoch = 0
        self.drives = find_raw_drives(root, date=date, drive=drive)
        self.T_world_from_velo = [drive_world_poses(d) or {} for d in self.drives]
        self.items = usable_items(self.drives, self.T_world_from_velo)
        self.radar_dirs = [radar_dir_for(root, d.path, radar_root) for d in self.drives]
        self.T_velo_from_radar: list[np.ndarray | None] = []
        for d_i in range(len(self.drives)):
            calib_path = self.radar_dirs[d_i] / "calib_radar_to_velo.txt"
            self.T_velo_from_radar.append(_read_calib_radar_to_velo(calib_path) if calib_path.is_file() else None)
        if self.spec.radar_input and any(t is None for t in self.T_velo_from_radar):
            missing = [str(r.parent) for r, t in zip(self.radar_dirs, self.T_velo_from_radar, strict=True) if t is None]
            raise FileNotFoundError(f"no {RADAR_DIR}/ (run `simradar kitti` first) in {missing[0]}")

    def __len__(self) -> int:
        return len(self.items)

    def summary(self) -> str:
        return f"KITTI raw: {len(self.items)} items from {len(self.drives)} drives"

    def _image(self, d_i: int, frame: int) -> tuple[Tensor, tuple[int, int, int, int]]:
        d = self.drives[d_i]
        path = d.path / "image_02" / "data" / f"{frame:010d}.png"
        bgr = read_bgr(path)
        h0, w0 = bgr.shape[:2]
        x0, y0, w, h = aspect_crop_window((w0, h0), self.size_wh[0] / self.size_wh[1])
        crop = cv2.resize(bgr[y0:y0 + h, x0:x0 + w], self.size_wh, interpolation=cv2.INTER_AREA)
        rgb = np.ascontiguousarray(crop[:, :, ::-1])
        return torch.from_numpy(rgb).permute(2, 0, 1).float().div_(255.0), (x0, y0, w, h)

    def _intrinsics(self, d_i: int, window: tuple[int, int, int, int]) -> Tensor:
        x0, y0, w, h = window
        K = torch.tensor(self.drives[d_i].calib.K_cam2, dtype=torch.float64).clone()
        K[0, 2] -= x0
        K[1, 2] -= y0
        return resize_intrinsics(K, (w, h), self.size_wh, half_pixel=self.spec.half_pixel).float()

    def T_world_from_cam2(self, d_i: int, frame: int) -> np.ndarray:
        return self.T_world_from_velo[d_i][frame] @ invert_transform(self.drives[d_i].calib.T_cam2_from_velo)

    def _translation(self, d_i: int, frame: int, other: int) -> Tensor:
        T = invert_transform(self.T_world_from_cam2(d_i, frame)) @ self.T_world_from_cam2(d_i, other)
        return torch.tensor(T[:3, 3], dtype=torch.float32)

    def _radar_image(self, d_i: int, frame: int, K: Tensor) -> np.ndarray:
        d = self.drives[d_i]
        T_vr = self.T_velo_from_radar[d_i]
        if T_vr is None:
            raise FileNotFoundError(f"no {RADAR_DIR}/ (run `simradar kitti` first) in {self.radar_dirs[d_i].parent}")
        poses = self.T_world_from_velo[d_i]
        T_w_r0 = poses[frame] @ T_vr
        names = {int(n): i for i, n in enumerate(d.frame_names)}
        sweeps = []
        for k in range(frame - self.spec.input_sweeps + 1, frame + 1):
            pcd = self.radar_dirs[d_i] / "data" / f"{k:010d}.pcd"
            if k not in poses or k not in names or not pcd.is_file():
                continue
            T_ref_from_sweep = invert_transform(T_w_r0) @ poses[k] @ T_vr
            dt = float(d.timestamps_s[names[frame]] - d.timestamps_s[names[k]])
            sweeps.append((read_radar_pcd(pcd), T_ref_from_sweep, dt))
        if not sweeps:
            return np.zeros((1, self.size_wh[1], self.size_wh[0]), np.float32)
        img = radar_input_depth(sweeps, d.calib.T_cam2_from_velo @ T_vr, K.double().numpy(), self.size_wh,
                                minpool=self.spec.input_minpool, doppler=self.spec.input_doppler)
        return img[None].astype(np.float32)

    def base_item(self, index: int) -> dict[str, Tensor | str]:
        """Item ``index`` before augmentation (:class:`r4dyn.data.base.DepthDataset` adds it)."""
        d_i, frame = self.items[index]
        image, window = self._image(d_i, frame)
        image_prev, _ = self._image(d_i, frame - 1)
        image_next, _ = self._image(d_i, frame + 1)
        K = self._intrinsics(d_i, window)
        item: dict[str, Tensor | str] = {
            S.IMAGE: image, S.IMAGE_PREV: image_prev, S.IMAGE_NEXT: image_next, S.K: K,
            S.TRANSLATION_PREV: self._translation(d_i, frame, frame - 1),
            S.TRANSLATION_NEXT: self._translation(d_i, frame, frame + 1), S.CONDITION: "day-clear",
            S.SAMPLE_TOKEN: f"{self.drives[d_i].name}/{frame:010d}",
        }
        if self.spec.radar_input:
            item[S.RADAR_IMAGE] = torch.from_numpy(np.ascontiguousarray(self._radar_image(d_i, frame, K)))
        return item
