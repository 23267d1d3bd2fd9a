"""nuScenes CAM_FRONT triplets for self-supervised depth training (through the nuscenes-devkit).

Items are CAM_FRONT ``sample_data`` records (key frames; also camera sweeps with ``use_sweeps=True``) whose
``prev`` and ``next`` CAM_FRONT records both exist; the neighbours are exactly those linked records, i.e. the
adjacent 12 Hz camera frames in full nuScenes (key frame to key frame where a dataroot holds key frames only,
as in the shared ``v1.0-mini`` excerpt).

Splits: ``<dataroot>/<version>/splits.json`` (``{"train": [...], "val": [...]}`` scene names, and ``"test"`` when
the synthetic generator wrote a test split) when present; else the devkit's ``create_splits_scenes()``:
``mini_train``/``mini_val`` for ``v1.0-mini`` and ``train``/``val`` (and ``test``) otherwise, and a scene present
in the version but in neither list (e.g. the single ``scene-0523`` excerpt labelled ``v1.0-mini``) falls back to
its official trainval split. ``split='all'`` keeps every scene.

Geometry: ``T_world_from_cam = T_world_from_ego (ego_pose) @ T_ego_from_cam (calibrated_sensor)`` per frame;
``translation_prev`` is the translation of ``inv(T_world_from_cam_t) @ T_world_from_cam_prev``, i.e. the
position of the neighbour camera in the target camera frame (metres). Sample keys: :mod:`r4dyn.data.sample`.

Radar (``radar_supervision`` / ``radar_input``, R4Dyn sections 3.2, 3.4, 4.1): the record of the radar channel
(``spec.radar_supervision_channel`` / ``radar_input_channel``: RADAR_FRONT, or RADAR_FRONT_SIM of a ``simradar
nuscenes`` derived table set) nearest in time to the target CAM_FRONT record (the sample's own record for key
frames) is the reference; the sweeps
t-3..t+3 (supervision) and t-3..t0 (input) are read with :func:`r4dyn.radar.nuscenes_radar_sweeps` (fewer at
scene ends) and accumulated, Doppler-compensated, in that radar frame. The supervising boxes are the
``vehicle.*`` / ``human.pedestrian.*`` boxes of ``nusc.get_boxes(cam_token)`` (interpolated for camera sweeps),
projected with :func:`r4dyn.radar.project_boxes_2d` at the network resolution. The radar maps, the boxes and the
ground truth share one pixel convention (centres at integers, :data:`simradar.geometry.PIXEL_CENTRE`) and the
network ``K``. Everything is computed on the un-flipped geometry and mirrored afterwards together with the
images.

Ablations (R4Dyn tables 2-4, switched by :func:`r4dyn.train.loop.configure_dataset` from the TrainConfig; the
defaults are the full method): ``supervision_mode`` (:data:`r4dyn.radar.SUPERVISION_MODES`; ``bilateral`` adds
the key ``radar_weight`` (H, W) float32, the association value w on the mask, 0 elsewhere), ``input_sweeps`` /
``input_doppler`` / ``input_minpool`` (radar input sweeps t-(n-1)..t0, Doppler compensation, min-pooling),
``radar_percentage`` (share of detections kept, :func:`r4dyn.radar.detection_keep_mask` keyed by the sweep token
and ``radar_seed``), detector boxes (:meth:`NuScenesDepth.load_boxes_file`, looked up by the CAM_FRONT
sample_data token, else, for key frames, by the sample token; a frame absent from the file has no boxes) and
``lidar_supervision`` (key ``lidar_depth`` (1, H, W) float32: the projected LIDAR_TOP sweep of the key frame,
:func:`r4dyn.eval.groundtruth.lidar_ground_truth`, camera z in metres, 0 = no point; all zero for sweeps).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from r4dyn import radar as R
from r4dyn.data import sample as S
from r4dyn.data.base import DepthDataset
from r4dyn.data.spec import DataSpec
from r4dyn.data.transforms import load_image, resize_intrinsics
from r4dyn.eval.groundtruth import lidar_ground_truth
from simradar.errors import UserError
from simradar.io.derived_tables import SIM_CHANNEL, table_set_name
from simradar.io.nuscenes import T_global_from_sensor, open_nuscenes

__all__ = ["CHANNEL", "LIDAR_DEPTH", "RADAR_WEIGHT", "NuScenesDepth", "scene_splits"]

CHANNEL = "CAM_FRONT"
RADAR_CHANNEL = "RADAR_FRONT"
SPLITS = ("train", "val", "test", "all")
#: Extra sample keys of the ablation modes (module docstring).
RADAR_WEIGHT = S.RADAR_WEIGHT
LIDAR_DEPTH = S.LIDAR_DEPTH


def _read_boxes_file(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Detector boxes of a JSON file (layout: :func:`r4dyn.radar.parse_boxes_file`); FileNotFoundError /
    ValueError (one line naming the file) for a missing or malformed file."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"boxes file not found: {p}")
    try:
        data = json.loads(p.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"boxes file {p} is not valid JSON: {exc}") from None
    return R.parse_boxes_file(data, str(p))


def scene_splits(dataroot: str | os.PathLike, version: str, scene_names: list[str]) -> dict[str, set[str]]:
    """Map 'train'/'val'/'test' to the scene names of this dataroot (see module docstring for the sources)."""
    path = Path(dataroot) / version / "splits.json"
    if path.is_file():
        data = json.loads(path.read_text())
        return {k: set(data.get(k, [])) for k in ("train", "val", "test")}
    from nuscenes.utils.splits import create_splits_scenes

    official = create_splits_scenes()
    if version == "v1.0-mini":
        out = {"train": set(official["mini_train"]), "val": set(official["mini_val"]), "test": set()}
        for name in scene_names:
            if name not in out["train"] and name not in out["val"]:
                if name in official["train"]:
                    out["train"].add(name)
                elif name in official["val"]:
                    out["val"].add(name)
        return out
    return {"train": set(official["train"]), "val": set(official["val"]), "test": set(official["test"])}


class NuScenesDepth(DepthDataset):
    """Torch dataset of CAM_FRONT (t-1, t, t+1) triplets; see the module docstring and :mod:`r4dyn.data.sample`.

    Args:
        dataroot, version: as for ``nuscenes.nuscenes.NuScenes``.
        split: 'train', 'val', 'test' (the synthetic world's test scenes, the official test split otherwise) or
            'all'.
        spec: the :class:`r4dyn.data.spec.DataSpec` (network size, augmentation, targets, radar and LiDAR keys and
            their ablation switches); ``spec_fields`` override single fields of it (``size_wh=(128, 64)``, ...).
            Images are resized without cropping (``cv2.INTER_AREA``); with ``spec.augment`` the base class
            (:class:`r4dyn.data.base.DepthDataset`) flips (p = 0.5, every key) and colour-jitters ``image_aug``
            (brightness, contrast, saturation +-0.2, hue +-0.05) from ``(seed, epoch, index)``.
        nusc: an already loaded ``NuScenes`` object to reuse (skips loading the tables again).
    """

    def __init__(self, dataroot: str | os.PathLike, version: str, split: str = "train", spec: DataSpec | None = None,
                 nusc=None, verbose: bool = False, **spec_fields) -> None:
        if split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
        self.spec = (spec or DataSpec()).replace(**spec_fields) if spec_fields else (spec or DataSpec())
        self.dataroot = str(dataroot)
        self.version = version
        self.split = split
        self.epoch = 0
        self.detector_boxes: dict[str, np.ndarray] | None = None
        if self.spec.boxes_file is not None:
            self.detector_boxes = _read_boxes_file(self.spec.boxes_file)
        if nusc is None:
            nusc = open_nuscenes(self.dataroot, version)
        self.nusc = nusc
        channels = sorted({r["channel"] for r in nusc.sensor if r["modality"] == "radar"})
        wanted = ([self.spec.radar_supervision_channel] if self.spec.radar_supervision else []) + \
            ([self.spec.radar_input_channel] if self.spec.radar_input else [])
        for ch in wanted:
            if ch not in channels:
                hint = (f"; run `simradar nuscenes {self.dataroot} --version {version}` and pass --version "
                        f"{table_set_name(version, SIM_CHANNEL)}" if ch == SIM_CHANNEL else "")
                raise UserError(f"{self.dataroot}: no radar channel {ch} in {version} (radar channels: "
                                f"{', '.join(channels) or 'none'}){hint}")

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
            if self.spec.day_clear_only and cond != "day-clear":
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
            kept = 0
            while True:
                if sd["is_key_frame"] or self.spec.use_sweeps:
                    if sd["prev"] and sd["next"]:
                        if kept % self.spec.target_stride == 0:
                            items.append((sd["token"], scene_condition[scene["token"]]))
                            per_condition[scene_condition[scene["token"]]] += 1
                        kept += 1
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

    def __len__(self) -> int:
        return len(self.items)

    def camera_pose(self, sd_token: str) -> np.ndarray:
        """``T_world_from_cam`` (4x4 float64) of a sample_data record (the nuScenes global frame)."""
        return T_global_from_sensor(self.nusc, sd_token)

    def _relative_translation(self, target: str, other: str) -> Tensor:
        T = np.linalg.inv(self.camera_pose(target)) @ self.camera_pose(other)
        return torch.tensor(T[:3, 3], dtype=torch.float32)

    def _image(self, sd: dict) -> tuple[Tensor, tuple[int, int]]:
        return load_image(os.path.join(self.dataroot, sd["filename"]), self.size_wh, reduced=self.spec.reduced_decode)

    def radar_reference(self, cam_token: str, channel: str = RADAR_CHANNEL) -> str | None:
        """Token of the ``channel`` sample_data nearest in time to a CAM_FRONT record (None without that radar)."""
        sd = self.nusc.get("sample_data", cam_token)
        sample = self.nusc.get("sample", sd["sample_token"])
        token = sample["data"].get(channel)
        if not token:
            return None
        if sd["is_key_frame"]:
            return token
        t = sd["timestamp"]
        best = token
        best_dt = abs(self.nusc.get("sample_data", token)["timestamp"] - t)
        for key in ("prev", "next"):
            cur = self.nusc.get("sample_data", token)[key]
            while cur:
                rec = self.nusc.get("sample_data", cur)
                dt = abs(rec["timestamp"] - t)
                if dt >= best_dt:
                    break
                best, best_dt = cur, dt
                cur = rec[key]
        return best

    def supervision_boxes(self, cam_token: str, K: np.ndarray, orig_wh: tuple[int, int] | None = None
                          ) -> np.ndarray:
        """(M,4) float64 2-D boxes of the vehicles/pedestrians at the network size (``K`` (3,3) there; pixel centres
        at integers, :data:`simradar.geometry.PIXEL_CENTRE`).

        Projected annotation boxes, or with a detector file loaded the file's rows for ``cam_token`` (else the
        sample token for key frames) scaled from ``orig_wh`` (the original image size, read from the image
        when None) with :func:`r4dyn.radar.detector_boxes_2d`.
        """
        if self.detector_boxes is not None:
            sd = self.nusc.get("sample_data", cam_token)
            rows = self.detector_boxes.get(cam_token)
            if rows is None and sd["is_key_frame"]:
                rows = self.detector_boxes.get(sd["sample_token"])
            if rows is None or len(rows) == 0:
                return np.zeros((0, 4))
            if orig_wh is None:
                orig_wh = self._image(sd)[1]
            return R.detector_boxes_2d(rows, orig_wh, self.size_wh, self.spec.boxes_min_score)
        return self.annotation_boxes(cam_token, K)[0]

    def annotation_boxes(self, cam_token: str, K: np.ndarray) -> tuple[np.ndarray, list[str]]:
        """((M,4) float64 projected 2-D boxes of the vehicle/pedestrian annotations (network size, ``K`` (3,3)
        there), their M sample_annotation tokens), in ``nusc.get_boxes`` order."""
        boxes = [b for b in self.nusc.get_boxes(cam_token) if R.is_supervision_category(b.name)]
        if not boxes:
            return np.zeros((0, 4)), []
        corners = np.stack([b.corners().T for b in boxes])  # (M,8,3) global frame
        T_cam_from_global = np.linalg.inv(self.camera_pose(cam_token))
        out, valid = R.project_boxes_2d(corners, T_cam_from_global, K, self.size_wh)
        return out[valid], [b.token for b, ok in zip(boxes, valid, strict=True) if ok]

    def intrinsics(self, sd: dict, orig_wh: tuple[int, int]) -> Tensor:
        """(3,3) float32 K of a camera record at the network size (pixel centres at integers, ``spec.half_pixel``)."""
        cal = self.nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
        K0 = torch.tensor(cal["camera_intrinsic"], dtype=torch.float64)
        return resize_intrinsics(K0, orig_wh, self.size_wh, half_pixel=self.spec.half_pixel).float()

    def _sweeps(self, ref: str, offsets: tuple[int, ...]) -> list:
        return R.nuscenes_radar_sweeps(self.nusc, ref, offsets, keep_fraction=self.spec.radar_percentage / 100.0,
                                       seed=self.spec.effective_radar_seed)

    def _radar(self, cam_token: str, K: Tensor, image: Tensor, orig_wh: tuple[int, int] | None = None
               ) -> dict[str, np.ndarray]:
        """Radar keys (un-flipped, numpy) of one item; see :mod:`r4dyn.data.sample`."""
        w, h = self.size_wh
        K_net = K.double().numpy()  # the network K: the radar maps share the ground truth's pixels

        def reference(channel: str):
            ref = self.radar_reference(cam_token, channel)
            if ref is None:
                return None, None
            return ref, np.linalg.inv(self.camera_pose(cam_token)) @ T_global_from_sensor(self.nusc, ref)

        out: dict[str, np.ndarray] = {}
        if self.spec.radar_supervision:
            ref, T_cam_from_ref = reference(self.spec.radar_supervision_channel)
            boxes = self.supervision_boxes(cam_token, K_net, orig_wh)
            src = np.full((h, w), -1, dtype=np.int64)
            dep = np.zeros((h, w), dtype=np.float32)
            mask = np.zeros((h, w), dtype=bool)
            weight = np.zeros((h, w), dtype=np.float32)
            if ref is not None and (len(boxes) or R.MODES[self.spec.supervision_mode].stage == "raw"):
                sweeps = self._sweeps(ref, R.SUPERVISION_SWEEP_OFFSETS)
                if sweeps:
                    intensity = R.rgb_to_intensity(image.permute(1, 2, 0).numpy())
                    maps = R.prepare_supervision(sweeps, T_cam_from_ref, K_net, boxes.reshape(-1, 4), intensity,
                                                 mode=self.spec.supervision_mode)
                    src, dep, mask = maps.source_pixel.astype(np.int64), maps.radar_depth, maps.mask
                    weight = np.where(mask, maps.weight, 0.0).astype(np.float32)
            box_arr = np.zeros((self.spec.max_boxes, 4), dtype=np.float32)
            valid = np.zeros(self.spec.max_boxes, dtype=bool)
            n = min(len(boxes), self.spec.max_boxes)
            box_arr[:n] = boxes[:n]
            valid[:n] = True
            out.update({S.RADAR_SOURCE_PIXEL: src, S.RADAR_DEPTH: dep.astype(np.float32), S.RADAR_MASK: mask,
                        S.BOXES: box_arr, S.BOXES_VALID: valid})
            if R.MODES[self.spec.supervision_mode].weighted:
                out[RADAR_WEIGHT] = weight
        if self.spec.radar_input:
            img = np.zeros((h, w), dtype=np.float32)
            ref, T_cam_from_ref = reference(self.spec.radar_input_channel)
            if ref is not None:
                sweeps = self._sweeps(ref, tuple(range(1 - self.spec.input_sweeps, 1)))
                if sweeps:
                    img = R.radar_input_depth(sweeps, T_cam_from_ref, K_net, self.size_wh,
                                              minpool=self.spec.input_minpool, doppler=self.spec.input_doppler)
            out[S.RADAR_IMAGE] = img[None].astype(np.float32)
        return out

    def lidar_depth(self, cam_token: str) -> np.ndarray:
        """(1, H, W) float32 projected LiDAR depth of a key frame (metres, 0 = no point; zeros for sweeps)."""

        w, h = self.size_wh
        img = np.zeros((1, h, w), dtype=np.float32)
        if not self.nusc.get("sample_data", cam_token)["is_key_frame"]:
            return img
        gt = lidar_ground_truth(self.nusc, cam_token, self.size_wh, half_pixel=self.spec.half_pixel, classes=False)
        img[0, gt.uv[:, 1], gt.uv[:, 0]] = gt.depth
        return img

    def base_item(self, index: int) -> dict[str, Tensor | str]:
        """Item ``index`` before augmentation (a pure function of the index and the dataset's switches, so it can be
        cached: :class:`r4dyn.data.cache.CachedItems`); :meth:`augment_item` turns it into the training item."""
        token, condition = self.items[index]
        sd = self.nusc.get("sample_data", token)
        sd_prev = self.nusc.get("sample_data", sd["prev"])
        sd_next = self.nusc.get("sample_data", sd["next"])
        image, orig_wh = self._image(sd)
        image_prev, _ = self._image(sd_prev)
        image_next, _ = self._image(sd_next)
        K = self.intrinsics(sd, orig_wh)
        radar = self._radar(token, K, image, orig_wh) if (self.spec.radar_supervision or self.spec.radar_input) else {}
        if self.spec.lidar_supervision:
            radar[LIDAR_DEPTH] = self.lidar_depth(token)
        item: dict[str, Tensor | str] = {
            S.IMAGE: image,
            S.IMAGE_PREV: image_prev,
            S.IMAGE_NEXT: image_next,
            S.K: K,
            S.TRANSLATION_PREV: self._relative_translation(token, sd_prev["token"]),
            S.TRANSLATION_NEXT: self._relative_translation(token, sd_next["token"]),
            S.CONDITION: condition,
            S.SAMPLE_TOKEN: token,
        }
        item.update({k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in radar.items()})
        return item
