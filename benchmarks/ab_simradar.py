"""A/B of the simulator between two source trees: this checkout against a git revision, alternated.

A speed change is a few per cent on this VM, whose speed drifts by more than that within minutes: a figure from
one run compared with one from another says little. This script checks out ``--base`` as a temporary git worktree
and times, in a fresh process per tree and round (each pinned to one core), the work ``bench_simradar.py`` times:
one KITTI sweep (read + simulate) and, with the shared nuScenes scene, ``simulate`` on 20 of its sweeps with the
static map (frames loaded before the clock). The trees alternate ``--rounds`` times; the medians and their ratio
are printed.

  R4DYN_REAL_DATA=../shared/data python benchmarks/ab_simradar.py --base HEAD~1 [--rounds 8] [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

# Run inside each tree (its own simradar on sys.path first): prints {"kitti": ms, "nuscenes": ms} as JSON. It sets
# the KITTI sweep up as bench_simradar.run does, written out here from public simradar names because a base tree
# predates any helper this checkout could share with it.
_TIMER = r'''
import json, os, statistics, sys, time
from pathlib import Path
import numpy as np
sys.path.insert(0, str(Path.cwd() / "benchmarks"))
from bench_simradar import K_CAM2, T_CAM2_FROM_VELO
from simradar.config import SimConfig
from simradar.convert import T_velo_from_radar_for, reference_view_for
from simradar.geometry import invert_transform
from simradar.io.kitti import KittiCameraCalib, read_velodyne_bin
from simradar.pipeline import simulate, sweep_rng
from simradar.sweep import EgoMotion, LidarSweep
repeat, scan_arg, scene_arg = int(sys.argv[1]), sys.argv[2], sys.argv[3]
scan = Path(scan_arg)
calib = KittiCameraCalib(T_cam2_from_velo=T_CAM2_FROM_VELO, K_cam2=K_CAM2, image_wh=(1242, 375),
                         T_velo_from_imu=np.eye(4))
T_velo_from_radar = T_velo_from_radar_for(None)
T_radar_from_velo = invert_transform(T_velo_from_radar)
view = reference_view_for(calib, T_velo_from_radar, (576, 320))
cfg, ego = SimConfig(), EgoMotion(velocity_mps=np.array([10.0, 0, 0]))
def kitti():
    p, r = read_velodyne_bin(scan)
    simulate(LidarSweep.from_points(p, r), T_radar_from_velo, ego, view, cfg, sweep_rng(0, "bench"))
work = {"kitti": kitti}
if scene_arg:
    from simradar.convert import nuscenes_default_config
    from simradar.io.nuscenes import open_nuscenes
    from simradar.sources.nuscenes import lidar_tokens, load_frame
    nusc = open_nuscenes(Path(scene_arg), "v1.0-mini")
    ncfg = nuscenes_default_config()
    toks = lidar_tokens(nusc)[5:25]
    frames = [load_frame(nusc, t, (576, 320), static_map_voxel_m=ncfg.detection.static_map_voxel_m) for t in toks]
    def nuscenes():
        for f, t in zip(frames, toks):
            simulate(f.lidar, f.T_radar_from_lidar, f.ego, f.view, ncfg, sweep_rng(0, t))
    work["nuscenes"] = nuscenes
per = {"kitti": 1, "nuscenes": 20}
for fn in work.values():
    fn()
times = {k: [] for k in work}
for _ in range(repeat):
    for k, fn in work.items():
        t0 = time.perf_counter()
        fn()
        times[k].append((time.perf_counter() - t0) * 1e3 / per[k])
print(json.dumps({k: statistics.median(v) for k, v in times.items()}))
'''


def time_tree(tree: Path, repeat: int, scan: Path, scene: Path | None) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-c", _TIMER, str(repeat), str(scan), str(scene or "")]
    if shutil.which("taskset"):
        cmd = ["taskset", "-c", str(sorted(os.sched_getaffinity(0))[0])] + cmd
    out = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"ab_simradar: the timer failed in {tree}:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", required=True, help="the git revision to compare this checkout with")
    ap.add_argument("--rounds", type=int, default=8, help="alternations of the two trees")
    ap.add_argument("--repeat", type=int, default=5, help="timed runs per process")
    args = ap.parse_args()
    real = os.environ.get("R4DYN_REAL_DATA")
    real = str(Path(real).resolve()) if real else None  # the timers run in the trees' folders
    tmp = Path(tempfile.mkdtemp(prefix="ab_simradar_"))
    try:
        scan = Path(real or "") / "kitti-object/training/velodyne/000001.bin"
        if not (real and scan.is_file()):
            sys.path.insert(0, str(REPO / "benchmarks"))
            from bench_simradar import synthetic_hdl64_scan

            scan = tmp / "synthetic.bin"
            scan.write_bytes(synthetic_hdl64_scan().tobytes())
        scene = Path(real) / "nuscenes-scene-0523" if real else None
        scene = scene if scene is not None and (scene / "v1.0-mini").is_dir() else None
        base = tmp / "base"
        rc = subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", "-q", str(base), args.base],
                            capture_output=True, text=True)
        if rc.returncode != 0:
            print(f"ab_simradar: --base {args.base}: {rc.stderr.strip()}", file=sys.stderr)
            return 2
        trees = {"base": base, "this": REPO}
        runs: dict[str, dict[str, list[float]]] = {name: {} for name in trees}
        for _ in range(args.rounds):
            for name, tree in trees.items():
                for k, v in time_tree(tree, args.repeat, scan, scene).items():
                    runs[name].setdefault(k, []).append(v)
        print(f"base {args.base} against this checkout, {args.rounds} alternated rounds of {args.repeat} runs:")
        for k in runs["base"]:
            b, t = statistics.median(runs["base"][k]), statistics.median(runs["this"][k])
            label = "KITTI sweep (read + simulate)" if k == "kitti" else "nuScenes sweep with the map (simulate)"
            print(f"  {label:<40} base {b:7.2f} ms  this {t:7.2f} ms  this/base {t / b:.3f}"
                  f"   (rounds base {' '.join(f'{x:.1f}' for x in runs['base'][k])};"
                  f" this {' '.join(f'{x:.1f}' for x in runs['this'][k])})")
        return 0
    finally:
        subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(tmp / "base")],
                       capture_output=True)
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
