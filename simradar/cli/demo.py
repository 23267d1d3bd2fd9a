"""`simradar demo`: build the built-in synthetic KITTI-raw drive and convert it, no dataset needed."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from simradar.cli.common import HelpFormatter, add_sim_options

EPILOG = """Writes OUT/kitti_raw/2011_09_26/2011_09_26_drive_0001_sync/ (velodyne scans ray cast from a
synthetic street with a leading car, oncoming cars, a crossing pedestrian; OXTS; tracklets) and
then runs `simradar kitti` on it, so the radar sweeps land in .../radar_sim/.

examples:
  simradar demo
  simradar demo --out /tmp/demo --frames 20 --density 0.06% --depth-png
"""


#: The longest demo drive (a demo, not a dataset: `simradar synth` makes longer worlds).
MAX_DEMO_FRAMES = 1000


def register(sub) -> None:
    p = sub.add_parser("demo", help="convert a built-in synthetic KITTI drive (no data needed)",
                       description=__doc__, epilog=EPILOG, formatter_class=HelpFormatter)
    p.add_argument("--out", default="simradar-demo", help="output folder (default ./simradar-demo)")
    p.add_argument("--frames", type=int, default=10, help="frames of the drive, 10 Hz (default 10)")
    p.add_argument("--depth-png", action="store_true", help="also write sparse depth PNGs")
    add_sim_options(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from simradar.cli.common import sim_config_from_args
    from simradar.convert import convert_kitti
    from simradar.demo import write_demo_drive
    from simradar.errors import UserError
    from simradar.runner import format_summary, parse_shard

    if not 1 <= args.frames <= MAX_DEMO_FRAMES:
        raise UserError(f"--frames must be in [1, {MAX_DEMO_FRAMES}] (a demo drive: {MAX_DEMO_FRAMES} frames are "
                        f"100 s at 10 Hz and a few GB), got {args.frames}")
    from simradar.synth.deps import require_synth_extra

    require_synth_extra("simradar demo")
    # every option is checked before the drive is written: a bad one leaves no half-made demo tree behind
    cfg = sim_config_from_args(args)
    shard = parse_shard(args.shard)
    root = Path(args.out) / "kitti_raw"
    print(f"simradar demo: writing a {args.frames}-frame synthetic KITTI raw drive to {root}", file=sys.stderr)
    write_demo_drive(root, n_frames=args.frames, seed=args.seed or 0)
    summary = convert_kitti(root, cfg, depth_png=args.depth_png, shard=shard,
                            workers=args.workers, overwrite=args.overwrite)  # radar sweeps inside the demo tree
    print(f"simradar kitti: {summary.jobs} scans in {len(summary.folders)} folder(s) under {root}", file=sys.stderr)
    print(format_summary(summary.figures, cfg.density.density_percent))
    overlay = write_overlay(root, Path(args.out) / "radar_on_image_02.png", args.frames // 2)
    print(f"simradar demo: radar clusters on camera 2 (frame {args.frames // 2}, coloured by depth): {overlay}")
    print(f"next: simradar kitti {root} --density 0.1% --out {Path(args.out) / 'radar-0.1'}   "
          "(the same drive at another density, into its own folder)")
    print(f"      simradar stats {summary.folders[0] / 'data'}   (the simulated sweeps' figures and histograms)")
    return 0


def write_overlay(root: Path, path: Path, frame: int) -> Path:
    """A PNG of the demo drive's camera-2 image ``frame`` with the radar clusters the devkit's filters keep, drawn
    where they project (their reported positions, z = 0 in the radar frame), coloured by depth."""
    import cv2
    import numpy as np

    from simradar.convert import T_velo_from_radar_for
    from simradar.demo import DATE, DRIVE_NAME
    from simradar.geometry import project_points
    from simradar.io.atomic import atomic_write_bytes
    from simradar.io.kitti import load_raw_calib
    from simradar.io.owned import check_own_file, with_png_fingerprint
    from simradar.io.pcd import default_filter_mask, read_radar_pcd
    from simradar.io.png import encode_image
    from simradar.synth.camera import preview_overlay

    drive = root / DATE / DRIVE_NAME
    calib = load_raw_calib(root / DATE)
    bgr = cv2.imread(str(drive / "image_02" / "data" / f"{frame:010d}.png"), cv2.IMREAD_COLOR)
    recs = read_radar_pcd(drive / "radar_sim" / "data" / f"{frame:010d}.pcd")
    recs = recs[default_filter_mask(recs)]
    xyz = np.column_stack([recs["x"], recs["y"], recs["z"]]).astype(np.float64)
    uv, depth, inside = project_points(xyz, calib.T_cam2_from_velo @ T_velo_from_radar_for(None), calib.K_cam2,
                                       calib.image_wh)
    rgb = preview_overlay(bgr[:, :, ::-1], uv[inside], depth[inside], radius_px=2)
    check_own_file(path, "--out", "simradar demo")
    atomic_write_bytes(path, with_png_fingerprint(encode_image(np.ascontiguousarray(rgb[:, :, ::-1])),
                                                  "simradar demo"))
    return path
