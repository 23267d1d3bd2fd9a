"""nuScenes -> KITTI transfer study (the paper's table 9): ``python transfer/eval_kitti.py --kitti-root ROOT ...``.

Runs nuScenes-trained checkpoints on KITTI raw without fine-tuning: image_02 cropped to the nuScenes aspect
(SPEC.md section 4, intrinsics adjusted), pseudo-radar from ``simradar kitti`` for radar-input checkpoints
(generated on the fly into OUT/radar/<setting>/ unless --radar-dir is given), velodyne ground truth <= 80 m on the
cropped area. Prints table 9 (markdown) and writes OUT/table.md, OUT/metrics.json, OUT/qualitative.png and, with
--sweep, OUT/sweep.{json,md,png}. Details: r4dyn/transfer/study.py, run.py, groundtruth.py.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from simradar.cli.common import seed_int
from simradar.errors import run_with_boundary

EPILOG = """examples:
  python transfer/eval_kitti.py --kitti-root /data/kitti_raw --checkpoints md2.ckpt r4dyn_li.ckpt
  python transfer/eval_kitti.py --kitti-root /data/kitti_raw --checkpoints md2.ckpt r4dyn_li.ckpt \\
      --split eigen_zhou_val --split-dir monodepth2/splits --out runs/kitti_transfer
  python transfer/eval_kitti.py --kitti-root /data/kitti_raw --checkpoints md2.ckpt r4dyn_li.ckpt --max-frames 200 \\
      --sweep density=0.01%,0.03%,0.06%,0.12% ghosts=0,0.1,0.3 see-through=0,0.1,0.3

The first checkpoint is the baseline of the 'rel. impr.' column. Median scaling follows each checkpoint's config
field median_scaling (on in the monodepth2 preset). `r4dyn transfer` takes the same options.
--radar-dir takes a tree written by `simradar kitti ROOT --out DIR` (or ROOT itself for in-tree radar_sim/).
"""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2)."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"eval_kitti: error: {message}\n")


def _int_at_least(minimum: int, what: str):
    """An argparse type: an integer >= ``minimum`` (``what`` names the rule in the message)."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            v = minimum - 1
        if v < minimum:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return v

    return parse


def _kitti_data(text: str) -> Path:
    """``kitti:ROOT`` (r4dyn's --data spelling) -> ROOT."""
    kind, sep, root = text.partition(":")
    if kind != "kitti" or not sep or not root:
        raise argparse.ArgumentTypeError(f"expected kitti:ROOT, got {text!r}")
    return Path(root)


_positive_int = _int_at_least(1, "a positive integer")
_count = _int_at_least(0, "an integer >= 0")


def build_parser() -> argparse.ArgumentParser:
    from simradar.cli.common import HelpFormatter

    p = _Parser(prog="eval_kitti.py", description=__doc__, epilog=EPILOG, formatter_class=HelpFormatter)
    add_arguments(p)
    return p


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The study's options on ``p`` (this script's parser and the ``r4dyn transfer`` subcommand share them)."""
    from r4dyn.transfer.frames import SPLITS
    from simradar.cli.common import fraction, parse_density

    root = p.add_mutually_exclusive_group(required=True)
    root.add_argument("--kitti-root", type=Path, help="KITTI raw root (holding YYYY_MM_DD/)")
    root.add_argument("--data", type=_kitti_data, dest="kitti_root", metavar="kitti:ROOT",
                      help="the same, in the --data spelling of r4dyn train / eval / viz")
    p.add_argument("--checkpoints", required=True, nargs="+", type=Path, metavar="CKPT",
                   help="nuScenes-trained checkpoints or run directories; the first is the baseline")
    sel = p.add_mutually_exclusive_group()
    sel.add_argument("--files", type=Path, default=None, metavar="LIST",
                     help="split file, lines 'DATE/DRIVE_sync FRAME l' (default: every usable frame)")
    sel.add_argument("--split", choices=tuple(SPLITS), default=None, help="a named split read from --split-dir")
    p.add_argument("--split-dir", type=Path, default=None, help="folder with the split files (Monodepth2 splits/)")
    p.add_argument("--max-frames", type=_positive_int, default=None, metavar="N",
                   help="evaluate at most N frames, evenly spaced over the selection")
    r = p.add_argument_group("pseudo-radar")
    r.add_argument("--density", type=parse_density, default=None, metavar="P%",
                   help="radar density in %% of the 576x320 reference view (default 0.03%%)")
    r.add_argument("--ghosts", type=fraction, default=None, metavar="F", help="ghost fraction (simradar default)")
    r.add_argument("--see-through", type=fraction, default=None, metavar="F",
                   help="see-through fraction (simradar default)")
    r.add_argument("--seed", type=seed_int, default=0, help="simulator seed (default 0; checked before any work)")
    r.add_argument("--radar-dir", type=Path, default=None, metavar="DIR",
                   help="existing pseudo-radar tree (`simradar kitti ROOT --out DIR`) instead of generating it")
    r.add_argument("--workers", type=_positive_int, default=1, help="simradar worker processes (default 1)")
    p.add_argument("--sweep", nargs="+", default=[], metavar="KNOB=V1,V2",
                   help="robustness sweep over density, ghosts, see-through (one knob at a time)")
    p.add_argument("--figure", type=_count, default=3, metavar="N",
                   help="frames in qualitative.png (0: none; default 3)")
    p.add_argument("--out", type=Path, default=Path("kitti_transfer"), help="output folder (default ./kitti_transfer)")


def run(args: argparse.Namespace) -> int:
    """Run the study from parsed options (errors propagate: the caller's error boundary reports them)."""
    from r4dyn.transfer.study import StudyOptions, run_study
    from r4dyn.transfer.sweep import parse_sweep

    opts = StudyOptions(kitti_root=args.kitti_root, checkpoints=list(args.checkpoints), out=args.out,
                        files=args.files, split=args.split, split_dir=args.split_dir, max_frames=args.max_frames,
                        density=args.density, ghosts=args.ghosts, see_through=args.see_through, seed=args.seed,
                        radar_dir=args.radar_dir, sweep=parse_sweep(args.sweep), figure=args.figure,
                        workers=args.workers, progress=True)
    run_study(opts)
    return 0


#: What Ctrl-C leaves behind, for the error boundary.
INTERRUPTED = "interrupted; pseudo-radar already written is kept, rerun to resume"


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)  # before the heavy imports: --help and usage errors stay fast
    return run_with_boundary("eval_kitti", lambda: run(args), interrupted=INTERRUPTED)


if __name__ == "__main__":
    sys.exit(main())
