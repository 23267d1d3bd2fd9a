"""Where the radar phase moves the depth: per-region depth ratios on fixed training frames, every few steps.

    python studies/synthetic/radar_trace.py [--work /tmp/r4dyn-study-full] [--report PATH] [--every 6]

Runs on the work folder of a finished ``run_study.py`` (the full plan by default; ``--plan quick`` for the quick
one), seed 0. Every variant forks the study's ``baseline`` at the radar start (the checkpoint ``r4dyn-l`` forks
from) and trains the radar phase with the study's r4dyn-l config and one change:

- ``protocol``: none (the study's r4dyn-l);
- ``no-radar``: ``loss.radar.weight=0``, the control: the same fork, learning rate and data, no L_r;
- ``fresh-adam``: a new Adam at the radar start (``optim.radar_reset``): are the moments continued from the
  photometric phase what lets L_r move the unsupervised pixels?
- ``image-normalised``: L_r divided by every pixel (``loss.radar.normalisation: image``, about 11x weaker);
- ``radar-x4``: the radar phase four times as long at the radar lr (as in ``radar_phase.py``).

Every ``--every`` steps a probe runs the depth net (eval mode) on 24 fixed training frames (augmentation off) and
takes, per frame, the median of predicted / dense ground-truth depth over: the supervised pixels (W = 1), their
depth-gradient-preserving radar targets, the radar pixels r_j themselves, and the unsupervised pixels (W = 0, all,
the top third, the bottom quarter); the table gives the median over frames. It answers: does L_r move the pixels
it supervises to the radar depth, and what happens to the pixels it does not supervise? Diagnostics of one seed:
they explain the study's numbers, they are no claim about the method.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from r4dyn.study.fork import dense_gt_m, radar_fork
from r4dyn.study.synthetic import VERSION

HERE = Path(__file__).resolve().parent

VARIANTS = {
    "protocol": {},
    "no-radar": {"loss.radar.weight": 0.0},
    "fresh-adam": {"optim.radar_reset": True},
    "image-normalised": {"loss.radar.normalisation": "image"},
    "radar-x4": {"schedule.epochs": 7, "schedule.radar_lr_step_epochs": 4},
}
REGIONS = (("supervised", "W = 1"), ("target", "radar target, W = 1"), ("radar_px", "radar pixels r_j"),
           ("unsupervised", "W = 0"), ("top", "W = 0, top third"), ("road", "W = 0, bottom quarter"))
PROBE_FRAMES = 24


def probe_frames(root: Path, cfg) -> list[tuple[dict, object]]:
    """Up to PROBE_FRAMES evenly spaced training items with radar supervision, each with its dense GT (metres)."""
    from r4dyn.data import NuScenesDepth
    from r4dyn.data import sample as S

    ds = NuScenesDepth(root, VERSION, spec=cfg.data.replace(augment=False))
    out = []
    for i in range(0, len(ds), max(1, len(ds) // PROBE_FRAMES)):
        it = ds[i]
        if not it[S.RADAR_MASK].any():
            continue
        out.append((it, dense_gt_m(ds, it[S.SAMPLE_TOKEN], cfg.data.size_wh)))
    return out[:PROBE_FRAMES]


def region_ratios(depth_m, target_m, mask, source_pixel, gt_m) -> dict[str, float]:
    """Medians of depth / GT over the regions of :data:`REGIONS` for one frame ((H, W) numpy arrays, metres)."""
    import numpy as np

    h, w = depth_m.shape
    has = gt_m > 0
    med = lambda num, sel: float(np.median(num[sel] / gt_m[sel])) if sel.any() else float("nan")  # noqa: E731
    sup = mask & has
    rest = has & ~mask
    top, road = rest.copy(), rest.copy()
    top[h // 3:] = False
    road[: 3 * h // 4] = False
    r = np.unique(source_pixel[mask])
    rv, ru = r // w, r % w
    at_r = np.zeros_like(mask)
    at_r[rv, ru] = True
    return {"supervised": med(depth_m, sup), "target": med(target_m, sup), "radar_px": med(depth_m, at_r & has),
            "unsupervised": med(depth_m, rest), "top": med(depth_m, top), "road": med(depth_m, road)}


class Probe:
    """The ``validator`` hook of :func:`r4dyn.train.train`: region ratios on the probe frames (and NaN for the keys
    the run log prints)."""

    def __init__(self, frames, cfg) -> None:
        self.frames, self.cfg = frames, cfg

    def __len__(self) -> int:
        return len(self.frames)

    def __call__(self, depth_net, pose_net=None) -> dict[str, float]:
        import numpy as np
        import torch

        from r4dyn.data import sample as S
        from r4dyn.models import disp_to_depth
        from r4dyn.radar.targets import depth_gradient_target

        was = depth_net.training
        depth_net.eval()
        rows = []
        with torch.no_grad():
            for it, gt in self.frames:
                disp = depth_net(it[S.IMAGE][None], it[S.RADAR_IMAGE][None] if S.RADAR_IMAGE in it else None)
                depth = disp_to_depth(disp[("disp", 0)].float(), self.cfg.model.min_depth, self.cfg.model.max_depth)[1]
                target, mask = depth_gradient_target(depth, it[S.RADAR_SOURCE_PIXEL][None], it[S.RADAR_DEPTH][None],
                                                     it[S.RADAR_MASK][None])
                rows.append(region_ratios(depth[0, 0].numpy(), target[0, 0].numpy(), mask[0, 0].numpy(),
                                          it[S.RADAR_SOURCE_PIXEL].numpy(), gt))
        depth_net.train(was)
        out = {k: float(np.nanmedian([r[k] for r in rows])) for k, _ in REGIONS}
        nan = float("nan")
        return {**out, "median_ratio": out["unsupervised"], "abs_rel": nan, "abs_rel_median_scaled": nan, "d1": nan,
                "top_farther_share": nan}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", default="/tmp/r4dyn-study-full", help="work folder of a finished study")
    ap.add_argument("--plan", default="full", choices=("full", "quick"), help="the study plan of --work")
    ap.add_argument("--report", default=str(Path(__file__).resolve().parent / "RADAR-TRACE.md"))
    ap.add_argument("--every", type=int, default=6, help="probe every N steps (default 6)")
    args = ap.parse_args(argv)

    from r4dyn.data import NuScenesDepth
    from r4dyn.predict import load_depth_model
    from r4dyn.train import train
    from simradar.io.atomic import atomic_write_text

    work = Path(args.work)
    f = radar_fork(work, args.plan, "radar_trace")
    plan, root, fork_at, fork = f.plan, f.root, f.step, f.checkpoint
    base = f.config.replace({"run.val_every": args.every})
    frames = probe_frames(root, base)
    ds = NuScenesDepth(root, VERSION, split="train", size_wh=plan.size_wh, augment=True, use_sweeps=True,
                       target_stride=plan.target_stride, radar_supervision=True, radar_input=True)
    traces = {}
    for name, changes in VARIANTS.items():
        cfg = base.replace(changes)
        out = work / "radar_trace" / name
        if not (out / "checkpoints" / "last.ckpt").is_file():
            train(cfg, ds, out, progress=False, validator=Probe(frames, cfg), fork_from=fork)
        log = f.study.read_jsonl(out / "val_log.jsonl")
        traces[name] = [r for r in log if r["step"] > fork_at and "supervised" in r]  # not the parent's records
        print(f"[radar_trace] {name}: {len(traces[name])} probes", file=sys.stderr, flush=True)
    at_fork = Probe(frames, base)(load_depth_model(fork)[0])
    lines = [f"# The radar phase, step by step ({plan.name} world, seed 0, training frames)", "",
             f"Generated by `python studies/synthetic/radar_trace.py --work {work} --plan {plan.name}`. Fork: "
             f"`{fork.name}` of `baseline-s0` (step {fork_at}, the radar start). Medians over {len(frames)} fixed "
             "training frames of predicted / dense ground-truth depth per region (W: the radar supervision mask). "
             "Diagnostics of one seed; no claim about the method.", ""]
    head = "| step | " + " | ".join(title for _, title in REGIONS) + " |"
    rule = "|---:|" + "---:|" * len(REGIONS)
    fmt = lambda rec: " | ".join(f"{rec[k]:.3f}" for k, _ in REGIONS)  # noqa: E731
    for name, trace in traces.items():
        change = ", ".join(f"{k}={v}" for k, v in VARIANTS[name].items()) or "the study's r4dyn-l"
        lines += [f"## {name} ({change})", "", head, rule, f"| {fork_at} (fork) | {fmt(at_fork)} |"]
        shown = trace if len(trace) <= 12 else trace[2::3]  # long runs: every third probe
        lines += [f"| {rec['step']} | {fmt(rec)} |" for rec in shown]
        lines.append("")
    notes = Path(__file__).with_name("interpretation-radar-trace.md")
    if notes.is_file():  # written by a person after reading the numbers
        lines += ["## Reading", "", notes.read_text().strip(), ""]
    atomic_write_text(Path(args.report), "\n".join(lines).rstrip() + "\n")
    atomic_write_text(work / "radar_trace" / "traces.json", json.dumps({"fork": at_fork, **traces}, indent=1))
    print(f"[radar_trace] report: {args.report}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
