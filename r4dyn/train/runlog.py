"""Rank 0's outputs of a training run: config.yaml, the JSONL logs (train and validation), TensorBoard, progress.

``train_log.jsonl``: one JSON object per step (``step``, ``epoch``, ``lr``, the loss components, ``radar_weight``,
``samples_per_s``); ``val_log.jsonl``: one per validation (:mod:`r4dyn.train.validate`); a resumed run keeps the
lines up to its checkpoint (a torn last line is dropped), a fork carries its parent's. TensorBoard under
``tensorboard/``: scalars ``loss/<component>``, ``lr``, ``samples_per_s`` every ``cfg.run.log_every`` steps,
``val/<key>``, and images (the input, its colour-mapped inverse depth with the key in metres, automask, radar mask,
LiDAR depth) every ``cfg.run.image_every`` steps, at the first and at every validation step.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

from r4dyn.colormap import preview_image
from r4dyn.train.config import TrainConfig
from simradar.io.atomic import atomic_write_text
from simradar.progress import Progress

__all__ = ["LOG_NAME", "TENSORBOARD_DIR", "VAL_LOG_NAME", "RunLog", "read_log", "step_record"]

LOG_NAME = "train_log.jsonl"
VAL_LOG_NAME = "val_log.jsonl"
TENSORBOARD_DIR = "tensorboard"


def read_log(path: Path, upto_step: int) -> list[str]:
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


def _image_for_log(x: torch.Tensor, normalise: bool) -> torch.Tensor:
    """(1, H, W) float32 in [0, 1] of the first sample of a (B, 1, H, W) map (min-max scaled when asked)."""
    img = x[0].detach().float().cpu().reshape(1, *x.shape[-2:])
    if normalise:
        lo, hi = float(img.min()), float(img.max())
        img = (img - lo) / (hi - lo) if hi > lo else torch.zeros_like(img)
    return img.clamp(0.0, 1.0)


def depth_picture(depth_m: torch.Tensor) -> np.ndarray:
    """(H + key, W, 3) uint8 RGB of the first sample of a (B, 1, H, W) depth map: colour-mapped inverse depth with
    its key in metres (:func:`r4dyn.colormap.preview_image`, as ``r4dyn predict`` writes it)."""
    d = depth_m[0, 0].detach().float().cpu().clamp(min=1e-3).numpy().astype(np.float64)
    return np.ascontiguousarray(preview_image(d)[:, :, ::-1])


def _log_images(writer: Any, maps: dict[str, torch.Tensor], step: int) -> None:
    if "image" in maps:  # the network's input, beside its depth
        writer.add_image("input", maps["image"][0].detach().float().cpu().clamp(0.0, 1.0), step, dataformats="CHW")
    if "depth" in maps:
        writer.add_image("depth", depth_picture(maps["depth"]), step, dataformats="HWC")
    for key in ("automask", "radar_mask"):
        if key in maps:
            writer.add_image(key, _image_for_log(maps[key], False), step, dataformats="CHW")
    if "lidar_depth" in maps:
        writer.add_image("lidar_depth", _image_for_log(maps["lidar_depth"], True), step, dataformats="CHW")


def step_record(step: int, epoch: int, lr: float, components: dict[str, torch.Tensor], samples_per_s: float
                ) -> dict[str, Any]:
    """The log record of a step, the loss components (0-d tensors) turned into numbers in one transfer."""
    keys = list(components)
    values = torch.stack([components[k].float().reshape(()) for k in keys]).cpu().tolist() if keys else []
    return {"step": step, "epoch": epoch, "lr": lr, **dict(zip(keys, values, strict=True)),
            "samples_per_s": samples_per_s}


class RunLog:
    """Rank 0's outputs of a run: config.yaml, the JSONL logs (train and val), TensorBoard and the progress bar."""

    def __init__(self, out: Path, cfg: TrainConfig, step: int, total: int, carry: Path | None, progress: bool,
                 resumed: bool) -> None:

        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / "config.yaml", cfg.to_yaml())
        self.cfg = cfg
        self.files = {}
        for name in (LOG_NAME, VAL_LOG_NAME):
            src = (carry / name) if carry is not None else (out / name if resumed else None)
            old = read_log(src, step) if src is not None else []
            atomic_write_text(out / name, "".join(line + "\n" for line in old))
            self.files[name] = (out / name).open("a")
        self.writer = None
        if cfg.run.tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(str(out / TENSORBOARD_DIR), purge_step=step + 1 if resumed else None)

        # a bar on a terminal, a line every 30 s in a log
        self.bar = Progress(total, f"r4dyn train {cfg.preset}", "step", initial=step, enabled=progress)

    def wants_images(self, step: int) -> bool:
        """Images of the step that ends at ``step + 1``: every ``image_every`` steps, the first, and every
        validation step (the pictures beside its figures)."""
        val = self.cfg.run.val_every
        return self.writer is not None and ((step + 1) % self.cfg.run.image_every == 0 or step == 0
                                            or (val > 0 and (step + 1) % val == 0))

    def step(self, rec: dict[str, Any], maps: dict[str, torch.Tensor] | None, radar: bool) -> None:
        """Log one step's record (:func:`step_record`)."""
        step = rec["step"]
        self.files[LOG_NAME].write(json.dumps(rec) + "\n")
        self.files[LOG_NAME].flush()
        if self.writer is not None:
            if step % self.cfg.run.log_every == 0 or step == 1:
                for key, value in rec.items():
                    if key not in ("step", "epoch", "lr", "samples_per_s"):
                        self.writer.add_scalar(f"loss/{key}", value, step)
                self.writer.add_scalar("lr", rec["lr"], step)
                self.writer.add_scalar("samples_per_s", rec["samples_per_s"], step)
            if maps:
                _log_images(self.writer, maps, step)
        post = {"loss": f"{rec['loss']:.4f}", "photo": f"{rec['photometric']:.4f}"}
        if radar:
            post["radar"] = f"{rec['radar']:.3f}"
        if self.cfg.data.lidar_supervision:
            post["lidar"] = f"{rec['lidar']:.3f}"
        post["samples/s"] = f"{rec['samples_per_s']:.2f}"
        self.bar.update(1, **post)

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


