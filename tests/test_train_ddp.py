"""Multi-process training under torchrun with two CPU ranks (gloo): one checkpoint written by rank 0, one set of
messages, the stop flag reduced every step (the ranks stay in step), and a resume under torchrun that continues
the run. The sampler's split of an epoch over ranks is tested in test_r4dyn_ablation (rank_batches)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import torch

from r4dyn.train import load_checkpoint


def _torchrun(synth_root, out, steps):
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "r4dyn.cli", "train", "--preset", "baseline", "--data", f"nuscenes:{synth_root}", "--split", "all",
           "--max-steps", str(steps), "--batch-size", "1", "--quiet", "--device", "cpu", "--set", "size_wh=[64,64]",
           "--set", "run.tensorboard=false", "--set", "run.log_every=1", "--out", str(out)]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run(cmd, capture_output=True, text=True, timeout=240, env=env)


def test_two_cpu_ranks_train_write_once_speak_once_and_resume(synth_root, tmp_path):
    out = tmp_path / "ddp"
    run = _torchrun(synth_root, out, 3)
    assert run.returncode == 0, run.stderr[-3000:]
    said = (run.stdout + run.stderr).splitlines()
    assert [ln for ln in said if ln.startswith("r4dyn: step ")] == \
        [f"r4dyn: step 3 loss {ln.split(' loss ')[1]}" for ln in said if ln.startswith("r4dyn: step 3 loss")]
    assert sum(ln.startswith("r4dyn: step 3 loss") for ln in said) == 1  # rank 0 only, loss rounded
    assert not any("already trained" in ln for ln in said)
    assert sum("items from 1 scenes" in ln for ln in said) == 1
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["last.ckpt", "step_0000003.ckpt"]
    ckpt = load_checkpoint(out)
    assert ckpt["step"] == 3 and all(torch.isfinite(v).all() for v in ckpt["depth_net"].values()
                                     if v.is_floating_point())
    again = _torchrun(synth_root, out, 5)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "holds this run at step 3: continuing it" in again.stderr
    assert load_checkpoint(out)["step"] == 5
    steps = [json.loads(ln)["step"] for ln in (out / "train_log.jsonl").read_text().splitlines()]
    assert steps == [1, 2, 3, 4, 5]  # one log, written by rank 0, continued
