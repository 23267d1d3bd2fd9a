"""`simradar` entry point: one sub-command per module in this package."""

from __future__ import annotations

import argparse
import sys

from simradar import __version__
from simradar.errors import UserError

# Each module defines register(subparsers) that adds its parser with set_defaults(run=...).
_COMMANDS = ("demo", "kitti", "nuscenes", "stats", "synth")

EPILOG = """examples:
  simradar kitti /data/kitti_raw --density 0.03%
  simradar nuscenes /data/nuscenes --version v1.0-mini --out /tmp/sim
  simradar stats /data/nuscenes/samples/RADAR_FRONT /tmp/sim/samples/RADAR_FRONT_SIM
"""


def build_parser() -> argparse.ArgumentParser:
    import importlib

    parser = argparse.ArgumentParser(
        prog="simradar",
        description="Simulate automotive radar (nuScenes RADAR_FRONT format) from LiDAR.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"simradar {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _COMMANDS:
        importlib.import_module(f"simradar.cli.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "run", None):
        parser.print_help()
        return 2
    try:
        return int(args.run(args) or 0)
    except UserError as e:
        print(f"simradar {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("simradar: interrupted; finished frames are kept, rerun to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
