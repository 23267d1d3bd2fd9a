"""The synthetic R4Dyn study's plan and its stages (``studies/synthetic/run_study.py`` is its command and report; the
sim-to-real study and the radar-phase diagnostics reuse it): the declared plans, each run's config, the world, the
trainings over seeds with r4dyn-l forked from baseline, the scale check, the declared selection of lambda_3, the
evaluations and the transfer."""

from __future__ import annotations

import json
import math
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

from r4dyn.data import NuScenesDepth
from r4dyn.data.cache import CachedItems
from r4dyn.eval.photometric_check import true_warp_check
from r4dyn.eval.radar_consistency import key_frames, measure
from r4dyn.eval.results import read_results, read_results_set
from r4dyn.eval.run import evaluate, open_nuscenes, write_outputs
from r4dyn.radar import SUPERVISION_SWEEP_OFFSETS
from r4dyn.study.runs import fork_checkpoint, run_name, train_resuming, val_log
from r4dyn.study.stages import NO_LIMIT, Sitting, SittingOver, Stamps, log, user_exit
from r4dyn.study.stats import _mean
from r4dyn.train import load_preset
from r4dyn.train.config import paper_schedule
from r4dyn.train.loop import steps_per_epoch
from r4dyn.train.validate import Validator, val_indices
from r4dyn.transfer.radar import default_config, setting_name
from r4dyn.transfer.study import StudyOptions, run_study
from r4dyn.viz import visualize
from simradar.synth.dataset import synthesize

VERSION = "v1.0-synth"


MODELS = ("monodepth2", "baseline", "r4dyn-l", "r4dyn-li")


ABLATION = "baseline-faithful"


METRIC_MODELS = ("baseline", "r4dyn-l", "r4dyn-li", ABLATION)  # trained with a metric scale source


GROUPS = ("All", "Cars", "NP-Cars", "Vehicles", "NP-Vehicles", "Pedestrians", "Other")

#: The scale check, fixed before any run (issue "R4Dyn learns"): unscaled d1 for metric models and the share of
#: val images whose top third is farther than their bottom quarter.
D1_MIN = 0.5
STRUCTURE_MIN = 0.9


#: The radar loss weights lambda_3 of the declared grid (issue "R4Dyn learns, second round", fixed before any run):
#: the paper's 0.2 first. Each is an r4dyn-l fork of every seed's baseline at the radar start.
RADAR_WEIGHTS = (0.2, 0.06, 0.02, 0.006, 0.002)


PAPER_WEIGHT = 0.2


#: The rule, fixed with the grid: the weight with the lowest mean val Cars AbsRel among those whose r4dyn-l passes
#: the scale check on val in every seed; r4dyn-li then trains with the same weight. It applies only when a model
#: fails the scale check at the paper's weight; otherwise the paper's weight is kept.
SELECTION_RULE = ("the lowest mean val Cars AbsRel among the weights whose r4dyn-l passes the scale check on val in "
                  "every seed; r4dyn-li uses the same weight; applied only when a model fails at the paper's 0.2")


#: The budget's precondition (issue "R4Dyn learns, second round", section 5; fixed before any run of the converged
#: plan): baseline's velocity loss L_v, the mean over its last 50 training steps before the radar start, at most
#: this many metres (1/16 of the world's mean ego motion per frame, 0.80 m; the 4-epoch runs sit flat at 0.14 m,
#: the 40-epoch diagnostic averaged 0.022 m over its whole pre-fork window).
LV_CONVERGED_M = 0.05


def variant(model: str, weight: float = PAPER_WEIGHT) -> str:
    """The name of ``model`` trained with radar loss weight ``weight`` (the paper's weight keeps the plain name)."""
    return model if weight == PAPER_WEIGHT else f"{model}-w{weight:g}"


def split_variant(name: str) -> tuple[str, float]:
    """(model, radar loss weight) of a :func:`variant` name."""
    model, _, w = name.partition("-w")
    return model, float(w) if w else PAPER_WEIGHT


