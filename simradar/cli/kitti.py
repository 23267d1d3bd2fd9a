"""`simradar kitti`: simulate a front radar for every velodyne scan of a KITTI tree."""

from __future__ import annotations

import argparse
import sys

from simradar.cli.common import HelpFormatter, add_sim_options, mount_parser, sim_config_from_args
from simradar.runner import format_summary, parse_shard

EPILOG = """Raw layout: ROOT/YYYY_MM_DD/{calib_*.txt, YYYY_MM_DD_drive_XXXX_sync/velodyne_points/data/*.bin}.
Writes, per drive, DRIVE/radar_sim/data/NNNNNNNNNN.pcd (nuScenes radar PCD, radar frame),
DRIVE/radar_sim/provenance/NNNNNNNNNN.npy (per point: real / ghost / see-through / clutter),
DRIVE/radar_sim/calib_radar_to_velo.txt (R: 9 floats, T: 3 floats; p_velo = R p_radar + T),
DRIVE/radar_sim/meta.json and, with --depth-png, sparse depth PNGs (uint16, metres x 256,
image_02 geometry, 0 = no point) in the KITTI depth-completion layout,
DRIVE/proj_depth/radar_sim/image_02/NNNNNNNNNN.png (--depth-layout legacy:
DRIVE/radar_sim/depth_02/). Object layout: the same under ROOT/{training,testing}/radar_sim/
(depth PNGs in radar_sim/depth_02/). The density refers to the nuScenes-aspect centre crop of
image_02 resized to the reference size (576x320). Finished frames are skipped on a rerun.

examples:
  simradar kitti /data/kitti_raw --density 0.03%
  simradar kitti /data/kitti_raw --date 2011_09_26 --drive 1 --density 0.06% --workers 2
  simradar kitti /data/kitti_raw --shard 3/16 --out /scratch/radar   # cluster array job 3 of 16
  simradar kitti /data/kitti_object --layout object --depth-png
"""


def register(sub) -> None:
    p = sub.add_parser("kitti", help="simulate radar sweeps for a KITTI raw or object tree",
                       description=__doc__, epilog=EPILOG, formatter_class=HelpFormatter)
    p.add_argument("root", help="KITTI raw root (holding YYYY_MM_DD/) or object root")
    p.add_argument("--layout", choices=("raw", "object"), default="raw", help="tree layout (default raw)")
    p.add_argument("--date", default=None, help="only this date folder, e.g. 2011_09_26")
    p.add_argument("--drive", default=None, help="only this drive number, e.g. 1 or 0001")
    p.add_argument("--out", default=None, help="output root mirroring the tree (default: inside the tree)")
    p.add_argument("--mount", type=mount_parser("velodyne"), default=None, metavar="X,Y,Z[,YAW]",
                   help="radar position (m) and yaw (deg) in the velodyne frame (default 2.4,0,-1.23: "
                        "front bumper, 0.5 m above the road)")
    p.add_argument("--depth-png", action="store_true", help="also write sparse depth PNGs (image_02 geometry)")
    p.add_argument("--depth-layout", choices=("completion", "legacy"), default="completion",
                   help="where --depth-png writes: DRIVE/proj_depth/radar_sim/image_02/ (completion, default, as "
                        "KITTI depth-completion loaders expect) or DRIVE/radar_sim/depth_02/ (legacy)")
    add_sim_options(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from simradar.convert import convert_kitti

    cfg = sim_config_from_args(args)
    summary = convert_kitti(args.root, cfg, out=args.out, layout=args.layout, date=args.date,
                            drive=args.drive, mount=args.mount, depth_png=args.depth_png,
                            depth_layout=args.depth_layout,
                            shard=parse_shard(args.shard), workers=args.workers, overwrite=args.overwrite)
    print(f"simradar kitti: {summary.jobs} scans in {len(summary.folders)} folder(s) under {args.root}",
          file=sys.stderr)
    print(format_summary(summary.figures, cfg.density.density_percent))
    return 0
