"""Self-supervised training loop (Monodepth2 scheme + R4Dyn weak velocity and radar supervision).

Each step is :class:`r4dyn.train.model.R4DynModel` ``forward(batch) -> StepOutput``: the loss of the batch and its
components; this module owns the rest: data order, optimiser and schedule, devices, resume and forks, logging
(:mod:`r4dyn.train.runlog`), validation and checkpoints.

Schedule: ``cfg.optim.lr`` halved (``cfg.schedule.lr_gamma``) every ``cfg.schedule.lr_step_epochs`` epochs; with
radar supervision the weak radar loss is on from ``cfg.schedule.radar_start_epoch`` and the learning rate is then
``cfg.optim.radar_lr`` multiplied by ``cfg.schedule.lr_gamma`` every ``cfg.schedule.radar_lr_step_epochs`` epochs
(paper: 1e-5 from epoch 30, halved after 8 epochs). One
``LambdaLR`` of :func:`lr_factor` serves every config, so a resumed run restores it from the epoch counter and a
fork (a run continued from another's checkpoint with the radar switched on) changes only the factor function.

Data: the dataset is built with everything the config needs (:func:`check_dataset`; radar keys from the first
epoch on), and only its epoch changes (``set_epoch``).

Reproducibility: the sample order of epoch ``e`` is a permutation drawn from ``(seed, e)``, augmentation from
``(seed, e, index)``, automask tie-break noise from ``(seed, step)``; the scheduler steps once per epoch
(``steps_per_epoch = len(dataset) // batch_size``, last partial batch dropped). A resumed run therefore continues
bit-identically on the same machine (CPU, same thread count).

Devices: ``train(device=None)`` picks CUDA when available, else the CPU. ``cfg.run.amp`` runs the forward pass and the
loss under ``torch.autocast`` (``cfg.run.amp_dtype`` bf16, or fp16 with a ``GradScaler`` whose state is checkpointed);
on the CPU it is a no-op with a warning. Multi-GPU / multi-node: start with ``torchrun``; when ``WORLD_SIZE > 1``
the process group is initialised (NCCL on CUDA, else gloo), each process uses ``cuda:LOCAL_RANK``, the networks are
wrapped in ``DistributedDataParallel`` and every rank draws its batches of ``cfg.optim.batch_size`` (so the global batch
is ``WORLD_SIZE * batch_size``) from a ``DistributedSampler`` seeded by ``cfg.seed``, epoch by epoch. Only rank 0
writes logs, TensorBoard and checkpoints; the logged losses are rank 0's. Exact resume is guaranteed for the
single-process CPU path only.

Outputs under ``out_dir``: ``config.yaml``, ``train_log.jsonl``, ``val_log.jsonl``, ``checkpoints/step_XXXXXXX.ckpt``
and ``checkpoints/last.ckpt``, and with ``cfg.run.tensorboard`` a ``tensorboard/`` event directory.
"""

from __future__ import annotations

import os
import random
import signal
import sys
import threading
import time
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, DistributedSampler, default_collate

from r4dyn.data import sample as S
from r4dyn.models import DepthNet, PoseNet
from r4dyn.models.init import init_depth_bias, init_forward_translation
from r4dyn.models.loading import load_state
from r4dyn.models.monodepth2 import load_monodepth2
from r4dyn.models.resnet import imagenet_weights_path
from r4dyn.settings import flatten
from r4dyn.train.checkpoint import (
    CHECKPOINT_DIR,
    LAST,
    capture_rng_state,
    checkpoint_path,
    load_checkpoint,
    require_training_state,
    restore_rng_state,
    save_checkpoint,
)
from r4dyn.train.config import FORK_FIELDS, TrainConfig
from r4dyn.train.model import R4DynModel, train_step
from r4dyn.train.runlog import LOG_NAME, TENSORBOARD_DIR, VAL_LOG_NAME, RunLog, step_record
from simradar.errors import Stopped, Terminated, UserError
from simradar.io.atomic import folder_lock