@dataclass(frozen=True)
class StudyPlan:
    """Sizes of one study variant."""

    name: str
    scenes: int
    seconds: float
    conditions: tuple[str, ...]  # per scene, cycled
    synth_preset: str
    kitti_drives: int
    kitti_seconds: float
    size_wh: tuple[int, int]
    batch_size: int
    epochs: int  # a multiple of 4 (the paper's schedule in proportion)
    target_stride: int
    seeds: tuple[int, ...]
    ablation: bool
    val_every: int
    val_samples: int
    transfer_max_frames: int | None
    device: str = "cpu"
    amp: bool = False
    init_depth_m: float = 10.0  # an urban scene's typical depth, a prior (not measured on the data)
    world_seed: int = 0
    #: the last ``test_scenes`` scenes are the test split (claims only); of the others scene i % 5 == 4 (or the
    #: last of < 5) is a val scene (scale check and selection), the rest train
    test_scenes: int = 0
    radar_weights: tuple[float, ...] = RADAR_WEIGHTS


# Full and GPU worlds: the 15 scenes of the first round (train and val unchanged: scene i's seed is
# world_seed * 1000 + i), then 3 test scenes with the val split's conditions (rain, clear, night).
_WORLD = ("clear",) * 4 + ("rain",) + ("clear",) * 9 + ("night",) + ("rain", "clear", "night")


PLANS = {
    # every second camera frame a target: the grid's forks and the selected r4dyn-li fit the 10 minutes
    "quick": StudyPlan("quick", scenes=4, seconds=5.0, conditions=("clear",), synth_preset="tiny", kitti_drives=1,
                       kitti_seconds=4.0, size_wh=(128, 64), batch_size=4, epochs=4, target_stride=2, seeds=(0,),
                       ablation=False, val_every=10, val_samples=8, transfer_max_frames=16, test_scenes=1,
                       radar_weights=(0.2, 0.02)),  # a smoke run of the grid and the selection, within 10 minutes
    "full": StudyPlan("full", scenes=18, seconds=6.0, conditions=_WORLD, synth_preset="study",
                      kitti_drives=2, kitti_seconds=6.0, size_wh=(128, 64), batch_size=4, epochs=4, target_stride=4,
                      seeds=(0, 1, 2), ablation=True, val_every=20, val_samples=12, transfer_max_frames=60,
                      test_scenes=3),
    # the full plan at the paper's 40 epochs, sized so that baseline's L_v converges before the radar start (the
    # 40-epoch diagnostic of RADAR-BUDGET.md: 0.022 m); the same number of validations per run as the full plan.
    # About 3.5 h on 2 cores (a seed ~58 min, measured 2026-12-24): run it in sittings (--sitting)
    "converged": StudyPlan("converged", scenes=18, seconds=6.0, conditions=_WORLD, synth_preset="study",
                           kitti_drives=2, kitti_seconds=6.0, size_wh=(128, 64), batch_size=4, epochs=40,
                           target_stride=4, seeds=(0, 1, 2), ablation=True, val_every=200, val_samples=12,
                           transfer_max_frames=60, test_scenes=3),
    # sized for one H100 in <= 10 minutes before the radar weight grid (not run yet: no GPU was lent to the
    # sessions that wrote it; the grid adds four short forks per seed)
    "gpu": StudyPlan("gpu", scenes=18, seconds=8.0, conditions=_WORLD, synth_preset="study",
                     kitti_drives=2, kitti_seconds=8.0, size_wh=(320, 192), batch_size=12, epochs=8,
                     target_stride=2, seeds=(0, 1, 2), ablation=True, val_every=50, val_samples=16,
                     transfer_max_frames=100, device="cuda", amp=True, test_scenes=3),
}


