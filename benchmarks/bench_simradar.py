"""Benchmark of the radar model on one KITTI-sized scan, against a floor measured in the same run.

Floor: read the .bin, transform the points into the radar frame, project them into image_02.
Prints per-stage and total milliseconds per sweep on one core (median of --repeat runs), the
ratio to the floor, then the throughput of `simradar kitti` over a whole drive with 1 and 2 workers.
With the shared nuScenes scene (R4DYN_REAL_DATA), also the nuScenes path per sweep (load + simulate, the scene's
static map cached) with the map and without it, as a ratio measured in the same run.

  python benchmarks/bench_simradar.py                 # synthetic HDL-64E-like scan (~120k points)
  python benchmarks/bench_simradar.py --bin scan.bin  # any KITTI velodyne scan
  R4DYN_REAL_DATA=../shared/data python benchmarks/bench_simradar.py   # a real KITTI scan
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core: set before numpy loads BLAS
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from simradar.config import SimConfig, with_changes  # noqa: E402
from simradar.convert import T_velo_from_radar_for, reference_view_for  # noqa: E402
from simradar.geometry import apply_transform, invert_transform, project_points  # noqa: E402
from simradar.io.kitti import KittiCameraCalib, read_velodyne_bin  # noqa: E402
from simradar.pipeline import simulate, sweep_rng  # noqa: E402
from simradar.sweep import EgoMotion, LidarSweep  # noqa: E402

# KITTI 2011_09_26 camera-2 calibration (P_rect_02, R_rect_00, Tr_velo_to_cam), rounded.
K_CAM2 = np.array([[721.5377, 0, 609.5593], [0, 721.5377, 172.854], [0, 0, 1]])
T_CAM2_FROM_VELO = np.array([
    [7.533745e-03, -9.999714e-01, -6.166020e-04, 0.0621],
    [1.480249e-02, 7.280733e-04, -9.998902e-01, -0.0763],
    [9.998621e-01, 7.523790e-03, 1.480755e-02, -0.2717],
    [0, 0, 0, 1.0],
])


def synthetic_hdl64_scan(seed: int = 0) -> np.ndarray:
    """(N,4) float32 x y z r: 64 beams (+2..-24.8 deg) x 0.19 deg azimuth cast against a street:
    road 1.73 m below, facades at y = +-9 m, a far wall at 70 m, a few parked boxes."""
    g = np.random.default_rng(seed)
    el = np.radians(np.linspace(2.0, -24.8, 64))
    az = np.radians(np.arange(-180.0, 180.0, 0.19))
    E, A = np.meshgrid(el, az, indexing="ij")
    d = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], axis=-1).reshape(-1, 3)
    t = np.full(len(d), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for axis, value in ((2, -1.73), (1, 9.0), (1, -9.0), (0, 70.0), (0, -70.0)):
            tt = value / d[:, axis]
            t = np.where((tt > 0) & (tt < t), tt, t)
        for cx, cy in ((8.0, 5.5), (15.0, -5.5), (25.0, 5.5), (-10.0, -5.5), (35.0, -2.0)):
            tt = (cx - 2.0) / d[:, 0]  # the face of a 4 m long, 1.8 m wide, 1.5 m high box
            hit = d * tt[:, None]
            ok = (tt > 0) & (np.abs(hit[:, 1] - cy) < 0.9) & (hit[:, 2] < -0.23) & (tt < t)
            t = np.where(ok, tt, t)
    ok = np.isfinite(t) & (t < 120.0)
    pts = d[ok] * t[ok, None] + g.normal(0, 0.01, (ok.sum(), 3))
    refl = g.uniform(0.0, 0.6, ok.sum())
    return np.column_stack([pts, refl]).astype(np.float32)


def alternated_median_ms(fns, repeat: int) -> list[float]:
    """Median ms of each function, run in turn within every repeat (one machine state for all of them)."""
    times: list[list[float]] = [[] for _ in fns]
    for _ in range(repeat):
        for i, fn in enumerate(fns):
            t0 = time.perf_counter()
            fn()
            times[i].append((time.perf_counter() - t0) * 1e3)
    return [statistics.median(t) for t in times]


def make_drive(root: Path, scan_path: Path, n_frames: int) -> Path:
    """A KITTI raw tree with one drive of n_frames copies of the scan (synthetic calibration)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    import kitti_fixtures

    tree = kitti_fixtures.make_raw_tree(root, n_frames=n_frames, with_tracklets=False)
    data = scan_path.read_bytes()
    for b in sorted(tree.glob("*/*/velodyne_points/data/*.bin")):
        b.write_bytes(data)
    return tree


