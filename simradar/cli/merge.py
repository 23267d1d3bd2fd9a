"""`simradar merge OUT`: the check-and-merge step after the shards of a conversion (:mod:`simradar.merge`)."""

from __future__ import annotations

import argparse

from simradar.cli.common import HelpFormatter

EPILOG = """examples:
  # after `simradar kitti /data/kitti_raw --shard I/16 --out /scratch/radar` for I = 0..15 (a SLURM array):
  simradar merge /scratch/radar
  # cluster/slurm_convert.sh runs the array and this step as a dependent job (docs/simradar.md)
"""


def register(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "merge",
        help="check a sharded conversion (every sweep once, same settings) and write its meta.json",
        description="Check the output tree of a conversion run as --shard I/N jobs: every shard finished, all ran "
                    "with the same settings, every sweep was converted exactly once and is whole; then write each "
                    "folder's meta.json (summary from the sidecars, as one unsharded run gives). Exit 2 with one line "
                    "naming the folder and the missing shard or sweep otherwise.",
        epilog=EPILOG,
        formatter_class=HelpFormatter,
    )
    p.add_argument("out", metavar="OUT", help="the --out of the shards (or the tree they wrote into)")
    p.set_defaults(run=run)
    return p


def run(args: argparse.Namespace) -> int:
    from simradar.merge import merge_shards

    results = merge_shards(args.out)
    for r in results:
        print(f"simradar merge: {r.meta_path}: {r.sweeps} sweeps from {r.shards} shards")
    print(f"simradar merge: {len(results)} folder(s), {sum(r.sweeps for r in results)} sweeps, each converted once")
    return 0
