"""The sim-to-real radar study in one command: what R4Dyn loses when trained on simulated radar, and how much of that
simradar recovers over a naive pseudo-radar.

    python studies/sim_to_real/run.py [--quick] [--out DIR] [--report PATH] [--redo]

On the synthetic study's ``simradar synth`` world (``studies/synthetic/run_study.py``; its work folder is shared,
so a finished synthetic study's world and baseline checkpoints are reused, and missing ones are made here), the
world's mesh radar ``RADAR_FRONT`` plays the real sensor, ``simradar nuscenes`` on the world's LiDAR gives the
simulated one (``RADAR_FRONT_SIM``, tables ``v1.0-synth-simradar``) and ``simradar nuscenes --naive`` the naive
pseudo-radar (``RADAR_FRONT_NAIVE``: FoV crop and uniform subsampling to the same counts, tables
``v1.0-synth-naive``). Per seed, r4dyn-l and r4dyn-li train with each channel as their radar (supervision and, for
r4dyn-li, input) under the synthetic study's protocol (the paper's schedule in proportion, radar supervision from
75 %, r4dyn-l forked from baseline at the radar start, the scale-aware initialisation); every run is then evaluated
on the val scenes with the real channel as its radar input (Monodepth2 protocol, per class).

Read (fixed before any run): per model and class (All, Cars, Pedestrians), the per-seed AbsRel loss of training on
a channel against training on the real one, ``(AbsRel_channel - AbsRel_real) / AbsRel_real``, and the share of the
naive loss that simradar recovers, ``(loss_naive - loss_sim) / loss_naive``. A verdict is read only where every run
it uses passes the synthetic study's scale check (unscaled d1 >= 0.5, top third farther on >= 90 % of images);
otherwise the numbers are printed and marked not read. The report also compares the world's three radars
(``simradar.stats``: counts, ranges, RCS, LiDAR support, in-box share, distribution distances).

On full nuScenes the same experiment is three commands per channel (README, "Sim-to-real on nuScenes").
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
for _p in (REPO, REPO / "studies" / "synthetic"):  # the packages, and the synthetic study's shared helpers
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

from radar_fork import load_study  # noqa: E402  (the synthetic study's run_study module, loaded once)

from simradar.io.derived_tables import NAIVE_CHANNEL, SIM_CHANNEL, table_set_name  # noqa: E402

VERSION = "v1.0-synth"
MODELS = ("r4dyn-l", "r4dyn-li")
#: channel label -> (radar channel, table set holding it)
CHANNELS = {
    "real": ("RADAR_FRONT", VERSION),
    "sim": (SIM_CHANNEL, table_set_name(VERSION, SIM_CHANNEL)),
    "naive": (NAIVE_CHANNEL, table_set_name(VERSION, NAIVE_CHANNEL)),
}
GROUPS = ("All", "Cars", "Pedestrians")
EVAL_CHANNEL = "RADAR_FRONT"


def log(msg: str) -> None:
    print(f"[sim-to-real] {msg}", file=sys.stderr, flush=True)


def run_name(model: str, channel: str, seed: int) -> str:
    return f"s2r-{model}-{channel}-s{seed}"


def channel_config(study, plan, model: str, channel: str, seed: int, forward_m: float):
    """The synthetic study's config of ``model`` with ``channel``'s radar as supervision and input."""
    ch = CHANNELS[channel][0]
    return study.study_config(plan, model, seed, forward_m).replace(radar_supervision_channel=ch,
                                                                     radar_input_channel=ch)


# ------------------------------------------------------------------------------------------------ stages


def simulate_channels(root: Path, plan) -> dict:
    """``simradar nuscenes`` (and ``--naive``) on the world: RADAR_FRONT_SIM and RADAR_FRONT_NAIVE with their tables."""
    from simradar.config import SimConfig
    from simradar.convert import convert_nuscenes

    out = {}
    for label, naive in (("sim", False), ("naive", True)):
        s = convert_nuscenes(root, VERSION, SimConfig(seed=plan.world_seed), naive=naive, progress=False)
        out[label] = {"sweeps": s.jobs, "tables": s.folders[-1].name, "points_mean": s.figures.get("points_mean")}
    return out


def radar_stats(root: Path) -> dict:
    """The three radars of the world on the key frames: figures, LiDAR / box support, distances to RADAR_FRONT."""
    from simradar.stats import distribution_distances, load_radar_set, nuscenes_supports, sweep_figures

    sets, figs = {}, {}
    for label, (ch, version) in CHANNELS.items():
        sets[label] = load_radar_set(root / "samples" / ch, label)
        support = nuscenes_supports(sets[label], root, version)
        figs[label] = sweep_figures(sets[label], support)
    dist = {label: distribution_distances(sets["real"], sets[label]) for label in ("sim", "naive")}
    return {"figures": figs, "distances": dist}


def train_runs(study, plan, seeds: tuple[int, ...], work: Path, stamps, durations: dict, forward_m: float) -> None:
    """Every (seed, channel, model) run, resuming; baseline's radar-start checkpoint is made where it is missing."""
    from r4dyn.data import NuScenesDepth
    from r4dyn.data.cache import CachedItems
    from r4dyn.data.spec import data_spec
    from r4dyn.train import train
    from r4dyn.train.loop import steps_per_epoch
    from r4dyn.train.validate import Validator

    todo = [(s, c, m) for s in seeds for c in CHANNELS for m in MODELS
            if stamps.done(f"train-{run_name(m, c, s)}") is None]
    for s in seeds:
        for c in CHANNELS:
            for m in MODELS:
                if (s, c, m) not in todo:
                    durations[f"train-{run_name(m, c, s)}"] = (stamps.done(f"train-{run_name(m, c, s)}")["seconds"],
                                                                True)
    if not todo:
        return
    root = work / "data" / "nuscenes"
    caches: dict[str, CachedItems] = {}

    def cache_for(channel: str) -> CachedItems:
        if channel not in caches:
            t = time.perf_counter()
            cfg = channel_config(study, plan, "r4dyn-li", channel, plan.seeds[0], forward_m)
            ds = NuScenesDepth(root, CHANNELS[channel][1], split="train", spec=data_spec(cfg))
            caches[channel] = CachedItems(ds)
            caches[channel].fill()
            log(f"data {channel}: {caches[channel].summary()} ({time.perf_counter() - t:.0f} s)")
        return caches[channel]

    # periodic validation on the real channel's input, as the final evaluation
    val_cfg = channel_config(study, plan, "r4dyn-li", "real", plan.seeds[0], forward_m)
    val = Validator.from_nuscenes(root, VERSION, val_cfg)
    if val is None:
        raise SystemExit(f"sim-to-real: no val key frame with LiDAR in {root}")
    spe = steps_per_epoch(len(cache_for("real")), plan.batch_size)
    for seed, channel, model in todo:
        cfg = channel_config(study, plan, model, channel, seed, forward_m)
        name = run_name(model, channel, seed)
        out = work / "runs" / name
        kw: dict = {}
        if (out / "checkpoints" / "last.ckpt").is_file():
            kw["resume"] = out / "checkpoints" / "last.ckpt"
        elif model == "r4dyn-l":  # forks from baseline at the radar start, as in the synthetic study
            fork = study.fork_checkpoint(work, seed, cfg.radar_start_epoch * spe)
            if not fork.is_file():
                log(f"baseline-s{seed}: steps 1-{cfg.radar_start_epoch * spe} (the radar-start checkpoint)")
                bcfg = study.study_config(plan, "baseline", seed, forward_m)
                train(bcfg, cache_for("real").with_seed(seed), work / "runs" / study.run_name("baseline", seed),
                      progress=False, device=plan.device, max_steps=cfg.radar_start_epoch * spe,
                      validator=Validator(val.items, val.gts, bcfg.min_depth, bcfg.max_depth))
            kw["fork_from"] = fork
        log(f"train {name}" + (" (forked from baseline at the radar start)" if "fork_from" in kw else ""))
        t = time.perf_counter()
        res = train(cfg, cache_for(channel).with_seed(seed), out, progress=False, device=plan.device,
                    validator=Validator(val.items, val.gts, cfg.min_depth, cfg.max_depth), **kw)
        secs = time.perf_counter() - t
        stamps.mark(f"train-{name}", secs, step=res["step"], total=res["total_steps"],
                    seconds_per_step=res["seconds_per_step"])
        durations[f"train-{name}"] = (secs, False)


