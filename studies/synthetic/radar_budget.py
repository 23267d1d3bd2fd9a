"""Does a baseline trained longer keep its scale through the radar phase? r4dyn-l at the paper's epoch count.

    python studies/synthetic/radar_budget.py [--work /tmp/r4dyn-study-full] [--epochs 40 ...]
        [--radar-weights W ...] [--faithful] [--sizes WxH ...] [--no-automask] [--report PATH]

The study trains 4 epochs (the paper: 40) and r4dyn-l forks ``baseline`` after 3 (162 steps on the full world):
there its radar phase shrinks the depth of everything it does not supervise (``RADAR-TRACE.md``). The paper
starts the radar loss on a model trained 30 epochs. This diagnostic runs, on the full study's world and seed,
``baseline`` and its ``r4dyn-l`` fork with the study's config at each ``--epochs`` E (the paper's schedule in
proportion, :func:`r4dyn.train.config.paper_schedule`; E = 40 is the paper's own: lr halved every 10 epochs, radar
from epoch 30 at 1e-5, halved after 8), evaluates both on the val scenes and applies the study's scale check. The
study's own 4-epoch runs are the first row. Nothing else changes (data, resolution, batch, initialisation, loss
weights), so the rows differ in training length only. One seed: a diagnostic of the study's failure, no claim.

``--radar-weights W ...`` adds, at the longest length, forks of the same baseline checkpoint with L_r weighted W
instead of the paper's lambda_3 = 0.2: a sensitivity diagnostic of how strongly L_r pulls against the photometric
and velocity losses, not a change of the protocol (the study keeps 0.2).

``--faithful`` adds, at the longest length, the study's ablation ``baseline-faithful`` (Monodepth2's initialisation,
no scale-aware start) trained for the whole run: does the longer budget escape the trap the study's 4 epochs stay
in (depth at ~2 % of the true scale)?

``--sizes WxH ...`` adds rows at the study's 4 epochs with another network input size (e.g. 320x192, the GPU
plan's): does a network that sees the cars with more pixels keep the scale through the radar phase? Everything
else is the study's (data, batch, initialisation, loss weights, schedule); the evaluation is on the Monodepth2
protocol (ground truth at the camera's resolution), so the rows compare across sizes.

``--no-automask`` adds a row at the study's 4 epochs with Monodepth2's automask off in baseline and r4dyn-l: the
automask keeps fewer pixels in L_p during the radar phase; is that what lets the shrink go unpunished?

Resumable: finished trainings and evaluations are stamped in ``WORK/radar_budget/<row>/`` (``e40``,
``e4-320x192``, ``e4-no-automask``; each training also resumes from its last checkpoint).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import r4dyn.study as study
from r4dyn.study.stages import user_exit
from r4dyn.study.synthetic import VERSION
from simradar.cli.common import parse_size

HERE = Path(__file__).resolve().parent

SEED = 0


def log(msg: str) -> None:
    print(f"[radar_budget] {msg}", file=sys.stderr, flush=True)


def record_at(records: list[dict], step: int) -> dict | None:
    """The last validation record at or before ``step`` (None when there is none)."""
    before = [r for r in records if r["step"] <= step]
    return before[-1] if before else None


def summary(res, check: tuple[bool, str]) -> dict:
    """The figures one row of the report shows, from a run's val :class:`Results` and its scale check."""
    return {"d1": res.value("all", "All", "d1"), "abs_rel": res.value("all"), "cars_abs_rel": res.value("all", "Cars"),
            "top_farther_share": float((res.info.get("structure") or {}).get("top_farther_share", float("nan"))),
            "passes": bool(check[0]), "problems": check[1]}


def weight_run(weight: float) -> str:
    """The run name of an r4dyn-l fork with ``loss.radar.weight = weight``."""
    return f"r4dyn-l-w{weight:g}"


@dataclasses.dataclass(frozen=True)
class Row:
    """One row of the report: ``baseline`` and its ``r4dyn-l`` fork trained ``epochs`` at ``size_wh`` (network
    input, pixels), with Monodepth2's automask on or off (in both runs)."""

    epochs: int
    size_wh: tuple[int, int]
    automask: bool = True

    def folder(self, study_wh: tuple[int, int]) -> str:
        """The folder of its runs under ``WORK/radar_budget/``: ``e<E>``, then ``-<W>x<H>`` at another input size
        than the study's and ``-no-automask``."""
        size = "" if tuple(self.size_wh) == tuple(study_wh) else f"-{self.size_wh[0]}x{self.size_wh[1]}"
        return f"e{self.epochs}{size}" + ("" if self.automask else "-no-automask")

    def label(self, study_wh: tuple[int, int], unit: str = "") -> str:
        """How the report names it: ``40``, ``4 at 320x192``, ``4, no automask`` (``unit`` after the epochs)."""
        size = "" if tuple(self.size_wh) == tuple(study_wh) else f" at {self.size_wh[0]}x{self.size_wh[1]}"
        return f"{self.epochs}{unit}{size}" + ("" if self.automask else ", no automask")


