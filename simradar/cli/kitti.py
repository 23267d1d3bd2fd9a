"""`simradar kitti`: simulate a front radar for every velodyne scan of a KITTI tree."""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from simradar import __version__
from simradar.cli.common import add_sim_options, sim_config_from_args
from simradar.errors import UserError
from simradar.runner import (
    FrameJob,
    Timer,
    format_summary,
    frame_summary,
    meta_name,
    parse_shard,
    run_jobs,
    select_shard,
    summarise,
    write_frame,
    write_meta,
)

EPILOG = """Raw layout: ROOT/YYYY_MM_DD/{calib_*.txt, YYYY_MM_DD_drive_XXXX_sync/velodyne_points/data/*.bin}.
Writes, per drive, DRIVE/radar_sim/data/NNNNNNNNNN.pcd (nuScenes radar PCD, radar frame),
DRIVE/radar_sim/provenance/NNNNNNNNNN.npy (per point: real / ghost / see-through / clutter),
DRIVE/radar_sim/calib_radar_to_velo.txt (R: 9 floats, T: 3 floats; p_velo = R p_radar + T),
DRIVE/radar_sim/meta.json and, with --depth-png, DRIVE/radar_sim/depth_02/NNNNNNNNNN.png
(uint16, metres x 256, image_02 geometry, 0 = no point). Object layout: the same under
ROOT/{training,testing}/radar_sim/. The density refers to the nuScenes-aspect centre crop of
image_02 resized to the reference size (576x320). Finished frames are skipped on a rerun.

examples:
  simradar kitti /data/kitti_raw --density 0.03%
  simradar kitti /data/kitti_raw --date 2011_09_26 --drive 1 --density 0.06% --workers 2
  simradar kitti /data/kitti_raw --shard 3/16 --out /scratch/radar   # cluster array job 3 of 16
  simradar kitti /data/kitti_object --layout object --depth-png
"""


def parse_mount(text: str) -> tuple[float, float, float, float]:
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        vals = []
    if len(vals) not in (3, 4):
        raise argparse.ArgumentTypeError(f"--mount needs x,y,z[,yaw_deg] in the velodyne frame, got '{text}'")
    return (*vals, 0.0)[:4] if len(vals) == 3 else tuple(vals)


