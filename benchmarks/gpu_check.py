"""CUDA correctness checks for the GPU validation (``benchmarks/gpu_check.sh`` runs this, then the speed benchmarks).

    python benchmarks/gpu_check.py [--dry-run] [--out DIR]

1. Step-1 loss of r4dyn-li on the device in fp32, bf16 autocast and fp16 autocast against the CPU fp32 loss on the
   same batch and weights (tolerances: 1e-3 relative for fp32, 2e-2 for bf16 and fp16), then two optimiser steps
   with fp16's gradient scaler (the weights stay finite).
2. ``--resume`` on the device continues exactly: ``r4dyn.train.train`` for 4 steps in one go against 2 steps,
   then a resume to 4; the logged losses of steps 3-4 and the final weights are compared.
3. A checkpoint written on the device loads on the CPU (``r4dyn.predict.load_depth_model``) and predicts what
   the device predicts (1e-3 relative).
4. Two steps of the training loop's own AMP path (``amp: true``; bf16, and fp16 with the loop's GradScaler) give
   finite losses.

Everything runs on random tensors (no dataset, no nuScenes devkit needed on the GPU machine). ``--dry-run`` runs
the same steps on the CPU at 64x64 (the "device" is the CPU too), so the script is tested before GPU time is
spent. Prints one JSON line per check and writes ``DIR/gpu_check.json``; exit code 1 when a check fails.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_train import make_batch  # noqa: E402

from r4dyn.data import sample as S  # noqa: E402
from r4dyn.train import load_preset, train, train_step  # noqa: E402
from r4dyn.train.loop import build_models  # noqa: E402

TOL = {"fp32": 1e-3, "bf16": 2e-2, "fp16": 2e-2}
DTYPES = {"fp32": None, "bf16": torch.bfloat16, "fp16": torch.float16}


class RandomItems(torch.utils.data.Dataset):
    """``n`` fixed random training items with every key r4dyn-li needs, and the spec ``train`` checks."""

    def __init__(self, cfg, n: int) -> None:
        w, h = cfg.data.size_wh
        batch = make_batch(n, w, h, torch.device("cpu"), channels_last=False)
        self.items = [{k: v[i].clone() for k, v in batch.items()} for i in range(n)]
        self.spec = cfg.data

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int) -> dict:
        return dict(self.items[i])

    def set_epoch(self, epoch: int) -> None:  # the items do not depend on the epoch
        pass


def step_loss(cfg, depth, pose, batch, dtype) -> torch.Tensor:
    device = next(depth.parameters()).device
    ctx = torch.autocast(device.type, dtype=dtype) if dtype is not None else torch.autocast(device.type,
                                                                                           enabled=False)
    with ctx:
        loss, _ = train_step(cfg, depth, pose, batch, use_radar=True)
    return loss.float()


def check_precisions(cfg, device: torch.device) -> list[dict]:
    w, h = cfg.data.size_wh
    torch.manual_seed(0)
    depth_cpu, pose_cpu = build_models(cfg)
    batch_cpu = make_batch(2, w, h, torch.device("cpu"), channels_last=False)
    ref = float(step_loss(cfg, depth_cpu, pose_cpu, batch_cpu, None).detach())
    out = []
    for name, dtype in DTYPES.items():
        if device.type == "cpu" and name == "fp16":
            continue  # CPU autocast has no fp16 matmuls worth checking; the GPU run covers it
        depth, pose = build_models(cfg)
        depth.load_state_dict(depth_cpu.state_dict())
        pose.load_state_dict(pose_cpu.state_dict())
        depth, pose = depth.to(device), pose.to(device)
        batch = {k: v.to(device) for k, v in batch_cpu.items()}
        loss = float(step_loss(cfg, depth, pose, batch, dtype).detach())
        rel = abs(loss - ref) / abs(ref)
        rec = {"check": f"step-1 loss {name}", "device": str(device), "loss": loss, "cpu_fp32_loss": ref,
               "relative_difference": rel, "tolerance": TOL[name], "pass": rel <= TOL[name]}
        if name == "fp16" and device.type == "cuda":
            params = list(depth.parameters()) + list(pose.parameters())
            opt = torch.optim.Adam(params, lr=cfg.optim.lr)
            scaler = torch.amp.GradScaler("cuda")
            for _ in range(2):
                opt.zero_grad(set_to_none=True)
                scaler.scale(step_loss(cfg, depth, pose, batch, dtype)).backward()
                scaler.step(opt)
                scaler.update()
            finite = all(bool(torch.isfinite(p).all()) for p in params)
            rec.update(grad_scaler_steps=2, weights_finite=finite, pass_=rec["pass"] and finite)
            rec["pass"] = rec.pop("pass_")
        out.append(rec)
    return out


def check_resume(cfg, device: torch.device, work: Path) -> dict:
    data = RandomItems(cfg, 8)
    straight, split = work / "straight", work / "split"
    train(cfg, data, straight, max_steps=4, progress=False, device=device)
    train(cfg, data, split, max_steps=2, progress=False, device=device)
    train(cfg, data, split, max_steps=4, resume=split, progress=False, device=device)

    def losses(run: Path) -> dict[int, float]:
        recs = [json.loads(x) for x in (run / "train_log.jsonl").read_text().splitlines() if x.strip()]
        return {r["step"]: r["loss"] for r in recs}

    a, b = losses(straight), losses(split)
    wa = torch.load(straight / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)["depth_net"]
    wb = torch.load(split / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)["depth_net"]
    max_w = max(float((wa[k].float() - wb[k].float()).abs().max()) for k in wa)
    same_losses = all(a.get(s) == b.get(s) for s in (3, 4))
    return {"check": "resume continues exactly", "device": str(device), "losses_straight": [a.get(3), a.get(4)],
            "losses_resumed": [b.get(3), b.get(4)], "max_weight_difference": max_w,
            "pass": same_losses and max_w == 0.0}


def check_loop_amp(cfg, device: torch.device, work: Path) -> dict:
    """Two steps of the training loop's own AMP path (``amp: true``, bf16 and fp16 with its GradScaler)."""
    data = RandomItems(cfg, 4)
    losses = {}
    for dt in ("bf16", "fp16"):
        run = work / f"amp_{dt}"
        train(cfg.replace(amp=True, amp_dtype=dt), data, run, max_steps=2, progress=False, device=device)
        recs = [json.loads(x) for x in (run / "train_log.jsonl").read_text().splitlines() if x.strip()]
        losses[dt] = [r["loss"] for r in recs]
    finite = all(v == v and abs(v) < float("inf") for ls in losses.values() for v in ls)
    return {"check": "training loop amp bf16 / fp16, 2 steps", "device": str(device), "losses": losses,
            "pass": finite and all(len(v) == 2 for v in losses.values())}