def evaluate_runs(seeds: tuple[int, ...], work: Path) -> dict:
    from r4dyn.eval.run import evaluate, open_nuscenes, write_outputs

    root = work / "data" / "nuscenes"
    nusc = open_nuscenes(root, VERSION)
    gt_cache: dict = {}
    out = {}
    for seed in seeds:
        for channel in CHANNELS:
            for model in MODELS:
                name = run_name(model, channel, seed)
                res = evaluate(work / "runs" / name, root, VERSION, split="val", nusc=nusc, name=name,
                               gt_cache=gt_cache, radar_channel=EVAL_CHANNEL)
                write_outputs(work / "eval" / name, res)
                out[name] = res.info["images"]
    return {"images": out}


# ------------------------------------------------------------------------------------------------ analysis


def relative_loss(x: float, ref: float) -> float:
    """``(x - ref) / ref`` in %: the AbsRel lost by a run (x) against the real-channel run (ref); positive = worse."""
    from r4dyn.eval.results import relative_improvement

    return 0.0 - relative_improvement(x, ref, "abs_rel")


def recovered_share(loss_sim: list[float], loss_naive: list[float]) -> float:
    """Share (%) of the naive pseudo-radar's mean loss that simradar recovers, ``(naive - sim) / naive`` on the means
    over seeds; NaN unless the naive mean loss is positive (nothing to recover). Per seed the ratio is unstable
    where the naive loss is near 0, so the report gives the per-seed differences in points next to it."""
    a = [x for x in loss_sim if math.isfinite(x)]
    b = [x for x in loss_naive if math.isfinite(x)]
    if not a or not b or sum(b) <= 0:
        return float("nan")
    ms, mn = sum(a) / len(a), sum(b) / len(b)
    return 100.0 * (mn - ms) / mn