def study_config(plan: StudyPlan, model: str, seed: int, forward_m: float):
    """The TrainConfig of one run (preset + the plan; the ablation is baseline with Monodepth2's initialisation;
    a :func:`variant` name sets the radar loss weight).

    ``forward_m``: the initial forward translation per frame (the training set's mean odometry translation, see
    :func:`odometry`)."""

    model, weight = split_variant(model)
    cfg = load_preset("baseline" if model == ABLATION else model)
    init = {} if model == ABLATION else {"model.init_depth_m": plan.init_depth_m,
                                         "model.init_forward_m": round(forward_m, 4)}
    radar = {"loss.radar.weight": weight} if cfg.data.radar_supervision else {}
    return cfg.replace({"data.size_wh": plan.size_wh, "optim.batch_size": plan.batch_size, "data.use_sweeps": True,
                        "data.target_stride": plan.target_stride, "run.val_every": plan.val_every,
                        "run.val_samples": plan.val_samples, "run.checkpoint_every": 10**9, "run.amp": plan.amp,
                        **paper_schedule(plan.epochs), **init, **radar},
                       seed=seed, preset=model if model == ABLATION else cfg.preset)


def overrides(plan: StudyPlan, model: str, seed: int, forward_m: float) -> list[str]:
    """The ``--set`` items that turn the preset into :func:`study_config` (for the equivalent CLI commands)."""

    preset = split_variant(model)[0]
    base = load_preset("baseline" if preset == ABLATION else preset).flat()
    cfg = study_config(plan, model, seed, forward_m).flat()
    out = []
    for k, v in cfg.items():
        if v != base[k] and k not in ("preset", "notes"):
            out.append(f"{k}={json.dumps(v) if isinstance(v, list) else v}")
    return out


def synth_worlds(plan: StudyPlan, work: Path, workers: int, rerender: bool = False) -> dict:
    """The study's two worlds. A scene already rendered in ``work`` with the same parameters is kept, whatever
    simulator made it (a study resumed after a code change trains on the world it started with); ``rerender``
    (``--redo``) renders every scene again with the simulator at hand."""
    s = synthesize(work / "data", "nuscenes", plan.scenes, plan.seconds, plan.world_seed, plan.synth_preset,
                   plan.conditions, workers=workers, test_scenes=plan.test_scenes, overwrite=rerender)
    k = synthesize(work / "kitti_world", "kitti", plan.kitti_drives, plan.kitti_seconds, plan.world_seed + 1,
                   "tiny", ("clear",), workers=workers, overwrite=rerender)
    return {"nuscenes": s, "kitti": k}


def odometry(plan: StudyPlan, work: Path, root: Path | None = None, version: str = VERSION,
             use_sweeps: bool = True) -> dict:
    """Mean norm (m) of the odometry translation between a training target and its next camera frame (of the
    training split of ``root`` / ``version``, camera sweeps or key frames only; default: the study's world in
    ``work``, its sweeps).

    The scale-aware initialisation starts the pose head at this forward motion: at this budget the pose head's
    translation hardly moves from where it starts (its output is scaled by 0.01, and Adam's steps are about the
    learning rate), so the velocity supervision's scale enters through the start value. It is a statistic of the
    odometry the velocity-supervised models train with anyway; monodepth2 gets the same start (median scaling
    removes its scale at evaluation)."""
    import numpy as np


    ds = NuScenesDepth(root or work / "data" / "nuscenes", version, split="train", size_wh=plan.size_wh,
                       use_sweeps=use_sweeps, target_stride=plan.target_stride)
    norms = []
    for token, _ in ds.items:
        nxt = ds.nusc.get("sample_data", token)["next"]
        norms.append(float(np.linalg.norm(ds._relative_translation(token, nxt).numpy())))
    return {"mean_translation_m": float(np.mean(norms)), "p10_m": float(np.percentile(norms, 10)),
            "p90_m": float(np.percentile(norms, 90)), "items": len(norms)}


