"""Training and inference speed of the R4Dyn networks at 576x320, against Monodepth2 in the same run.

Inference: latency of the depth network at batch 1 (DepthNet for monodepth2/baseline, RadarDepthNet
for r4dyn-li; the radar branch should cost under 15 % extra; the paper reports 27 ms for R4Dyn-LI
on a GTX 1080). Training: samples per second of one optimisation step (depth + pose networks,
total loss, backward, Adam) on random tensors at batch B. Runs on CUDA when available (AMP
bf16, channels-last), else on the CPU; the device is printed.

  python benchmarks/bench_r4dyn.py [--batch 2] [--repeat 5]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import torch

from r4dyn.losses import total_loss
from r4dyn.models import DepthNet, PoseNet, RadarDepthNet, transformation_from_parameters


def timed(fn, repeat: int, device: torch.device) -> float:
    out = []
    for _ in range(repeat):
        if device.type == "cuda":
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        fn()
        if device.type == "cuda":
            torch.cuda.synchronize()
        out.append(time.perf_counter() - t0)
    return statistics.median(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batch", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    name = torch.cuda.get_device_name(0) if device.type == "cuda" else f"CPU, {torch.get_num_threads()} threads"
    print(f"device: {name}, torch {torch.__version__}")
    H, W = 320, 576
    torch.manual_seed(0)
    img = torch.rand(1, 3, H, W, device=device)
    radar = torch.zeros(1, 1, H, W, device=device)
    radar[0, 0, 200:210:3, 100:400:7] = 20.0
    nets = {"monodepth2": DepthNet().to(device).eval(), "r4dyn-li": RadarDepthNet().to(device).eval()}
    runs = {"monodepth2": lambda: nets["monodepth2"](img), "r4dyn-li": lambda: nets["r4dyn-li"](img, radar)}
    samples: dict[str, list[float]] = {k: [] for k in runs}
    with torch.no_grad():
        for run in runs.values():
            run()
            run()
        for _ in range(args.repeat):  # interleaved, so machine noise hits both alike
            for key, run in runs.items():
                samples[key].append(timed(run, 1, device))
    lat = {k: statistics.median(v) for k, v in samples.items()}
    print(f"\ninference, batch 1, {W}x{H}:")
    for key, s in lat.items():
        print(f"  {key:<11} {s * 1e3:8.1f} ms")
    print(f"  radar branch overhead: {(lat['r4dyn-li'] / lat['monodepth2'] - 1) * 100:.1f} % (goal < 15 %)")

    B = args.batch
    pose = PoseNet().to(device).train()
    rates = {}
    for key in ("monodepth2", "r4dyn-li"):
        net = (DepthNet() if key == "monodepth2" else RadarDepthNet()).to(device).train()
        opt = torch.optim.Adam(list(net.parameters()) + list(pose.parameters()), lr=2e-4)
        tgt, prev, nxt = (torch.rand(B, 3, H, W, device=device) for _ in range(3))
        rad = radar.expand(B, -1, -1, -1)
        K = torch.tensor([[400.0, 0, W / 2], [0, 400.0, H / 2], [0, 0, 1]], device=device).expand(B, 3, 3)

        def step(net=net, key=key, opt=opt, tgt=tgt, prev=prev, nxt=nxt, rad=rad, K=K):
            out = net(tgt) if key == "monodepth2" else net(tgt, rad)
            disps = [out[("disp", s)] for s in range(4)]
            poses = []
            for src, invert in ((prev, True), (nxt, False)):
                a, t = pose(src, tgt) if invert else pose(tgt, src)
                poses.append(transformation_from_parameters(a[:, 0], t[:, 0], invert=invert))
            loss, _ = total_loss(tgt, [prev, nxt], poses, disps, K)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()

        step()
        rates[key] = B / timed(step, max(2, args.repeat // 2), device)
    print(f"\ntraining step, batch {B}, {W}x{H} (depth + pose, total loss, Adam):")
    for key, r in rates.items():
        print(f"  {key:<11} {r:8.2f} samples/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
