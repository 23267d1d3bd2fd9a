"""Fit the unlabelled-structure RCS law's sigma0 on real nuScenes scenes, by the rule declared before its first run.

    python studies/ars408_fields/fit_structure.py DATAROOT [DATAROOT ...] [--grid -15,-10,-5,0,2.5,5,7.5,10]
                                                  [--json PATH]

Each DATAROOT (a nuScenes root with real RADAR_FRONT, as for ``simradar fidelity``) is converted with the default
config but for ``detection.unknown_rcs_model`` and ``detection.structure_sigma0_db``: once with the first model (point
targets, the reference row) and once per grid value of the "extent" law; every conversion gets the 12 checks of
``simradar stats --check``. Rule (declared 2026-12-24 before the first run): among the grid values that pass all 12
checks on every given scene, the one with the smallest max over scenes of max(count [1] / 0.25, RCS KS [12] / 0.25),
the two checks sigma0 moves most directly. Give it the scenes to fit on only; the scenes left to check on go to
``simradar fidelity`` afterwards, once. The package's 5 dB was selected on scene-0523 alone
(docs/radar-model.md, change 3).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from r4dyn.study.stages import user_exit
from simradar.io.atomic import atomic_write_text

DEFAULT_GRID = (-15.0, -10.0, -5.0, 0.0, 2.5, 5.0, 7.5, 10.0)
COUNT, RCS_KS = 0, 11  # indices of the two selection checks among the 12
SHOWN = ((0, "count [1]"), (2, "raw [3]"), (5, "invalid [6]"), (7, "in-box [8]"), (8, "LiDAR [9]"),
         (9, "range [10]"), (11, "RCS KS [12]"))


def select_sigma0(rows: list[dict]) -> float | None:
    """The declared rule over ``rows`` ({"model", "sigma0", "scenes": [{"checks": [12 check dicts]}]}): the extent
    row passing every check on every scene with the smallest max(count / tol, RCS KS / tol); None when none passes."""
    best, best_score = None, float("inf")
    for row in rows:
        if row["model"] != "extent":
            continue
        if not all(c["passed"] for sc in row["scenes"] for c in sc["checks"]):
            continue
        score = max(max(sc["checks"][COUNT]["value"] / sc["checks"][COUNT]["tolerance"],
                        sc["checks"][RCS_KS]["value"] / sc["checks"][RCS_KS]["tolerance"]) for sc in row["scenes"])
        if score < best_score:
            best, best_score = row["sigma0"], score
    return best


def parse_grid(text: str) -> tuple[float, ...]:
    try:
        grid = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise user_exit(f"fit_structure: --grid must be comma-separated dB values, got {text!r}") from None
    if not grid or any(not (-60.0 <= v <= 40.0) for v in grid):
        raise user_exit(f"fit_structure: --grid values must lie in [-60, 40] dB, got {text!r}")
    return grid


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dataroots", nargs="+", metavar="DATAROOT[:VERSION]", help="the scenes to fit on")
    ap.add_argument("--grid", default=",".join(f"{v:g}" for v in DEFAULT_GRID), help="sigma0 values (dB)")
    ap.add_argument("--json", default=None, metavar="PATH", help="also write every row as JSON")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    grid = parse_grid(args.grid)

    from simradar.cli.fidelity import _root_and_version, scene_checks
    from simradar.errors import UserError

    roots = []
    for text in args.dataroots:
        try:
            roots.append(_root_and_version(text))
        except UserError as e:
            raise user_exit(f"fit_structure: {e}") from None
    rows = []
    for model, sigma0 in (("point", None), *(("extent", v) for v in grid)):
        change = {"unknown_rcs_model": model} | ({} if sigma0 is None else {"structure_sigma0_db": sigma0})
        scenes = []
        for root, version in roots:
            with tempfile.TemporaryDirectory(prefix="fit_structure_") as work:
                scenes.append({"scene": root.resolve().name,
                               "checks": scene_checks(root, version, Path(work), args.seed, detection=change)})
        rows.append({"model": model, "sigma0": sigma0, "scenes": scenes})
        print(f"fit_structure: {model} {'' if sigma0 is None else f'{sigma0:g} dB'} done", file=sys.stderr)
    selected = select_sigma0(rows)
    head = ["law", "scene", "passed", *(name for _, name in SHOWN)]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for row in rows:
        law = "point target (first model)" if row["model"] == "point" else f"extent, sigma0 {row['sigma0']:g} dB"
        if row["model"] == "extent" and row["sigma0"] == selected:
            law += " (selected)"
        for sc in row["scenes"]:
            c = sc["checks"]
            cells = [f"{c[i]['value']:.3f}" + ("" if c[i]["passed"] else "!") for i, _ in SHOWN]
            print(f"| {law} | {sc['scene']} | {sum(x['passed'] for x in c)}/12 | " + " | ".join(cells) + " |")
    print(f"selected sigma0: {'none passes every check' if selected is None else f'{selected:g} dB'}")
    if args.json:
        atomic_write_text(Path(args.json), json.dumps({"rows": rows, "selected": selected}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
