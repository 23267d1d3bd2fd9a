"""One training step of R4Dyn as a module: :class:`R4DynModel` ``forward(batch) -> StepOutput``.

Depth on ``image_aug`` (all decoder scales; radar-input configs also read ``radar_image``), poses for the pairs
(t-1, t) and (t, t+1) fed in temporal order, the first inverted (Monodepth2), so both are ``T_source_from_target``
as :func:`r4dyn.losses.total_loss` expects; the velocity loss compares their translation norms with the odometry
translations when ``cfg.loss.velocity`` is on. Pose inputs are the un-jittered images.

Radar (paper sections 3.2, 3.4): with ``use_radar`` the pseudo ground truth of
:func:`r4dyn.radar.targets.depth_gradient_target` is built from the full-resolution depth of decoder scale 0
(detached there) and the batch's ``radar_source_pixel`` / ``radar_depth`` / ``radar_mask``, and enters the loss
with weight ``cfg.loss.radar.weight`` and the rest of the ``loss.radar`` section. Ablations (the registry
:data:`r4dyn.radar.MODES` of ``cfg.data.supervision_mode``): the target is that pseudo ground truth only in modes with
``gradient_target`` (else the associated radar depth itself), and ``weighted`` modes weight ``L_r`` by the batch's
``radar_weight``. A step first checks the batch for every key its terms read
(:func:`r4dyn.losses.terms.required_keys`). ``data.lidar_supervision`` replaces the whole objective by
:func:`r4dyn.losses.lidar_l1_loss` on the batch's ``lidar_depth``, averaged over the decoder scales (each
upsampled to full resolution); the pose network is then not run.

Loss components stay detached 0-d tensors (no device sync per step); the logger turns them into numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from r4dyn.data import sample as S
from r4dyn.losses import LossWeights, disp_to_depth, lidar_l1_loss, total_loss
from r4dyn.losses.terms import required_keys
from r4dyn.models import neighbour_poses
from r4dyn.radar.modes import supervision_mode
from r4dyn.radar.targets import depth_gradient_target

__all__ = ["R4DynModel", "StepOutput", "train_step"]


@dataclass
class StepOutput:
    """The loss of one batch (with gradients), its components (detached 0-d tensors: ``loss``, ``photometric``,
    ``smoothness``, ``velocity``, ``radar``, ``automask_fraction``; ``lidar`` with LiDAR supervision), the weight of
    ``L_r`` in the step (``radar_weight``) and, when asked,
    detached (B, 1, H, W) logging maps: ``depth`` (metres, scale 0), ``automask`` and, when used, ``radar_mask`` /
    ``lidar_depth``."""

    loss: Tensor
    components: dict[str, Tensor]
    maps: dict[str, Tensor] = field(default_factory=dict)
    radar_weight: float = 0.0  # the weight L_r had in this step (a config value: no tensor, no sync)


class R4DynModel(nn.Module):
    """The depth and pose networks of a config and the R4Dyn objective (see the module docstring).

    ``depth_net`` / ``pose_net`` may be wrapped (e.g. ``DistributedDataParallel``).
    """

    def __init__(self, cfg, depth_net: nn.Module, pose_net: nn.Module) -> None:
        super().__init__()
        self.cfg = cfg
        self.depth_net = depth_net
        self.pose_net = pose_net

    def forward(self, batch: dict[str, Any], use_radar: bool = False, generator: torch.Generator | None = None,
                want_maps: bool = False) -> StepOutput:
        cfg = self.cfg
        missing = [k for k in required_keys(cfg, use_radar) if k not in batch]
        if missing:
            raise KeyError(f"preset {cfg.preset} needs {missing} in the batch (build the dataset with the config's "
                           f"data section)")
        target, prev, nxt = batch[S.IMAGE], batch[S.IMAGE_PREV], batch[S.IMAGE_NEXT]
        out = self.depth_net(batch[S.IMAGE_AUG], batch.get(S.RADAR_IMAGE))
        disps = [out[k] for k in sorted((k for k in out if k[0] == "disp"), key=lambda k: k[1])]
        maps: dict[str, Tensor] | None = {} if want_maps else None
        if cfg.data.lidar_supervision:
            return self._lidar(disps, batch, maps)
        poses = neighbour_poses(self.pose_net, prev, target, nxt)
        t_gt = [batch[S.TRANSLATION_PREV], batch[S.TRANSLATION_NEXT]] if cfg.loss.velocity else None
        radar_kw = self._radar_targets(disps[0], batch, maps) if use_radar else {}
        weights = LossWeights(smoothness=cfg.loss.smoothness_weight, velocity=cfg.loss.velocity_weight,
                              radar=cfg.loss.radar.weight if use_radar else 0.0)
        loss, components = total_loss(
            target, [prev, nxt], poses, disps, batch[S.K], t_gt=t_gt, weights=weights, **radar_kw,
            radar=cfg.loss.radar, min_depth=cfg.model.min_depth, max_depth=cfg.model.max_depth,
            automask=cfg.loss.automask, generator=generator, maps=maps,
        )
        return StepOutput(loss, components, maps or {}, weights.radar)

    def _radar_targets(self, disp0: Tensor, batch: dict[str, Any], maps: dict[str, Tensor] | None
                       ) -> dict[str, Tensor]:
        cfg = self.cfg
        mode = supervision_mode(cfg.data.supervision_mode)
        target = batch[S.IMAGE]
        if disp0.shape[-2:] != target.shape[-2:]:
            disp0 = F.interpolate(disp0, size=target.shape[-2:], mode="bilinear", align_corners=False)
        _, depth0 = disp_to_depth(disp0, cfg.model.min_depth, cfg.model.max_depth)
        if mode.gradient_target:
            radar_target, radar_mask = depth_gradient_target(
                depth0, batch[S.RADAR_SOURCE_PIXEL], batch[S.RADAR_DEPTH], batch[S.RADAR_MASK])
        else:  # ablations L2-L5: the associated radar depth is the target
            radar_mask = batch[S.RADAR_MASK].to(device=depth0.device, dtype=torch.bool).reshape(depth0.shape)
            radar_target = batch[S.RADAR_DEPTH].to(device=depth0.device, dtype=depth0.dtype).reshape(depth0.shape)
        out = {"radar_depth": radar_target, "radar_mask": radar_mask}
        if mode.weighted:
            out["radar_weight"] = batch[S.RADAR_WEIGHT].to(depth0.device, depth0.dtype).reshape(depth0.shape)
        if maps is not None:
            maps["radar_mask"] = radar_mask.detach().to(depth0.dtype)
        return out

    def _lidar(self, disps: list[Tensor], batch: dict[str, Any], maps: dict[str, Tensor] | None) -> StepOutput:
        """LiDAR-supervised objective: mean over scales of the L1 to ``lidar_depth`` of the upsampled depth."""
        cfg = self.cfg
        target, gt = batch[S.IMAGE], batch[S.LIDAR_DEPTH]
        loss = target.new_zeros(())
        for scale, disp in enumerate(disps):
            disp_full = F.interpolate(disp, size=target.shape[-2:], mode="bilinear", align_corners=False)
            _, depth = disp_to_depth(disp_full, cfg.model.min_depth, cfg.model.max_depth)
            loss = loss + lidar_l1_loss(depth, gt.reshape(depth.shape))
            if maps is not None and scale == 0:
                maps["depth"] = depth.detach()
                maps["lidar_depth"] = gt.detach().reshape(depth.shape).to(depth.dtype)
        loss = loss / len(disps)
        zero = loss.detach().new_zeros(())
        components = {"loss": loss.detach(), "photometric": zero, "smoothness": zero, "velocity": zero,
                      "radar": zero, "automask_fraction": zero, "lidar": loss.detach()}
        return StepOutput(loss, components, maps or {})


def train_step(cfg, depth_net: nn.Module, pose_net: nn.Module, batch: dict[str, Any],
               generator: torch.Generator | None = None, use_radar: bool = False,
               maps: dict[str, Tensor] | None = None) -> tuple[Tensor, dict[str, float]]:
    """``(loss, {component: float})`` of one batch through :class:`R4DynModel` (tests and benchmarks); ``maps``,
    when a dict, receives the logging maps."""
    out = R4DynModel(cfg, depth_net, pose_net)(batch, use_radar=use_radar, generator=generator,
                                               want_maps=maps is not None)
    if maps is not None:
        maps.update(out.maps)
    return out.loss, {**{k: float(v) for k, v in out.components.items()}, "radar_weight": out.radar_weight}