def train_pair(study, plan, work: Path, out: Path, forward_m: float, weights: tuple[float, ...] = (),
               faithful: bool = False, automask: bool = True) -> dict:
    """``baseline`` (to its fork step, then to the end), ``r4dyn-l`` forked from it, one fork per radar loss
    weight in ``weights`` and with ``faithful`` the study's ablation (its own run); ``automask=False`` switches
    Monodepth2's automask off in baseline and r4dyn-l. Returns the step counts."""
    from r4dyn.data import NuScenesDepth
    from r4dyn.data.cache import CachedItems
    from r4dyn.train.loop import steps_per_epoch
    from r4dyn.train.validate import Validator

    root = work / "data" / "nuscenes"
    cfg_b = study.study_config(plan, "baseline", SEED, forward_m).replace({"loss.automask": automask})
    cfg_l = study.study_config(plan, "r4dyn-l", SEED, forward_m).replace({"loss.automask": automask})
    ds = NuScenesDepth(root, VERSION, split="train", size_wh=plan.size_wh, augment=True, use_sweeps=True,
                       target_stride=plan.target_stride, radar_supervision=True, radar_input=False)
    spe = steps_per_epoch(len(ds), plan.batch_size)
    fork_step, total = cfg_l.schedule.radar_start_epoch * spe, plan.epochs * spe
    info = {"steps_per_epoch": spe, "fork_step": fork_step, "total_steps": total}
    stamp = out / "trained.json"
    if stamp.is_file():
        done = json.loads(stamp.read_text())
        if set(done.get("weights", [])) >= set(weights) and (done.get("faithful", False) or not faithful):
            return done
    cache = CachedItems(ds)
    cache.fill()
    val = Validator.from_nuscenes(root, VERSION, cfg_b, nusc=ds.nusc)
    runs = {m: out / "runs" / study.run_name(m, SEED)
            for m in ("baseline", "r4dyn-l", *map(weight_run, weights), study.ABLATION)}

    def finished(run: Path) -> bool:
        records = study.read_jsonl(run / "train_log.jsonl")
        return bool(records) and records[-1]["step"] >= total

    t0 = time.perf_counter()
    fork = study.train_until(cfg_b, cache.with_seed(SEED), runs["baseline"], plan.device, val, fork_step,
                             before=lambda: log(f"baseline: steps 1-{fork_step} of {total} (r4dyn-l forks there)"))
    forks = [("r4dyn-l", cfg_l)] + [(weight_run(w), cfg_l.replace({"loss.radar.weight": float(w)})) for w in weights]
    for name, cfg in forks:
        run = runs[name]
        if finished(run):
            continue
        log(f"{name}: forked at step {fork_step}, to {total}")
        study.train_resuming(cfg, cache.with_seed(SEED), run, plan.device, val, fork_from=fork)
    if not finished(runs["baseline"]):
        log(f"baseline: steps {fork_step + 1}-{total}")
        study.train_resuming(cfg_b, cache.with_seed(SEED), runs["baseline"], plan.device, val)
    if faithful and not finished(runs[study.ABLATION]):
        log(f"{study.ABLATION}: steps 1-{total} (Monodepth2's initialisation)")
        study.train_resuming(study.study_config(plan, study.ABLATION, SEED, forward_m), cache.with_seed(SEED),
                             runs[study.ABLATION], plan.device, val)
    from simradar.io.atomic import atomic_write_text

    before = json.loads(stamp.read_text()) if stamp.is_file() else {}  # an earlier call trained other forks
    info["seconds"] = time.perf_counter() - t0 + float(before.get("seconds", 0.0))
    info["weights"] = sorted(set(weights) | set(before.get("weights", [])))
    info["faithful"] = bool(faithful or before.get("faithful", False))
    atomic_write_text(stamp, json.dumps(info, indent=1))
    return info