def photometric_check(plan: StudyPlan, work: Path) -> dict:
    ds = NuScenesDepth(work / "data" / "nuscenes", VERSION, split="train", size_wh=plan.size_wh, augment=False,
                       use_sweeps=True)
    idx = val_indices(len(ds), 24)
    return {"size_wh": list(plan.size_wh), "items": len(idx), **true_warp_check(ds, idx)}


#: The sizes and sweep sets of the radar consistency table (section 1 of the issue): the study's size and the GPU
#: plan's, the paper's seven sweeps and the reference sweep alone.
CONSISTENCY_SIZES = ((128, 64), (320, 192))


ONE_SWEEP = (0,)


def radar_consistency(plan: StudyPlan, work: Path, real_root: Path | None) -> dict:
    """Section 1: does L_r vanish at the true depth? :func:`r4dyn.eval.radar_consistency.measure` on the study
    world's train key frames (dense ray-cast truth and, as on real data, LiDAR truth) and on a real nuScenes
    dataroot (its RADAR_FRONT, LiDAR truth), at :data:`CONSISTENCY_SIZES`, with the paper's 7 sweeps and 1 sweep."""

    rows = []
    sources = [("study world", work / "data" / "nuscenes", VERSION, "train", ("dense", "lidar"))]
    if real_root is not None:
        sources.append((real_root.name, real_root, "v1.0-mini", "all", ("lidar",)))
    for label, root, version, split, truths in sources:
        nusc = None
        for size in CONSISTENCY_SIZES:
            ds = NuScenesDepth(root, version, split=split, size_wh=size, radar_supervision=True, nusc=nusc)
            nusc = ds.nusc
            tokens = key_frames(ds)
            by_sweeps = {sweeps: measure(ds, tokens, truths, sweeps) for sweeps in (SUPERVISION_SWEEP_OFFSETS,
                                                                                   ONE_SWEEP)}
            for truth in truths:
                for sweeps, figures in by_sweeps.items():
                    rows.append({"data": label, "size_wh": list(size), "truth": truth, "sweeps": len(sweeps),
                                 **figures[truth]})
    return {"rows": rows}


def first_runs(plan: StudyPlan) -> list[str]:
    """The variants trained before the selection, in training order per seed: monodepth2, baseline, the r4dyn-l
    grid (forks of baseline at the radar start), r4dyn-li at the paper's weight, the ablation."""
    return ["monodepth2", "baseline", *(variant("r4dyn-l", w) for w in plan.radar_weights), "r4dyn-li",
            *((ABLATION,) if plan.ablation else ())]


