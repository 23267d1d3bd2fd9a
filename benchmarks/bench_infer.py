"""Inference latency of the depth networks at 576x320, batch 1: monodepth2 (DepthNet) vs r4dyn-li (RadarDepthNet).

The radar branch should cost under 15 % extra (the paper reports 27 ms for R4Dyn-LI on a GTX 1080). Both
networks are timed in the same run, interleaved, so machine noise hits both alike; the median is reported.

  python benchmarks/bench_infer.py [--device auto|cpu|cuda] [--amp] [--channels-last] [--compile]
                                   [--repeat 20] [--size 576x320]

--amp: autocast in bfloat16 (CUDA, or the CPU's bf16 kernels). --channels-last: NHWC memory format for the
networks and inputs. --compile: torch.compile both networks (the first calls, not timed, include compilation).
Prints the device, both latencies and the ratio r4dyn-li / monodepth2.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from contextlib import nullcontext

import torch

from r4dyn.models import DepthNet, RadarDepthNet


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise SystemExit("bench: error: --device cuda but CUDA is not available")
    return torch.device(name)


def describe(device: torch.device) -> str:
    if device.type == "cuda":
        return f"{torch.cuda.get_device_name(device)} (CUDA {torch.version.cuda})"
    return f"CPU, {torch.get_num_threads()} threads"


def autocast(device: torch.device, enabled: bool):
    return torch.autocast(device.type, dtype=torch.bfloat16) if enabled else nullcontext()


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def timed(fn, device: torch.device) -> float:
    sync(device)
    t0 = time.perf_counter()
    fn()
    sync(device)
    return time.perf_counter() - t0


def parse_size(text: str) -> tuple[int, int]:
    w, h = (int(v) for v in text.lower().split("x"))
    return w, h


def options(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--device", default="auto", help="auto (CUDA if available), cpu, cuda, cuda:1, ...")
    ap.add_argument("--amp", action="store_true", help="bfloat16 autocast")
    ap.add_argument("--channels-last", action="store_true", help="NHWC memory format")
    ap.add_argument("--compile", action="store_true", help="torch.compile the networks")
    ap.add_argument("--size", type=parse_size, default=(576, 320), help="WxH (default 576x320)")


def prepare(net: torch.nn.Module, device: torch.device, channels_last: bool, compile_: bool) -> torch.nn.Module:
    net = net.to(device)
    if channels_last:
        net = net.to(memory_format=torch.channels_last)
    return torch.compile(net) if compile_ else net


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    options(ap)
    ap.add_argument("--repeat", type=int, default=20)
    args = ap.parse_args()
    device = pick_device(args.device)
    W, H = args.size
    print(f"device: {describe(device)}, torch {torch.__version__}, amp={args.amp}, "
          f"channels_last={args.channels_last}, compile={args.compile}")
    torch.manual_seed(0)
    fmt = torch.channels_last if args.channels_last else torch.contiguous_format
    img = torch.rand(1, 3, H, W, device=device).contiguous(memory_format=fmt)
    radar = torch.zeros(1, 1, H, W, device=device)
    radar[0, 0, H * 5 // 8 : H * 5 // 8 + 10 : 3, W // 6 : W * 2 // 3 : 7] = 20.0
    radar = radar.contiguous(memory_format=fmt)
    nets = {"monodepth2": prepare(DepthNet().eval(), device, args.channels_last, args.compile),
            "r4dyn-li": prepare(RadarDepthNet().eval(), device, args.channels_last, args.compile)}
    runs = {"monodepth2": lambda: nets["monodepth2"](img), "r4dyn-li": lambda: nets["r4dyn-li"](img, radar)}
    samples: dict[str, list[float]] = {k: [] for k in runs}
    with torch.inference_mode(), autocast(device, args.amp):
        for run in runs.values():
            for _ in range(3):
                run()
        for _ in range(args.repeat):
            for key, run in runs.items():
                samples[key].append(timed(run, device))
    lat = {k: statistics.median(v) for k, v in samples.items()}
    print(f"inference, batch 1, {W}x{H}, median of {args.repeat}:")
    for key, s in lat.items():
        print(f"  {key:<11} {s * 1e3:8.2f} ms")
    ratio = lat["r4dyn-li"] / lat["monodepth2"]
    print(f"  ratio r4dyn-li / monodepth2: {ratio:.3f} (radar branch {(ratio - 1) * 100:+.1f} %, goal < +15 %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
