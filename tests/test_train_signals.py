"""Training on a cluster: SIGTERM (what SLURM and Kubernetes send before a kill) and Ctrl-C stop at the next step
boundary with a checkpoint there and one line saying so (exit 143 / 130); the same command then resumes and
finishes. A time-based checkpoint (``run.checkpoint_minutes``) is written besides the step one."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from r4dyn.train import load_checkpoint, train
from r4dyn.train.config import TrainConfig


def _cmd(synth_root: Path, out: Path, steps: int) -> list[str]:
    return [sys.executable, "-m", "r4dyn.cli", "train", "--preset", "baseline", "--data", f"nuscenes:{synth_root}",
            "--split", "all", "--max-steps", str(steps), "--batch-size", "1", "--quiet", "--set", "size_wh=[64,64]",
            "--set", "run.log_every=1", "--set", "run.tensorboard=false", "--out", str(out)]


def _steps_logged(out: Path) -> int:
    log = out / "train_log.jsonl"
    return len(log.read_text().splitlines()) if log.is_file() else 0


@pytest.mark.parametrize(("sig", "code", "name"), [(signal.SIGTERM, 143, "SIGTERM"), (signal.SIGINT, 130, "SIGINT")])
def test_a_stop_signal_saves_a_checkpoint_at_the_step_boundary_and_the_rerun_finishes(synth_root, tmp_path, sig,
                                                                                       code, name):
    out = tmp_path / "run"
    proc = subprocess.Popen(_cmd(synth_root, out, 400), stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while _steps_logged(out) < 2 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.send_signal(sig)
    err = proc.stderr.read()
    assert proc.wait(timeout=120) == code, err
    lines = [ln for ln in err.strip().splitlines() if ln.startswith("r4dyn:")]
    assert "Traceback" not in err and lines[-1].startswith(f"r4dyn: stopped by {name} at step "), err
    step = int(lines[-1].split(" at step ")[1].split()[0])
    assert 2 <= step < 400 and f"checkpoint {out / 'checkpoints' / f'step_{step:07d}.ckpt'} saved" in lines[-1]
    assert load_checkpoint(out)["step"] == step  # last.ckpt is the stop's checkpoint (checkpoint_every is 1000)
    assert json.loads((out / "train_log.jsonl").read_text().splitlines()[-1])["step"] == step
    rerun = subprocess.run(_cmd(synth_root, out, step + 2), capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    assert load_checkpoint(out)["step"] == step + 2


def test_time_based_checkpoints_besides_the_step_ones(synth_root, tmp_path):
    from r4dyn.data import NuScenesDepth

    cfg = TrainConfig().replace({"data.size_wh": (64, 64), "optim.batch_size": 1, "run.tensorboard": False,
                                 "run.checkpoint_every": 1000, "run.keep_last": 0,
                                 "run.checkpoint_minutes": 1e-9})  # due after every step
    ds = NuScenesDepth(synth_root, "v1.0-synth", split="all", spec=cfg.data)
    train(cfg, ds, tmp_path / "t", max_steps=3, progress=False)
    assert sorted(p.name for p in (tmp_path / "t" / "checkpoints").glob("step_*.ckpt")) == \
        [f"step_{i:07d}.ckpt" for i in (1, 2, 3)]
    off = cfg.replace({"run.checkpoint_minutes": 0})
    train(off, ds, tmp_path / "o", max_steps=3, progress=False)
    assert [p.name for p in (tmp_path / "o" / "checkpoints").glob("step_*.ckpt")] == ["step_0000003.ckpt"]
    with pytest.raises(ValueError, match="checkpoint_minutes"):
        cfg.replace({"run.checkpoint_minutes": -1})