def nuscenes_path(dataroot: Path, repeat: int) -> None:
    """ms per sweep of simradar nuscenes' work (load_frame + simulate) on the shared scene, with and without the
    static map (its one-off build per scene and worker printed apart)."""
    from simradar.convert import nuscenes_default_config
    from simradar.io.nuscenes import open_nuscenes
    from simradar.sources.nuscenes import lidar_tokens, load_frame

    nusc = open_nuscenes(dataroot, "v1.0-mini")
    toks = lidar_tokens(nusc)[5:5 + max(5, min(repeat, 30))]
    with_map = nuscenes_default_config()
    no_map = nuscenes_default_config(static_map=False)
    t0 = time.perf_counter()
    load_frame(nusc, toks[0], (576, 320), static_map_voxel_m=with_map.detection.static_map_voxel_m)
    build_s = time.perf_counter() - t0
    times: dict[str, list[float]] = {"with map": [], "no map": []}
    for tok in toks:  # the two alternate per sweep, so a drift of this VM's speed moves both
        for label, cfg in (("with map", with_map), ("no map", no_map)):
            t = time.perf_counter()
            fr = load_frame(nusc, tok, (576, 320), static_map_voxel_m=cfg.detection.static_map_voxel_m)
            simulate(fr.lidar, fr.T_radar_from_lidar, fr.ego, fr.view, cfg, sweep_rng(0, tok))
            times[label].append((time.perf_counter() - t) * 1e3)
    out = {label: statistics.median(t) for label, t in times.items()}
    print(f"\nnuScenes scene-0523, simradar nuscenes per sweep (load + simulate, median of {len(toks)}):")
    print(f"  with the static map {out['with map']:8.1f} ms (its build once per scene and worker: {build_s:.2f} s)")
    print(f"  --no-static-map     {out['no map']:8.1f} ms")
    print(f"  ratio map / no map: {out['with map'] / out['no map']:.2f}x (goal <= 1.2x)")


