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

Outputs under ``out_dir``: ``config.yaml``, ``train_log.jsonl`` (one JSON object per step),
``checkpoints/step_XXXXXXX.ckpt`` and ``checkpoints/last.ckpt``. TensorBoard is not written:
``torch.utils.tensorboard`` needs the ``tensorboard`` package, which is not installed.
"""

from __future__ import annotations

import json
import random
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch.utils.data import DataLoader, Dataset, default_collate

from r4dyn.data import sample as S
from r4dyn.losses import LossWeights, disp_to_depth, total_loss
from r4dyn.models import DepthNet, PoseNet, RadarDepthNet, transformation_from_parameters
from r4dyn.radar.targets import depth_gradient_target
from r4dyn.train.checkpoint import capture_rng_state, load_checkpoint, restore_rng_state, save_checkpoint
from r4dyn.train.config import TrainConfig

__all__ = ["LOG_NAME", "build_models", "epoch_batches", "lr_factor", "radar_active", "steps_per_epoch", "train",
           "train_step"]

LOG_NAME = "train_log.jsonl"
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


def build_models(cfg: TrainConfig) -> tuple[torch.nn.Module, PoseNet]:
    depth = RadarDepthNet(cfg.pretrained_path) if cfg.radar_input else DepthNet(cfg.pretrained_path)
    return depth, PoseNet(cfg.pretrained_path)


def train_step(
    cfg: TrainConfig,
    depth_net: torch.nn.Module,
    pose_net: PoseNet,
    batch: dict[str, Any],
    generator: torch.Generator | None = None,
    use_radar: bool = False,
) -> tuple[torch.Tensor, dict[str, float]]:
    """Forward pass and loss of one batch (no optimizer step).

    ``use_radar``: add the weak radar loss (needs the radar supervision keys in the batch); see the module
    docstring. ``cfg.radar_input`` needs ``radar_image`` in the batch.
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
    aa_p, t_p = pose_net(prev, target)
    aa_n, t_n = pose_net(target, nxt)
    poses = [
        transformation_from_parameters(aa_p[:, 0], t_p[:, 0], invert=True),
        transformation_from_parameters(aa_n[:, 0], t_n[:, 0]),
    ]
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
        radar_target, radar_mask = depth_gradient_target(
            depth0, batch[S.RADAR_SOURCE_PIXEL], batch[S.RADAR_DEPTH], batch[S.RADAR_MASK])
        radar_kw = {"radar_depth": radar_target, "radar_mask": radar_mask}
    weights = LossWeights(smoothness=cfg.smoothness_weight, velocity=cfg.velocity_weight,
                          radar=cfg.radar_loss_weight if use_radar else 0.0)
    loss, components = total_loss(
        target, [prev, nxt], poses, disps, batch[S.K], t_gt=t_gt, weights=weights, **radar_kw,
        min_depth=cfg.min_depth, max_depth=cfg.max_depth, automask=cfg.automask, generator=generator,
    )
    components["radar_weight"] = weights.radar
    return loss, components


def _read_log(path: Path, upto_step: int) -> list[str]:
    if not path.is_file():
        return []
    keep = []
    for line in path.read_text().splitlines():
        if line.strip() and json.loads(line)["step"] <= upto_step:
            keep.append(line)
    return keep


