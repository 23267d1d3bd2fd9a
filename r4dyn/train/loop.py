"""Self-supervised training loop (Monodepth2 scheme + R4Dyn weak velocity supervision).

One step: depth on ``image_aug`` (all decoder scales), poses for the pairs (t-1, t) and (t, t+1) fed in temporal
order, the first inverted (Monodepth2), so both are ``T_source_from_target`` as
:func:`r4dyn.losses.total_loss` expects; the velocity loss compares their translation norms with the odometry
translations ``translation_prev`` / ``translation_next`` when ``cfg.velocity_loss`` is on. Pose inputs are the
un-jittered images.

Radar (paper sections 3.2, 3.4, 4.1): with ``cfg.radar_supervision`` and ``epoch >= cfg.radar_start_epoch`` the
pseudo ground truth of :func:`r4dyn.radar.targets.depth_gradient_target` is built from the full-resolution depth
of decoder scale 0 (detached there) and the batch's ``radar_source_pixel`` / ``radar_depth`` / ``radar_mask``,
and enters :func:`total_loss` with weight ``cfg.radar_loss_weight`` (``L_r`` is logged as ``radar``, with
``radar_weight``; before the start epoch both are 0). Learning rate with radar supervision: ``cfg.lr`` halved
(``cfg.lr_gamma``) every ``cfg.lr_step_epochs`` epochs before ``radar_start_epoch``; from that epoch on
``cfg.radar_lr`` multiplied by ``cfg.lr_gamma`` every ``cfg.radar_lr_step_epochs`` epochs (paper: 1e-5 from
epoch 30, halved after 8 epochs), a ``LambdaLR`` (:func:`lr_factor`), so a resumed run restores it from the
epoch counter; runs without radar supervision keep the plain ``StepLR``. With ``cfg.radar_input`` the
:class:`RadarDepthNet` gets the batch's ``radar_image`` (metres, 0 = empty). :func:`train` switches the
``radar_supervision`` (from the start epoch) and ``radar_input`` attributes of the dataset on when it has them
(:class:`r4dyn.data.NuScenesDepth`); other datasets must provide the radar keys themselves.

Reproducibility: the sample order of epoch ``e`` is a permutation drawn from ``(seed, e)``, augmentation from
``(seed, e, index)`` (the dataset's ``set_epoch``), automask tie-break noise from ``(seed, step)``; the StepLR
scheduler steps once per epoch (``steps_per_epoch = len(dataset) // batch_size``, last partial batch dropped).
A resumed run therefore continues bit-identically on the same machine (CPU, same thread count).

Ablations (:mod:`r4dyn.train.config`): :func:`configure_dataset` hands the radar-preparation switches to the
dataset; in :func:`train_step` the radar target is the pseudo ground truth of ``depth_gradient_target`` only for
``radar_supervision_mode == "gradient"`` (else the associated radar depth itself), and ``bilateral`` weights
``L_r`` by the batch's ``radar_weight``. ``lidar_supervision`` replaces the whole objective by
:func:`r4dyn.losses.lidar_l1_loss` on the batch's ``lidar_depth``, averaged over the decoder scales (each
upsampled to full resolution); the pose network is then not run.

Devices: ``train(device=None)`` picks CUDA when available, else the CPU. ``cfg.amp`` runs the forward pass and
the loss under ``torch.autocast`` (``cfg.amp_dtype`` bf16, or fp16 with a ``GradScaler`` whose state is
checkpointed); on the CPU it is a no-op with a warning. Multi-GPU / multi-node: start with ``torchrun``; when
``WORLD_SIZE > 1`` the process group is initialised (NCCL on CUDA, else gloo), each process uses
``cuda:LOCAL_RANK``, the networks are wrapped in ``DistributedDataParallel`` and every rank draws its batches
of ``cfg.batch_size`` (so the global batch is ``WORLD_SIZE * batch_size``) from a ``DistributedSampler``
seeded by ``cfg.seed``, epoch by epoch. Only rank 0 writes logs, TensorBoard and checkpoints; the logged losses
are rank 0's. Exact resume is guaranteed for the single-process CPU path only.

Outputs under ``out_dir``: ``config.yaml``, ``train_log.jsonl`` (one JSON object per step: ``step``, ``epoch``,
``lr``, the loss components, ``radar_weight``, ``samples_per_s``), ``checkpoints/step_XXXXXXX.ckpt`` and
``checkpoints/last.ckpt``, and with ``cfg.tensorboard`` a ``tensorboard/`` event directory: scalars
``loss/<component>``, ``lr`` and ``samples_per_s`` every ``cfg.log_every`` steps, images ``depth``
(normalised inverse depth of scale 0), ``automask`` and, when present, ``radar_mask`` / ``lidar_depth`` of the
batch's first sample every ``cfg.image_every`` steps (and at step 1). A resumed run purges the events after
the checkpoint's step.
"""