def register(sub) -> None:
    p = sub.add_parser("kitti", help="simulate radar sweeps for a KITTI raw or object tree",
                       description=__doc__, epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("root", help="KITTI raw root (holding YYYY_MM_DD/) or object root")
    p.add_argument("--layout", choices=("raw", "object"), default="raw", help="tree layout (default raw)")
    p.add_argument("--date", default=None, help="only this date folder, e.g. 2011_09_26")
    p.add_argument("--drive", default=None, help="only this drive number, e.g. 1 or 0001")
    p.add_argument("--out", default=None, help="output root mirroring the tree (default: inside the tree)")
    p.add_argument("--mount", type=parse_mount, default=None, metavar="X,Y,Z[,YAW]",
                   help="radar position (m) and yaw (deg) in the velodyne frame (default 2.4,0,-1.23: "
                        "front bumper, 0.5 m above the road)")
    p.add_argument("--depth-png", action="store_true", help="also write sparse depth PNGs (image_02 geometry)")
    add_sim_options(p)
    p.set_defaults(run=run)


@dataclass(frozen=True)
class _KittiPayload:
    layout: str
    drive_index: int  # index into the drive list (raw) or frame list (object)
    frame: int


def T_velo_from_radar_for(mount) -> np.ndarray:
    from simradar.geometry import transform_from_xyz_yaw
    from simradar.stages.mount import kitti_default_T_velo_from_radar

    if mount is None:
        return kitti_default_T_velo_from_radar()
    x, y, z, yaw_deg = mount
    return transform_from_xyz_yaw(x, y, z, np.radians(yaw_deg))


def calib_radar_to_velo_text(T_velo_from_radar: np.ndarray) -> str:
    R = " ".join(f"{v:.9e}" for v in T_velo_from_radar[:3, :3].ravel())
    t = " ".join(f"{v:.9e}" for v in T_velo_from_radar[:3, 3])
    return f"calib_time: simradar {__version__}\nR: {R}\nT: {t}\n"


def reference_view_for(calib, T_velo_from_radar: np.ndarray, reference_wh: tuple[int, int]):
    """The nuScenes-aspect centre crop of image_02, resized to the reference size."""
    from simradar.geometry import aspect_crop_window, crop_resize_intrinsics
    from simradar.sweep import CameraView

    window = aspect_crop_window(calib.image_wh, reference_wh[0] / reference_wh[1])
    K = crop_resize_intrinsics(calib.K_cam2, window, reference_wh)
    return CameraView(K=K, size_wh=tuple(reference_wh), T_cam_from_radar=calib.T_cam2_from_velo @ T_velo_from_radar)


def depth_png_bytes(records: np.ndarray, calib, T_velo_from_radar: np.ndarray) -> bytes:
    """KITTI depth-completion PNG: uint16 depth_m * 256 at the projected pixels, nearest wins."""
    import cv2

    from simradar.geometry import project_points

    W, H = calib.image_wh
    xyz = np.column_stack([records["x"], records["y"], records["z"]]).astype(np.float64)
    uv, z, inside = project_points(xyz, calib.T_cam2_from_velo @ T_velo_from_radar, calib.K_cam2, (W, H))
    img = np.zeros((H, W), np.uint16)
    order = np.argsort(-z[inside])  # far first, so nearer points overwrite
    u = uv[inside, 0].astype(int)[order]
    v = uv[inside, 1].astype(int)[order]
    img[v, u] = np.clip(np.round(z[inside][order] * 256.0), 1, 65535).astype(np.uint16)
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def run(args: argparse.Namespace) -> int:
    from simradar.geometry import invert_transform
    from simradar.io.atomic import atomic_write_text
    from simradar.pipeline import simulate, sweep_rng
    from simradar.sources import kitti as src
    from simradar.sweep import EgoMotion

    cfg = sim_config_from_args(args)
    shard = parse_shard(args.shard)
    root = Path(args.root)
    T_velo_from_radar = T_velo_from_radar_for(args.mount)
    T_radar_from_velo = invert_transform(T_velo_from_radar)
    ref_wh = cfg.density.reference_wh

    jobs: list[FrameJob] = []
    groups: dict[Path, list[str]] = {}  # radar_sim folder -> job keys
    if args.layout == "raw":
        if (args.date or args.drive) and not root.is_dir():
            raise UserError("KITTI raw root not found", root)
        drives = src.find_raw_drives(root, date=args.date, drive=args.drive)
        containers = drives
        for d_i, drive in enumerate(drives):
            rel = drive.path.relative_to(root) if drive.path.is_relative_to(root) else Path(drive.path.name)
            out_dir = (Path(args.out) / rel if args.out else drive.path) / "radar_sim"
            for name in drive.frame_names:
                key = f"{drive.name}/{name}"
                jobs.append(FrameJob(key=key, pcd_path=out_dir / "data" / f"{name}.pcd",
                                     provenance_path=out_dir / "provenance" / f"{name}.npy",
                                     payload=_KittiPayload("raw", d_i, int(name)),
                                     depth_png_path=out_dir / "depth_02" / f"{name}.png" if args.depth_png else None))
                groups.setdefault(out_dir, []).append(key)
    else:
        if args.date or args.drive:
            raise UserError("--date/--drive apply to the raw layout only")
        containers = src.find_object_frames(root)
        for f_i, ref in enumerate(containers):
            split_dir = ref.velodyne_path.parent.parent
            rel = split_dir.relative_to(root) if split_dir.is_relative_to(root) else Path(split_dir.name)
            out_dir = (Path(args.out) / rel if args.out else split_dir) / "radar_sim"
            jobs.append(FrameJob(key=ref.key, pcd_path=out_dir / "data" / f"{ref.name}.pcd",
                                 provenance_path=out_dir / "provenance" / f"{ref.name}.npy",
                                 payload=_KittiPayload("object", f_i, 0),
                                 depth_png_path=out_dir / "depth_02" / f"{ref.name}.png" if args.depth_png else None))
            groups.setdefault(out_dir, []).append(ref.key)
    if not jobs:
        raise UserError("no velodyne scans found", root)
    jobs = select_shard(jobs, shard)
    selected = {j.key for j in jobs}

    def work(job: FrameJob) -> dict:
        pl: _KittiPayload = job.payload
        if pl.layout == "raw":
            frame = src.load_raw_frame(containers[pl.drive_index], pl.frame)
        else:
            frame = src.load_object_frame(containers[pl.drive_index])
        ego = (src.ego_motion_in_frame(frame.oxts, T_radar_from_velo, frame.calib.T_velo_from_imu)
               if frame.oxts is not None else EgoMotion())
        view = reference_view_for(frame.calib, T_velo_from_radar, ref_wh)
        res = simulate(frame.lidar, T_radar_from_velo, ego, view, cfg, sweep_rng(cfg.seed, job.key))
        png = depth_png_bytes(res.records, frame.calib, T_velo_from_radar) if job.depth_png_path else None
        write_frame(job, res, png)
        return frame_summary(res.provenance)

    for out_dir, keys in groups.items():
        if selected.intersection(keys):
            atomic_write_text(out_dir / "calib_radar_to_velo.txt", calib_radar_to_velo_text(T_velo_from_radar))
    with Timer() as t:
        summaries, skipped = run_jobs(jobs, work, args.workers, args.overwrite, "kitti")
    for out_dir, keys in groups.items():
        mine = [summaries[k] for k in keys if k in summaries]
        if not mine:
            continue
        group_skipped = sum(1 for k in keys if k in skipped)
        meta = {
            "tool": "simradar kitti", "version": __version__, "root": str(root.resolve()),
            "layout": args.layout, "shard": list(shard), "frame": "radar (x forward, y left, z up)",
            "T_velo_from_radar": T_velo_from_radar.tolist(), "seed": cfg.seed,
            "options": {"date": args.date, "drive": args.drive, "depth_png": bool(args.depth_png),
                        "workers": args.workers},
            "config": cfg.to_dict(),
            "summary": summarise(mine, ref_wh, t.seconds * len(mine) / max(len(summaries), 1), group_skipped),
        }
        write_meta(out_dir / meta_name(shard), meta)
    total = summarise(list(summaries.values()), ref_wh, t.seconds, len(skipped))
    print(f"simradar kitti: {len(jobs)} scans in {len(groups)} folder(s) under {root}", file=sys.stderr)
    print(format_summary(total, cfg.density.density_percent))
    return 0