def evaluate_runs(study, work: Path, runs: dict[str, Path], evals: dict[str, Path], nusc) -> dict[str, dict]:
    """``{model: summary}`` of each run's val evaluation (written to ``evals[model]``; reused when there)."""
    from r4dyn.eval.results import read_results
    from r4dyn.eval.run import evaluate, write_outputs

    rows = {}
    for model, run in runs.items():
        metrics = evals[model] / "metrics.json"
        if metrics.is_file():
            res = read_results(metrics)
        else:
            res = evaluate(run, work / "data" / "nuscenes", VERSION, split="val", nusc=nusc, name=model)
            write_outputs(evals[model], res)
        check_as = "r4dyn-l" if model.startswith("r4dyn-l") else model  # weight forks: r4dyn-l's check
        rows[model] = summary(res, study.scale_check(check_as, res))
    return rows


def f3(x) -> str:
    return "-" if x is None else f"{x:.3f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", default="/tmp/r4dyn-study-full", help="work folder of a finished full study")
    ap.add_argument("--epochs", type=int, nargs="*", default=[40], help="training lengths (multiples of 4)")
    ap.add_argument("--radar-weights", type=float, nargs="*", default=[],
                    help="at the longest length, also forks with these L_r weights (the paper: 0.2)")
    ap.add_argument("--faithful", action="store_true",
                    help="at the longest length, also train the ablation baseline-faithful (Monodepth2's start)")
    ap.add_argument("--sizes", type=parse_size, nargs="*", default=[], metavar="WxH",
                    help="also rows at the study's 4 epochs with these network input sizes (e.g. 320x192)")
    ap.add_argument("--no-automask", action="store_true",
                    help="also a row at the study's 4 epochs with Monodepth2's automask off in both runs")
    ap.add_argument("--report", default=str(HERE / "RADAR-BUDGET.md"))
    args = ap.parse_args(argv)
    study.report_file(args.report, "radar_budget")
    if not all(math.isfinite(w) and w > 0 for w in args.radar_weights):
        ap.error(f"--radar-weights must be positive numbers, got {args.radar_weights}")
    if any(e < 8 or e % 4 for e in args.epochs):
        ap.error("--epochs: multiples of 4 above the study's 4 (the paper's schedule in proportion), e.g. 40")
    base_plan = study.PLANS["full"]
    study_wh, own = base_plan.size_wh, Row(base_plan.epochs, base_plan.size_wh)
    for size_wh in args.sizes:
        if size_wh == study_wh:
            ap.error(f"--sizes: {size_wh[0]}x{size_wh[1]} is the study's own input size (its runs are the first row)")
        try:  # TrainConfig's own rule (multiples of 32), before any training
            study.study_config(dataclasses.replace(base_plan, size_wh=size_wh), "baseline", SEED, 1.0)
        except ValueError as e:
            ap.error(f"--sizes: {e}")
    from r4dyn.eval.run import open_nuscenes
    from simradar.io.atomic import atomic_write_text

    work = Path(args.work)
    odometry = work / "stamps" / "odometry.json"
    if not odometry.is_file():
        raise user_exit(f"radar_budget: {work} holds no finished full study (no {odometry}; run run_study.py first)")
    forward_m = float(json.loads(odometry.read_text())["mean_translation_m"])
    nusc = open_nuscenes(work / "data" / "nuscenes", VERSION)
    rows = []
    study_runs = {m: work / "runs" / study.run_name(m, SEED)
                  for m in ("baseline", "r4dyn-l", *((study.ABLATION,) if args.faithful else ()))}
    spe0 = None
    grid = [own, *(Row(e, study_wh) for e in args.epochs), *(Row(base_plan.epochs, s) for s in args.sizes),
            *((Row(base_plan.epochs, study_wh, automask=False),) if args.no_automask else ())]
    for row in grid:
        epochs = row.epochs
        plan = dataclasses.replace(base_plan, epochs=epochs, size_wh=row.size_wh,
                                   val_every=max(base_plan.val_every, base_plan.val_every * epochs // 16))
        if row == own:  # the study's own runs
            runs = study_runs
            evals = {m: work / "eval" / study.run_name(m, SEED) for m in runs}  # the study's own evaluations
            cfg = study.study_config(plan, "r4dyn-l", SEED, forward_m)
            spe0 = spe0 or json.loads((work / "stamps" / f"train-{study.run_name('baseline', SEED)}.json")
                                      .read_text())["steps_per_epoch"]
            steps = {"steps_per_epoch": spe0, "fork_step": cfg.schedule.radar_start_epoch * spe0,
                     "total_steps": epochs * spe0}
        else:
            out = work / "radar_budget" / row.folder(study_wh)
            longest = row == Row(max(args.epochs), study_wh)
            weights = tuple(args.radar_weights) if longest else ()
            faithful = args.faithful and longest
            steps = train_pair(study, plan, work, out, forward_m, weights, faithful, row.automask)
            models = ("baseline", "r4dyn-l", *map(weight_run, weights), *((study.ABLATION,) if faithful else ()))
            runs = {m: out / "runs" / study.run_name(m, SEED) for m in models}
            evals = {m: out / "eval" / m for m in runs}
        ev = evaluate_runs(study, work, runs, evals, nusc)
        logs = {m: study.read_jsonl(r / "val_log.jsonl") for m, r in runs.items()}
        f, t = steps["fork_step"], steps["total_steps"]
        windows = {"before the fork": (f - 19, f), "radar steps 1-20": (f + 1, f + 20),
                   "radar steps, the last 50": (max(f + 1, t - 49), t)}
        trade = {m: {w: study.loss_means(train_log, *span) for w, span in windows.items()}
                 for m, r in runs.items() if m != study.ABLATION
                 for train_log in [study.read_jsonl(r / "train_log.jsonl")]}  # read once per run
        rows.append({"epochs": epochs, "label": row.label(study_wh), "title": row.label(study_wh, " epochs"),
                     **steps, "eval": ev, "trade": trade,
                     "at_fork": record_at(logs["baseline"], steps["fork_step"]),
                     "end": {m: (lg[-1] if lg else None) for m, lg in logs.items()},
                     "curve": [(r["step"], r["median_ratio"], b["median_ratio"] if b else None)
                               for r in logs["r4dyn-l"] if r["step"] > steps["fork_step"]
                               for b in [record_at(logs["baseline"], r["step"])]]})
        log(f"{row.label(study_wh)}: {json.dumps(ev)}")
    lines = ["# Training length" + (", input size" if args.sizes else "") + (", automask" if args.no_automask else "")
             + " and the radar phase (diagnostic, full world, seed 0)", "",
             f"Generated by `python studies/synthetic/radar_budget.py --work {work} --epochs "
             f"{' '.join(map(str, args.epochs))}"
             + (f" --radar-weights {' '.join(f'{w:g}' for w in args.radar_weights)}" if args.radar_weights else "")
             + (" --faithful" if args.faithful else "")
             + (f" --sizes {' '.join('x'.join(map(str, s)) for s in args.sizes)}" if args.sizes else "")
             + (" --no-automask" if args.no_automask else "")
             + "`. `baseline` and its `r4dyn-l` fork with the study's config "
             "(128x64, batch 4, the scale-aware initialisation, the paper's loss weights), the paper's schedule in "
             "proportion to each length; only " + ("what the epochs column names (the number of epochs, the network "
             "input size, the automask in both runs)" if args.sizes or args.no_automask else "the number of epochs")
             + " differs between rows. " + ("The runs of row `4`" if args.sizes or args.no_automask else "4 epochs")
             + " are the study's own. Evaluation and scale check as in "
             "the study (val scenes, unscaled, d1 >= 0.5 and the top third farther on >= 90 % of images). One "
             "seed: a diagnostic of the study's failure, no claim.", "",
             "## At the radar start and at the end", "",
             "| epochs | steps (fork / total) | baseline at the fork: depth / LiDAR, d1 (val subset) | "
             "baseline: d1, AbsRel, Cars AbsRel | r4dyn-l: d1, AbsRel, Cars AbsRel | r4dyn-l / baseline "
             "depth at the end (val subset) | pose ‖t‖ / ego at the end (baseline) | scale check (baseline; r4dyn-l) |",
             "|---:|---:|---:|---:|---:|---:|---:|:---|"]
    for r in rows:
        b, lr = r["eval"]["baseline"], r["eval"]["r4dyn-l"]
        fork, end_b, end_l = r["at_fork"], r["end"]["baseline"], r["end"]["r4dyn-l"]
        verdict = "; ".join(("pass" if x["passes"] else "FAIL: " + x["problems"]) for x in (b, lr))
        lines.append(
            f"| {r['label']} | {r['fork_step']} / {r['total_steps']} | "
            f"{f3(fork and fork['median_ratio'])}, {f3(fork and fork['d1'])} | "
            f"{b['d1']:.3f}, {b['abs_rel']:.3f}, {b['cars_abs_rel']:.3f} | "
            f"{lr['d1']:.3f}, {lr['abs_rel']:.3f}, {lr['cars_abs_rel']:.3f} | "
            f"{f3(end_l['median_ratio'])} / {f3(end_b['median_ratio'])} | {f3(end_b.get('t_ratio'))} | {verdict} |")
    lines += ["", "## What the radar phase trades (training losses, means over logged steps)", "",
              "L_p photometric, L_v velocity (m), L_r radar (m; the total loss weighs them 1, 0.02 and 0.2, "
              "the paper's lambda_2 and lambda_3); automask: the share of pixels it keeps in L_p (Monodepth2's "
              "automask drops a pixel whose unwarped source frame matches better than the warped one).", "",
              "| epochs | run | window (steps) | L_p | L_v | L_r | 0.2 L_r / L_p | automask: share kept |",
              "|---:|:---|:---|---:|---:|---:|---:|---:|"]
    for r in rows:
        for m in ("baseline", "r4dyn-l"):
            for w, v in r["trade"][m].items():
                if m == "r4dyn-l" and w == "before the fork":  # the fork: the same steps as baseline's
                    continue
                ratio = 0.2 * v["radar"] / v["photometric"] if v["radar"] > 0 else float("nan")
                lines.append(f"| {r['label']} | {m} | {w} | {v['photometric']:.4f} | {v['velocity']:.3f} | "
                             f"{v['radar']:.3f} | {'-' if ratio != ratio else f'{ratio:.0f}'} | "
                             f"{v['automask_fraction']:.3f} |")
    extra = [(r, m) for r in rows for m in r["eval"] if m.startswith("r4dyn-l-w")]
    if extra:
        lines += ["", "## Sensitivity to the radar loss weight (forks of the same checkpoint; the protocol keeps "
                  "0.2)", "",
                  "| epochs | L_r weight | d1 | AbsRel | Cars AbsRel | depth / LiDAR at the end (val subset) | "
                  "pose ‖t‖ / ego at the end | L_p, the last 50 steps | scale check |",
                  "|---:|---:|---:|---:|---:|---:|---:|---:|:---|"]
        for r, m in [(r, "r4dyn-l") for r in rows if extra and r is extra[0][0]] + extra:
            e, end = r["eval"][m], r["end"][m]
            w = 0.2 if m == "r4dyn-l" else float(m[len("r4dyn-l-w"):])
            lines.append(f"| {r['epochs']} | {w:g} | {e['d1']:.3f} | {e['abs_rel']:.3f} | {e['cars_abs_rel']:.3f} | "
                         f"{f3(end['median_ratio'])} | {f3(end.get('t_ratio'))} | "
                         f"{r['trade'][m]['radar steps, the last 50']['photometric']:.4f} | "
                         f"{'pass' if e['passes'] else 'FAIL: ' + e['problems']} |")
    faithful_rows = [r for r in rows if study.ABLATION in r["eval"]]
    if faithful_rows:
        lines += ["", "## Monodepth2's initialisation at this length (the study's ablation, no radar)", "",
                  "| epochs | d1 | AbsRel | Cars AbsRel | depth / LiDAR at the end (val subset) | pose ‖t‖ (m) / ego "
                  "at the end | scale check |", "|---:|---:|---:|---:|---:|---:|:---|"]
        for r in faithful_rows:
            e, end = r["eval"][study.ABLATION], r["end"][study.ABLATION]
            lines.append(f"| {r['epochs']} | {e['d1']:.3f} | {e['abs_rel']:.3f} | {e['cars_abs_rel']:.3f} | "
                         f"{f3(end['median_ratio'])} | {f3(end.get('t_pred_m'))} / {f3(end.get('t_ego_m'))} | "
                         f"{'pass' if e['passes'] else 'FAIL: ' + e['problems']} |")
    lines += ["", "## The radar phase on the val subset (unscaled median predicted / LiDAR depth)", ""]
    for r in rows:
        lines += [f"{r['title']} (fork at step {r['fork_step']}):", "",
                  "| step | r4dyn-l | baseline (same step) |", "|---:|---:|---:|"]
        lines += [f"| {s} | {a:.3f} | {f3(b)} |" for s, a, b in r["curve"]] + [""]
    notes = HERE / "interpretation-radar-budget.md"
    if notes.is_file():  # written by a person after reading the numbers
        lines += ["## Reading", "", notes.read_text().strip(), ""]
    atomic_write_text(Path(args.report), "\n".join(lines).rstrip() + "\n")
    log(f"report: {args.report}")
    return 0


if __name__ == "__main__":
    from simradar.errors import run_with_boundary

    sys.exit(run_with_boundary("radar_budget", main, interrupted="interrupted; a rerun resumes from the last "
                                                                 "checkpoints"))
