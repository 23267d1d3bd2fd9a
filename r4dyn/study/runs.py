"""Training runs of a study: names, resuming a run where it stopped, training a run up to the step where another
forks from it, and reading its logs."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from r4dyn.train import train
from r4dyn.train.checkpoint import checkpoint_path


def run_name(model: str, seed: int) -> str:
    return f"{model}-s{seed}"


def fork_checkpoint(work: Path, seed: int, step: int) -> Path:
    """baseline's checkpoint at ``step`` (the radar start), where r4dyn-l of the same seed forks."""

    return checkpoint_path(work / "runs" / run_name("baseline", seed), step)


def train_resuming(cfg, items, out: Path, device: str, validator, fork_from: Path | None = None,
                   max_steps: int | None = None, stop_after_s: float | None = None) -> dict:
    """Train ``cfg`` on ``items`` into ``out``: continue ``out``'s last checkpoint when it has one (also a fork that
    already started: it is its own run from its first step on), else start fresh, or from ``fork_from``'s weights
    and step. ``max_steps`` stops there (it is then the summary's ``total``); ``stop_after_s`` ends the call earlier
    with a checkpoint (a sitting's end, :func:`r4dyn.train.train`). Returns the summary the stamps hold
    (``steps_this_call``: the steps this call trained; ``stopped``: the sitting ended it before ``total``)."""

    last = out / "checkpoints" / "last.ckpt"
    kw: dict[str, Any] = {"resume": last} if last.is_file() else ({"fork_from": fork_from} if fork_from else {})
    res = train(cfg, items, out, max_steps=max_steps, progress=False, device=device, validator=validator,
                stop_after_s=stop_after_s, **kw)
    return {"step": res["step"], "total": res["total_steps"], "steps_per_epoch": res["steps_per_epoch"],
            "seconds_per_step": res["seconds_per_step"], "steps_this_call": len(res["losses"]),
            "stopped": res["stopped"]}


def train_until(cfg, items, out: Path, device: str, validator, step: int,
                before: Callable[[], None] | None = None) -> Path:
    """``out``'s checkpoint at ``step`` (where a fork starts), training ``out`` up to it first when it is missing
    (:func:`train_resuming` with ``max_steps=step``: an interrupted run continues; ``before()`` is called first,
    for a progress line)."""

    ckpt = checkpoint_path(out, step)
    if not ckpt.is_file():
        if before is not None:
            before()
        train_resuming(cfg, items, out, device, validator, max_steps=step)
    return ckpt


def read_jsonl(path: Path) -> list[dict]:
    """The records of a run's JSON-lines log (``train_log.jsonl``, ``val_log.jsonl``); none when it is not there."""
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()] if path.is_file() else []


def val_log(work: Path, name: str) -> list[dict]:
    return read_jsonl(work / "runs" / name / "val_log.jsonl")
