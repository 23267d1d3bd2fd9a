"""The sim-to-real radar study in one command: what R4Dyn loses when trained on simulated radar, and how much of that
simradar recovers over a naive pseudo-radar.

    python studies/sim_to_real/run.py [--quick | --converged] [--out DIR] [--report PATH] [--redo] [--sitting MINUTES]
    python studies/sim_to_real/run.py --dataroot /data/nuscenes --version v1.0-trainval --out DIR [--plan smoke]

On the synthetic study's ``simradar synth`` world (``studies/synthetic/run_study.py``; its work folder is shared,
so a finished synthetic study's world and baseline checkpoints are reused, and missing ones are made here), the
world's mesh radar ``RADAR_FRONT`` plays the real sensor, ``simradar nuscenes`` on the world's LiDAR gives the
simulated one (``RADAR_FRONT_SIM``, tables ``v1.0-synth-simradar``) and ``simradar nuscenes --naive`` the naive
pseudo-radar (``RADAR_FRONT_NAIVE``: FoV crop and uniform subsampling to the same counts, tables
``v1.0-synth-naive``). Per seed, r4dyn-l and r4dyn-li train with each channel as their radar (supervision and, for
r4dyn-li, input) under the synthetic study's protocol (the paper's schedule in proportion, radar supervision from
75 %, r4dyn-l forked from baseline at the radar start, the scale-aware initialisation); every run is then evaluated
with the real channel as its radar input (Monodepth2 protocol, per class): on the val scenes for the scale check
and on the world's test scenes for the tables. lambda_3 is the synthetic study's declared selection on val (its
``select`` stamp; the paper's 0.2 when it selected nothing or has not run yet).

Read (fixed before any run): per model and class (All, Cars, Pedestrians), the per-seed AbsRel loss of training on
a channel against training on the real one, ``(AbsRel_channel - AbsRel_real) / AbsRel_real``, and the share of the
naive loss that simradar recovers, ``(loss_naive - loss_sim) / loss_naive``. A verdict is read only where every run
it uses passes the synthetic study's scale check (unscaled d1 >= 0.5, top third farther on >= 90 % of images);
otherwise the numbers are printed and marked not read. The report also compares the world's three radars
(``simradar.stats``: counts, ranges, RCS, LiDAR support, in-box share, distribution distances).

On a nuScenes dataroot (``--dataroot ROOT --version V``) the same command runs the same stages with the real
``RADAR_FRONT`` as the real channel: ``simradar nuscenes`` and ``--naive`` write ``RADAR_FRONT_SIM`` /
``RADAR_FRONT_NAIVE`` and the table sets ``V-simradar`` / ``V-naive`` into ROOT (V itself is never touched), every
run trains on V's training split and is evaluated on its val split with ``RADAR_FRONT`` input. The plan
(:data:`NUSCENES_PLANS`) is ``paper`` (section 4.1: 576x320, batch 16, 40 epochs, lr halved every 10, radar from
epoch 30 at 1e-5, day-clear key frames, ImageNet weights; CUDA with bf16 autocast) or ``smoke`` (a few CPU steps at
64x64: the pipeline, not a result). Both keep the synthetic study's scale-aware initialisation and its scale check.
Items are read from disk by ``--loader-workers`` processes (the synthetic world is cached in memory instead).

``--converged`` takes the synthetic study's ``converged`` plan (40 epochs; run ``run_study.py --plan converged`` into
the same ``--out`` first: its world and baselines are reused), about 2.3 h of training on 2 cores for its 18 runs.
``--sitting M`` ends a call after M minutes at the next training step or stage boundary (a checkpoint there, exit
code 3): the same command continues there, and a run's seconds add up over its sittings.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import r4dyn.study as study
from r4dyn.study import PAPER_WEIGHT, StudyPlan, variant
from r4dyn.study.stages import user_exit
from simradar.io.derived_tables import NAIVE_CHANNEL, SIM_CHANNEL, table_set_name

HERE = Path(__file__).resolve().parent

VERSION = "v1.0-synth"
MODELS = ("r4dyn-l", "r4dyn-li")
LABELS = ("real", "sim", "naive")
GROUPS = ("All", "Cars", "Pedestrians")
EVAL_CHANNEL = "RADAR_FRONT"


def channels(version: str) -> dict[str, tuple[str, str]]:
    """channel label -> (radar channel, the table set holding it), for the table set ``version`` of the real data."""
    return {"real": (EVAL_CHANNEL, version), "sim": (SIM_CHANNEL, table_set_name(version, SIM_CHANNEL)),
            "naive": (NAIVE_CHANNEL, table_set_name(version, NAIVE_CHANNEL))}


@dataclass(frozen=True)
class Source:
    """The data one study run reads: the synthetic study's world (``synthetic``) or a nuScenes dataroot.

    ``config``: TrainConfig fields set beyond the synthetic study's protocol (the nuScenes plans' key frames, data
    loader workers, ImageNet weights)."""

    root: Path
    version: str
    synthetic: bool
    config: dict = field(default_factory=dict)
    #: lambda_3 of every run: the synthetic study's selection on val (its ``select`` stamp) on its world, the
    #: paper's 0.2 on nuScenes
    radar_weight: float = PAPER_WEIGHT
    #: where ``radar_weight`` came from, as the report prints it after the value (in brackets)
    radar_weight_origin: str = " (the paper's)"
    #: the split of the loss table (the scale check is always on val): the world's test scenes when it has them
    table_split: str = "val"

    @property
    def models(self) -> tuple[str, ...]:
        """The run variants of :data:`MODELS` at ``radar_weight`` (the synthetic study's :func:`variant` names)."""
        return tuple(variant(m, self.radar_weight) for m in MODELS)

    @property
    def channels(self) -> dict[str, tuple[str, str]]:
        return channels(self.version)


def _nuscenes_plan(name: str, **kw):
    """A synthetic-study StudyPlan for a nuScenes dataroot (its world fields are unused and zero)."""
    return StudyPlan(name, scenes=0, seconds=0.0, conditions=(), synth_preset="-", kitti_drives=0,
                           kitti_seconds=0.0, ablation=False, transfer_max_frames=None, **kw)


#: plan name -> (plan, config fields beyond the synthetic study's protocol); the paper's key frames (day-clear:
#: 15129 training samples of v1.0-trainval, section 4.1), so ``target_stride`` counts key frames
NUSCENES_PLANS = {
    "paper": (_nuscenes_plan("nuscenes-paper", size_wh=(576, 320), batch_size=16, epochs=40, target_stride=1,
                             seeds=(0, 1, 2), val_every=1000, val_samples=32, device="cuda", amp=True),
              {"data.use_sweeps": False, "model.pretrained": "imagenet"}),
    "smoke": (_nuscenes_plan("nuscenes-smoke", size_wh=(64, 64), batch_size=2, epochs=4, target_stride=20,
                             seeds=(0,), val_every=0, val_samples=4),
              {"data.use_sweeps": False}),
}


def log(msg: str) -> None:
    print(f"[sim-to-real] {msg}", file=sys.stderr, flush=True)


def synthetic_source(study, plan, work: Path) -> Source:
    """The synthetic world as a :class:`Source`: lambda_3 from the synthetic study's declared selection on val (its
    ``select`` stamp in the shared work folder; the paper's 0.2 when it selected nothing or has not run), the loss
    table on the test scenes when the plan has them."""
    sel = work / "stamps" / "select.json"
    chosen = json.loads(sel.read_text()).get("selected") if sel.is_file() else None
    origin = (" (the synthetic study's selection on val)" if chosen is not None
              else " (the paper's: the synthetic study's selection chose no value)" if sel.is_file()
              else " (the paper's: the synthetic study's selection has not run in this folder)")
    return Source(work / "data" / "nuscenes", VERSION, synthetic=True,
                  radar_weight=float(chosen) if chosen is not None else study.PAPER_WEIGHT,
                  radar_weight_origin=origin, table_split="test" if plan.test_scenes else "val")


def run_name(model: str, channel: str, seed: int) -> str:
    return f"s2r-{model}-{channel}-s{seed}"


def channel_config(study, plan, model: str, channel: str, seed: int, forward_m: float, source: Source | None = None):
    """The synthetic study's config of ``model`` with ``channel``'s radar as supervision and input (and the source's
    extra fields; default source: the synthetic world)."""
    extra = {} if source is None else source.config
    ch = channels(VERSION)[channel][0]
    return study.study_config(plan, model, seed, forward_m).replace(
        {"data.radar_supervision_channel": ch, "data.radar_input_channel": ch, **extra})


def config_overrides(study, plan, model: str, seed: int, forward_m: float, source: Source) -> list[str]:
    """The ``--set`` items of the equivalent ``r4dyn train`` command: the run's config against its preset (the
    radar channels are the command's ``--radar-channel``)."""
    from r4dyn.train import load_preset

    base = load_preset(study.split_variant(model)[0]).flat()
    cfg = study.study_config(plan, model, seed, forward_m).replace(source.config).flat()
    skip = ("preset", "notes", "data.radar_supervision_channel", "data.radar_input_channel")
    return [f"{k}={json.dumps(v) if isinstance(v, list) else v}" for k, v in cfg.items()
            if v != base[k] and k not in skip]


# ------------------------------------------------------------------------------------------------ stages


def simulate_channels(source: Source, plan, workers: int) -> dict:
    """``simradar nuscenes --density 0.03%`` (and ``--naive``) on the source: RADAR_FRONT_SIM and RADAR_FRONT_NAIVE
    with their tables (resumed sweep by sweep, as the command does). The paper's fixed density, not the command's
    detection-driven default: the naive pseudo-radar subsamples to the same count. On the synthetic world (the
    study's own) a conversion of another simulator version is replaced; a nuScenes dataroot's channels are never
    written over (the conversion refuses, one line)."""
    from simradar.convert import convert_nuscenes, nuscenes_default_config

    out = {}
    cfg = nuscenes_default_config(density_percent=0.03, seed=plan.world_seed)  # as `--density 0.03%`
    for label, naive in (("sim", False), ("naive", True)):
        s = convert_nuscenes(source.root, source.version, cfg, naive=naive, overwrite=source.synthetic,
                             workers=workers, progress=False)
        out[label] = {"sweeps": s.jobs, "tables": s.folders[-1].name, "points_mean": s.figures.get("points_mean")}
    return out


def radar_stats(source: Source) -> dict:
    """The three radars on the key frames: figures, LiDAR / box support, distances to the real RADAR_FRONT."""
    from simradar.stats import distribution_distances, load_radar_set, nuscenes_supports, sweep_figures

    sets, figs = {}, {}
    for label, (ch, version) in source.channels.items():
        sets[label] = load_radar_set(source.root / "samples" / ch, label)
        support = nuscenes_supports(sets[label], source.root, version)
        figs[label] = sweep_figures(sets[label], support)
    dist = {label: distribution_distances(sets["real"], sets[label]) for label in ("sim", "naive")}
    return {"figures": figs, "distances": dist}


def train_runs(study, plan, source: Source, seeds: tuple[int, ...], work: Path, stamps, durations: dict,
               forward_m: float, sitting=None) -> None:
    """Every (seed, channel, model) run, resuming; baseline's radar-start checkpoint is made where it is missing. A
    ``sitting`` (:class:`r4dyn.study.Sitting`) that ends stops the call at the next run or training step
    (:class:`r4dyn.study.SittingOver`, a checkpoint there; ``part-<stage>`` stamps carry a run's seconds on).

    The synthetic world's items are read once into memory per channel; a nuScenes dataroot is read from disk by the
    config's ``num_workers`` loader processes (one dataset per channel, sharing the devkit tables of its set)."""
    from r4dyn.data.cache import CachedItems
    from r4dyn.train.loop import steps_per_epoch
    from r4dyn.train.session import run_validator, training_data
    from r4dyn.train.validate import Validator
    from simradar.errors import UserError

    todo = [(s, c, m) for s in seeds for c in LABELS for m in source.models
            if stamps.done(f"train-{run_name(m, c, s)}") is None]
    for s in seeds:
        for c in LABELS:
            for m in source.models:
                if (s, c, m) not in todo:
                    durations[f"train-{run_name(m, c, s)}"] = (stamps.done(f"train-{run_name(m, c, s)}")["seconds"],
                                                                True)
    if not todo:
        return
    sitting = sitting or study.NO_LIMIT
    sitting.check(f"train-{run_name(todo[0][2], todo[0][1], todo[0][0])}")  # before the data is read
    root = source.root
    datasets: dict = {}

    def data_for(channel: str, seed: int):
        """The training items of ``channel`` (its table set) with augmentation seed ``seed`` (r4dyn-li's spec: it
        holds every key any of the models reads)."""
        if (channel, seed) not in datasets:
            t = time.perf_counter()
            cfg = channel_config(study, plan, source.models[1], channel, seed, forward_m, source)
            first = next((d for (c, _), d in datasets.items() if c == channel), None)
            if isinstance(first, CachedItems):
                datasets[(channel, seed)] = first.with_seed(seed)
                return datasets[(channel, seed)]
            try:  # the wiring of `r4dyn train`: the config's data section, checked against the config
                ds = training_data("nuscenes", root, source.channels[channel][1], cfg,
                                   nusc=None if first is None else first.nusc)
            except (UserError, ValueError) as exc:
                raise user_exit(f"sim-to-real: {exc}") from None
            if source.synthetic:
                ds = CachedItems(ds)
                ds.fill()
            datasets[(channel, seed)] = ds
            log(f"data {channel}: {ds.summary()} ({time.perf_counter() - t:.0f} s)")
        return datasets[(channel, seed)]

    # periodic validation on the real channel's input, as the final evaluation
    val_cfg = channel_config(study, plan, source.models[1], "real", plan.seeds[0], forward_m, source)
    val, what = run_validator("nuscenes", root, source.version, val_cfg)
    if val is None and val_cfg.run.val_every > 0:
        raise user_exit(f"sim-to-real: {root} ({source.version}): {what}")

    def validator(cfg):
        """The shared val frames with ``cfg``'s depth range (None when the plan does not validate)."""
        return None if val is None else Validator(val.items, val.gts, cfg.model.min_depth, cfg.model.max_depth)
    spe = steps_per_epoch(len(data_for("real", plan.seeds[0])), plan.batch_size)
    for seed, channel, model in todo:
        cfg = channel_config(study, plan, model, channel, seed, forward_m, source)
        name = run_name(model, channel, seed)
        out = work / "runs" / name
        fork = None
        if model == source.models[0]:  # r4dyn-l forks from baseline at the radar start, as in the synthetic study
            step = cfg.schedule.radar_start_epoch * spe
            fork = study.fork_checkpoint(work, seed, step)
            if not (out / "checkpoints" / "last.ckpt").is_file():  # a started fork continues without it
                bcfg = study.study_config(plan, "baseline", seed, forward_m).replace(source.config)
                note = functools.partial(log, f"baseline-s{seed}: steps 1-{step} (the radar-start checkpoint)")
                study.train_until(bcfg, data_for("real", seed), work / "runs" / study.run_name("baseline", seed),
                                  plan.device, validator(bcfg), step, before=note)
        stage = f"train-{name}"
        sitting.check(stage)
        log(f"train {name}" + (" (forked from baseline at the radar start)" if fork else ""))
        t = time.perf_counter()
        info = study.train_resuming(cfg, data_for(channel, seed), out, plan.device, validator(cfg),
                                    fork_from=fork, stop_after_s=sitting.left_s())
        part = stamps.done(f"part-{stage}")
        secs = time.perf_counter() - t + (float(part["seconds"]) if part else 0.0)
        if info["stopped"]:
            stamps.mark(f"part-{stage}", secs, step=info["step"], total=info["total"])
            raise study.SittingOver(stage, info["step"], info["total"])
        stamps.mark(stage, secs, **info)
        durations[stage] = (secs, False)


def evaluate_runs(source: Source, seeds: tuple[int, ...], work: Path, max_samples: int | None = None,
                  split: str = "val") -> dict:
    """``r4dyn eval`` of every run on ``split`` of the real table set, with the real channel as radar input, into
    ``work/eval[-<split>]/``."""
    from r4dyn.eval.run import evaluate, open_nuscenes, write_outputs

    nusc = open_nuscenes(source.root, source.version)
    gt_cache: dict = {}
    out = {}
    for seed in seeds:
        for channel in LABELS:
            for model in source.models:
                name = run_name(model, channel, seed)
                res = evaluate(work / "runs" / name, source.root, source.version, split=split, nusc=nusc, name=name,
                               gt_cache=gt_cache, radar_channel=EVAL_CHANNEL, max_samples=max_samples)
                write_outputs(eval_folder(work, split) / name, res)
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


def eval_folder(work: Path, split: str) -> Path:
    return work / ("eval" if split == "val" else f"eval-{split}")


def load_results(seeds: tuple[int, ...], work: Path, models: tuple[str, ...] = MODELS,
                 split: str = "val") -> dict[tuple[str, str], list]:
    """``{(model, channel): [Results per seed]}`` (in ``seeds`` order) of the evaluations on ``split``."""
    from r4dyn.eval.results import read_results

    return {(m, c): [read_results(eval_folder(work, split) / run_name(m, c, s) / "metrics.json") for s in seeds]
            for m in models for c in LABELS}


def fmt_pct(values: list[float], unit: str = " %") -> str:
    """The mean of ``values`` then each of them, signed, one decimal; ``unit`` after the mean (" %" for losses,
    "" for differences of two losses, which are percentage points)."""
    v = [x for x in values if math.isfinite(x)]
    if not v:
        return "-"
    mean = sum(v) / len(v)
    return f"{mean:+.1f}{unit} ({', '.join(f'{x:+.1f}' for x in values)})"


def analysis_rows(study, results: dict, subset: str, val: dict | None = None
                  ) -> tuple[list[list[str]], list[list[str]]]:
    """(metric rows, loss rows) of the report: metrics of ``results``, the scale check of ``val`` (the val split's
    results of the same runs; default ``results`` themselves)."""
    from r4dyn.eval.results import fmt_value, mean_over_seeds

    val = results if val is None else val
    metric_rows = []
    for (m, c), rs in results.items():
        passed = [study.scale_check(m, r) for r in val[(m, c)]]
        mean = mean_over_seeds(rs)
        metric_rows.append([m, c] + [fmt_value(mean.value(subset, g), mean.std(subset, g)) for g in GROUPS]
                           + [fmt_value(mean.value("all", "All", "d1"), mean.std("all", "All", "d1")),
                              f"{sum(p for p, _ in passed)}/{len(passed)}"
                              + ("" if all(p for p, _ in passed) else f" ({next(w for p, w in passed if not p)})")])
    loss_rows = []
    for m in dict.fromkeys(m for m, _ in results):
        ok_all = {c: all(study.scale_check(m, r)[0] for r in val[(m, c)]) for c in LABELS}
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
            loss_rows.append([m, g, fmt_pct(loss["sim"]), fmt_pct(loss["naive"]), fmt_pct(gain, ""),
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
    rows = [[label] + [fmt.format(f[c][k]) if math.isfinite(f[c].get(k, math.nan)) else "-" for c in LABELS]
            for k, label, fmt in keys]
    for q, unit in (("range_m", "m"), ("azimuth_deg", "deg"), ("rcs_dbsm", "dB"), ("points_per_sweep", "points")):
        rows.append([f"Wasserstein to real, {q} ({unit})", "0"]
                    + [f"{stats['distances'][c][q]['wasserstein']:.2f}" for c in ("sim", "naive")])
    return rows


def earlier_commits(stamps, durations: dict) -> str:
    """A sentence naming the commits the stages stamped by an earlier run ran at ("" when none): the simulated
    channels and trainings of a report written later are the earlier code's."""
    by_commit = stamps.commits([stage for stage, (_, earlier) in durations.items() if earlier])
    if not by_commit:
        return ""
    parts = [f"{c} ({len(v)} stage{'s' if len(v) > 1 else ''}: {', '.join(v[:3])}{', ...' if len(v) > 3 else ''})"
             for c, v in sorted(by_commit.items())]
    return " Stages of an earlier run ran at commit " + "; ".join(parts) + "; this report was written later."


def write_report(path: Path, study, plan, source: Source, seeds: tuple[int, ...], work: Path, stamps,
                 durations: dict, started: str, argv: list[str], speed_s: float, max_eval: int | None = None) -> None:
    from simradar.io.atomic import atomic_write_text

    val = load_results(seeds, work, source.models)
    results = load_results(seeds, work, source.models, source.table_split)
    subset = "day-clear" if all(math.isfinite(r.value("day-clear")) for rs in results.values() for r in rs) else "all"
    metric_rows, loss_rows = analysis_rows(study, results, subset, val)
    stats = json.loads((work / "stamps" / "s2r-stats.json").read_text())
    total = sum(s for s, _ in durations.values())
    seed_list = ", ".join(str(s) for s in seeds) + ("" if seeds == plan.seeds else
                                                    f" (the first {len(seeds)} of the plan's {len(plan.seeds)}: "
                                                    "a budget cut, --seeds)")
    root, version = source.root, source.version
    interp = HERE / f"interpretation-{plan.name}.md"
    if source.synthetic:
        world = (f"World: the synthetic study's `{plan.name}` world ({plan.scenes} scenes of {plan.seconds:g} s, "
                 f"preset `{plan.synth_preset}`, seed {plan.world_seed}). Real radar: its mesh radar `RADAR_FRONT`. ")
    else:
        world = (f"Data: the nuScenes dataroot `{root}`, table set `{version}` (train split for training, val split "
                 f"for evaluation). Real radar: its `RADAR_FRONT` (Continental ARS 408-21). Plan `{plan.name}`: "
                 f"{plan.size_wh[0]}x{plan.size_wh[1]}, batch {plan.batch_size}, {plan.epochs} epochs (the paper's "
                 f"schedule in proportion), "
                 + ("every" if plan.target_stride == 1 else f"every {plan.target_stride}th") + " training key frame a "
                 f"target, device "
                 f"{plan.device}; extra config " + ", ".join(f"`{k}={v}`" for k, v in source.config.items()) + ". ")
    lines = [
        f"# Sim-to-real radar study ({plan.name})",
        "",
        f"Generated by `python studies/sim_to_real/run.py {' '.join(argv)}`".rstrip() + f" on {started}, commit "
        f"{study.git_commit()}.",
        "",
        f"Device: {study.device_line()}. Speed reference: a 3 M-step Python loop took {speed_s:.2f} s in this run.",
        "",
        world + "Simulated: `simradar nuscenes` on its LiDAR (`RADAR_FRONT_SIM`). Naive: `simradar nuscenes --naive` "
        "(`RADAR_FRONT_NAIVE`). Seeds: " + seed_list + f". Radar loss weight λ3 = {source.radar_weight:g}"
        + source.radar_weight_origin
        + f". Tables: {source.table_split} scenes; the scale check: val scenes"
        + ("" if max_eval is None else f" (val and test: their first {max_eval} key frames only, a budget cut, "
                                       "--max-eval)")
        + f"; `{EVAL_CHANNEL}` as the radar input "
        f"of every run, unscaled (metric) AbsRel, subset `{subset}`.",
        "",
        f"Total time of the stages: {total / 60:.1f} min (stages stamped by an earlier run are counted with their "
        "time then)." + earlier_commits(stamps, durations),
        "",
        "## The three radars (key frames)",
        "",
        study.md_table(["figure", "real (RADAR_FRONT)", "sim (RADAR_FRONT_SIM)", "naive (RADAR_FRONT_NAIVE)"],
                       stats_rows(stats)),
        "## Precondition: the scale check",
        "",
        f"AbsRel per class (mean ± sd over seeds; {source.table_split} scenes, subset `{subset}`), unscaled d1 "
        f"({source.table_split} scenes, every condition), and how many seeds pass the synthetic study's scale check "
        f"on the val scenes (unscaled d1 >= {study.D1_MIN}, top third farther than the bottom quarter on >= "
        f"{100 * study.STRUCTURE_MIN:.0f} % of images; the first failing seed's reason in brackets).",
        "",
        study.md_table(["model", "trained on", *[f"AbsRel {g}" for g in GROUPS], "d1 (All)", "scale check (val)"],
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
        "The study calls the libraries; these commands reproduce its stages one by one.", "", "```bash"]
    if source.synthetic:
        flag = {"quick": " --quick", "full": ""}.get(plan.name, f" --plan {plan.name}")
        lines.append(f"python studies/synthetic/run_study.py{flag}   # the world, baseline (the stages this study "
                     "reuses)")
    lines += [f"simradar nuscenes {root} --version {version} --density 0.03%",
              f"simradar nuscenes {root} --version {version} --density 0.03% --naive"]
    forward = float(json.loads((work / "stamps" / "odometry.json").read_text())["mean_translation_m"])
    if not source.synthetic:  # the baseline run r4dyn-l forks from (in the synthetic study it is run_study's)
        base = work / "runs" / study.run_name("baseline", seeds[0])
        sets = " ".join(f"--set '{o}'" for o in config_overrides(study, plan, "baseline", seeds[0], forward, source))
        lines.append(f"r4dyn train --preset baseline --data nuscenes:{root} --version {version} {sets} --out {base}"
                     "   # stopped at the radar start (the study: max_steps)")
    for c, (ch, table_set) in source.channels.items():
        for m in source.models:
            sets = " ".join(f"--set '{o}'" for o in config_overrides(study, plan, m, seeds[0], forward, source))
            fork = ""
            if m == source.models[0]:
                cfg = study.study_config(plan, m, seeds[0], forward)
                done = stamps.done(f"train-{run_name(m, c, seeds[0])}") or {}
                spe = int(done.get("total", 0)) // cfg.schedule.epochs
                fork = f" --fork-from {study.fork_checkpoint(work, seeds[0], cfg.schedule.radar_start_epoch * spe)}"
            run = work / "runs" / run_name(m, c, seeds[0])
            lines.append(f"r4dyn train --preset {study.split_variant(m)[0]} --data nuscenes:{root} "
                         f"--version {table_set} --radar-channel {ch} {sets}{fork} --out {run}")
            lines.append(f"r4dyn eval {run} --data nuscenes:{root} --version {version} --radar-channel "
                         f"{EVAL_CHANNEL} --out {work / 'eval' / run.name}"
                         + ("" if source.table_split == "val" else f" && r4dyn eval {run} --data nuscenes:{root} "
                            f"--version {version} --radar-channel {EVAL_CHANNEL} --split {source.table_split} "
                            f"--out {eval_folder(work, source.table_split) / run.name}"))
    lines += ["```", ""]
    atomic_write_text(path, "\n".join(lines) + "\n")


def stages(study, plan, source: Source, seeds: tuple[int, ...], work: Path, stamps, durations: dict, sitting,
           workers: int, max_eval: int | None) -> None:
    """Every stage of the study in order, each skipped when stamped done (:class:`r4dyn.study.SittingOver` at a
    sitting's end)."""
    if source.synthetic:
        study.timed(stamps, "synth", lambda: study.synth_worlds(plan, work, workers, rerender=stamps.redo), durations,
                    sitting)
    odo = study.timed(stamps, "odometry", lambda: study.odometry(plan, work, source.root, source.version,
                                                                 source.config.get("data.use_sweeps", True)),
                      durations, sitting)
    study.timed(stamps, "s2r-simulate", lambda: simulate_channels(source, plan, workers), durations, sitting)
    study.timed(stamps, "s2r-stats", lambda: radar_stats(source), durations, sitting)
    train_runs(study, plan, source, seeds, work, stamps, durations, float(odo["mean_translation_m"]), sitting)
    stage = "s2r-eval" + ("" if seeds == plan.seeds else f"-{len(seeds)}-seeds") + \
        ("" if max_eval is None else f"-max{max_eval}")
    study.timed(stamps, stage, lambda: evaluate_runs(source, seeds, work, max_eval), durations, sitting)
    if source.table_split != "val":
        study.timed(stamps, stage.replace("s2r-eval", f"s2r-eval-{source.table_split}"),
                    lambda: evaluate_runs(source, seeds, work, max_eval, source.table_split), durations, sitting)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="the synthetic study's quick plan (1 seed, a smoke run)")
    ap.add_argument("--converged", action="store_true",
                    help="the synthetic study's converged plan (40 epochs, about 2.3 h on 2 cores: use --sitting)")
    ap.add_argument("--sitting", type=float, default=None, metavar="MINUTES",
                    help="end this call after MINUTES at the next training step or stage (exit 3; rerun to continue)")
    ap.add_argument("--dataroot", default=None, help="a nuScenes dataroot: the study on its real RADAR_FRONT "
                                                     "(instead of the synthetic world; needs --version, --out)")
    ap.add_argument("--version", default=None, help="the dataroot's table set, e.g. v1.0-trainval")
    ap.add_argument("--plan", choices=sorted(NUSCENES_PLANS), default="paper",
                    help="with --dataroot: paper (default; section 4.1, CUDA) or smoke (a few CPU steps)")
    ap.add_argument("--device", default=None, help="with --dataroot: the torch device (default: the plan's)")
    ap.add_argument("--pretrained-path", default=None, metavar="PTH",
                    help="with --dataroot: a local ImageNet ResNet-18 .pth instead of the torch hub download")
    ap.add_argument("--loader-workers", type=int, default=None, metavar="N",
                    help="with --dataroot: data loader processes per training (default 8 on CUDA, else 0)")
    ap.add_argument("--max-eval", type=int, default=None, metavar="N",
                    help="evaluate on the first N val key frames only (a budget cut; the report says so)")
    ap.add_argument("--out", default=None, help="work folder; on the synthetic world shared with the synthetic study "
                                                "of the same plan (default /tmp/r4dyn-study-<plan>)")
    ap.add_argument("--report", default=None, help="report path (default studies/sim_to_real/REPORT[-plan].md; with "
                                                   "--dataroot OUT/REPORT.md)")
    ap.add_argument("--workers", type=int, default=2, help="simradar worker processes (default 2)")
    ap.add_argument("--redo", action="store_true", help="run every stage again even when it is stamped done (the "
                    "worlds rendered again with the simulator at hand; without it a resumed study keeps its world)")
    ap.add_argument("--seeds", type=int, default=None, metavar="N",
                    help="only the first N seeds of the plan (a budget cut; the report says so)")
    args = ap.parse_args(argv)
    if args.device is not None:
        study.check_device(ap, args.device)
    if args.quick and args.converged:
        ap.error("--quick and --converged are two plans: choose one")
    if args.sitting is not None and not (math.isfinite(args.sitting) and args.sitting > 0):
        ap.error(f"--sitting must be a positive number of minutes, got {args.sitting:g}")
    for name, value, low in (("--workers", args.workers, 1), ("--loader-workers", args.loader_workers, 0),
                             ("--max-eval", args.max_eval, 1)):
        if value is not None and value < low:
            ap.error(f"{name} must be >= {low}, got {value}")
    if args.dataroot is None:
        if args.version or args.device or args.pretrained_path or "--plan" in argv:
            ap.error("--version, --plan, --device and --pretrained-path go with --dataroot")
        plan = study.PLANS["quick" if args.quick else ("converged" if args.converged else "full")]
        report = study.report_file(args.report or HERE / ("REPORT.md" if plan.name == "full" else
                                                          f"REPORT-{plan.name}.md"), "sim-to-real")
        work = study.work_folder(args.out or f"/tmp/r4dyn-study-{plan.name}", "sim-to-real")
        source = synthetic_source(study, plan, work)
    else:
        if args.quick or args.converged:
            ap.error("--quick and --converged are plans of the synthetic world; with --dataroot use --plan")
        if not args.version or not args.out:
            ap.error("--dataroot needs --version and --out (the work folder: runs, evaluations, the report)")
        root = Path(args.dataroot)
        if not (root / args.version).is_dir():
            raise user_exit(f"sim-to-real: {root}: no table set folder {args.version}")
        plan, extra = NUSCENES_PLANS[args.plan]
        device = args.device or plan.device
        plan = replace(plan, device=device, amp=plan.amp and device.startswith("cuda"))
        if device.startswith("cuda"):
            import torch

            if not torch.cuda.is_available():
                raise user_exit(f"sim-to-real: plan {args.plan} runs on {device}, and torch.cuda is unavailable "
                                 "(pass --device cpu to run it on the CPU anyway)")
        workers = args.loader_workers if args.loader_workers is not None else (8 if device.startswith("cuda") else 0)
        extra = {**extra, "run.num_workers": workers}
        if args.pretrained_path:
            extra = {k: v for k, v in extra.items() if k != "model.pretrained"} | {"model.pretrained_path":
                                                                                  args.pretrained_path}
        if extra.get("model.pretrained") == "imagenet":  # fetched (or found cached) before any stage: offline, one line
            from r4dyn.models.resnet import imagenet_weights_path
            from simradar.errors import UserError

            try:
                imagenet_weights_path()
            except UserError as exc:
                raise user_exit(f"sim-to-real: {exc} (in this study: --pretrained-path PTH)") from None
        work = study.work_folder(args.out, "sim-to-real")
        source = Source(root.resolve(), args.version, synthetic=False, config=extra)
        report = study.report_file(args.report or work / "REPORT.md", "sim-to-real")
    if args.seeds is not None and not 1 <= args.seeds <= len(plan.seeds):
        ap.error(f"--seeds must be 1..{len(plan.seeds)}")
    seeds = plan.seeds[:args.seeds]
    started = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    speed_s = study.speed_reference()
    context = None if source.synthetic else {  # what the stamps' results depend on (not the loader processes)
        "dataroot": str(source.root), "version": source.version,
        "config": {k: v for k, v in source.config.items() if k != "run.num_workers"}}
    stamps = study.Stamps(work, plan, args.redo, context)
    durations: dict[str, tuple[float, bool]] = {}
    sitting = study.Sitting.of_minutes(args.sitting)
    try:
        stages(study, plan, source, seeds, work, stamps, durations, sitting, args.workers, args.max_eval)
    except study.SittingOver as over:
        log(f"the sitting of {args.sitting:g} min ended before {over.where()} (checkpointed): the same command "
            f"continues there; {len(durations)} stages done so far")
        return 3
    write_report(report, study, plan, source, seeds, work, stamps, durations, started, argv, speed_s, args.max_eval)
    log(f"report: {report}")
    return 0


if __name__ == "__main__":
    from simradar.errors import run_with_boundary

    sys.exit(run_with_boundary("sim-to-real", main,
                               interrupted="interrupted; a rerun resumes from the stages stamped done"))
