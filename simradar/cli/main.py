"""`simradar` entry point: one sub-command per module in this package."""

from __future__ import annotations

import argparse
import sys

from simradar import __version__
from simradar.cli.common import HelpFormatter
from simradar.errors import run_with_boundary

# Each module defines register(subparsers) that adds its parser with set_defaults(run=...).
_COMMANDS = ("demo", "fidelity", "kitti", "merge", "nuscenes", "stats", "synth")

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
        formatter_class=HelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"simradar {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _COMMANDS:
        importlib.import_module(f"simradar.cli.{name}").register(sub)
    return parser


def join_negative_values(argv: list[str]) -> list[str]:
    """``--density -1%`` -> ``--density=-1%``: argparse reads a value starting with '-' that is not a plain number as
    an option and says "expected one argument"; joined, the option's own check explains what is wrong."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a.startswith("--") and "=" not in a and i + 1 < len(argv) and len(argv[i + 1]) > 1 \
                and argv[i + 1][0] == "-" and (argv[i + 1][1].isdigit() or argv[i + 1][1] == "."):
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(join_negative_values(list(sys.argv[1:] if argv is None else argv)))
    if not getattr(args, "run", None):
        parser.print_help()
        return 2
    return run_with_boundary(f"simradar {args.command}", lambda: args.run(args),
                             interrupted="interrupted; finished frames are kept, rerun to resume")


if __name__ == "__main__":
    sys.exit(main())
