"""Training throughput (samples per second) at 576x320: monodepth2 vs r4dyn-li, measured in the same run.

One step is what :func:`r4dyn.train.loop.train` does per batch: :func:`r4dyn.train.train_step` (depth network,
pose network on both pairs, total loss; for r4dyn-li the radar input and the weak radar loss with the
depth-gradient target on synthetic association maps), backward and an Adam step. Data loading is not included
(random tensors on the device).

  python benchmarks/bench_train.py [--device auto|cpu|cuda] [--amp] [--channels-last] [--compile]
                                   [--batch 2] [--steps 5] [--size 576x320]

--amp: bfloat16 autocast of forward + loss (as ``amp: true``). --channels-last: NHWC networks and images.
--compile: torch.compile the depth and pose networks (warm-up steps, not timed, include compilation).
Prints the device, samples/s of both and the ratio r4dyn-li / monodepth2 (time per sample).
"""

from __future__ import annotations

import argparse
import statistics
import sys

import torch
from bench_infer import autocast, describe, options, pick_device, prepare, timed

from r4dyn.data import sample as S
from r4dyn.models import DepthNet, PoseNet, RadarDepthNet
from r4dyn.train import load_preset, train_step


def make_batch(B: int, W: int, H: int, device: torch.device, channels_last: bool) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    fmt = torch.channels_last if channels_last else torch.contiguous_format

    def img():
        return torch.rand(B, 3, H, W, generator=g).to(device).contiguous(memory_format=fmt)

    K = torch.tensor([[0.8 * W, 0, W / 2], [0, 1.4 * H, H / 2], [0, 0, 1]]).expand(B, 3, 3).contiguous()
    t = torch.tensor([[0.0, 0.0, 0.8]]).expand(B, 3).contiguous()
    radar = torch.zeros(B, 1, H, W)
    radar[:, 0, H * 5 // 8 : H * 5 // 8 + 10 : 3, W // 6 : W * 2 // 3 : 7] = 20.0
    mask = torch.zeros(B, H, W, dtype=torch.bool)
    mask[:, H // 2 : H * 3 // 4, W // 3 : W // 2] = True  # one supervised object
    src = torch.where(mask, torch.full((B, H, W), (H * 5 // 8) * W + W // 3), torch.full((B, H, W), -1))
    batch = {S.IMAGE: img(), S.IMAGE_PREV: img(), S.IMAGE_NEXT: img(), S.K: K, S.TRANSLATION_PREV: t,
             S.TRANSLATION_NEXT: t, S.RADAR_IMAGE: radar.contiguous(memory_format=fmt), S.RADAR_MASK: mask,
             S.RADAR_DEPTH: torch.where(mask, 15.0, 0.0), S.RADAR_SOURCE_PIXEL: src}
    batch[S.IMAGE_AUG] = batch[S.IMAGE]
    return {k: v.to(device) for k, v in batch.items()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    options(ap)
    ap.add_argument("--batch", type=int, default=2)
    ap.add_argument("--steps", type=int, default=5, help="timed steps per model (after 2 warm-up steps)")
    args = ap.parse_args()
    device = pick_device(args.device)
    W, H = args.size
    B = args.batch
    print(f"device: {describe(device)}, torch {torch.__version__}, amp={args.amp}, "
          f"channels_last={args.channels_last}, compile={args.compile}")
    torch.manual_seed(0)
    batch = make_batch(B, W, H, device, args.channels_last)
    steps = {}
    for key in ("monodepth2", "r4dyn-li"):
        cfg = load_preset(key).replace(size_wh=(W, H), radar_start_epoch=0)
        depth = prepare((DepthNet() if key == "monodepth2" else RadarDepthNet()).train(), device,
                        args.channels_last, args.compile)
        pose = prepare(PoseNet().train(), device, args.channels_last, args.compile)
        opt = torch.optim.Adam(list(depth.parameters()) + list(pose.parameters()), lr=2e-4)

        def step(cfg=cfg, depth=depth, pose=pose, opt=opt, key=key):
            with autocast(device, args.amp):
                loss, _ = train_step(cfg, depth, pose, batch, use_radar=key == "r4dyn-li")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()

        steps[key] = step
    for step in steps.values():  # warm-up
        step()
        step()
    times: dict[str, list[float]] = {k: [] for k in steps}
    for _ in range(args.steps):  # interleaved
        for key, step in steps.items():
            times[key].append(timed(step, device))
    rate = {k: B / statistics.median(v) for k, v in times.items()}
    print(f"training step, batch {B}, {W}x{H} (depth + pose, total loss, backward, Adam), median of {args.steps}:")
    for key, r in rate.items():
        print(f"  {key:<11} {r:8.2f} samples/s  ({statistics.median(times[key]) * 1e3:8.1f} ms/step)")
    print(f"  ratio r4dyn-li / monodepth2 (time per sample): {rate['monodepth2'] / rate['r4dyn-li']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
