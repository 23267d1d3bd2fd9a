"""nuScenes CAM_FRONT triplets for self-supervised depth training (through the nuscenes-devkit).

Items are CAM_FRONT ``sample_data`` records (key frames; also camera sweeps with ``use_sweeps=True``) whose
``prev`` and ``next`` CAM_FRONT records both exist; the neighbours are exactly those linked records, i.e. the
adjacent 12 Hz camera frames in full nuScenes (key frame to key frame where a dataroot holds key frames only,
as in the shared ``v1.0-mini`` excerpt).

Splits: ``<dataroot>/<version>/splits.json`` (``{"train": [...], "val": [...]}`` scene names, written by the
synthetic generator) when present; else the devkit's ``create_splits_scenes()``: ``mini_train``/``mini_val``
for ``v1.0-mini`` and ``train``/``val`` otherwise, and a scene present in the version but in neither list
(e.g. the single ``scene-0523`` excerpt labelled ``v1.0-mini``) falls back to its official trainval split.
``split='all'`` keeps every scene.

Geometry: ``T_world_from_cam = T_world_from_ego (ego_pose) @ T_ego_from_cam (calibrated_sensor)`` per frame;
``translation_prev`` is the translation of ``inv(T_world_from_cam_t) @ T_world_from_cam_prev``, i.e. the
position of the neighbour camera in the target camera frame (metres). Sample keys: :mod:`r4dyn.data.sample`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset

from r4dyn.data import sample as S
from r4dyn.data.transforms import (
    color_jitter,
    flip_intrinsics,
    item_generator,
    load_image,
    resize_intrinsics,
    sample_jitter,
)

__all__ = ["CHANNEL", "NuScenesDepth", "pose_matrix", "scene_splits"]

CHANNEL = "CAM_FRONT"
SPLITS = ("train", "val", "all")


def pose_matrix(translation, rotation_wxyz) -> np.ndarray:
    """4x4 float64 ``[R | t]`` from a nuScenes translation and (w, x, y, z) quaternion."""
    w, x, y, z = (float(v) for v in rotation_wxyz)
    n = np.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(translation, dtype=np.float64)
    return T


def scene_splits(dataroot: str | os.PathLike, version: str, scene_names: list[str]) -> dict[str, set[str]]:
    """Map 'train'/'val' to the scene names of this dataroot (see module docstring for the sources)."""
    path = Path(dataroot) / version / "splits.json"
    if path.is_file():
        data = json.loads(path.read_text())
        return {"train": set(data.get("train", [])), "val": set(data.get("val", []))}
    from nuscenes.utils.splits import create_splits_scenes

    official = create_splits_scenes()
    if version == "v1.0-mini":
        out = {"train": set(official["mini_train"]), "val": set(official["mini_val"])}
        for name in scene_names:
            if name not in out["train"] and name not in out["val"]:
                if name in official["train"]:
                    out["train"].add(name)
                elif name in official["val"]:
                    out["val"].add(name)
        return out
    return {"train": set(official["train"]), "val": set(official["val"])}


class NuScenesDepth(Dataset):
    """Torch dataset of CAM_FRONT (t-1, t, t+1) triplets; see the module docstring and :mod:`r4dyn.data.sample`.

    Args:
        dataroot, version: as for ``nuscenes.nuscenes.NuScenes``.
        split: 'train', 'val' or 'all'.
        size_wh: network resolution ``(W, H)``; images are resized without cropping (``cv2.INTER_AREA``).
        day_clear_only: keep only day-clear scenes (no 'night'/'rain' in the description).
        augment: horizontal flip (p = 0.5, everything) and colour jitter (``image_aug`` only; brightness,
            contrast, saturation +-0.2, hue +-0.05), drawn from a generator seeded by ``(seed, epoch, index)``.
        seed: augmentation seed; call :meth:`set_epoch` once per epoch.
        use_sweeps: also use non-key-frame CAM_FRONT records as targets.
        half_pixel: intrinsics scaling convention, see :func:`r4dyn.data.transforms.resize_intrinsics`.
        nusc: an already loaded ``NuScenes`` object to reuse (skips loading the tables again).
    """

    def __init__(
        self,
        dataroot: str | os.PathLike,
        version: str,
        split: str = "train",
        size_wh: tuple[int, int] = (576, 320),
        day_clear_only: bool = True,
        augment: bool = False,
        seed: int = 0,
        use_sweeps: bool = False,
        half_pixel: bool = True,
        nusc=None,
        verbose: bool = False,
    ) -> None:
        if split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
        if len(size_wh) != 2 or min(size_wh) <= 0:
            raise ValueError(f"size_wh must be (W, H) > 0, got {size_wh}")
        self.dataroot = str(dataroot)
        self.version = version
        self.split = split
        self.size_wh = (int(size_wh[0]), int(size_wh[1]))
        self.augment = augment
        self.seed = int(seed)
        self.half_pixel = half_pixel
        self.epoch = 0
        if nusc is None:
            from nuscenes.nuscenes import NuScenes

            nusc = NuScenes(version=version, dataroot=self.dataroot, verbose=verbose)
        self.nusc = nusc

        names = [s["name"] for s in nusc.scene]
        splits = scene_splits(self.dataroot, version, names)
        counts = {"scenes": 0, "scenes_other_split": 0, "scenes_condition_skipped": 0, "items": 0,
                  "frames_without_neighbours": 0}
        per_condition: dict[str, int] = dict.fromkeys(S.CONDITIONS, 0)
        scene_condition: dict[str, str] = {}
        for scene in nusc.scene:
            if split != "all" and scene["name"] not in splits[split]:
                counts["scenes_other_split"] += 1
                continue
            cond = S.condition_of(scene["description"])
            if day_clear_only and cond != "day-clear":
                counts["scenes_condition_skipped"] += 1
                continue
            scene_condition[scene["token"]] = cond
            counts["scenes"] += 1

        items: list[tuple[str, str]] = []  # (sample_data token, condition)
        for scene in nusc.scene:
            if scene["token"] not in scene_condition:
                continue
            sample = nusc.get("sample", scene["first_sample_token"])
            sd = nusc.get("sample_data", sample["data"][CHANNEL])
            while sd["prev"]:  # the first CAM_FRONT record of the scene (may be a sweep)
                sd = nusc.get("sample_data", sd["prev"])
            while True:
                if sd["is_key_frame"] or use_sweeps:
                    if sd["prev"] and sd["next"]:
                        items.append((sd["token"], scene_condition[scene["token"]]))
                        per_condition[scene_condition[scene["token"]]] += 1
                    else:
                        counts["frames_without_neighbours"] += 1
                if not sd["next"]:
                    break
                sd = nusc.get("sample_data", sd["next"])
        counts["items"] = len(items)
        counts.update({f"items_{k}": v for k, v in per_condition.items()})
        self.items = items
        self.counts = counts

    def summary(self) -> str:
        """One line with the counts of this split."""
        c = self.counts
        return (
            f"{self.version} {self.split}: {c['items']} items from {c['scenes']} scenes "
            f"({c['scenes_condition_skipped']} scenes skipped for condition, "
            f"{c['frames_without_neighbours']} frames without prev/next)"
        )

    def set_epoch(self, epoch: int) -> None:
        """Select the augmentation draw of this epoch (items are a function of ``(seed, epoch, index)``)."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.items)

    def camera_pose(self, sd_token: str) -> np.ndarray:
        """``T_world_from_cam`` (4x4 float64) of a sample_data record."""
        sd = self.nusc.get("sample_data", sd_token)
        ego = self.nusc.get("ego_pose", sd["ego_pose_token"])
        cal = self.nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
        return pose_matrix(ego["translation"], ego["rotation"]) @ pose_matrix(cal["translation"], cal["rotation"])

    def _relative_translation(self, target: str, other: str) -> Tensor:
        T = np.linalg.inv(self.camera_pose(target)) @ self.camera_pose(other)
        return torch.tensor(T[:3, 3], dtype=torch.float32)

    def _image(self, sd: dict) -> tuple[Tensor, tuple[int, int]]:
        return load_image(os.path.join(self.dataroot, sd["filename"]), self.size_wh)

    def __getitem__(self, index: int) -> dict[str, Tensor | str]:
        token, condition = self.items[index]
        sd = self.nusc.get("sample_data", token)
        sd_prev = self.nusc.get("sample_data", sd["prev"])
        sd_next = self.nusc.get("sample_data", sd["next"])
        image, orig_wh = self._image(sd)
        image_prev, _ = self._image(sd_prev)
        image_next, _ = self._image(sd_next)
        cal = self.nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
        K0 = torch.tensor(cal["camera_intrinsic"], dtype=torch.float64)
        K = resize_intrinsics(K0, orig_wh, self.size_wh, half_pixel=self.half_pixel).float()
        t_prev = self._relative_translation(token, sd_prev["token"])
        t_next = self._relative_translation(token, sd_next["token"])
        image_aug = image
        if self.augment:
            g = item_generator(self.seed, self.epoch, index)
            flip = bool(torch.rand((), generator=g) < 0.5)
            jitter = sample_jitter(g)
            if flip:
                image, image_prev, image_next = (x.flip(-1) for x in (image, image_prev, image_next))
                K = flip_intrinsics(K, self.size_wh[0])
                t_prev = t_prev * torch.tensor([-1.0, 1.0, 1.0])
                t_next = t_next * torch.tensor([-1.0, 1.0, 1.0])
            image_aug = color_jitter(image, jitter)
        return {
            S.IMAGE: image,
            S.IMAGE_PREV: image_prev,
            S.IMAGE_NEXT: image_next,
            S.IMAGE_AUG: image_aug,
            S.K: K,
            S.TRANSLATION_PREV: t_prev,
            S.TRANSLATION_NEXT: t_next,
            S.CONDITION: condition,
            S.SAMPLE_TOKEN: token,
        }
