"""`r4dyn` entry point. The training and evaluation commands arrive with the training-stack issue;
until then this only reports its version and says so, instead of pretending to train."""

from __future__ import annotations

import argparse
import sys

from r4dyn import __version__


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="r4dyn", description="R4Dyn training and evaluation (in progress).")
    parser.add_argument("--version", action="version", version=f"r4dyn {__version__}")
    parser.parse_args(argv)
    print("r4dyn: no sub-commands yet; the training stack is not implemented in this version.", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