__all__ = ["FORK_FIELDS", "LOG_NAME", "TENSORBOARD_DIR", "VAL_LOG_NAME", "build_models", "check_dataset",
           "check_fork", "epoch_batches", "lr_factor", "radar_active", "rank_batches", "steps_per_epoch", "train",
           "train_step"]

_ORDER_SALT = 0x5EED0DE5
_MASK_SALT = 0xA070A5C
_LOADER_SALT = 0x10ADE5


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
    """Whether the weak radar supervision is on in ``epoch`` (``cfg.data.radar_supervision`` and the start epoch)."""
    return bool(cfg.data.radar_supervision) and int(epoch) >= cfg.schedule.radar_start_epoch


def lr_factor(cfg: TrainConfig, epoch: int) -> float:
    """Learning rate of ``epoch`` divided by ``cfg.optim.lr`` (the ``LambdaLR`` factor of radar-supervised runs)."""
    if radar_active(cfg, epoch):
        k = (int(epoch) - cfg.schedule.radar_start_epoch) // cfg.schedule.radar_lr_step_epochs
        return cfg.optim.radar_lr / cfg.optim.lr * cfg.schedule.lr_gamma**k
    return cfg.schedule.lr_gamma ** (int(epoch) // cfg.schedule.lr_step_epochs)


def check_dataset(dataset: Dataset, cfg: TrainConfig) -> None:
    """ValueError (one line) unless ``dataset`` yields what ``cfg`` trains on.

    Datasets are configured once, at construction, by their :class:`r4dyn.data.spec.DataSpec` (the config's
    ``data`` section); nothing is switched on later, so the batch keys never change during a run. A dataset may
    carry more keys than the config uses (e.g. a cache shared by several presets): :meth:`DataSpec.mismatches`.
    """
    cfg.check_runnable()
    problems = dataset.spec.mismatches(cfg.data)
    if problems:
        raise ValueError(f"preset {cfg.preset}: the dataset was built for other settings "
                         f"({', '.join('data.' + p for p in problems)}); build it with the config's data section")


def build_models(cfg: TrainConfig) -> tuple[torch.nn.Module, PoseNet]:
    """Depth and pose networks of a config: encoders from ``pretrained`` / ``pretrained_path`` (ImageNet) or random,
    a Monodepth2 model (``init_from``), then the optional scale-aware head biases (``init_depth_m``,
    ``init_forward_m``; :mod:`r4dyn.models.init`)."""
    weights = cfg.model.pretrained_path
    if cfg.model.pretrained == "imagenet":
        weights = str(imagenet_weights_path())
    depth = DepthNet(weights, radar_input=cfg.data.radar_input)
    pose = PoseNet(weights)
    if cfg.model.init_from is not None:
        load_monodepth2(depth, pose, cfg.model.init_from.split(":", 1)[1])
    if cfg.model.init_depth_m is not None:
        init_depth_bias(depth.decoder, cfg.model.init_depth_m, cfg.model.min_depth, cfg.model.max_depth)
    if cfg.model.init_forward_m is not None:
        init_forward_translation(pose.decoder, cfg.model.init_forward_m)
    return depth, pose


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
    if cfg.run.amp and device.type == "cuda":
        return torch.autocast("cuda", dtype=torch.bfloat16 if cfg.run.amp_dtype == "bf16" else torch.float16)
    return nullcontext()


def check_fork(parent: TrainConfig, child: TrainConfig, step: int, steps_per_epoch_: int) -> None:
    """ValueError unless ``child`` continues ``parent`` exactly: only :data:`FORK_FIELDS` differ and the fork step
    lies before the child's radar supervision starts (so up to there both runs are the same computation). The radar
    input channel may change only where neither run has a radar input."""
    a, b = parent.flat(), child.flat()
    free = FORK_FIELDS | ({"data.radar_input_channel"} if not (parent.data.radar_input or child.data.radar_input)
                          else set())
    differ = sorted(k for k in a if a[k] != b[k] and k not in free)
    if differ:
        raise ValueError(f"cannot fork: the configs differ in {', '.join(differ)}")
    if child.data.radar_supervision and step > child.schedule.radar_start_epoch * steps_per_epoch_:
        raise ValueError(f"cannot fork at step {step}: radar supervision starts at step "
                         f"{child.schedule.radar_start_epoch * steps_per_epoch_}")
    trained = -(-step // steps_per_epoch_)  # epochs the parent trained in, the current partial one included
    if any(lr_factor(parent, e) != lr_factor(child, e) for e in range(trained)):
        raise ValueError(f"cannot fork at step {step}: the learning-rate schedules differ before it")


def _optimiser(cfg: TrainConfig, params) -> tuple[torch.optim.Optimizer, torch.optim.lr_scheduler.LambdaLR]:
    """Adam and the per-epoch learning-rate schedule :func:`lr_factor` (a LambdaLR for every config, so a fork that
    switches radar supervision on changes only the factor function)."""
    opt = torch.optim.Adam(params, lr=cfg.optim.lr, betas=cfg.optim.betas)
    return opt, torch.optim.lr_scheduler.LambdaLR(opt, lambda e: lr_factor(cfg, e))


def _restore(ckpt: dict[str, Any], cfg: TrainConfig, depth_net, pose_net, opt, sched, scaler, spe: int) -> int:
    """Load a checkpoint's state into the run's objects; returns its step. The learning rate of the current epoch
    is set from ``cfg`` (a no-op on a plain resume; a fork gets its own schedule from the fork step on)."""
    try:  # a checkpoint of another network is one line, not torch's many
        load_state(depth_net, ckpt["depth_net"], "the checkpoint's depth network")
        load_state(pose_net, ckpt["pose_net"], "the checkpoint's pose network")
    except ValueError as exc:
        raise UserError(str(exc)) from None
    opt.load_state_dict(ckpt["optimizer"])
    sched.load_state_dict({"lr_lambdas": [None], **ckpt["scheduler"]})  # older runs stored a StepLR state
    if "scaler" in ckpt and scaler.is_enabled():
        scaler.load_state_dict(ckpt["scaler"])
    restore_rng_state(ckpt["rng"])
    step = int(ckpt["step"])
    for group in opt.param_groups:
        group["lr"] = cfg.optim.lr * lr_factor(cfg, step // spe)
    return step


@dataclass
class _Run:
    """What one call of :func:`train` works with (built by :func:`_start`)."""

    cfg: TrainConfig
    dev: torch.device
    world: int
    rank: int
    spe: int
    total: int
    step: int
    depth_net: torch.nn.Module
    pose_net: torch.nn.Module
    model: R4DynModel
    opt: torch.optim.Optimizer
    sched: Any
    scaler: Any
    log: RunLog | None
    out: Path
    resumed: bool = False
    losses: list[float] = field(default_factory=list)
    times: list[float] = field(default_factory=list)
    vals: list[dict[str, Any]] = field(default_factory=list)
    record: dict[str, Any] = field(default_factory=dict)
    last_path: Path | None = None
    last_save_s: float = field(default_factory=time.monotonic)  # when the last checkpoint was written (or the start)

    def state(self) -> dict[str, Any]:
        st = {"step": self.step, "epoch": self.step // self.spe, "steps_per_epoch": self.spe,
              "depth_net": self.depth_net.state_dict(), "pose_net": self.pose_net.state_dict(),
              "optimizer": self.opt.state_dict(), "scheduler": self.sched.state_dict(),
              "rng": capture_rng_state(), "config": self.cfg.to_dict()}
        if self.scaler.is_enabled():
            st["scaler"] = self.scaler.state_dict()
        return st


def _existing_run(cfg: TrainConfig | None, out_dir: str | Path, resume, fork_from
                  ) -> tuple[str | Path | None, dict[str, Any] | None]:
    """(``resume``, its loaded checkpoint or None) for a call into ``out_dir``: a folder that already holds a run's
    ``last.ckpt`` continues it when the stored config equals ``cfg`` (a rerun), else a UserError, so a run is never
    overwritten by mistake."""
    last = Path(out_dir) / CHECKPOINT_DIR / LAST
    if resume is not None or not last.exists():
        return resume, None
    old = load_checkpoint(last)
    stored = old["config"]
    try:  # with the defaults of fields added since it was written
        stored = TrainConfig.from_dict(stored).to_dict()
    except (ValueError, TypeError):
        pass
    what = f"{out_dir} holds a training run"
    where = f"(preset {stored.get('preset')}, step {old.get('step')})"
    if fork_from is not None:
        raise UserError(f"{what} {where}: a fork needs a new --out (or pass --resume {out_dir} to continue it)")
    if cfg is not None and cfg.to_dict() != stored:
        flat_stored = flatten(stored)
        differ = sorted(k for k, v in cfg.flat().items() if flat_stored.get(k) != v and k != "notes")
        why = f"; differs in {', '.join(differ[:6])}" if differ else ""
        raise UserError(f"{what} of another config {where[:-1]}{why}): pass --resume {out_dir} to continue it or "
                        f"choose another --out")
    if _world()[1] == 0:
        print(f"r4dyn: {out_dir} holds this run at step {old.get('step')}: continuing it", file=sys.stderr)
    return last, old


def _start(cfg, dataset, out_dir, max_steps, resume, fork_from, device, progress) -> _Run:
    """Config, device, networks, optimiser and schedule, restored from a checkpoint or a fork, and the run log."""
    if resume is not None and fork_from is not None:
        raise ValueError("resume and fork_from exclude each other")
    resume, ckpt = _existing_run(cfg, out_dir, resume, fork_from)
    source = resume if resume is not None else fork_from
    if ckpt is None and source is not None:
        ckpt = load_checkpoint(source)
    if ckpt is not None:
        require_training_state(ckpt, source, "resume" if resume is not None else "fork")
    if cfg is None:
        if ckpt is None or fork_from is not None:
            raise ValueError("train() needs a config (or a checkpoint to resume from)")
        cfg = TrainConfig.from_dict(ckpt["config"])
    check_dataset(dataset, cfg)
    world, rank, local_rank = _world()
    if world > 1 and not torch.distributed.is_initialized():
        torch.distributed.init_process_group("nccl" if torch.cuda.is_available() and device != "cpu" else "gloo")
    dev = _pick_device(device, world, local_rank)
    if cfg.run.amp and dev.type != "cuda" and rank == 0:
        print(f"r4dyn: warning: amp needs CUDA, training in float32 on {dev}", file=sys.stderr)
    spe = len(rank_batches(len(dataset), cfg.optim.batch_size, cfg.seed, 0, world, rank))
    total = cfg.schedule.epochs * spe if max_steps is None else min(int(max_steps), cfg.schedule.epochs * spe)
    if fork_from is not None:
        check_fork(TrainConfig.from_dict(ckpt["config"]), cfg, int(ckpt["step"]), spe)
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed % 2**32)  # noqa: NPY002 (seed the legacy global RNG too)
    random.seed(cfg.seed)
    depth_net, pose_net = build_models(cfg)
    depth_net.to(dev)
    pose_net.to(dev)
    opt, sched = _optimiser(cfg, list(depth_net.parameters()) + list(pose_net.parameters()))
    scaler = torch.amp.GradScaler("cuda", enabled=cfg.run.amp and dev.type == "cuda" and cfg.run.amp_dtype == "fp16")
    step = 0 if ckpt is None else _restore(ckpt, cfg, depth_net, pose_net, opt, sched, scaler, spe)
    model = R4DynModel(cfg, *_wrap_ddp(cfg, depth_net, pose_net, dev, world))
    carry = None if fork_from is None else (Path(fork_from).parent.parent if Path(fork_from).is_file()
                                            else Path(fork_from))
    log = RunLog(Path(out_dir), cfg, step, total, carry, progress, resume is not None) if rank == 0 else None
    return _Run(cfg, dev, world, rank, spe, total, step, depth_net, pose_net, model, opt, sched, scaler, log,
                Path(out_dir), resumed=resume is not None)


def _optimise(run: _Run, batch: dict[str, Any], use_radar: bool) -> Any:
    """Forward, backward and optimiser step of one batch; returns the :class:`StepOutput`."""
    want = run.log is not None and run.log.wants_images(run.step)
    with _autocast(run.cfg, run.dev):
        out = run.model(_to_device(batch, run.dev), use_radar=use_radar,
                        generator=_generator(_MASK_SALT, run.cfg.seed, run.step), want_maps=want)
    if want and out.maps is not None:
        out.maps["image"] = batch[S.IMAGE_AUG][:1].detach()  # the network's input, logged beside its depth
    run.opt.zero_grad(set_to_none=True)
    run.scaler.scale(out.loss).backward()
    run.scaler.step(run.opt)
    run.scaler.update()
    run.step += 1
    if run.step % run.spe == 0:
        run.sched.step()
    if run.dev.type == "cuda":
        torch.cuda.synchronize(run.dev)
    return out


def _after_step(run: _Run, out, epoch: int, lr: float, batch_size: int, dt: float, use_radar: bool,
                validator) -> bool:
    """Log, validate and checkpoint after a step; True when a validation ran (its time is not step time)."""
    run.times.append(dt)
    run.record = step_record(run.step, epoch, lr, out.components, batch_size * run.world / dt)
    run.record["radar_weight"] = out.radar_weight
    run.losses.append(run.record["loss"])
    validated = False
    if run.log is not None:
        run.log.step(run.record, out.maps, use_radar)
        if validator is not None and run.cfg.run.val_every > 0 and (run.step % run.cfg.run.val_every == 0
                                                                or run.step == run.total):
            run.vals.append({"step": run.step, "epoch": epoch, **validator(run.depth_net, run.pose_net)})
            run.log.val(run.vals[-1])
            validated = True
    minutes = run.cfg.run.checkpoint_minutes
    due = minutes > 0 and time.monotonic() - run.last_save_s >= 60.0 * minutes
    if run.rank == 0 and (run.step % run.cfg.run.checkpoint_every == 0 or run.step == run.total or due):
        run.last_path = save_checkpoint(run.out, run.state(), run.cfg.run.keep_last)
        run.last_save_s = time.monotonic()
    return validated


class _StopRequest:
    """SIGINT / SIGTERM during training: the first one asks the loop to stop at the next step boundary (a
    checkpoint there, then :class:`simradar.errors.Stopped`); a second one interrupts at once."""

    def __init__(self) -> None:
        self.signum: int | None = None

    def _handler(self, signum, frame) -> None:
        if self.signum is not None:  # asked twice: stop now, without waiting for the step
            raise Terminated if signum == signal.SIGTERM else KeyboardInterrupt
        self.signum = signum

    @contextmanager
    def installed(self):
        if threading.current_thread() is not threading.main_thread():  # handlers live in the main thread only
            yield self
            return
        previous = {sig: signal.signal(sig, self._handler) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield self
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)

    def agreed(self, run: _Run) -> bool:
        """Whether to stop now; under torchrun every rank stops at the same step (the flag is reduced)."""
        flag = self.signum is not None
        if run.world > 1:
            t = torch.tensor([1.0 if flag else 0.0], device=run.dev)
            torch.distributed.all_reduce(t, op=torch.distributed.ReduceOp.MAX)
            flag = bool(t.item() > 0)
            if flag and self.signum is None:
                self.signum = signal.SIGTERM  # another rank was signalled
        return flag


def _ignore_stop_signals(_worker_id: int) -> None:
    """DataLoader workers leave SIGINT / SIGTERM to the main process, which stops at a step boundary (a Ctrl-C or a
    scheduler's SIGTERM reaches the whole process group)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


def train(cfg: TrainConfig | None, dataset: Dataset, out_dir: str | Path, max_steps: int | None = None,
          resume: str | Path | None = None, progress: bool = True, device: str | torch.device | None = None,
          validator: Any = None, fork_from: str | Path | None = None,
          stop_after_s: float | None = None) -> dict[str, Any]:
    """Train (or resume, or fork) and return a summary.

    Args:
        cfg: the configuration; None with ``resume`` uses the checkpoint's stored config.
        dataset: a map-style dataset of :mod:`r4dyn.data.sample` items with a ``spec`` covering ``cfg``
            (:func:`check_dataset`) and ``set_epoch``.
        out_dir: run directory (created). One that already holds a run's ``last.ckpt`` is continued when its stored
            config equals ``cfg`` (a rerun resumes) and refused otherwise (UserError), as is a fork into it.
        max_steps: stop after this global step (default: ``cfg.schedule.epochs`` full epochs).
        resume: a checkpoint file (or run directory) of this run to continue from.
        progress: show a tqdm bar (rank 0; losses and samples per second).
        device: ``"cpu"``, ``"cuda"``, ...; None = CUDA when available (``cuda:LOCAL_RANK`` under torchrun).
        validator: ``validator(depth_net, pose_net) -> {key: value}`` (:class:`r4dyn.train.validate.Validator`),
            run every ``cfg.run.val_every`` steps and at the last step when ``cfg.run.val_every > 0``; rank 0 only.
        fork_from: a checkpoint of *another* run whose config differs from ``cfg`` only in :data:`FORK_FIELDS`
            (e.g. baseline -> r4dyn-l at the radar start): training continues from it into ``out_dir`` with
            ``cfg``, and the parent's logs up to the fork step are copied, so the run reads as one from step 0.
        stop_after_s: stop at the first step that ends this many wall-clock seconds after the call began, with a
            checkpoint there (a sitting's end: resuming from it is the same computation as not stopping). Single
            process only (under torchrun the ranks would not agree on the step).

    Returns:
        dict with ``step``, ``epoch``, ``loss`` (last step), ``components`` (last step), ``losses`` (per step of
        this call), ``val`` (the validation records of this call), ``checkpoint`` (last written path; None on
        ranks > 0), ``steps_per_epoch``, ``total_steps``, ``seconds_per_step`` (mean wall time per step of this
        call, excluding the first), ``device``, ``world_size``, ``depth_net`` and ``pose_net`` (unwrapped modules),
        ``stopped`` (True when ``stop_after_s`` ended the call before ``total_steps``).
    """
    if stop_after_s is not None and _world()[0] > 1:
        raise ValueError("stop_after_s is for a single process: under torchrun the ranks would stop at different steps")
    # one run at a time in a folder (rank 0 writes; a second process gets one line, not a clash of temp files)
    with folder_lock(out_dir, "a training run") if _world()[1] == 0 else nullcontext():
        return _train(cfg, dataset, out_dir, max_steps, resume, progress, device, validator, fork_from, stop_after_s)


def _train(cfg, dataset, out_dir, max_steps, resume, progress, device, validator, fork_from, stop_after_s
           ) -> dict[str, Any]:
    """:func:`train`'s body, under the folder's lock."""
    deadline = None if stop_after_s is None else time.monotonic() + float(stop_after_s)
    stopped = False
    run = _start(cfg, dataset, out_dir, max_steps, resume, fork_from, device, progress)
    run.depth_net.train()
    run.pose_net.train()
    request = _StopRequest()
    try:
        with request.installed():
            stopped = _epochs(run, dataset, validator, deadline, request)
    finally:
        if run.log is not None:
            run.log.close()
    saved_here = run.last_path is not None and run.last_path == checkpoint_path(run.out, run.step)
    if run.rank == 0 and ((run.last_path is None and not run.resumed) or (stopped and not saved_here)):
        run.last_path = save_checkpoint(run.out, run.state(), run.cfg.run.keep_last)
    if request.signum is not None:
        name = signal.Signals(request.signum).name
        raise Stopped(f"stopped by {name} at step {run.step} of {run.total}"
                      + (f": checkpoint {run.last_path} saved" if run.rank == 0 else "")
                      + "; rerun the same command to resume", 143 if request.signum == signal.SIGTERM else 130)
    timed = run.times[1:] if len(run.times) > 1 else run.times
    components = {k: v for k, v in run.record.items() if k not in ("step", "epoch", "lr", "samples_per_s")}
    return {"step": run.step, "epoch": run.step // run.spe, "loss": run.losses[-1] if run.losses else None,
            "components": components, "losses": run.losses, "val": run.vals,
            "checkpoint": str(run.last_path) if run.last_path is not None else None, "steps_per_epoch": run.spe,
            "total_steps": run.total, "seconds_per_step": float(np.mean(timed)) if timed else None,
            "device": str(run.dev), "world_size": run.world, "depth_net": run.depth_net, "pose_net": run.pose_net,
            "stopped": stopped}


def _epochs(run: _Run, dataset, validator, deadline: float | None, request: _StopRequest) -> bool:
    """The steps from ``run.step`` to ``run.total``; True when a deadline or a stop signal ended them early (at a
    step boundary)."""
    stopped = False
    while run.step < run.total and not stopped:
        epoch, first = divmod(run.step, run.spe)
        dataset.set_epoch(epoch)
        use_radar = radar_active(run.cfg, epoch)
        if use_radar and run.cfg.optim.radar_reset and epoch == run.cfg.schedule.radar_start_epoch and first == 0:
            run.opt.state.clear()  # a fresh Adam for the radar phase: no moments of the photometric-only phase
        batches = rank_batches(len(dataset), run.cfg.optim.batch_size, run.cfg.seed, epoch, run.world, run.rank)
        # the loader's own generator: each new iterator draws its base seed from it, not from the global
        # torch RNG (a resumed run makes one more iterator, which moved the checkpoint's RNG state)
        loader = DataLoader(dataset, batch_sampler=batches[first: first + (run.total - run.step)],
                            num_workers=run.cfg.run.num_workers, collate_fn=default_collate,
                            pin_memory=run.dev.type == "cuda", worker_init_fn=_ignore_stop_signals,
                            generator=_generator(_LOADER_SALT, run.cfg.seed, epoch))
        t0 = time.perf_counter()
        for batch in loader:
            lr = run.opt.param_groups[0]["lr"]
            out = _optimise(run, batch, use_radar)
            dt, t0 = time.perf_counter() - t0, time.perf_counter()
            if _after_step(run, out, epoch, lr, batch[S.IMAGE].shape[0], dt, use_radar, validator):
                t0 = time.perf_counter()
            if deadline is not None and run.step < run.total and time.monotonic() >= deadline:
                stopped = True
                break
            if run.step < run.total and request.agreed(run):
                stopped = True
                break
    return stopped


def _wrap_ddp(cfg: TrainConfig, depth_net, pose_net, dev: torch.device, world: int):
    """The modules the step runs: DistributedDataParallel wrappers under torchrun, else the nets themselves."""
    if world <= 1:
        return depth_net, pose_net
    from torch.nn.parallel import DistributedDataParallel as DDP

    ids = [dev.index] if dev.type == "cuda" else None
    pose = pose_net if cfg.data.lidar_supervision else DDP(pose_net, device_ids=ids)  # no pose gradient under LiDAR
    return DDP(depth_net, device_ids=ids), pose