def main() -> int:
    tmp = Path(tempfile.mkdtemp(prefix="bench_simradar_"))
    try:  # the throughput drive and its outputs are a few hundred MB: never left behind
        return run(tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def run(tmp: Path) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bin", default=None, help="a KITTI velodyne .bin (default: real scan or synthetic)")
    ap.add_argument("--repeat", type=int, default=30)
    ap.add_argument("--frames", type=int, default=200, help="frames of the throughput drive")
    ap.add_argument("--skip-throughput", action="store_true")
    ap.add_argument("--throughput-repeat", type=int, default=3, help="alternated 1- and 2-worker runs of the drive")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})

    real = os.environ.get("R4DYN_REAL_DATA")
    if args.bin:
        scan_path, source = Path(args.bin), args.bin
    elif real and (Path(real) / "kitti-object/training/velodyne/000001.bin").is_file():
        scan_path, source = Path(real) / "kitti-object/training/velodyne/000001.bin", "real KITTI 000001.bin"
    else:
        scan_path, source = tmp / "synthetic.bin", "synthetic HDL-64E-like scan"
        scan_path.write_bytes(synthetic_hdl64_scan().tobytes())

    calib = KittiCameraCalib(T_cam2_from_velo=T_CAM2_FROM_VELO, K_cam2=K_CAM2, image_wh=(1242, 375),
                             T_velo_from_imu=np.eye(4))
    T_velo_from_radar = T_velo_from_radar_for(None)
    T_radar_from_velo = invert_transform(T_velo_from_radar)
    view = reference_view_for(calib, T_velo_from_radar, (576, 320))
    cfg = SimConfig()
    ego = EgoMotion(velocity_mps=np.array([10.0, 0, 0]))
    pts, refl = read_velodyne_bin(scan_path)
    print(f"scan: {source}, {len(pts)} points")

    def floor():
        p, _ = read_velodyne_bin(scan_path)
        apply_transform(T_radar_from_velo, p)
        project_points(p, calib.T_cam2_from_velo, calib.K_cam2, calib.image_wh)

    stage_runs: list[dict[str, float]] = []

    def full():
        p, r = read_velodyne_bin(scan_path)
        res = simulate(LidarSweep.from_points(p, r), T_radar_from_velo, ego, view, cfg, sweep_rng(0, "bench"))
        stage_runs.append(res.stage_ms)

    for _ in range(3):
        floor()
        full()
    stage_runs.clear()
    # Floor, read and total alternate within each repeat: this VM's speed drifts within a minute, and a ratio of
    # two medians taken one after the other moved with it.
    floor_ms, read_ms, total_ms = alternated_median_ms([floor, lambda: read_velodyne_bin(scan_path), full],
                                                       args.repeat)

    print(f"\n{'stage':<16}{'ms/sweep':>10}")
    print(f"{'read .bin':<16}{read_ms:>10.2f}")
    for name in stage_runs[0]:
        print(f"{name:<16}{statistics.median(r[name] for r in stage_runs):>10.2f}")
    print(f"{'total':<16}{total_ms:>10.2f}   (read + all stages)")
    print(f"{'floor':<16}{floor_ms:>10.2f}   (read + transform + project)")
    print(f"ratio total / floor: {total_ms / floor_ms:.2f}x (goal <= 2.0x)")

    # The portable transform (geometry.affine_rows: the same bits on every CPU) against numpy's BLAS product, on the
    # scan's points as float32 (the LiDAR's) and float64 (the static map's), alternated.
    R, t = T_radar_from_velo[:3, :3], T_radar_from_velo[:3, 3]
    for dtype in (np.float32, np.float64):
        q = pts.astype(dtype)
        Rt, tt = np.ascontiguousarray(R.T, dtype=dtype), t.astype(dtype)
        portable_ms, blas_ms = alternated_median_ms([lambda q=q: apply_transform(T_radar_from_velo, q),
                                                     lambda q=q, Rt=Rt, tt=tt: q @ Rt + tt], args.repeat)
        print(f"transform of {len(q)} {np.dtype(dtype).name} points: portable {portable_ms:.2f} ms / BLAS "
              f"{blas_ms:.2f} ms: {portable_ms / blas_ms:.2f}x")

    # The unlabelled-structure RCS law (detection.unknown_rcs_model), the cost of its per-cell span against the
    # first model's point targets, alternated in one run.
    point_cfg = with_changes(cfg, detection={"unknown_rcs_model": "point"})
    laws: dict[str, list[float]] = {"extent": [], "point": []}
    for _ in range(args.repeat):
        for law, c in (("extent", cfg), ("point", point_cfg)):
            p, r = read_velodyne_bin(scan_path)
            res = simulate(LidarSweep.from_points(p, r), T_radar_from_velo, ego, view, c, sweep_rng(0, "bench"))
            laws[law].append(res.stage_ms["detect"])
    ext, pnt = statistics.median(laws["extent"]), statistics.median(laws["point"])
    print(f"detect stage, structure law extent {ext:.2f} ms / point {pnt:.2f} ms: {ext / pnt:.2f}x")

    scene = Path(real) / "nuscenes-scene-0523" if real else None
    if scene is not None and (scene / "v1.0-mini").is_dir():
        nuscenes_path(scene, args.repeat)

    if not args.skip_throughput:
        from simradar.cli.main import main as simradar_main

        if hasattr(os, "sched_setaffinity"):
            os.sched_setaffinity(0, set(range(os.cpu_count() or 1)))
        tree = make_drive(tmp / "drive", scan_path, args.frames)
        print(f"\nthroughput, one drive of {args.frames} frames ({source}), 1 and 2 workers alternated:")
        # 1 and 2 workers alternate, args.throughput_repeat times (this VM's speed drifts between runs of a few
        # seconds); the medians of the converting rates and their ratio.
        rates: dict[int, list[float]] = {1: [], 2: []}
        for i in range(args.throughput_repeat):
            for workers in (1, 2):
                out = tmp / f"out{workers}-{i}"
                t0 = time.perf_counter()
                with open(os.devnull, "w") as devnull, contextlib.redirect_stdout(devnull):
                    rc = simradar_main(["kitti", str(tree), "--out", str(out), "--workers", str(workers)])
                dt = time.perf_counter() - t0
                meta = json.loads(next(out.rglob("meta.json")).read_text())
                rates[workers].append(meta["summary"]["sweeps_per_second"])
                print(f"  workers {workers}: {rates[workers][-1]:7.1f} sweeps/s converting "
                      f"({args.frames / dt:.1f} sweeps/s counting start-up: {dt:.2f} s, rc {rc})", flush=True)
                shutil.rmtree(out, ignore_errors=True)
        med = {w: statistics.median(r) for w, r in rates.items()}
        print(f"  medians of {args.throughput_repeat}: workers 1 {med[1]:.1f}, workers 2 {med[2]:.1f} sweeps/s")
        print(f"  speed-up 2 workers / 1: {med[2] / med[1]:.2f}x (goal >= 1.9x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