from __future__ import annotations

import json
import os
import random
import sys
import time
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import DataLoader, Dataset, DistributedSampler, default_collate

from r4dyn.data import sample as S
from r4dyn.data.nuscenes import LIDAR_DEPTH, RADAR_WEIGHT
from r4dyn.losses import LossWeights, disp_to_depth, lidar_l1_loss, total_loss
from r4dyn.models import DepthNet, PoseNet, RadarDepthNet, neighbour_poses
from r4dyn.models.init import init_depth_bias, init_forward_translation
from r4dyn.models.resnet import imagenet_weights_path
from r4dyn.radar.targets import depth_gradient_target
from r4dyn.train.checkpoint import capture_rng_state, load_checkpoint, restore_rng_state, save_checkpoint
from r4dyn.train.config import TrainConfig

__all__ = ["FORK_FIELDS", "LOG_NAME", "TENSORBOARD_DIR", "VAL_LOG_NAME", "build_models", "check_fork",
           "configure_dataset", "epoch_batches", "lr_factor", "radar_active", "rank_batches", "steps_per_epoch",
           "train", "train_step"]

LOG_NAME = "train_log.jsonl"
VAL_LOG_NAME = "val_log.jsonl"
TENSORBOARD_DIR = "tensorboard"
_ORDER_SALT = 0x5EED0DE5
_MASK_SALT = 0xA070A5C


def _generator(*words: int) -> torch.Generator:
    state = np.random.SeedSequence([int(w) for w in words]).generate_state(2, dtype=np.uint32)
    return torch.Generator().manual_seed(int(state[0]) << 32 | int(state[1]))