def check_cpu_load(cfg, device: torch.device, work: Path) -> dict:
    import copy

    from r4dyn.models import disp_to_depth
    from r4dyn.predict import load_depth_model

    net_cpu, _ = load_depth_model(work / "straight")  # written by the device run of check_resume
    net_dev = copy.deepcopy(net_cpu).to(device).eval()
    w, h = cfg.data.size_wh
    b = make_batch(1, w, h, torch.device("cpu"), channels_last=False)
    with torch.no_grad():
        d_cpu = disp_to_depth(net_cpu(b[S.IMAGE], b[S.RADAR_IMAGE])[("disp", 0)], cfg.model.min_depth,
                              cfg.model.max_depth)[1]
        d_dev = disp_to_depth(net_dev(b[S.IMAGE].to(device), b[S.RADAR_IMAGE].to(device))[("disp", 0)],
                              cfg.model.min_depth, cfg.model.max_depth)[1].cpu()
    rel = float(((d_cpu - d_dev).abs() / d_cpu).max())
    return {"check": "checkpoint written on the device loads on the CPU", "device": str(device),
            "max_relative_depth_difference": rel, "pass": rel <= 1e-3}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dry-run", action="store_true", help="CPU only, 64x64: test the script itself")
    ap.add_argument("--out", type=Path, default=Path("."), help="folder for gpu_check.json (default .)")
    args = ap.parse_args(argv)
    if args.dry_run:
        device, size = torch.device("cpu"), (64, 64)
    else:
        if not torch.cuda.is_available():
            print("gpu_check: error: CUDA is not available (use --dry-run on a CPU machine)", file=sys.stderr)
            return 2
        device, size = torch.device("cuda"), (576, 320)
    cfg = load_preset("r4dyn-li").replace(size_wh=size, radar_start_epoch=0, batch_size=2, log_every=1,
                                          checkpoint_every=2, val_every=0, tensorboard=False, num_workers=0)
    head = {"torch": torch.__version__, "cuda": torch.version.cuda, "device": str(device),
            "name": torch.cuda.get_device_name(device) if device.type == "cuda" else "CPU", "size_wh": list(size)}
    print(json.dumps(head), flush=True)
    results = []
    t0 = time.perf_counter()
    results += check_precisions(cfg, device)
    for r in results:
        print(json.dumps(r), flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        for fn in (check_resume, check_cpu_load, check_loop_amp):
            try:
                r = fn(cfg, device, Path(tmp))
            except Exception as exc:  # a check that crashes is a failed check, reported, and the others still run
                r = {"check": fn.__name__, "device": str(device), "error": f"{type(exc).__name__}: {exc}",
                     "pass": False}
            results.append(r)
            print(json.dumps(r), flush=True)
    doc = {**head, "seconds": time.perf_counter() - t0, "checks": results, "pass": all(r["pass"] for r in results)}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "gpu_check.json").write_text(json.dumps(doc, indent=1) + "\n")
    print(f"gpu_check: {'all checks pass' if doc['pass'] else 'FAILED'} ({doc['seconds']:.0f} s)", flush=True)
    return 0 if doc["pass"] else 1


if __name__ == "__main__":
    sys.exit(main())
