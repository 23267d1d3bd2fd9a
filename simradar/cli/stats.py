"""`simradar stats A B`: compare two radar sets (folders of nuScenes radar PCDs), print a table."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from simradar.cli.common import HelpFormatter
from simradar.errors import UserError
from simradar.io.atomic import atomic_write_bytes, atomic_write_text
from simradar.io.owned import FINGERPRINT_KEY, check_own_file, refuse_input_overlap, with_png_fingerprint

EPILOG = """examples:
  # real RADAR_FRONT against a simulated set, with LiDAR / box support shares:
  simradar stats /data/nuscenes/samples/RADAR_FRONT /tmp/sim/samples/RADAR_FRONT_SIM \\
      --names real sim --nuscenes /data/nuscenes --version v1.0-mini --json /tmp/stats.json

figures: points per sweep raw and after the devkit's default filters; range (m, sqrt(x^2+y^2)),
azimuth (deg), RCS (dBsm) percentiles; dyn_prop counts and shares; share with pdh0 >= 5; with
--nuscenes the shares of points with a LiDAR point 0.3-3 m high within 1 m (bird's-eye view) and
inside an annotated box enlarged by 1 m. Distances: 1-D Wasserstein and KS statistic of range,
azimuth, RCS, points per sweep and |v_comp|.
"""


def register(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "stats",
        help="compare two radar sets (e.g. real RADAR_FRONT vs simulated)",
        description="Compare two sets of nuScenes radar PCDs: per-set figures, their difference, "
                    "distribution distances and a PNG of histograms.",
        epilog=EPILOG,
        formatter_class=HelpFormatter,
    )
    p.add_argument("a", metavar="A", help="folder of *.pcd radar sweeps (or one .pcd file)")
    p.add_argument("b", metavar="B", nargs="?", default=None,
                   help="second folder of *.pcd radar sweeps (or one .pcd file); without it: the figures and "
                        "histograms of A alone (e.g. simulated KITTI sweeps, which have no real radar to compare)")
    p.add_argument("--names", nargs=2, metavar=("NAME_A", "NAME_B"),
                   help="column names for A and B (default: the folder names)")
    p.add_argument("--nuscenes", metavar="DATAROOT",
                   help="nuScenes dataroot: adds LiDAR-support and in-box shares per set")
    p.add_argument("--version", default="v1.0-mini", metavar="V",
                   help="nuScenes table version under DATAROOT (default: %(default)s)")
    plot = p.add_mutually_exclusive_group()
    plot.add_argument("--plot", default="radar_stats.png", metavar="PNG",
                      help="write the histogram figure here (default: %(default)s in the current folder)")
    plot.add_argument("--no-plot", action="store_true", help="do not write the PNG")
    p.add_argument("--json", metavar="PATH", help="also write the figures and distances as JSON")
    p.add_argument("--no-filter", action="store_true",
                   help="use every point (skip the devkit's default radar filters)")
    p.add_argument("--check", action="store_true",
                   help="A is the real sensor, B the simulated one: also check the fidelity tolerances (counts, "
                        "their spread, field total variations, support shares, KS distances) and exit 1 when one "
                        "fails")
    p.set_defaults(run=run)
    return p


def _default_names(a: Path, b: Path) -> tuple[str, str]:
    def folder_name(p: Path) -> str:
        folder = p if p.is_dir() else p.parent
        return folder.resolve().name or str(folder)

    na, nb = folder_name(a), folder_name(b)
    if na == nb:
        return f"{na} (A)", f"{nb} (B)"
    return na, nb


def _json_safe(obj):
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_json_safe(v) for v in obj]
    return obj


TOOL = "simradar stats"


def _check_outputs(args: argparse.Namespace, inputs) -> None:
    """Before any work: --plot and --json are never an input, never a file of the user's, never one file."""
    outputs = ([] if args.no_plot else [("--plot", args.plot)]) + ([("--json", args.json)] if args.json else [])
    for option, out in outputs:
        refuse_input_overlap(out, inputs, option)
        check_own_file(out, option, TOOL)
    if len(outputs) == 2 and Path(outputs[0][1]).resolve() == Path(outputs[1][1]).resolve():
        raise UserError(f"--plot and --json name the same file {args.json}")


def run(args: argparse.Namespace) -> int:
    from simradar import stats
    from simradar.io.nuscenes import open_nuscenes

    if args.b is None:
        return _run_one(args)
    path_a, path_b = Path(args.a), Path(args.b)
    _check_outputs(args, (path_a, path_b, args.nuscenes))
    names = tuple(args.names) if args.names else _default_names(path_a, path_b)
    apply_filters = not args.no_filter
    set_a = stats.load_radar_set(path_a, names[0], apply_filters)
    set_b = stats.load_radar_set(path_b, names[1], apply_filters)

    sup_a = sup_b = None
    if args.nuscenes:
        nusc = open_nuscenes(args.nuscenes, args.version)
        sup_a = stats.nuscenes_supports(set_a, args.nuscenes, args.version, nusc=nusc)
        sup_b = stats.nuscenes_supports(set_b, args.nuscenes, args.version, nusc=nusc)
    fig_a = stats.sweep_figures(set_a, sup_a)
    fig_b = stats.sweep_figures(set_b, sup_b)
    dist = stats.distribution_distances(set_a, set_b)
    fields = stats.field_distances(set_a, set_b)

    sys.stdout.write(stats.format_table(fig_a, fig_b, dist, names, fields))
    checks = stats.fidelity_checks(fig_a, fig_b, dist, fields) if args.check else None
    if checks is not None:
        sys.stdout.write("\n" + stats.format_checks(checks))
    if not args.no_plot:
        png = Path(args.plot)
        atomic_write_bytes(png, with_png_fingerprint(stats.plot_comparison(set_a, set_b, names), TOOL))
        print(f"wrote {png}", file=sys.stderr)
    if args.json:
        doc = {
            FINGERPRINT_KEY: TOOL,
            "names": list(names),
            "inputs": [str(path_a), str(path_b)],
            "filtered": apply_filters,
            "files": [len(set_a.files), len(set_b.files)],
            "figures": {"A": fig_a, "B": fig_b},
            "distances": dist,
            "field_total_variation": fields,
        }
        if checks is not None:
            doc["checks"] = checks
        atomic_write_text(Path(args.json), json.dumps(_json_safe(doc), indent=2, allow_nan=False) + "\n")
        print(f"wrote {args.json}", file=sys.stderr)
    return 1 if checks is not None and any(c["passed"] is False for c in checks) else 0


def _run_one(args: argparse.Namespace) -> int:
    """``simradar stats A``: one set's figures (stdout), histograms (--plot) and JSON (--json)."""
    from simradar import stats
    from simradar.io.nuscenes import open_nuscenes

    if args.check:
        raise UserError("--check compares a real set A with a simulated set B: give both")
    path_a = Path(args.a)
    _check_outputs(args, (path_a, args.nuscenes))
    folder = (path_a if path_a.is_dir() else path_a.parent).resolve()
    # a KITTI radar folder is DRIVE/radar_sim/data: the drive names it
    name = args.names[0] if args.names else (folder.parent.parent.name if folder.name == "data" else folder.name)
    radar = stats.load_radar_set(path_a, name, not args.no_filter)
    support = None
    if args.nuscenes:
        support = stats.nuscenes_supports(radar, args.nuscenes, args.version,
                                          nusc=open_nuscenes(args.nuscenes, args.version))
    fig = stats.sweep_figures(radar, support)
    sys.stdout.write(stats.format_figures(fig, name))
    if not args.no_plot:
        png = Path(args.plot)
        atomic_write_bytes(png, with_png_fingerprint(stats.plot_sets([radar], [name]), TOOL))
        print(f"wrote {png}", file=sys.stderr)
    if args.json:
        doc = {FINGERPRINT_KEY: TOOL, "names": [name], "inputs": [str(path_a)], "filtered": not args.no_filter,
               "files": [len(radar.files)], "figures": {"A": fig}}
        atomic_write_text(Path(args.json), json.dumps(_json_safe(doc), indent=2, allow_nan=False) + "\n")
        print(f"wrote {args.json}", file=sys.stderr)
    return 0
