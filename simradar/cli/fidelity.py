"""`simradar fidelity ROOT [ROOT ...]`: the fidelity checks of `simradar stats --check` on several real nuScenes
scenes, one row per scene, with the same config for all (no per-scene setting)."""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from simradar.cli.common import HelpFormatter, check_fields_file

EPILOG = """examples:
  simradar fidelity ../shared/data/nuscenes-scene-0523 /data/nuscenes-scene-0916 --fitted nuscenes-scene-0523

Each ROOT is a nuScenes dataroot with real RADAR_FRONT key frames (its one table set, or ROOT:VERSION). Every
scene is converted with `simradar nuscenes`' default into a temporary folder, then its real RADAR_FRONT is
compared with the simulated one (the LiDAR-support and in-box shares from the scene's own tables). --fitted names
the scenes the sensor model was fitted on; the others are marked "checked only": the model's claim to generalise
rests on those rows.
"""


def register(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "fidelity",
        help="the fidelity checks on several real nuScenes scenes, one row each",
        description="Convert each real nuScenes scene with the default config and check the simulated RADAR_FRONT "
                    "against the real one (the 12 checks of `simradar stats --check`): one table, one row per "
                    "scene, the scenes the model was fitted on marked. Exit 1 when a check fails on a scene the "
                    "model was only checked on.",
        epilog=EPILOG,
        formatter_class=HelpFormatter,
    )
    p.add_argument("roots", nargs="+", metavar="ROOT[:VERSION]", help="nuScenes dataroots with real RADAR_FRONT")
    p.add_argument("--fitted", nargs="*", default=[], metavar="NAME",
                   help="folder names of the roots the sensor model was fitted on (marked in the table)")
    p.add_argument("--json", default=None, metavar="PATH", help="also write the table as JSON")
    p.add_argument("--seed", type=int, default=0, help="the conversion's seed (default 0)")
    p.add_argument("--fields", default="", metavar="JSON",
                   help="field tables and validity model to simulate with, a file of studies/ars408_fields/measure.py "
                        "(default the package's); for a leave-one-out check, the same file for every scene")
    p.set_defaults(run=run)
    return p


def _root_and_version(text: str) -> tuple[Path, str]:
    from simradar.errors import UserError
    from simradar.io.nuscenes import table_versions

    root, sep, version = text.partition(":")
    path = Path(root)
    if not path.is_dir():
        raise UserError("dataroot not found", path)
    if sep:
        return path, version
    found = table_versions(path)
    if len(found) != 1:
        raise UserError(f"holds {len(found)} table sets ({', '.join(found) or 'none'}): name one as ROOT:VERSION", path)
    return path, found[0]


def scene_checks(root: Path, version: str, work: Path, seed: int, fields_file: str = "",
                 detection: dict | None = None) -> list[dict]:
    """The fidelity checks of one scene (real RADAR_FRONT key frames against the default simulation; with
    ``fields_file``, its field tables and validity model instead of the package's; ``detection``, DetectionConfig
    fields changed from the default, as a fit of them does: ``studies/ars408_fields/fit_structure.py``)."""
    from simradar import stats
    from simradar.config import with_changes
    from simradar.convert import convert_nuscenes, nuscenes_default_config
    from simradar.io.nuscenes import open_nuscenes

    cfg = with_changes(nuscenes_default_config(), seed=seed, measurement={"fields_file": fields_file},
                       detection=detection or {})
    convert_nuscenes(root, version, cfg, out=work, key_frames_only=True, tables=None, progress=False)
    real = stats.load_radar_set(root / "samples" / "RADAR_FRONT", "real", True)
    sim = stats.load_radar_set(work / "samples" / "RADAR_FRONT_SIM", "sim", True)
    nusc = open_nuscenes(root, version)
    fig_real = stats.sweep_figures(real, stats.nuscenes_supports(real, root, version, nusc=nusc))
    fig_sim = stats.sweep_figures(sim, stats.nuscenes_supports(sim, root, version, nusc=nusc))
    return stats.fidelity_checks(fig_real, fig_sim, stats.distribution_distances(real, sim),
                                 stats.field_distances(real, sim))


def format_rows(rows: list[dict]) -> str:
    """One line per scene: name, fitted / checked only, passed of total, then each check's value (``!`` where it
    fails its tolerance, ``?`` where it cannot be measured); the checks' names under the table."""
    checks = [c["check"] for c in rows[0]["checks"]]
    table = [["scene", "role", "passed", *(f"[{i + 1}]" for i in range(len(checks)))]]
    for r in rows:
        cells = [f"{c['value']:.3f}" + {True: "", False: "!", None: "?"}[c["passed"]]
                 if c["value"] == c["value"] else "n/a" for c in r["checks"]]
        n = sum(c["passed"] is not False for c in r["checks"])
        table.append([r["scene"], r["role"], f"{n}/{len(r['checks'])}", *cells])
    widths = [max(len(row[i]) for row in table) for i in range(len(table[0]))]
    out = ["  ".join(cell.ljust(w) if i < 2 else cell.rjust(w) for i, (cell, w) in enumerate(zip(row, widths,
                                                                                              strict=True)))
           for row in table]
    out.append("")
    out += [f"[{i + 1}] {name}" for i, name in enumerate(checks)]
    out.append("! fails its tolerance; ? not measurable")
    return "\n".join(out) + "\n"


def run(args: argparse.Namespace) -> int:
    from simradar.errors import UserError
    from simradar.io.atomic import atomic_write_text
    from simradar.io.owned import FINGERPRINT_KEY, check_own_file

    if args.json:
        check_own_file(args.json, "--json", "simradar fidelity")
    check_fields_file(args.fields, "--fields")
    scenes = [_root_and_version(t) for t in args.roots]
    names = [root.resolve().name for root, _ in scenes]
    unknown = sorted(set(args.fitted) - set(names))
    if unknown:
        raise UserError(f"--fitted names {', '.join(unknown)}, which is not one of the roots ({', '.join(names)})")
    rows = []
    with tempfile.TemporaryDirectory(prefix="simradar_fidelity_") as tmp:
        for (root, version), name in zip(scenes, names, strict=True):
            print(f"simradar fidelity: {name} ({version}) ...", file=sys.stderr)
            checks = scene_checks(root, version, Path(tmp) / name, args.seed, args.fields)
            rows.append({"scene": name, "version": version, "role": "fitted" if name in args.fitted
                         else "checked only", "checks": checks})
    sys.stdout.write(format_rows(rows))
    if args.json:
        doc = {FINGERPRINT_KEY: "simradar fidelity", "seed": args.seed, "fields": args.fields or None, "rows": rows}
        atomic_write_text(Path(args.json), json.dumps(doc, indent=1, default=float) + "\n")
    failed = [r["scene"] for r in rows if r["role"] == "checked only" and any(c["passed"] is False
                                                                             for c in r["checks"])]
    return 1 if failed else 0