def train(
    cfg: TrainConfig | None,
    dataset: Dataset,
    out_dir: str | Path,
    max_steps: int | None = None,
    resume: str | Path | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Train (or resume) and return a summary.

    Args:
        cfg: the configuration; None with ``resume`` uses the checkpoint's stored config.
        dataset: a map-style dataset of :mod:`r4dyn.data.sample` items (``set_epoch`` is called if present).
        out_dir: run directory (created).
        max_steps: stop after this global step (default: ``cfg.epochs`` full epochs).
        resume: a checkpoint file (or run directory) to continue from.
        progress: show a tqdm bar.

    Returns:
        dict with ``step``, ``epoch``, ``loss`` (last step), ``components`` (last step), ``losses`` (per step of
        this call), ``checkpoint`` (last written path), ``steps_per_epoch``, ``total_steps``,
        ``seconds_per_step`` (mean wall time per step of this call, excluding the first).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ckpt = load_checkpoint(resume) if resume is not None else None
    if cfg is None:
        if ckpt is None:
            raise ValueError("train() needs a config or a checkpoint to resume from")
        cfg = TrainConfig.from_dict(ckpt["config"])

    n = len(dataset)
    spe = steps_per_epoch(n, cfg.batch_size)
    total = cfg.epochs * spe if max_steps is None else min(int(max_steps), cfg.epochs * spe)

    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed % 2**32)  # noqa: NPY002 (seed the legacy global RNG too)
    random.seed(cfg.seed)
    depth_net, pose_net = build_models(cfg)
    params = list(depth_net.parameters()) + list(pose_net.parameters())
    opt = torch.optim.Adam(params, lr=cfg.lr, betas=cfg.betas)
    if cfg.radar_supervision:
        sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda e: lr_factor(cfg, e))
    else:
        sched = torch.optim.lr_scheduler.StepLR(opt, step_size=cfg.lr_step_epochs, gamma=cfg.lr_gamma)
    step = 0
    if ckpt is not None:
        depth_net.load_state_dict(ckpt["depth_net"])
        pose_net.load_state_dict(ckpt["pose_net"])
        opt.load_state_dict(ckpt["optimizer"])
        sched.load_state_dict(ckpt["scheduler"])
        step = int(ckpt["step"])
        restore_rng_state(ckpt["rng"])
    cfg.save(out / "config.yaml")
    log_path = out / LOG_NAME
    old = _read_log(log_path, step) if ckpt is not None else []
    log_path.write_text("".join(line + "\n" for line in old))

    depth_net.train()
    pose_net.train()
    losses: list[float] = []
    times: list[float] = []
    components: dict[str, float] = {}
    last_path: Path | None = None

    def state() -> dict[str, Any]:
        return {
            "step": step, "epoch": step // spe, "steps_per_epoch": spe,
            "depth_net": depth_net.state_dict(), "pose_net": pose_net.state_dict(),
            "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
            "rng": capture_rng_state(), "config": cfg.to_dict(),
        }

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=total, initial=step, desc=f"train {cfg.preset}", unit="step", dynamic_ncols=True)
    with log_path.open("a") as log:
        while step < total:
            epoch, first = divmod(step, spe)
            if hasattr(dataset, "set_epoch"):
                dataset.set_epoch(epoch)
            _set_dataset_radar(dataset, cfg, epoch)
            use_radar = radar_active(cfg, epoch)
            batches = epoch_batches(n, cfg.batch_size, cfg.seed, epoch)[first : first + (total - step)]
            loader = DataLoader(dataset, batch_sampler=batches, num_workers=cfg.num_workers, collate_fn=default_collate)
            t0 = time.perf_counter()
            for batch in loader:
                gen = _generator(_MASK_SALT, cfg.seed, step)
                lr = opt.param_groups[0]["lr"]
                loss, components = train_step(cfg, depth_net, pose_net, batch, gen, use_radar=use_radar)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                step += 1
                if step % spe == 0:
                    sched.step()
                dt = time.perf_counter() - t0
                t0 = time.perf_counter()
                times.append(dt)
                losses.append(components["loss"])
                bs = batch[S.IMAGE].shape[0]
                rec = {"step": step, "epoch": epoch, "lr": lr, **components, "samples_per_s": bs / dt}
                log.write(json.dumps(rec) + "\n")
                log.flush()
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(loss=f"{components['loss']:.4f}", sps=f"{bs / dt:.2f}")
                if step % cfg.checkpoint_every == 0 or step == total:
                    last_path = save_checkpoint(out, state())
    if bar is not None:
        bar.close()
    if last_path is None and ckpt is None:
        last_path = save_checkpoint(out, state())
    timed = times[1:] if len(times) > 1 else times
    return {
        "step": step,
        "epoch": step // spe,
        "loss": losses[-1] if losses else None,
        "components": components,
        "losses": losses,
        "checkpoint": str(last_path) if last_path is not None else None,
        "steps_per_epoch": spe,
        "total_steps": total,
        "seconds_per_step": float(np.mean(timed)) if timed else None,
        "depth_net": depth_net,
        "pose_net": pose_net,
    }
