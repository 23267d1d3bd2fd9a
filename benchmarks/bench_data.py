"""Data loading speed: samples per second of one worker, NuScenesDepth at 576x320, image-only vs full radar items.

An item is what one training step needs per sample: three CAM_FRONT images decoded and resized, intrinsics,
translations, augmentation; ``radar`` items also carry the weak supervision (7 radar sweeps, Doppler
accumulation, box filtering, bilateral association maps, depth target) and the radar input image (4 sweeps,
min-pooled). Both kinds are loaded in the same run from the same dataroot, so the ratio compares like with like.
One process, one thread (a DataLoader worker); a GPU step at batch 16 needs about 16 / step-time samples/s.

  R4DYN_REAL_DATA=../shared/data python benchmarks/bench_data.py [--dataroot DIR --version V] [--items 20]

Without ``--dataroot`` it uses the real nuScenes scene of ``$R4DYN_REAL_DATA``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path


def time_items(ds, indices: list[int]) -> list[float]:
    out = []
    for i in indices:
        t0 = time.perf_counter()
        ds[i]
        out.append(time.perf_counter() - t0)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataroot", default=None)
    ap.add_argument("--version", default=None)
    ap.add_argument("--items", type=int, default=20)
    ap.add_argument("--size", default="576x320")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    from nuscenes.nuscenes import NuScenes

    from r4dyn.data import NuScenesDepth

    if args.dataroot is None:
        real = os.environ.get("R4DYN_REAL_DATA")
        if not real:
            print("bench_data: pass --dataroot or set R4DYN_REAL_DATA", file=sys.stderr)
            return 2
        root, version = Path(real) / "nuscenes-scene-0523", "v1.0-mini"
    else:
        root = Path(args.dataroot)
        version = args.version or next(p.name for p in sorted(root.glob("v1.0-*")))
    w, h = (int(v) for v in args.size.lower().split("x"))
    nusc = NuScenes(version=version, dataroot=str(root), verbose=False)
    common = dict(split="all", size_wh=(w, h), day_clear_only=False, augment=True, nusc=nusc)
    plain = NuScenesDepth(root, version, **common)
    radar = NuScenesDepth(root, version, radar_supervision=True, radar_input=True, **common)
    n = min(args.items, len(plain))
    indices = [round(i * (len(plain) - 1) / max(1, n - 1)) for i in range(n)]
    time_items(plain, indices[:2])  # warm-up: file cache, lazy imports
    time_items(radar, indices[:2])
    t_plain, t_radar = [], []
    for i in indices:  # interleaved so machine noise hits both alike
        t_plain += time_items(plain, [i])
        t_radar += time_items(radar, [i])
    mp, mr = statistics.median(t_plain), statistics.median(t_radar)
    print(f"dataroot: {root} ({version}), {n} items at {w}x{h}, one thread")
    print(f"{'item':<32}{'ms/item':>10}{'items/s':>10}")
    print(f"{'images only (monodepth2)':<32}{1e3 * mp:>10.1f}{1 / mp:>10.1f}")
    print(f"{'images + radar sup. + input':<32}{1e3 * mr:>10.1f}{1 / mr:>10.1f}")
    print(f"ratio radar / images: {mr / mp:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