def load_results(seeds: tuple[int, ...], work: Path) -> dict[tuple[str, str], list]:
    """``{(model, channel): [Results per seed]}`` (in ``seeds`` order)."""
    from r4dyn.eval.results import read_results

    return {(m, c): [read_results(work / "eval" / run_name(m, c, s) / "metrics.json") for s in seeds]
            for m in MODELS for c in CHANNELS}


def fmt_pct(values: list[float]) -> str:
    v = [x for x in values if math.isfinite(x)]
    if not v:
        return "-"
    mean = sum(v) / len(v)
    return f"{mean:+.1f} % ({', '.join(f'{x:+.1f}' for x in values)})"


def analysis_rows(study, results: dict, subset: str) -> tuple[list[list[str]], list[list[str]]]:
    """(metric rows, loss rows) of the report."""
    from r4dyn.eval.results import fmt_value, mean_over_seeds

    metric_rows = []
    for (m, c), rs in results.items():
        passed = [study.scale_check(m, r) for r in rs]
        mean = mean_over_seeds(rs)
        metric_rows.append([m, c] + [fmt_value(mean.value(subset, g), mean.std(subset, g)) for g in GROUPS]
                           + [fmt_value(mean.value("all", "All", "d1"), mean.std("all", "All", "d1")),
                              f"{sum(p for p, _ in passed)}/{len(passed)}"
                              + ("" if all(p for p, _ in passed) else f" ({passed[0][1]})")])
    loss_rows = []
    for m in MODELS:
        ok_all = {c: all(study.scale_check(m, r)[0] for r in results[(m, c)]) for c in CHANNELS}
        for g in GROUPS:
            real = [r.value(subset, g, "abs_rel") for r in results[(m, "real")]]
            loss = {c: [relative_loss(r.value(subset, g, "abs_rel"), ref) for r, ref in zip(results[(m, c)], real,
                                                                                              strict=True)]
                    for c in ("sim", "naive")}
            gain = [n - x for x, n in zip(loss["sim"], loss["naive"], strict=True)]  # points simradar saves
            mean, se, v = study.verdict(gain, 0.0)
            if not all(ok_all.values()):
                v = "not read: " + ", ".join(f"{m} {c}" for c, ok in ok_all.items() if not ok) + \
                    " failed the scale check"
            share = recovered_share(loss["sim"], loss["naive"])
            loss_rows.append([m, g, fmt_pct(loss["sim"]), fmt_pct(loss["naive"]), fmt_pct(gain),
                              "-" if not math.isfinite(share) else f"{share:.0f} %", v])
    return metric_rows, loss_rows


