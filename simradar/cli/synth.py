"""`simradar synth`: synthetic dynamic driving scenes in the nuScenes and KITTI-raw formats."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from simradar.cli.common import HelpFormatter, seed_int
from simradar.errors import UserError

EPILOG = """Writes OUT/nuscenes/ (dataroot, version folder v1.0-synth, NuScenes(version='v1.0-synth',
dataroot=OUT/nuscenes) loads it; splits in v1.0-synth/splits.json) and/or OUT/kitti/ (KITTI raw
root, one drive per scene; pykitti.raw loads it; Monodepth2-style split files and gt_depths.npz in
OUT/kitti/splits/synth/). Dense depth and instance maps per camera frame in OUT/nuscenes/gt/ and,
for KITTI, in DRIVE/proj_depth/groundtruth/image_02/ and DRIVE/gt/instance_02/. Presets: tiny
(CI-sized: quarter resolution images, thinned LiDAR), study (576x324 images, full LiDAR), full
(real resolutions). A rerun skips finished scenes; one made with other options stops the run.

examples:
  simradar synth /tmp/synth --format nuscenes --scenes 2 --seconds 4 --preset tiny
  simradar synth /data/synth --format both --scenes 40 --seconds 20 --preset study --workers 2
  simradar synth --preview frame.png --preset full --conditions night
"""


def _conditions(text: str) -> tuple[str, ...]:
    from simradar.synth.dataset import CONDITIONS

    vals = tuple(v.strip() for v in text.split(",") if v.strip())
    bad = [v for v in vals if v not in CONDITIONS]
    if not vals or bad:
        raise argparse.ArgumentTypeError(f"conditions must be from {','.join(CONDITIONS)}, got '{text}'")
    return vals


def register(sub) -> None:
    p = sub.add_parser("synth", help="generate synthetic dynamic scenes in nuScenes / KITTI-raw format",
                       description=__doc__, epilog=EPILOG, formatter_class=HelpFormatter)
    p.add_argument("out", nargs="?", help="output folder")
    p.add_argument("--format", choices=("nuscenes", "kitti", "both"), default="nuscenes",
                   help="dataset format(s) to write; 'both' renders every scene in each")
    p.add_argument("--scenes", type=int, default=2, help="number of scenes")
    p.add_argument("--seconds", type=float, default=20.0, help="seconds per scene, 1 to 3600")
    p.add_argument("--seed", type=seed_int, default=0,
                   help="world seed: scene i uses a seed derived from it, so the same seed gives the same bytes")
    p.add_argument("--preset", choices=("tiny", "study", "full"), default="tiny",
                   help="image size and LiDAR density (see below)")
    p.add_argument("--conditions", type=_conditions, default=("clear", "rain", "night"),
                   help="comma list cycled over the scenes (default clear,rain,night)")
    p.add_argument("--test-scenes", type=int, default=0, metavar="N",
                   help="the last N scenes form a test split (never trained on or selected with); the others "
                        "split into train and val as without it (default 0)")
    p.add_argument("--workers", type=int, default=1, help="scenes rendered in parallel processes")
    p.add_argument("--overwrite", action="store_true", help="re-render finished scenes")
    p.add_argument("--preview", metavar="PNG", default=None,
                   help="render one frame with LiDAR, radar and boxes overlaid to PNG instead")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from simradar.synth.deps import require_synth_extra

    require_synth_extra("simradar synth")
    if args.preview:
        from simradar.synth.preview import write_preview

        write_preview(Path(args.preview), seed=args.seed, preset=args.preset, condition=args.conditions[0])
        print(f"simradar synth: wrote preview {args.preview}", file=sys.stderr)
        return 0
    if not args.out:
        raise UserError("give an output folder (or --preview PNG)")
    if args.scenes < 1 or args.workers < 1 or not 1.0 <= args.seconds <= 3600.0:  # nan fails the comparison
        raise UserError(f"--scenes and --workers must be >= 1 and --seconds in [1, 3600], got --scenes "
                        f"{args.scenes} --workers {args.workers} --seconds {args.seconds}")
    if not 0 <= args.test_scenes < args.scenes:
        raise UserError(f"--test-scenes must be in 0..{args.scenes - 1} (some scenes must stay for training), "
                        f"got {args.test_scenes}")
    from simradar.progress import Progress
    from simradar.synth.dataset import synthesize
    from simradar.synth.generate import samples_per_scene

    out = Path(args.out)
    t0 = time.perf_counter()
    formats = ("nuscenes", "kitti") if args.format == "both" else (args.format,)
    total = args.scenes * sum(samples_per_scene(f, args.seconds) for f in formats)
    with Progress(total, "simradar synth", "sample", every_s=10.0) as bar:
        summary = synthesize(out, args.format, args.scenes, args.seconds, args.seed, args.preset, args.conditions,
                             args.workers, args.overwrite, progress_samples=lambda n: bar.update(n - bar.done),
                             test_scenes=args.test_scenes)
    dt = time.perf_counter() - t0
    rows = [(k.replace("_", " "), v) for k, v in summary.items()] + [("time", f"{dt:.1f} s")]
    width = max(len(k) for k, _ in rows)
    print(f"simradar synth: {out}", file=sys.stderr)
    print("\n".join(f"  {k:<{width}}  {v if not isinstance(v, list) else ', '.join(v)}" for k, v in rows))
    return 0
