"""Data loading speed: samples per second of one worker, NuScenesDepth at 576x320, image-only vs full radar items,
each read three ways: the JPEGs decoded in full (the default), decoded reduced (``data.reduced_decode``: 1/2 size
for 1600x900 at 576x320) and from a prepared cache (``r4dyn cache``, built first into a temporary folder).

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
import shutil
import statistics
import sys
import tempfile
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
    from r4dyn.data.prepared import PreparedItems, write_cache
    from r4dyn.train.session import run_config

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
    common = {"data.size_wh": (w, h), "data.day_clear_only": False, "data.augment": True}
    specs = {"monodepth2": run_config("monodepth2", None, common).data,
             "r4dyn-li": run_config("r4dyn-li", None, common).data}
    tmp = Path(tempfile.mkdtemp(prefix="bench_data_"))
    try:
        loaders = {}
        for name, spec in specs.items():
            full = NuScenesDepth(root, version, split="all", spec=spec, nusc=nusc)
            reduced = NuScenesDepth(root, version, split="all", spec=spec.replace(reduced_decode=True), nusc=nusc)
            n = min(args.items, len(full))
            indices = [round(i * (len(full) - 1) / max(1, n - 1)) for i in range(n)]
            sub = NuScenesDepth(root, version, split="all", spec=spec, nusc=nusc)
            measured = sorted(set(indices))
            sub.items = [full.items[i] for i in measured]  # cache only the measured items
            t0 = time.perf_counter()
            write_cache(sub, tmp / name, "all")
            build_s = time.perf_counter() - t0
            at = {i: k for k, i in enumerate(measured)}  # the cache view holds the measured items only
            loaders[name] = ({"jpeg": (full, dict(zip(indices, indices, strict=True))),
                              "reduced": (reduced, dict(zip(indices, indices, strict=True))),
                              "cache": (PreparedItems(sub, tmp / name), at)}, indices, build_s)
        for ways, indices, _ in loaders.values():
            for ds, at in ways.values():
                time_items(ds, [at[i] for i in indices[:2]])  # warm-up: file cache, lazy imports
        rates = {}
        for name, (ways, indices, _) in loaders.items():
            t = {way: [] for way in ways}
            for i in indices:  # interleaved so machine noise hits every way alike
                for way, (ds, at) in ways.items():
                    t[way] += time_items(ds, [at[i]])
            rates[name] = {way: 1.0 / statistics.median(v) for way, v in t.items()}
        print(f"dataroot: {root} ({version}), {n} items at {w}x{h}, one thread (one loader worker)")
        print(f"{'items/s per worker':<28}{'jpeg':>8}{'reduced':>9}{'cache':>8}{'cache/jpeg':>12}")
        for name, r in rates.items():
            print(f"{name:<28}{r['jpeg']:>8.1f}{r['reduced']:>9.1f}{r['cache']:>8.1f}{r['cache'] / r['jpeg']:>11.2f}x")
        li = rates["r4dyn-li"]
        print(f"r4dyn-li reduced / jpeg: {li['reduced'] / li['jpeg']:.2f}x; radar / images (jpeg): "
              f"{rates['monodepth2']['jpeg'] / li['jpeg']:.2f}x; cache build: "
              f"{loaders['r4dyn-li'][2] / len(loaders['r4dyn-li'][1]) * 1e3:.0f} ms/item")
        print(f"r4dyn-li from the cache: {li['cache']:.1f} items/s per worker (goal >= 40)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