def stats_rows(stats: dict) -> list[list[str]]:
    keys = (("points_filtered_mean", "points per sweep (after the devkit filters)", "{:.1f}"),
            ("range_p10_m", "range p10 (m)", "{:.1f}"), ("range_p50_m", "range p50 (m)", "{:.1f}"),
            ("range_p90_m", "range p90 (m)", "{:.1f}"), ("azimuth_p5_deg", "azimuth p5 (deg)", "{:.1f}"),
            ("azimuth_p95_deg", "azimuth p95 (deg)", "{:.1f}"), ("rcs_p50_dbsm", "RCS p50 (dBsm)", "{:.1f}"),
            ("lidar_support_share", "LiDAR support (share)", "{:.2f}"), ("in_box_share", "in an annotated box (share)",
                                                                         "{:.2f}"))
    f = stats["figures"]
    rows = [[label] + [fmt.format(f[c][k]) if math.isfinite(f[c].get(k, math.nan)) else "-" for c in CHANNELS]
            for k, label, fmt in keys]
    for q, unit in (("range_m", "m"), ("azimuth_deg", "deg"), ("rcs_dbsm", "dB"), ("points_per_sweep", "points")):
        rows.append([f"Wasserstein to real, {q} ({unit})", "0"]
                    + [f"{stats['distances'][c][q]['wasserstein']:.2f}" for c in ("sim", "naive")])
    return rows


