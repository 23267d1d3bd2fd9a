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
    return 0