def train_all(plan: StudyPlan, work: Path, stamps: Stamps, durations: dict, forward_m: float,
              variants: list[str] | None = None, sitting: Sitting = NO_LIMIT) -> None:
    """Every run of ``variants`` (default :func:`first_runs`) of every seed (resuming), in an order that lets the
    r4dyn-l variants fork from baseline at the radar start. Each run checkpoints at every quarter of its schedule
    (a crash loses at most a quarter run) and where the ``sitting`` ends (:class:`SittingOver`); a run's stamp holds
    its seconds summed over the sittings it took (``part-<stage>`` stamps carry them between calls)."""
    import torch


    variants = list(variants or first_runs(plan))
    todo = [(m, s) for s in plan.seeds for m in variants if stamps.done(f"train-{run_name(m, s)}") is None]
    if not todo:  # every run is done: nothing to load
        for s in plan.seeds:
            for m in variants:
                durations[f"train-{run_name(m, s)}"] = (stamps.done(f"train-{run_name(m, s)}")["seconds"], True)
        return
    torch.manual_seed(0)
    root = work / "data" / "nuscenes"
    t0 = time.perf_counter()
    base_cfg = study_config(plan, "r4dyn-li", plan.seeds[0], forward_m)
    ds = NuScenesDepth(root, VERSION, split="train", size_wh=plan.size_wh, augment=True, use_sweeps=True,
                       target_stride=plan.target_stride, radar_supervision=True, radar_input=True)
    cache = CachedItems(ds)
    cache.fill()
    val_items = Validator.from_nuscenes(root, VERSION, base_cfg, nusc=ds.nusc)
    if val_items is None:
        raise user_exit(f"study: no val key frame with LiDAR in {root}")
    log(f"data: {cache.summary()}; validation on {len(val_items)} val key frames "
        f"({time.perf_counter() - t0:.0f} s)")
    runs = work / "runs"

    spe = steps_per_epoch(len(cache), plan.batch_size)
    # the fork step (75 %) is a quarter: keep_last=2 keeps it until the forks are done (baseline's rest trains after
    # them); two 0.3 GB step files a run at most
    quarter = max(1, plan.epochs // 4) * spe

    def setup(model: str, seed: int) -> tuple:  # train_resuming's leading arguments for one run
        cfg = study_config(plan, model, seed, forward_m).replace(checkpoint_every=quarter, keep_last=2)
        validator = Validator(val_items.items, val_items.gts, cfg.model.min_depth, cfg.model.max_depth)
        return cfg, cache.with_seed(seed), runs / run_name(model, seed), plan.device, validator

    def part_s(stage: str) -> float:  # this stage's seconds in earlier sittings
        part = stamps.done(f"part-{stage}")
        return float(part["seconds"]) if part else 0.0

    def trained(stage: str, info: dict, secs: float) -> None:  # a sitting's end: carry the time, stop the call
        if info["stopped"]:
            stamps.mark(f"part-{stage}", secs, step=info["step"], total=info["total"])
            raise SittingOver(stage, info["step"], info["total"])

    def stage_run(model: str, seed: int, **kw) -> None:
        stage = f"train-{run_name(model, seed)}"
        if stamps.done(stage) is not None:
            durations[stage] = (stamps.done(stage)["seconds"], True)
            return
        sitting.check(stage)
        t = time.perf_counter()
        log(stage + (" (forked from baseline at the radar start)" if "fork_from" in kw else ""))
        info = train_resuming(*setup(model, seed), stop_after_s=sitting.left_s(), **kw)
        secs = time.perf_counter() - t + part_s(stage)
        trained(stage, info, secs)
        stamps.mark(stage, secs, **info)
        durations[stage] = (secs, False)

    for seed in plan.seeds:
        fork_step = study_config(plan, "r4dyn-l", seed, forward_m).schedule.radar_start_epoch * spe
        forks = [m for m in variants if split_variant(m)[0] == "r4dyn-l"]
        b_stage = f"train-{run_name('baseline', seed)}"
        for model in variants:
            if model == "baseline" and forks and stamps.done(b_stage) is None:
                pending = [f for f in forks if stamps.done(f"train-{run_name(f, seed)}") is None]
                if pending and not fork_checkpoint(work, seed, fork_step).is_file():
                    sitting.check(b_stage)
                    t = time.perf_counter()
                    log(f"{b_stage}: steps 1-{fork_step} (the r4dyn-l variants fork there)")
                    info = train_resuming(*setup("baseline", seed), max_steps=fork_step,
                                          stop_after_s=sitting.left_s())
                    secs = time.perf_counter() - t + part_s(b_stage)
                    trained(b_stage, info, secs)
                    stamps.mark(f"part-{b_stage}", secs, step=info["step"], total=info["total"])
                for f in forks:
                    stage_run(f, seed, fork_from=fork_checkpoint(work, seed, fork_step))
                stage_run("baseline", seed)  # the rest of its run (a resume: the same as one uninterrupted run)
            elif model in forks:
                stage_run(model, seed, fork_from=fork_checkpoint(work, seed, fork_step))
            else:
                stage_run(model, seed)


def eval_runs(plan: StudyPlan, work: Path, variants: list[str], split: str) -> dict:
    """``r4dyn eval`` of every seed's run of ``variants`` on ``split`` into ``work/eval[-test]/<run>/``."""

    root = work / "data" / "nuscenes"
    nusc = open_nuscenes(root, VERSION)
    cache: dict = {}
    out = {}
    for seed in plan.seeds:
        for model in variants:
            name = run_name(model, seed)
            res = evaluate(work / "runs" / name, root, VERSION, split=split, nusc=nusc, name=name, gt_cache=cache)
            write_outputs(eval_dir(work, split) / name, res)
            out[name] = res.info["images"]
    return {"images": out}


def eval_dir(work: Path, split: str) -> Path:
    return work / ("eval" if split == "val" else f"eval-{split}")


def select_radar_weight(plan: StudyPlan, work: Path) -> dict:
    """The declared selection of lambda_3 on val (:data:`SELECTION_RULE`): the grid's r4dyn-l rows (per-seed scale
    check, mean val AbsRel and Cars AbsRel over all val images), whether the fallback applies (some model fails the
    scale check at the paper's weight) and the selected weight (None when no weight passes in every seed)."""
    results = load_results(plan, work, "val", first_runs(plan))
    grid = {}
    for w in plan.radar_weights:
        rs = results[variant("r4dyn-l", w)]
        checks = [scale_check("r4dyn-l", r) for r in rs]
        grid[f"{w:g}"] = {"weight": w, "passes": all(ok for ok, _ in checks), "why": [why for _, why in checks],
                          "d1": [r.value("all", "All", "d1") for r in rs],
                          "abs_rel": _mean([r.value("all", "All", "abs_rel") for r in rs]),
                          "cars_abs_rel": _mean([r.value("all", "Cars", "abs_rel") for r in rs])}
    paper_fails = [m for m in MODELS if not all(scale_check(m, r)[0] for r in results[m])]
    selected: float | None = PAPER_WEIGHT
    if paper_fails:
        passing = [g for g in grid.values() if g["passes"] and math.isfinite(g["cars_abs_rel"])]
        selected = min(passing, key=lambda g: g["cars_abs_rel"])["weight"] if passing else None  # ties: grid order
    return {"grid": grid, "paper_fails": paper_fails, "fallback": bool(paper_fails), "selected": selected}


def second_runs(selection: dict) -> list[str]:
    """The variants trained after the selection: r4dyn-li at the selected weight (none when it is the paper's, or
    when nothing was selected)."""
    w = selection.get("selected")
    return [] if w is None or w == PAPER_WEIGHT else [variant("r4dyn-li", w)]


def claim_models(selection: dict) -> dict[str, str]:
    """Claim role -> variant: monodepth2, baseline, and r4dyn-l / r4dyn-li at the selected weight (the paper's when
    the fallback does not apply or selected nothing)."""
    w = selection.get("selected")
    w = PAPER_WEIGHT if w is None else w
    return {"monodepth2": "monodepth2", "baseline": "baseline", "r4dyn-l": variant("r4dyn-l", w),
            "r4dyn-li": variant("r4dyn-li", w)}


def all_runs(plan: StudyPlan, selection: dict) -> list[str]:
    return first_runs(plan) + second_runs(selection)


def transfer_all(plan: StudyPlan, work: Path, variants: list[str]) -> dict:
    """The transfer of every seed's ``variants`` to the KITTI-format world (:func:`r4dyn.transfer.study.run_study`).
    The stage runs only when it is not stamped done (or with ``--redo``): what an earlier call left in
    ``WORK/transfer`` (the study's own folder) is stale, so it starts from an empty one; the pseudo-radar is made
    again with the simulator at hand (a cached conversion of another simulator version would be refused)."""
    shutil.rmtree(work / "transfer", ignore_errors=True)
    out = {}
    first = plan.seeds[0]
    radar = work / "transfer" / f"s{first}" / "radar" / setting_name(default_config(0.03))
    for seed in plan.seeds:  # the first seed generates the pseudo-radar, the others read it
        opts = StudyOptions(kitti_root=work / "kitti_world" / "kitti",
                            checkpoints=[work / "runs" / run_name(m, seed) for m in variants],
                            out=work / "transfer" / f"s{seed}", max_frames=plan.transfer_max_frames, density=0.03,
                            figure=3 if seed == first else 0, radar_dir=None if seed == first else radar)
        with open(os.devnull, "w") as sink:
            res = run_study(opts, out=sink)
        out[seed] = res["settings"]["frames"]
    return {"frames": out, "variants": list(variants)}


def viz(plan: StudyPlan, work: Path) -> dict:
    paths = visualize(work / "runs" / run_name("r4dyn-li", plan.seeds[0]), work / "data" / "nuscenes", VERSION,
                      split="val", max_samples=2, out_dir=work / "viz")
    return {"frames": len(paths)}


def load_results(plan: StudyPlan, work: Path, split: str, variants: list[str]) -> dict[str, list]:
    """``{variant: [Results per seed]}`` of the evaluations on ``split`` (seed order of the plan)."""

    return {m: [read_results(eval_dir(work, split) / run_name(m, s) / "metrics.json").renamed(m) for s in plan.seeds]
            for m in variants}


def load_transfer(plan: StudyPlan, work: Path) -> dict[str, list]:
    """``{variant: [Results per seed]}`` of the transfer, each entry named by its run folder (``<variant>-s<seed>``)."""

    out: dict[str, list] = {}
    for seed in plan.seeds:
        entries, _, _ = read_results_set(work / "transfer" / f"s{seed}" / "metrics.json")
        for e in entries:
            ckpt = Path(str(e.info.get("checkpoint")))
            folder = next((p.name for p in (ckpt, *ckpt.parents) if p.name.endswith(f"-s{seed}")), ckpt.name)
            name = folder[: -len(f"-s{seed}")]
            out.setdefault(name, []).append(e.renamed(name))
    return out


def scale_check(model: str, res) -> tuple[bool, str]:
    """(passed, reason) of one run's val results against :data:`D1_MIN` / :data:`STRUCTURE_MIN`."""
    d1 = res.value("all", "All", "d1")
    share = float((res.info.get("structure") or {}).get("top_farther_share", float("nan")))
    problems = []
    if split_variant(model)[0] in METRIC_MODELS and not d1 >= D1_MIN:
        problems.append(f"unscaled d1 {d1:.3f} < {D1_MIN}")
    if not share >= STRUCTURE_MIN:
        problems.append(f"top third farther on {100 * share:.0f} % < {100 * STRUCTURE_MIN:.0f} % of images")
    return not problems, "; ".join(problems) or "passes"


def results_subset(results: dict[str, list]) -> str:
    return "day-clear" if all(math.isfinite(r.value("day-clear")) for rs in results.values() for r in rs) else "all"


def radar_start_records(plan: StudyPlan, work: Path) -> dict[int, dict]:
    """Per seed, baseline's validation record at the radar start: the last record before the radar epochs in
    r4dyn-l's log (its steps up to the fork are baseline's, carried over)."""
    out = {}
    start = plan.epochs * 3 // 4
    for s in plan.seeds:
        before = [r for r in val_log(work, run_name("r4dyn-l", s)) if r["epoch"] < start]
        if before:
            out[s] = before[-1]
    return out


def radar_start_step(plan: StudyPlan, work: Path) -> int | None:
    """The radar start step of seed 0, where r4dyn-l forks (None before baseline's training is stamped)."""

    stamp = work / "stamps" / f"train-{run_name('baseline', plan.seeds[0])}.json"
    if not stamp.is_file():
        return None
    spe = int(json.loads(stamp.read_text())["steps_per_epoch"])
    return paper_schedule(plan.epochs)["schedule.radar_start_epoch"] * spe