def steps_per_epoch(n_items: int, batch_size: int) -> int:
    """Full batches per epoch (one partial batch when the dataset is smaller than a batch)."""
    if n_items <= 0:
        raise ValueError("the training dataset is empty")
    return max(1, n_items // batch_size)


def epoch_batches(n_items: int, batch_size: int, seed: int, epoch: int) -> list[list[int]]:
    """The batches (dataset indices) of epoch ``epoch``: a permutation drawn from ``(seed, epoch)``."""
    order = torch.randperm(n_items, generator=_generator(_ORDER_SALT, seed, epoch)).tolist()
    return [order[i * batch_size : (i + 1) * batch_size] for i in range(steps_per_epoch(n_items, batch_size))]


def rank_batches(n_items: int, batch_size: int, seed: int, epoch: int, world_size: int = 1, rank: int = 0
                 ) -> list[list[int]]:
    """The batches of this process in epoch ``epoch``.

    One process: :func:`epoch_batches`. ``world_size > 1``: the indices a ``DistributedSampler`` (shuffled from
    ``seed`` and ``epoch``, ``drop_last``) gives ``rank``, cut into full batches of ``batch_size``; every rank
    gets the same number of batches.
    """
    if world_size <= 1:
        return epoch_batches(n_items, batch_size, seed, epoch)
    if n_items < world_size:
        raise ValueError(f"{n_items} training items cannot be shared by {world_size} processes")
    sampler = DistributedSampler(range(n_items), num_replicas=world_size, rank=rank, shuffle=True, seed=seed,
                                 drop_last=True)
    sampler.set_epoch(epoch)
    idx = list(sampler)
    return [idx[i * batch_size : (i + 1) * batch_size] for i in range(steps_per_epoch(len(idx), batch_size))]


def radar_active(cfg: TrainConfig, epoch: int) -> bool:
    """Whether the weak radar supervision is on in ``epoch`` (``cfg.radar_supervision`` and the start epoch)."""
    return bool(cfg.radar_supervision) and int(epoch) >= cfg.radar_start_epoch


def lr_factor(cfg: TrainConfig, epoch: int) -> float:
    """Learning rate of ``epoch`` divided by ``cfg.lr`` (the ``LambdaLR`` factor of radar-supervised runs)."""
    if radar_active(cfg, epoch):
        k = (int(epoch) - cfg.radar_start_epoch) // cfg.radar_lr_step_epochs
        return cfg.radar_lr / cfg.lr * cfg.lr_gamma**k
    return cfg.lr_gamma ** (int(epoch) // cfg.lr_step_epochs)


def _set_dataset_radar(dataset: Dataset, cfg: TrainConfig, epoch: int) -> None:
    if cfg.radar_input and hasattr(dataset, "radar_input"):
        dataset.radar_input = True
    if radar_active(cfg, epoch) and hasattr(dataset, "radar_supervision"):
        dataset.radar_supervision = True


def configure_dataset(dataset: Dataset, cfg: TrainConfig, epoch: int = 0) -> None:
    """Hand the configuration's radar / LiDAR switches to a dataset that has them (NuScenesDepth).

    Sets ``radar_input`` / ``radar_supervision`` (from the start epoch), the ablation attributes
    (``supervision_mode``, ``input_sweeps``, ``input_doppler``, ``input_minpool``, ``radar_percentage``,
    ``radar_seed = cfg.seed``, ``boxes_min_score``, ``lidar_supervision``) and loads ``cfg.boxes_file`` for
    ``box_source: detector``. ValueError / FileNotFoundError (one line) for an unusable configuration, e.g.
    a detector preset without a file or LiDAR supervision on a dataset that cannot provide it.
    """
    cfg.check_runnable()
    _set_dataset_radar(dataset, cfg, epoch)
    switches = {
        "supervision_mode": cfg.radar_supervision_mode, "input_sweeps": cfg.radar_input_sweeps,
        "input_doppler": cfg.radar_input_doppler, "input_minpool": cfg.radar_input_minpool,
        "radar_percentage": cfg.radar_percentage, "radar_seed": cfg.seed, "boxes_min_score": cfg.boxes_min_score,
        "lidar_supervision": cfg.lidar_supervision,
    }
    for attr, value in switches.items():
        if hasattr(dataset, attr):
            setattr(dataset, attr, value)
    if cfg.lidar_supervision and not hasattr(dataset, "lidar_supervision"):
        raise ValueError(f"preset {cfg.preset}: LiDAR supervision needs nuScenes data (NuScenesDepth)")
    if cfg.box_source == "detector":
        if not hasattr(dataset, "load_boxes_file"):
            raise ValueError(f"preset {cfg.preset}: detector boxes need nuScenes data (NuScenesDepth)")
        if getattr(dataset, "boxes_file", None) != str(cfg.boxes_file):
            dataset.load_boxes_file(cfg.boxes_file)


def build_models(cfg: TrainConfig) -> tuple[torch.nn.Module, PoseNet]:
    """Depth and pose networks of a config: encoders from ``pretrained`` / ``pretrained_path`` (ImageNet) or random,
    then the optional scale-aware head biases (``init_depth_m``, ``init_forward_m``; :mod:`r4dyn.models.init`)."""
    weights = cfg.pretrained_path
    if cfg.pretrained == "imagenet":
        weights = str(imagenet_weights_path())
    depth = RadarDepthNet(weights) if cfg.radar_input else DepthNet(weights)
    pose = PoseNet(weights)
    if cfg.init_depth_m is not None:
        init_depth_bias(depth.decoder, cfg.init_depth_m, cfg.min_depth, cfg.max_depth)
    if cfg.init_forward_m is not None:
        init_forward_translation(pose.decoder, cfg.init_forward_m)
    return depth, pose


def train_step(
    cfg: TrainConfig,
    depth_net: torch.nn.Module,
    pose_net: PoseNet,
    batch: dict[str, Any],
    generator: torch.Generator | None = None,
    use_radar: bool = False,
    maps: dict[str, torch.Tensor] | None = None,
) -> tuple[torch.Tensor, dict[str, float]]:
    """Forward pass and loss of one batch (no optimizer step).

    ``use_radar``: add the weak radar loss (needs the radar supervision keys in the batch); see the module
    docstring. ``cfg.radar_input`` needs ``radar_image`` in the batch; ``cfg.lidar_supervision`` needs
    ``lidar_depth``. ``maps``: optional dict filled with detached (B,1,H,W) logging maps ``depth`` (metres,
    scale 0), ``automask`` and, when used, ``radar_mask`` / ``lidar_depth``.
    """
    target, prev, nxt = batch[S.IMAGE], batch[S.IMAGE_PREV], batch[S.IMAGE_NEXT]
    inp = batch[S.IMAGE_AUG]
    if cfg.radar_input:
        if S.RADAR_IMAGE not in batch:
            raise KeyError(f"cfg.radar_input needs {S.RADAR_IMAGE!r} in the batch (NuScenesDepth(radar_input=True))")
        out = depth_net(inp, batch[S.RADAR_IMAGE].to(inp.dtype))
    else:
        out = depth_net(inp)
    disps = [out[k] for k in sorted((k for k in out if k[0] == "disp"), key=lambda k: k[1])]
    if cfg.lidar_supervision:
        return _lidar_step(cfg, disps, batch, maps)
    poses = neighbour_poses(pose_net, prev, target, nxt)
    t_gt = [batch[S.TRANSLATION_PREV], batch[S.TRANSLATION_NEXT]] if cfg.velocity_loss else None
    radar_kw: dict[str, torch.Tensor] = {}
    if use_radar:
        missing = [k for k in (S.RADAR_SOURCE_PIXEL, S.RADAR_DEPTH, S.RADAR_MASK) if k not in batch]
        if missing:
            raise KeyError(f"radar supervision needs {missing} in the batch (NuScenesDepth(radar_supervision=True))")
        disp0 = disps[0]
        if disp0.shape[-2:] != target.shape[-2:]:
            disp0 = F.interpolate(disp0, size=target.shape[-2:], mode="bilinear", align_corners=False)
        _, depth0 = disp_to_depth(disp0, cfg.min_depth, cfg.max_depth)
        if cfg.radar_supervision_mode == "gradient":
            radar_target, radar_mask = depth_gradient_target(
                depth0, batch[S.RADAR_SOURCE_PIXEL], batch[S.RADAR_DEPTH], batch[S.RADAR_MASK])
        else:  # ablations L2-L5: the associated radar depth is the target
            radar_mask = batch[S.RADAR_MASK].to(device=depth0.device, dtype=torch.bool).reshape(depth0.shape)
            radar_target = batch[S.RADAR_DEPTH].to(device=depth0.device, dtype=depth0.dtype).reshape(depth0.shape)
        radar_kw = {"radar_depth": radar_target, "radar_mask": radar_mask}
        if cfg.radar_supervision_mode == "bilateral":
            if RADAR_WEIGHT not in batch:
                raise KeyError(f"radar_supervision_mode 'bilateral' needs {RADAR_WEIGHT!r} in the batch")
            radar_kw["radar_weight"] = batch[RADAR_WEIGHT].to(depth0.device, depth0.dtype).reshape(depth0.shape)
        if maps is not None:
            maps["radar_mask"] = radar_mask.detach().to(depth0.dtype)
    weights = LossWeights(smoothness=cfg.smoothness_weight, velocity=cfg.velocity_weight,
                          radar=cfg.radar_loss_weight if use_radar else 0.0)
    loss, components = total_loss(
        target, [prev, nxt], poses, disps, batch[S.K], t_gt=t_gt, weights=weights, **radar_kw,
        min_depth=cfg.min_depth, max_depth=cfg.max_depth, automask=cfg.automask, generator=generator, maps=maps,
    )
    components["radar_weight"] = weights.radar
    return loss, components


def _lidar_step(cfg: TrainConfig, disps: list[torch.Tensor], batch: dict[str, Any],
                maps: dict[str, torch.Tensor] | None) -> tuple[torch.Tensor, dict[str, float]]:
    """LiDAR-supervised objective: mean over scales of the L1 to ``lidar_depth`` of the upsampled depth."""
    if LIDAR_DEPTH not in batch:
        raise KeyError(f"cfg.lidar_supervision needs {LIDAR_DEPTH!r} in the batch (NuScenesDepth(lidar_supervision))")
    target = batch[S.IMAGE]
    gt = batch[LIDAR_DEPTH]
    loss = target.new_zeros(())
    for scale, disp in enumerate(disps):
        disp_full = F.interpolate(disp, size=target.shape[-2:], mode="bilinear", align_corners=False)
        _, depth = disp_to_depth(disp_full, cfg.min_depth, cfg.max_depth)
        loss = loss + lidar_l1_loss(depth, gt.reshape(depth.shape))
        if maps is not None and scale == 0:
            maps["depth"] = depth.detach()
            maps["lidar_depth"] = gt.detach().reshape(depth.shape).to(depth.dtype)
    loss = loss / len(disps)
    value = float(loss.detach())
    components = {"loss": value, "photometric": 0.0, "smoothness": 0.0, "velocity": 0.0, "radar": 0.0,
                  "automask_fraction": 0.0, "lidar": value, "radar_weight": 0.0}
    return loss, components


def _read_log(path: Path, upto_step: int) -> list[str]:
    """The lines of a JSONL log up to ``upto_step`` (a torn or undecodable line, e.g. after a kill, is dropped)."""
    if not path.is_file():
        return []
    keep = []
    for line in path.read_text(errors="replace").splitlines():
        try:
            rec = json.loads(line) if line.strip() else None
        except json.JSONDecodeError:
            continue
        if isinstance(rec, dict) and isinstance(rec.get("step"), int) and rec["step"] <= upto_step:
            keep.append(line)
    return keep


def _world() -> tuple[int, int, int]:
    """(world_size, rank, local_rank) from the torchrun environment (1, 0, 0 without it)."""
    env = os.environ
    return int(env.get("WORLD_SIZE", "1")), int(env.get("RANK", "0")), int(env.get("LOCAL_RANK", "0"))


def _pick_device(device: str | torch.device | None, world_size: int, local_rank: int) -> torch.device:
    if device is not None:
        dev = torch.device(device)
    else:
        dev = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if dev.type == "cuda" and world_size > 1:
        dev = torch.device("cuda", local_rank)
    if dev.type == "cuda":
        torch.cuda.set_device(dev)
    return dev


def _to_device(batch: dict[str, Any], device: torch.device) -> dict[str, Any]:
    if device.type == "cpu":
        return batch
    return {k: v.to(device, non_blocking=True) if torch.is_tensor(v) else v for k, v in batch.items()}


def _autocast(cfg: TrainConfig, device: torch.device):
    if cfg.amp and device.type == "cuda":
        return torch.autocast("cuda", dtype=torch.bfloat16 if cfg.amp_dtype == "bf16" else torch.float16)
    return nullcontext()


def _image_for_log(x: torch.Tensor, normalise: bool) -> torch.Tensor:
    """(1, H, W) float32 in [0, 1] of the first sample of a (B, 1, H, W) map (min-max scaled when asked)."""
    img = x[0].detach().float().cpu().reshape(1, *x.shape[-2:])
    if normalise:
        lo, hi = float(img.min()), float(img.max())
        img = (img - lo) / (hi - lo) if hi > lo else torch.zeros_like(img)
    return img.clamp(0.0, 1.0)


def _log_images(writer: Any, maps: dict[str, torch.Tensor], step: int) -> None:
    if "depth" in maps:
        writer.add_image("depth", _image_for_log(1.0 / maps["depth"].clamp(min=1e-3), True), step, dataformats="CHW")
    for key in ("automask", "radar_mask"):
        if key in maps:
            writer.add_image(key, _image_for_log(maps[key], False), step, dataformats="CHW")
    if "lidar_depth" in maps:
        writer.add_image("lidar_depth", _image_for_log(maps["lidar_depth"], True), step, dataformats="CHW")


#: Config fields a fork (:func:`train` ``fork_from``) may change: the radar supervision and logging switches.
FORK_FIELDS = frozenset({"preset", "radar_supervision", "radar_loss_weight", "radar_lr", "radar_lr_step_epochs",
                         "radar_supervision_mode", "box_source", "boxes_file", "boxes_min_score", "notes",
                         "checkpoint_every", "log_every", "image_every", "val_every", "val_samples", "tensorboard",
                         "num_workers"})


def check_fork(parent: TrainConfig, child: TrainConfig, step: int, steps_per_epoch_: int) -> None:
    """ValueError unless ``child`` continues ``parent`` exactly: only :data:`FORK_FIELDS` differ and the fork step
    lies before the child's radar supervision starts (so up to there both runs are the same computation)."""
    a, b = parent.to_dict(), child.to_dict()
    differ = sorted(k for k in a if a[k] != b[k] and k not in FORK_FIELDS)
    if differ:
        raise ValueError(f"cannot fork: the configs differ in {', '.join(differ)}")
    if child.radar_supervision and step > child.radar_start_epoch * steps_per_epoch_:
        raise ValueError(f"cannot fork at step {step}: radar supervision starts at step "
                         f"{child.radar_start_epoch * steps_per_epoch_}")


def _optimiser(cfg: TrainConfig, params) -> tuple[torch.optim.Optimizer, torch.optim.lr_scheduler.LambdaLR]:
    """Adam and the per-epoch learning-rate schedule :func:`lr_factor` (a LambdaLR for every config, so a fork that
    switches radar supervision on changes only the factor function)."""
    opt = torch.optim.Adam(params, lr=cfg.lr, betas=cfg.betas)
    return opt, torch.optim.lr_scheduler.LambdaLR(opt, lambda e: lr_factor(cfg, e))


def _restore(ckpt: dict[str, Any], cfg: TrainConfig, depth_net, pose_net, opt, sched, scaler, use_scaler: bool,
             spe: int) -> int:
    """Load a checkpoint's state into the run's objects; returns its step. The learning rate of the current epoch
    is set from ``cfg`` (a no-op on a plain resume; a fork gets its own schedule from the fork step on)."""
    depth_net.load_state_dict(ckpt["depth_net"])
    pose_net.load_state_dict(ckpt["pose_net"])
    opt.load_state_dict(ckpt["optimizer"])
    sched.load_state_dict({"lr_lambdas": [None], **ckpt["scheduler"]})  # older runs stored a StepLR state
    if "scaler" in ckpt and use_scaler:
        scaler.load_state_dict(ckpt["scaler"])
    restore_rng_state(ckpt["rng"])
    step = int(ckpt["step"])
    for group in opt.param_groups:
        group["lr"] = cfg.lr * lr_factor(cfg, step // spe)
    return step


class _RunLog:
    """Rank 0's outputs of a run: config.yaml, the JSONL logs (train and val), TensorBoard and the progress bar."""

    def __init__(self, out: Path, cfg: TrainConfig, step: int, total: int, carry: Path | None, progress: bool,
                 resumed: bool) -> None:
        from simradar.io.atomic import atomic_write_text

        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / "config.yaml", cfg.to_yaml())
        self.cfg = cfg
        self.files = {}
        for name in (LOG_NAME, VAL_LOG_NAME):
            src = (carry / name) if carry is not None else (out / name if resumed else None)
            old = _read_log(src, step) if src is not None else []
            atomic_write_text(out / name, "".join(line + "\n" for line in old))
            self.files[name] = (out / name).open("a")
        self.writer = None
        if cfg.tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(str(out / TENSORBOARD_DIR), purge_step=step + 1 if resumed else None)
        self.bar = None
        if progress:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=step, desc=f"train {cfg.preset}", unit="step", dynamic_ncols=True)

    def wants_images(self, step: int) -> bool:
        return self.writer is not None and ((step + 1) % self.cfg.image_every == 0 or step == 0)

    def step(self, rec: dict[str, Any], maps: dict[str, torch.Tensor] | None, radar: bool) -> None:
        step = rec["step"]
        self.files[LOG_NAME].write(json.dumps(rec) + "\n")
        self.files[LOG_NAME].flush()
        if self.writer is not None:
            if step % self.cfg.log_every == 0 or step == 1:
                for key, value in rec.items():
                    if key not in ("step", "epoch", "lr", "samples_per_s"):
                        self.writer.add_scalar(f"loss/{key}", value, step)
                self.writer.add_scalar("lr", rec["lr"], step)
                self.writer.add_scalar("samples_per_s", rec["samples_per_s"], step)
            if maps:
                _log_images(self.writer, maps, step)
        if self.bar is not None:
            self.bar.update(1)
            post = {"loss": f"{rec['loss']:.4f}", "photo": f"{rec['photometric']:.4f}"}
            if radar:
                post["radar"] = f"{rec['radar']:.3f}"
            if self.cfg.lidar_supervision:
                post["lidar"] = f"{rec['lidar']:.3f}"
            post["samples/s"] = f"{rec['samples_per_s']:.2f}"
            self.bar.set_postfix(post)

    def val(self, rec: dict[str, Any]) -> None:
        self.files[VAL_LOG_NAME].write(json.dumps(rec) + "\n")
        self.files[VAL_LOG_NAME].flush()
        if self.writer is not None:
            for key, value in rec.items():
                if key not in ("step", "epoch"):
                    self.writer.add_scalar(f"val/{key}", value, rec["step"])
        print(f"r4dyn: val step {rec['step']}: depth / LiDAR {rec['median_ratio']:.3f}, AbsRel {rec['abs_rel']:.3f} "
              f"(median-scaled {rec['abs_rel_median_scaled']:.3f}), d1 {rec['d1']:.3f}, |t| / ego "
              f"{rec.get('t_ratio', float('nan')):.3f}, top farther {100 * rec['top_farther_share']:.0f} %",
              file=sys.stderr, flush=True)

    def close(self) -> None:
        for fh in self.files.values():
            fh.close()
        if self.writer is not None:
            self.writer.close()
        if self.bar is not None:
            self.bar.close()


def train(
    cfg: TrainConfig | None,
    dataset: Dataset,
    out_dir: str | Path,
    max_steps: int | None = None,
    resume: str | Path | None = None,
    progress: bool = True,
    device: str | torch.device | None = None,
    validator: Any = None,
    fork_from: str | Path | None = None,
) -> dict[str, Any]:
    """Train (or resume, or fork) and return a summary.

    Args:
        cfg: the configuration; None with ``resume`` uses the checkpoint's stored config.
        dataset: a map-style dataset of :mod:`r4dyn.data.sample` items (``set_epoch`` is called if present).
        out_dir: run directory (created).
        max_steps: stop after this global step (default: ``cfg.epochs`` full epochs).
        resume: a checkpoint file (or run directory) of this run to continue from.
        progress: show a tqdm bar (rank 0; losses and samples per second).
        device: ``"cpu"``, ``"cuda"``, ...; None = CUDA when available (``cuda:LOCAL_RANK`` under torchrun).
        validator: ``validator(depth_net, pose_net) -> {key: value}`` (:class:`r4dyn.train.validate.Validator`),
            run every ``cfg.val_every`` steps and at the last step when ``cfg.val_every > 0``; rank 0 only.
        fork_from: a checkpoint of *another* run whose config differs from ``cfg`` only in :data:`FORK_FIELDS`
            (e.g. baseline -> r4dyn-l at the radar start): training continues from it into ``out_dir`` with
            ``cfg``, and the parent's logs up to the fork step are copied, so the run reads as one from step 0.

    Returns:
        dict with ``step``, ``epoch``, ``loss`` (last step), ``components`` (last step), ``losses`` (per step of
        this call), ``val`` (the validation records of this call), ``checkpoint`` (last written path; None on
        ranks > 0), ``steps_per_epoch``, ``total_steps``, ``seconds_per_step`` (mean wall time per step of this
        call, excluding the first), ``device``, ``world_size``, ``depth_net`` and ``pose_net`` (unwrapped modules).
    """
    if resume is not None and fork_from is not None:
        raise ValueError("resume and fork_from exclude each other")
    out = Path(out_dir)
    source = resume if resume is not None else fork_from
    ckpt = load_checkpoint(source) if source is not None else None
    if cfg is None:
        if ckpt is None or fork_from is not None:
            raise ValueError("train() needs a config (or a checkpoint to resume from)")
        cfg = TrainConfig.from_dict(ckpt["config"])
    configure_dataset(dataset, cfg, 0)

    world, rank, local_rank = _world()
    if world > 1 and not torch.distributed.is_initialized():
        torch.distributed.init_process_group("nccl" if torch.cuda.is_available() and device != "cpu" else "gloo")
    dev = _pick_device(device, world, local_rank)
    main_rank = rank == 0
    if cfg.amp and dev.type != "cuda" and main_rank:
        print(f"r4dyn: warning: amp needs CUDA, training in float32 on {dev}", file=sys.stderr)
    use_scaler = cfg.amp and dev.type == "cuda" and cfg.amp_dtype == "fp16"

    n = len(dataset)
    spe = len(rank_batches(n, cfg.batch_size, cfg.seed, 0, world, rank))
    total = cfg.epochs * spe if max_steps is None else min(int(max_steps), cfg.epochs * spe)
    if fork_from is not None:
        check_fork(TrainConfig.from_dict(ckpt["config"]), cfg, int(ckpt["step"]), spe)

    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed % 2**32)  # noqa: NPY002 (seed the legacy global RNG too)
    random.seed(cfg.seed)
    depth_net, pose_net = build_models(cfg)
    depth_net.to(dev)
    pose_net.to(dev)
    opt, sched = _optimiser(cfg, list(depth_net.parameters()) + list(pose_net.parameters()))
    scaler = torch.amp.GradScaler("cuda", enabled=use_scaler)
    step = 0 if ckpt is None else _restore(ckpt, cfg, depth_net, pose_net, opt, sched, scaler, use_scaler, spe)
    depth_model, pose_model = _wrap_ddp(cfg, depth_net, pose_net, dev, world)
    carry = None
    if fork_from is not None:
        p = Path(fork_from)
        carry = (p.parent.parent if p.is_file() else p)
    log = _RunLog(out, cfg, step, total, carry, progress, resume is not None) if main_rank else None

    def state() -> dict[str, Any]:
        st = {"step": step, "epoch": step // spe, "steps_per_epoch": spe,
              "depth_net": depth_net.state_dict(), "pose_net": pose_net.state_dict(),
              "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
              "rng": capture_rng_state(), "config": cfg.to_dict()}
        if use_scaler:
            st["scaler"] = scaler.state_dict()
        return st

    depth_net.train()
    pose_net.train()
    losses: list[float] = []
    times: list[float] = []
    vals: list[dict[str, Any]] = []
    components: dict[str, float] = {}
    last_path: Path | None = None
    try:
        while step < total:
            epoch, first = divmod(step, spe)
            if hasattr(dataset, "set_epoch"):
                dataset.set_epoch(epoch)
            _set_dataset_radar(dataset, cfg, epoch)
            use_radar = radar_active(cfg, epoch)
            batches = rank_batches(n, cfg.batch_size, cfg.seed, epoch, world, rank)[first : first + (total - step)]
            loader = DataLoader(dataset, batch_sampler=batches, num_workers=cfg.num_workers, collate_fn=default_collate,
                                pin_memory=dev.type == "cuda")
            t0 = time.perf_counter()
            for batch in loader:
                batch = _to_device(batch, dev)
                lr = opt.param_groups[0]["lr"]
                maps: dict[str, torch.Tensor] | None = {} if log is not None and log.wants_images(step) else None
                with _autocast(cfg, dev):
                    loss, components = train_step(cfg, depth_model, pose_model, batch,
                                                  _generator(_MASK_SALT, cfg.seed, step), use_radar=use_radar,
                                                  maps=maps)
                opt.zero_grad(set_to_none=True)
                scaler.scale(loss).backward()
                scaler.step(opt)
                scaler.update()
                step += 1
                if step % spe == 0:
                    sched.step()
                if dev.type == "cuda":
                    torch.cuda.synchronize(dev)
                dt, t0 = time.perf_counter() - t0, time.perf_counter()
                times.append(dt)
                losses.append(components["loss"])
                bs = batch[S.IMAGE].shape[0] * world
                if log is not None:
                    log.step({"step": step, "epoch": epoch, "lr": lr, **components, "samples_per_s": bs / dt}, maps,
                             use_radar)
                    if validator is not None and cfg.val_every > 0 and (step % cfg.val_every == 0 or step == total):
                        vals.append({"step": step, "epoch": epoch, **validator(depth_net, pose_net)})
                        log.val(vals[-1])
                        t0 = time.perf_counter()  # validation time is not step time
                if main_rank and (step % cfg.checkpoint_every == 0 or step == total):
                    last_path = save_checkpoint(out, state())
    finally:
        if log is not None:
            log.close()
    if main_rank and last_path is None and resume is None:
        last_path = save_checkpoint(out, state())
    timed = times[1:] if len(times) > 1 else times
    return {
        "step": step, "epoch": step // spe, "loss": losses[-1] if losses else None, "components": components,
        "losses": losses, "val": vals, "checkpoint": str(last_path) if last_path is not None else None,
        "steps_per_epoch": spe, "total_steps": total,
        "seconds_per_step": float(np.mean(timed)) if timed else None, "device": str(dev), "world_size": world,
        "depth_net": depth_net, "pose_net": pose_net,
    }


def _wrap_ddp(cfg: TrainConfig, depth_net, pose_net, dev: torch.device, world: int):
    """The modules the step runs: DistributedDataParallel wrappers under torchrun, else the nets themselves."""
    if world <= 1:
        return depth_net, pose_net
    from torch.nn.parallel import DistributedDataParallel as DDP

    ids = [dev.index] if dev.type == "cuda" else None
    pose = pose_net if cfg.lidar_supervision else DDP(pose_net, device_ids=ids)  # no pose gradient under LiDAR
    return DDP(depth_net, device_ids=ids), pose