def write_report(path: Path, study, plan, seeds: tuple[int, ...], work: Path, durations: dict, started: str,
                 argv: list[str], speed_s: float) -> None:
    from simradar.io.atomic import atomic_write_text

    results = load_results(seeds, work)
    subset = "day-clear" if all(math.isfinite(r.value("day-clear")) for rs in results.values() for r in rs) else "all"
    metric_rows, loss_rows = analysis_rows(study, results, subset)
    stats = json.loads((work / "stamps" / "s2r-stats.json").read_text())
    total = sum(s for s, _ in durations.values())
    seed_list = ", ".join(str(s) for s in seeds) + ("" if seeds == plan.seeds else
                                                    f" (the first {len(seeds)} of the plan's {len(plan.seeds)}: "
                                                    "a budget cut, --seeds)")
    root = work / "data" / "nuscenes"
    interp = HERE / f"interpretation-{plan.name}.md"
    lines = [
        f"# Sim-to-real radar study ({plan.name})",
        "",
        f"Generated by `python studies/sim_to_real/run.py {' '.join(argv)}`".rstrip() + f" on {started}, commit "
        f"{study.git_commit()}.",
        "",
        f"Device: {study.device_line()}. Speed reference: a 3 M-step Python loop took {speed_s:.2f} s in this run.",
        "",
        f"World: the synthetic study's `{plan.name}` world ({plan.scenes} scenes of {plan.seconds:g} s, preset "
        f"`{plan.synth_preset}`, seed {plan.world_seed}). Real radar: its mesh radar `RADAR_FRONT`. Simulated: "
        "`simradar nuscenes` on its LiDAR (`RADAR_FRONT_SIM`). Naive: `simradar nuscenes --naive` "
        "(`RADAR_FRONT_NAIVE`). Seeds: " + seed_list + f". Evaluation: val scenes, `{EVAL_CHANNEL}` as the radar input "
        f"of every run, unscaled (metric) AbsRel, subset `{subset}`.",
        "",
        f"Total time of the stages: {total / 60:.1f} min (stages stamped by an earlier run are counted with their "
        "time then).",
        "",
        "## The three radars of the world (key frames)",
        "",
        study.md_table(["figure", "real (RADAR_FRONT)", "sim (RADAR_FRONT_SIM)", "naive (RADAR_FRONT_NAIVE)"],
                       stats_rows(stats)),
        "## Precondition: the scale check",
        "",
        "AbsRel per class (mean ± sd over seeds), unscaled d1, and how many seeds pass the synthetic study's scale "
        f"check (unscaled d1 >= {study.D1_MIN}, top third farther than the bottom quarter on >= "
        f"{100 * study.STRUCTURE_MIN:.0f} % of images; the first failing seed's reason in brackets).",
        "",
        study.md_table(["model", "trained on", *[f"AbsRel {g}" for g in GROUPS], "d1 (All)", "scale check"],
                       metric_rows),
        "## What is lost by training on simulated radar",
        "",
        "Per-seed AbsRel loss against the same model trained on the real channel, `(AbsRel_x - AbsRel_real) / "
        "AbsRel_real` (positive = worse; mean, then the seeds); what simradar saves over the naive pseudo-radar per "
        "seed, `loss_naive - loss_sim` in points, with the fixed verdict rule of the synthetic study (agrees when "
        "mean - 2 se > 0: simradar loses less; disagrees when mean + 2 se < 0; one seed: the mean decides); and the "
        "share of the naive mean loss that simradar recovers, `(naive - sim) / naive` on the means (only where the "
        "naive mean loss is positive).",
        "",
        study.md_table(["model", "class", "loss, simradar", "loss, naive", "naive - simradar (points)",
                        "share of the naive loss recovered", "simradar loses less?"], loss_rows),
    ]
    if interp.is_file():
        lines += ["## Reading", "", interp.read_text().strip(), ""]
    lines += ["## Durations", "", study.md_table(["stage", "seconds", "when"], [
        [k, f"{s:.0f}", "earlier run" if earlier else "this run"] for k, (s, earlier) in durations.items()]),
        "## Equivalent commands (seed 0)", "",
        "The study calls the libraries; these commands reproduce its stages one by one.", "", "```bash",
        f"python studies/synthetic/run_study.py{' --quick' if plan.name == 'quick' else ''}   # the world, "
        "baseline (the stages this study reuses)",
        f"simradar nuscenes {root} --version {VERSION}",
        f"simradar nuscenes {root} --version {VERSION} --naive"]
    forward = float(json.loads((work / "stamps" / "odometry.json").read_text())["mean_translation_m"])
    for c, (ch, version) in CHANNELS.items():
        for m in MODELS:
            sets = " ".join(f"--set '{o}'" for o in study.overrides(plan, m, seeds[0], forward))
            fork = ""
            if m == "r4dyn-l":
                cfg = study.study_config(plan, m, seeds[0], forward)
                done = study.Stamps(work, plan, False).done(f"train-{run_name(m, c, seeds[0])}") or {}
                spe = int(done.get("total", 0)) // cfg.epochs
                fork = f" --fork-from {study.fork_checkpoint(work, seeds[0], cfg.radar_start_epoch * spe)}"
            run = work / "runs" / run_name(m, c, seeds[0])
            lines.append(f"r4dyn train --preset {m} --data nuscenes:{root} --version {version} --radar-channel {ch} "
                         f"{sets}{fork} --out {run}")
            lines.append(f"r4dyn eval {run} --data nuscenes:{root} --version {VERSION} --radar-channel "
                         f"{EVAL_CHANNEL} --out {work / 'eval' / run.name}")
    lines += ["```", ""]
    atomic_write_text(path, "\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="the synthetic study's quick plan (1 seed, a smoke run)")
    ap.add_argument("--out", default=None, help="work folder, shared with the synthetic study of the same plan "
                                                "(default /tmp/r4dyn-study-<plan>)")
    ap.add_argument("--report", default=None, help="report path (default studies/sim_to_real/REPORT[-quick].md)")
    ap.add_argument("--workers", type=int, default=2, help="simradar synth worker processes (default 2)")
    ap.add_argument("--redo", action="store_true", help="run every stage again even when it is stamped done")
    ap.add_argument("--seeds", type=int, default=None, metavar="N",
                    help="only the first N seeds of the plan (a budget cut; the report says so)")
    args = ap.parse_args(argv)
    study = load_study()
    plan = study.PLANS["quick" if args.quick else "full"]
    if args.seeds is not None and not 1 <= args.seeds <= len(plan.seeds):
        ap.error(f"--seeds must be 1..{len(plan.seeds)}")
    seeds = plan.seeds[:args.seeds]
    work = Path(args.out or f"/tmp/r4dyn-study-{plan.name}")
    report = Path(args.report) if args.report else HERE / ("REPORT.md" if plan.name == "full" else
                                                           f"REPORT-{plan.name}.md")
    started = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    speed_s = study.speed_reference()
    stamps = study.Stamps(work, plan, args.redo)
    durations: dict[str, tuple[float, bool]] = {}
    root = work / "data" / "nuscenes"
    study.timed(stamps, "synth", lambda: study.synth_worlds(plan, work, args.workers), durations)
    odo = study.timed(stamps, "odometry", lambda: study.odometry(plan, work), durations)
    study.timed(stamps, "s2r-simulate", lambda: simulate_channels(root, plan), durations)
    study.timed(stamps, "s2r-stats", lambda: radar_stats(root), durations)
    train_runs(study, plan, seeds, work, stamps, durations, float(odo["mean_translation_m"]))
    stage = "s2r-eval" if seeds == plan.seeds else f"s2r-eval-{len(seeds)}-seeds"
    study.timed(stamps, stage, lambda: evaluate_runs(seeds, work), durations)
    write_report(report, study, plan, seeds, work, durations, started, argv, speed_s)
    log(f"report: {report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
