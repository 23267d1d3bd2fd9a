"""Periodic validation during training: is the run learning the metric scale and the scene's structure?

A run that is not learning must be visible while it runs. Every ``cfg.run.val_every`` steps the trainer calls a
:class:`Validator` on a fixed subset of val key frames (``cfg.run.val_samples``, evenly spaced over the val split, with
their LiDAR ground truth at the native camera resolution, loaded once) and logs, without any median scaling
unless named so:

* ``median_ratio``: median over images of ``median(pred) / median(LiDAR)`` at the GT points (1 = metric scale);
* ``abs_rel``, ``d1``: the unscaled metrics; ``abs_rel_median_scaled``: AbsRel after per-image median scaling
  (structure alone);
* ``t_pred_m``, ``t_ego_m``, ``t_ratio``: mean norm of the pose net's translation ``T_next_from_t`` and of the
  ego-pose translation between the same frames (metres per frame), and their ratio;
* ``top_farther_share``, ``top_over_road_median``: the structure figures of :mod:`r4dyn.eval.structure`.

Scoring is that of ``r4dyn eval`` (:func:`r4dyn.eval.score.add_prediction`: prediction upsampled to the GT).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from r4dyn.data import NuScenesDepth
from r4dyn.data import sample as S
from r4dyn.data.spec import eval_spec
from r4dyn.eval.groundtruth import GroundTruth, native_ground_truth
from r4dyn.eval.metrics import ALL, MetricAccumulator
from r4dyn.eval.score import add_prediction
from r4dyn.eval.structure import StructureTally
from r4dyn.models import disp_to_depth, neighbour_poses

__all__ = ["VAL_KEYS", "Validator", "val_indices"]

VAL_KEYS = ("median_ratio", "abs_rel", "abs_rel_median_scaled", "d1", "t_pred_m", "t_ego_m", "t_ratio",
            "top_farther_share", "top_over_road_median")


def val_indices(n_items: int, n: int) -> list[int]:
    """``n`` indices spread evenly over ``range(n_items)`` (all of them when there are fewer)."""
    if n_items <= n:
        return list(range(n_items))
    return sorted({int(round(i * (n_items - 1) / max(1, n - 1))) for i in range(n)})


class Validator:
    """Scores the depth and pose nets on fixed items (see the module docstring).

    Args:
        items: dataset items (:mod:`r4dyn.data.sample` keys; ``radar_image`` for radar-input configs).
        gts: the native-resolution :class:`GroundTruth` of each item.
        min_depth, max_depth: from the run's config (items with ``radar_image`` feed radar-input nets).
    """

    def __init__(self, items: Sequence[dict], gts: Sequence[GroundTruth], min_depth: float = 0.1,
                 max_depth: float = 100.0, batch_size: int = 8) -> None:
        if len(items) != len(gts) or not items:
            raise ValueError("a validator needs at least one item with its ground truth")
        self.items = list(items)
        self.gts = list(gts)
        self.min_depth, self.max_depth = min_depth, max_depth
        self.batch_size = batch_size

    def __len__(self) -> int:
        return len(self.items)

    @classmethod
    def from_nuscenes(cls, dataroot: str | Path, version: str, cfg, nusc=None, split: str = "val") -> Validator | None:
        """Validator on ``cfg.run.val_samples`` key frames of ``split`` (None when the split has no key frame with
        GT)."""

        ds = NuScenesDepth(dataroot, version, split=split, spec=eval_spec(cfg), nusc=nusc)
        items, gts = [], []
        for i in val_indices(len(ds), cfg.run.val_samples):
            item = ds[i]
            gt = native_ground_truth(ds.nusc, item[S.SAMPLE_TOKEN], classes=False)
            if len(gt):
                items.append(item)
                gts.append(gt)
        if not items:
            return None
        return cls(items, gts, cfg.model.min_depth, cfg.model.max_depth)

    @torch.no_grad()
    def __call__(self, depth_net: torch.nn.Module, pose_net: torch.nn.Module | None = None) -> dict[str, float]:
        device = next(depth_net.parameters()).device
        was = depth_net.training, pose_net.training if pose_net is not None else False
        depth_net.eval()
        if pose_net is not None:
            pose_net.eval()
        try:
            unscaled, scaled = MetricAccumulator(), MetricAccumulator(median_scaling=True)
            structure = StructureTally()
            t_pred, t_ego = [], []
            for b in range(0, len(self.items), self.batch_size):
                chunk = self.items[b:b + self.batch_size]
                image = torch.stack([it[S.IMAGE] for it in chunk]).to(device)
                radar = (torch.stack([it[S.RADAR_IMAGE] for it in chunk]).to(device)
                         if all(S.RADAR_IMAGE in it for it in chunk) else None)
                out = depth_net(image, radar)  # an image-only net ignores the radar
                _, depth = disp_to_depth(out[("disp", 0)].float(), self.min_depth, self.max_depth)
                depth = depth[:, 0].cpu().numpy()
                for d, gt in zip(depth, self.gts[b:b + self.batch_size], strict=True):
                    add_prediction(unscaled, gt, d, structure=structure)
                    add_prediction(scaled, gt, d)
                if pose_net is not None:
                    prev = torch.stack([it[S.IMAGE_PREV] for it in chunk]).to(device)
                    nxt = torch.stack([it[S.IMAGE_NEXT] for it in chunk]).to(device)
                    T_next = neighbour_poses(pose_net, prev, image, nxt)[1]
                    t_pred += torch.linalg.vector_norm(T_next[:, :3, 3].float(), dim=-1).cpu().tolist()
                    t_ego += [float(torch.linalg.vector_norm(it[S.TRANSLATION_NEXT])) for it in chunk]
        finally:
            depth_net.train(was[0])
            if pose_net is not None:
                pose_net.train(was[1])
        m = unscaled.metrics("all", ALL)
        st = structure.result()
        out = {"median_ratio": float(np.median(1.0 / np.asarray(scaled.ratios))), "abs_rel": m["abs_rel"],
               "abs_rel_median_scaled": scaled.metrics("all", ALL)["abs_rel"], "d1": m["d1"],
               "top_farther_share": float(st["top_farther_share"]),
               "top_over_road_median": float(st["top_over_road_median"])}
        if t_pred:
            out["t_pred_m"] = float(np.mean(t_pred))
            out["t_ego_m"] = float(np.mean(t_ego))
            out["t_ratio"] = out["t_pred_m"] / out["t_ego_m"] if out["t_ego_m"] > 0 else float("nan")
        return out
