"""What the radar phase does to a model that has learned the scale: r4dyn-l forked from the study's baseline.

    python studies/synthetic/radar_phase.py [--work /tmp/r4dyn-study-quick] [--report PATH]

Runs on the work folder of a finished ``run_study.py --quick`` (seed 0). Every variant starts from the same
checkpoint, the study's ``baseline`` at the radar start (75 % of the run), and trains the radar phase with one of
the readings the paper leaves open (:mod:`r4dyn.train.config`), then is evaluated on the val scenes:

- ``protocol``: the study's r4dyn-l (Adam's moments continued, L_r the mean over the supervised pixels, every
  decoder scale);
- ``fresh-adam``: a new optimiser at the radar start (``optim.radar_reset``);
- ``image-normalised``: L_r divided by every pixel (``loss.radar.normalisation: image``);
- ``full-scale-only``: L_r on the full-resolution depth only (``loss.radar.scales: full``);
- ``radar-x4``: the radar phase four times as long at the radar lr (the run extended from 4 to 7 epochs; the
  schedule before the fork is the same).

Before the variants it measures, on the training frames at the fork, the predicted depth, the radar target of the
depth-gradient preservation and the dense ground truth at the supervised pixels: is the supervision pointing the
right way? Diagnostics of one seed on the quick world: they explain the study's numbers, they are no claim.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from r4dyn.study.fork import dense_gt_m, radar_fork
from r4dyn.study.synthetic import VERSION

HERE = Path(__file__).resolve().parent

VARIANTS = {
    "protocol": {},
    "fresh-adam": {"optim.radar_reset": True},
    "image-normalised": {"loss.radar.normalisation": "image"},
    "full-scale-only": {"loss.radar.scales": "full"},
    "radar-x4": {"schedule.epochs": 7, "schedule.radar_lr_step_epochs": 4},
}


def supervision_check(ckpt: Path, root: Path, cfg) -> dict:
    """Medians (over frames) of prediction / GT, target / GT and radar depth / GT at the supervised pixels."""
    import numpy as np
    import torch

    from r4dyn.data import NuScenesDepth
    from r4dyn.data import sample as S
    from r4dyn.models import disp_to_depth
    from r4dyn.predict import load_depth_model
    from r4dyn.radar.targets import depth_gradient_target

    net, _ = load_depth_model(ckpt)
    ds = NuScenesDepth(root, VERSION, spec=cfg.data.replace(augment=False))
    rows = []
    for i in range(0, len(ds), 4):
        it = ds[i]
        if not it[S.RADAR_MASK].any():
            continue
        with torch.no_grad():
            depth = disp_to_depth(net(it[S.IMAGE][None], it.get(S.RADAR_IMAGE))[("disp", 0)])[1]
        target, mask = depth_gradient_target(depth, it[S.RADAR_SOURCE_PIXEL][None], it[S.RADAR_DEPTH][None],
                                             it[S.RADAR_MASK][None])
        gt = dense_gt_m(ds, it[S.SAMPLE_TOKEN], cfg.data.size_wh)
        m = mask[0, 0].numpy() & (gt > 0)
        if m.sum() == 0:
            continue
        g = gt[m]
        rows.append((m.sum(), np.median(depth[0, 0].numpy()[m] / g), np.median(target[0, 0].numpy()[m] / g),
                     np.median(it[S.RADAR_DEPTH].numpy()[m] / g)))
    r = np.asarray(rows, dtype=np.float64)
    return {"frames": len(r), "pixels_per_frame": float(r[:, 0].mean()),
            "prediction_over_gt": float(np.median(r[:, 1])), "target_over_gt": float(np.median(r[:, 2])),
            "radar_over_gt": float(np.median(r[:, 3]))}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", default="/tmp/r4dyn-study-quick", help="work folder of a finished --quick study")
    ap.add_argument("--report", default=str(Path(__file__).resolve().parent / "RADAR-PHASE.md"))
    args = ap.parse_args(argv)
    from r4dyn.data import NuScenesDepth
    from r4dyn.data.cache import CachedItems
    from r4dyn.eval.run import evaluate, open_nuscenes
    from r4dyn.train import train
    from r4dyn.train.validate import Validator
    from simradar.io.atomic import atomic_write_text

    work = Path(args.work)
    f = radar_fork(work, "quick", "radar_phase")
    plan, root, base, fork = f.plan, f.root, f.config, f.checkpoint
    check = supervision_check(fork, root, base)
    ds = NuScenesDepth(root, VERSION, split="train", size_wh=plan.size_wh, augment=True, use_sweeps=True,
                       target_stride=plan.target_stride, radar_supervision=True, radar_input=True)
    cache = CachedItems(ds)
    val = Validator.from_nuscenes(root, VERSION, base, nusc=ds.nusc)
    nusc = open_nuscenes(root, VERSION)
    rows = {}
    for name, changes in VARIANTS.items():
        cfg = base.replace(changes)
        out = work / "radar_phase" / name
        t0 = time.perf_counter()
        if not (out / "checkpoints" / "last.ckpt").is_file():
            train(cfg, cache.with_seed(0), out, progress=False, validator=val, fork_from=fork)
        res = evaluate(out, root, VERSION, split="val", nusc=nusc, name=name)
        log = f.study.read_jsonl(out / "val_log.jsonl")
        rows[name] = {"changes": changes, "seconds": time.perf_counter() - t0, "abs_rel": res.value("all"),
                      "cars_abs_rel": res.value("all", "Cars"), "d1": res.value("all", "All", "d1"),
                      "median_ratio": log[-1]["median_ratio"], "radar_steps": log[-1]["step"] - f.step}
        print(f"[radar_phase] {name}: {rows[name]}", file=sys.stderr, flush=True)
    baseline = evaluate(work / "runs" / "baseline-s0", root, VERSION, split="val", nusc=nusc, name="baseline")
    lines = ["# The radar phase, forked from the study's baseline (diagnostics, quick world, seed 0)", "",
             f"Generated by `python studies/synthetic/radar_phase.py --work {work}`. Fork: `{fork.name}` of "
             "`baseline-s0` (the radar start, 75 % of the run). One seed on the quick world: these explain the "
             "study's numbers; they are no claim about the method.", "",
             "## Does the supervision point the right way? (training frames at the fork, supervised pixels)", "",
             f"{check['frames']} frames, {check['pixels_per_frame']:.0f} supervised pixels per frame (of "
             f"{plan.size_wh[0] * plan.size_wh[1]}); medians of the ratios to the dense ground truth:", "",
             "| prediction / GT | radar target / GT | radar depth / GT |", "|---:|---:|---:|",
             f"| {check['prediction_over_gt']:.3f} | {check['target_over_gt']:.3f} | {check['radar_over_gt']:.3f} |",
             "", "## Variants of the radar phase (val scenes, all points)", "",
             "| Variant | config change | radar steps | depth / LiDAR (val subset) | AbsRel | Cars AbsRel | δ<1.25 |",
             "|:---|:---|---:|---:|---:|---:|---:|",
             f"| baseline (no radar phase) | - | 0 | - | {baseline.value('all'):.3f} | "
             f"{baseline.value('all', 'Cars'):.3f} | {baseline.value('all', 'All', 'd1'):.3f} |"]
    for name, r in rows.items():
        change = ", ".join(f"{k}={v}" for k, v in r["changes"].items()) or "-"
        lines.append(f"| {name} | {change} | {r['radar_steps']} | {r['median_ratio']:.3f} | {r['abs_rel']:.3f} | "
                     f"{r['cars_abs_rel']:.3f} | {r['d1']:.3f} |")
    notes = Path(__file__).with_name("interpretation-radar-phase.md")
    if notes.is_file():  # written by a person after reading the numbers
        lines += ["", "## Reading", "", notes.read_text().strip()]
    atomic_write_text(Path(args.report), "\n".join(lines) + "\n")
    print(f"[radar_phase] report: {args.report}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
