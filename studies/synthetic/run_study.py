"""The synthetic R4Dyn study in one command: world, trainings over seeds, scale check, claims, transfer, REPORT.md.

    python studies/synthetic/run_study.py [--quick | --plan converged | --device cuda] [--out DIR] [--workers N]
                                          [--sitting MINUTES] [--redo] [--real-scene DATAROOT]

Everything runs in this process through the libraries (``simradar.synth``, ``r4dyn.train``, ``r4dyn.eval``,
``transfer.study``); no command of our own tools is spawned. Stages resume: a finished stage leaves a stamp
(``OUT/stamps/<stage>.json`` holding the plan), a training resumes from its last checkpoint, and a rerun with
another plan into the same ``--out`` stops with one line (use ``--redo`` or another ``--out``). ``--sitting M``
ends a call after M minutes at the next training step or stage boundary (a checkpoint there, exit code 3): a plan
longer than one sitting (``--plan converged``, about 3.5 h on 2 cores) runs over several calls into the same
``--out``, and the report's durations add up every sitting's.

Protocol (see :data:`PLANS`; the report lists every deviation from the paper next to the numbers):

1. A ``simradar synth`` nuScenes-format world (day-clear training scenes; val scenes clear, rain and night in the
   full plan; the last ``test_scenes`` scenes, with the val scenes' conditions, a test split that nothing trains on
   or is selected with) and a KITTI-format world of day-clear drives for the transfer.
2. The photometric signal check (:mod:`r4dyn.eval.photometric_check`): true-depth, true-pose warp error per image
   band at the network size, against the unwarped error; and the radar consistency table
   (:mod:`r4dyn.eval.radar_consistency`: is L_r zero at the true depth?) on the world and, when given
   (``--real-scene`` or ``$R4DYN_REAL_DATA``), on the real nuScenes scene-0523.
3. Per seed: ``monodepth2``, ``baseline``, ``r4dyn-l`` at every radar loss weight of the declared grid
   (:data:`RADAR_WEIGHTS`), ``r4dyn-li`` and the ablation ``baseline-faithful`` (Monodepth2's initialisation), each
   with the paper's schedule in proportion (:func:`r4dyn.train.config.paper_schedule`: lr halved at every 25 %,
   radar supervision from 75 % at the paper's radar lr 1e-5) and, except the ablation, the scale-aware
   initialisation (``init_depth_m``, ``init_forward_m``). The ``r4dyn-l`` runs are forked from ``baseline`` at the
   radar start (:func:`r4dyn.train.train` ``fork_from``: the same computation as training it from step 0, tested).
   Periodic validation logs the scale and structure while the runs train. The items are read once into a shared
   in-memory cache (:class:`r4dyn.data.cache.CachedItems`).
4. ``r4dyn eval`` of every run on the val scenes and the scale check; the declared selection of lambda_3
   (:func:`select_radar_weight`, :data:`SELECTION_RULE`), and ``r4dyn-li`` at the selected weight; ``r4dyn eval``
   of every run on the test scenes, the claims of the paper there with paired per-seed changes, and the transfer of
   every seed's models to the KITTI-format world.
5. ``REPORT.md`` (full) or ``REPORT-<plan>.md`` (``--quick``, ``--plan converged``, ``--device cuda``) next to this
   file, with figures in ``figures-<plan>/``; a person's reading of the numbers goes in ``interpretation-<plan>.md``
   and is embedded.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

from r4dyn.study import (
    ABLATION,
    D1_MIN,
    GROUPS,
    LV_CONVERGED_M,
    MODELS,
    PAPER_WEIGHT,
    PLANS,
    SELECTION_RULE,
    STRUCTURE_MIN,
    VERSION,
    Sitting,
    SittingOver,
    Stamps,
    StudyPlan,
    all_runs,
    check_device,
    claim_models,
    device_line,
    eval_runs,
    first_runs,
    git_commit,
    load_results,
    load_transfer,
    log,
    loss_means,
    md_table,
    odometry,
    overrides,
    paired,
    photometric_check,
    radar_consistency,
    radar_start_records,
    radar_start_step,
    read_jsonl,
    report_file,
    results_subset,
    run_name,
    scale_check,
    second_runs,
    select_radar_weight,
    speed_reference,
    split_variant,
    synth_worlds,
    timed,
    train_all,
    transfer_all,
    user_exit,
    val_log,
    variant,
    verdict,
    viz,
    work_folder,
)

HERE = Path(__file__).resolve().parent

# ------------------------------------------------------------------------------------------------ the report


def consistency_tables(doc: dict) -> list[str]:
    """The report's section-1 tables from the ``radar`` stage's record."""
    rows = doc["rows"]

    def pct(x: float | None) -> str:
        return "-" if x is None or not math.isfinite(x) else f"{100 * x:.1f}"

    head = ["data", "size", "truth at r_j", "sweeps", "frames", "W = 1 px (with truth)",
            "parked / oncoming / leading / stopped / pedestrian %", "on no object %",
            "d_j / truth within 10 % / < 0.8 / > 1.25 (%)"]
    body = [[r["data"], f"{r['size_wh'][0]}x{r['size_wh'][1]}", r["truth"], str(r["sweeps"]), str(r["frames"]),
             f"{r['supervised_pixels']} ({r['with_truth']})",
             " / ".join(pct(r["motion_share"][k]) for k in ("parked", "oncoming", "leading", "stopped", "pedestrian")),
             pct(r.get("on_no_object_share")),
             " / ".join(pct(r["ratio_share"][k]) for k in ("within 10 %", "< 0.8", "> 1.25"))] for r in rows]
    head.append("< 0.8 on parked / oncoming / leading (%)")
    for r, row in zip(rows, body, strict=True):
        by = r.get("near_share_by_motion", {})
        row.append(" / ".join(pct(by.get(k)) for k in ("parked", "oncoming", "leading")))
    cause_keys = ("r_j is a copy", "surface at r_j: own box", "surface at r_j: other box",
                  "surface at r_j: static world", "radar point outside its box footprint")
    causes = [[r["data"], f"{r['size_wh'][0]}x{r['size_wh'][1]}", r["truth"], str(r["sweeps"]), str(r["near_pixels"]),
               *(pct(r["near_by"][k]) for k in cause_keys)] for r in rows]
    return [md_table(head, body), "Where the pixels with d_j / truth < 0.8 come from (shares of those pixels, %):",
            "", md_table(["data", "size", "truth", "sweeps", "pixels < 0.8", *cause_keys], causes)]


# ------------------------------------------------------------------------------------------------ analysis


#: (claim, paper improvement in %, threshold in %, how it is measured)
CLAIMS = (
    ("r4dyn-l lowers Cars AbsRel vs baseline", 27.9, 5.0, ("r4dyn-l", "baseline", "Cars")),
    ("r4dyn-li lowers Cars AbsRel vs baseline", 32.9, 5.0, ("r4dyn-li", "baseline", "Cars")),
    ("r4dyn-l overall AbsRel not worse than baseline", 1.4, -1.0, ("r4dyn-l", "baseline", "All")),
    ("r4dyn-li overall AbsRel not worse than baseline", 4.3, -1.0, ("r4dyn-li", "baseline", "All")),
    ("r4dyn-l: the Cars gain exceeds the overall gain (points)", 26.5, 5.0, ("r4dyn-l", "baseline", "gap")),
    ("r4dyn-li: the Cars gain exceeds the overall gain (points)", 28.6, 5.0, ("r4dyn-li", "baseline", "gap")),
    ("radar input helps: r4dyn-li vs r4dyn-l, AbsRel", 2.9, 0.0, ("r4dyn-li", "r4dyn-l", "All")),
    ("radar input helps: r4dyn-li vs r4dyn-l, Cars AbsRel", 6.9, 0.0, ("r4dyn-li", "r4dyn-l", "Cars")),
)
TRANSFER_CLAIM = ("r4dyn-li beats monodepth2 on the KITTI-format transfer, AbsRel", 11.5, 0.0)


def claim_rows(results: dict[str, list], transfer: dict[str, list], checks: dict[str, bool],
               roles: dict[str, str] | None = None) -> list[list[str]]:
    """The claims table; ``roles`` maps the claims' model names to the variants that play them (default: the same
    names, the paper's weight)."""
    subset = results_subset(results)
    roles = roles or {}
    rows = []

    def add(label, paper, threshold, values, needs):
        mean, se, v = verdict(values, threshold)
        if not all(checks.get(m, False) for m in needs):
            v = "not read: " + ", ".join(m for m in needs if not checks.get(m, False)) + " failed the scale check"
        rows.append([label, f"{paper:+.1f} %", f"> {threshold:+.1f} %",
                     "-" if not math.isfinite(mean) else f"{mean:+.1f} %" + (f" ± {se:.1f}" if len(values) > 1
                                                                           else ""),
                     ", ".join(f"{x:+.1f}" for x in values), v])

    for label, paper, threshold, (a, b, group) in CLAIMS:
        a, b = roles.get(a, a), roles.get(b, b)
        if group == "gap":
            values = [c - o for c, o in zip(paired(results[a], results[b], subset, "Cars"),
                                            paired(results[a], results[b], subset, "All"), strict=True)]
        else:
            values = paired(results[a], results[b], subset, group)
        add(f"{label} ({subset})", paper, threshold, values, (a, b))
    li, md = roles.get("r4dyn-li", "r4dyn-li"), roles.get("monodepth2", "monodepth2")
    if transfer.get(li) and transfer.get(md):
        label, paper, threshold = TRANSFER_CLAIM
        add(label, paper, threshold, paired(transfer[li], transfer[md], "all", "All"), (li, md))
    return rows


def pose_rows(plan: StudyPlan, work: Path, variants: list[str]) -> list[list[str]]:
    rows = []
    for s in plan.seeds:
        for m in variants:
            recs = [r for r in val_log(work, run_name(m, s)) if "t_ratio" in r]
            if recs:
                a, b = recs[0], recs[-1]
                rows.append([run_name(m, s), f"{a['t_ratio']:.3f} (step {a['step']})",
                             f"{b['t_ratio']:.3f} (step {b['step']})", f"{a['t_pred_m']:.3f} -> {b['t_pred_m']:.3f}"])
    return rows


def velocity_rows(plan: StudyPlan, work: Path, window: int = 50) -> list[list[str]]:
    """Per seed, baseline's velocity loss L_v (mean |‖t‖ - ego|, metres) over its first and its last ``window``
    training steps before the radar start, and the pose ‖t‖ / ego at the radar start (is L_v converged when the
    radar starts?)."""
    rows = []
    start = radar_start_records(plan, work)  # the last validation before the radar start: its pose ratio
    fork = radar_start_step(plan, work)
    for s in plan.seeds:
        recs = read_jsonl(work / "runs" / run_name("baseline", s) / "train_log.jsonl")
        if fork is None or not recs:
            continue
        first, last = loss_means(recs, 1, window), loss_means(recs, fork - window + 1, fork)
        t_ratio = start.get(s, {}).get("t_ratio", float("nan"))
        rows.append([str(s), str(fork), f"{first['velocity']:.3f}", f"{last['velocity']:.3f}", f"{t_ratio:.3f}",
                     "yes" if last["velocity"] <= LV_CONVERGED_M else "no"])
    return rows


def curves_png(plan: StudyPlan, work: Path, variants: list[str]) -> bytes:
    """Validation curves of every run: depth/LiDAR scale, unscaled d1, median-scaled AbsRel, structure share."""
    import io

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    panels = (("median_ratio", "predicted / LiDAR depth (median)", True), ("d1", "unscaled δ<1.25", False),
              ("abs_rel_median_scaled", "AbsRel, median-scaled", False),
              ("top_farther_share", "share: top third farther than bottom quarter", False))
    fig = Figure(figsize=(11, 7.5), dpi=100)
    FigureCanvasAgg(fig)
    colours = {"monodepth2": "tab:grey", "baseline": "tab:blue", "r4dyn-l": "tab:orange", "r4dyn-li": "tab:green",
               ABLATION: "tab:red"}
    styles = dict(zip(plan.radar_weights, ("-", "--", "-.", ":", (0, (1, 3))), strict=False))
    for k, (key, title, logy) in enumerate(panels):
        ax = fig.add_subplot(2, 2, k + 1)
        for m in variants:
            preset, weight = split_variant(m)
            for i, s in enumerate(plan.seeds):
                recs = val_log(work, run_name(m, s))
                if not recs:
                    continue
                ax.plot([r["step"] for r in recs], [r.get(key, float("nan")) for r in recs], color=colours[preset],
                        ls=styles.get(weight, "-"), alpha=0.85, lw=1.2, label=m if i == 0 else None)
        if key == "median_ratio":
            ax.axhline(1.0, color="black", lw=0.6, ls="--")
        if key == "d1":
            ax.axhline(D1_MIN, color="black", lw=0.6, ls="--")
        if key == "top_farther_share":
            ax.axhline(STRUCTURE_MIN, color="black", lw=0.6, ls="--")
        if logy:
            ax.set_yscale("log")
        ax.set_title(title, fontsize="medium")
        ax.set_xlabel("training step")
        if k == 0:
            ax.legend(fontsize="small")
    fig.suptitle(f"Validation during training ({len(plan.seeds)} seed(s) per run; line style: radar loss weight; "
                 "black dashed: 1.0 / the scale check)", fontsize="medium")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


# ------------------------------------------------------------------------------------------------ report


def commands(plan: StudyPlan, work: Path, forward_m: float, fork_step: int | None = None) -> list[str]:
    """Equivalent CLI commands of the stages (the study itself calls the libraries).

    ``fork_step``: the radar start step (``radar_start_epoch`` x steps per epoch), where baseline stops for r4dyn-l
    to fork and then resumes; None writes ``FORK_STEP`` for the reader to fill in."""
    data = work / "data" / "nuscenes"
    conds = ",".join(plan.conditions)
    out = [f"simradar synth {work / 'data'} --format nuscenes --preset {plan.synth_preset} --scenes {plan.scenes} "
           f"--seconds {plan.seconds} --seed {plan.world_seed} --conditions {conds}",
           f"simradar synth {work / 'kitti_world'} --format kitti --preset tiny --scenes {plan.kitti_drives} "
           f"--seconds {plan.kitti_seconds} --seed {plan.world_seed + 1} --conditions clear"]
    s = plan.seeds[0]
    step = "FORK_STEP" if fork_step is None else str(fork_step)
    ckpt = "step_FORK_STEP" if fork_step is None else f"step_{fork_step:07d}"
    base_run = work / "runs" / run_name("baseline", s)
    for m in (*MODELS, *((ABLATION,) if plan.ablation else ())):
        preset = "baseline" if m == ABLATION else m
        sets = " ".join(f"--set '{o}'" for o in overrides(plan, m, s, forward_m))
        extra = ""
        if m == "baseline":  # to the radar start only: r4dyn-l forks there, then baseline resumes
            extra = f" --max-steps {step}"
        if m == "r4dyn-l":
            extra = f" --fork-from {base_run}/checkpoints/{ckpt}.ckpt"
        out.append(f"r4dyn train --preset {preset} --data nuscenes:{data} --version {VERSION} "
                   f"--out {work / 'runs' / run_name(m, s)} --device {plan.device} --quiet {sets}{extra}")
        if m == "r4dyn-l":
            out.append(f"r4dyn train --resume {base_run}/checkpoints/last.ckpt --data nuscenes:{data} "
                       f"--version {VERSION} --out {base_run} --device {plan.device} --quiet")
    out.append(f"r4dyn eval {work / 'runs' / run_name('r4dyn-li', s)} --data nuscenes:{data} --version {VERSION} "
               f"--split val --out {work / 'eval' / run_name('r4dyn-li', s)}")
    ckpts = " ".join(str(work / "runs" / run_name(m, s)) for m in MODELS)
    out.append(f"python transfer/eval_kitti.py --kitti-root {work / 'kitti_world' / 'kitti'} --checkpoints {ckpts} "
               f"--density 0.03% --max-frames {plan.transfer_max_frames} --out {work / 'transfer' / f's{s}'}")
    return out


def report_order(plan: StudyPlan, selection: dict) -> list[str]:
    """Every variant of the study in the report's order: the models at the paper's weight, the grid, the selected
    r4dyn-li, the ablation."""
    grid = [variant("r4dyn-l", w) for w in plan.radar_weights if w != PAPER_WEIGHT]
    return [*MODELS, *grid, *second_runs(selection), *((ABLATION,) if plan.ablation else ())]


def write_report(path: Path, plan: StudyPlan, work: Path, stamps: Stamps, durations: dict, started: str,
                 argv: list[str], speed_s: float) -> str:
    from r4dyn.eval.results import class_table, condition_table, headline_table, mean_over_seeds

    selection = json.loads((work / "stamps" / "select.json").read_text())
    order = report_order(plan, selection)
    roles = claim_models(selection)
    val = load_results(plan, work, "val", order)
    results = load_results(plan, work, "test", order)  # claims and tables: the test split
    transfer = load_transfer(plan, work) if (work / "transfer").is_dir() else {}
    radar_doc = work / "stamps" / "radar.json"
    odo = json.loads((work / "stamps" / "odometry.json").read_text())
    forward_m = float(odo["mean_translation_m"])
    means = {m: mean_over_seeds(rs, m) for m, rs in results.items()}
    subset = results_subset(results)
    fig_dir = path.parent / f"figures-{plan.name}"
    fig_dir.mkdir(parents=True, exist_ok=True)
    (fig_dir / "validation.png").write_bytes(curves_png(plan, work, order))
    figures = [("Validation curves of every run", "validation.png")]
    for src, dst, title in ((work / "transfer" / f"s{plan.seeds[0]}" / "qualitative.png", "transfer.png",
                             "KITTI-format transfer: image and each model's depth (seed 0)"),):
        if src.is_file():
            shutil.copyfile(src, fig_dir / dst)
            figures.append((title, dst))
    viz_png = sorted((work / "viz").glob("*.png")) if (work / "viz").is_dir() else []
    if viz_png:
        shutil.copyfile(viz_png[0], fig_dir / "viz-r4dyn-li.png")
        figures.append(("r4dyn viz of r4dyn-li on a val frame: image | inverse depth | AbsRel error with radar | "
                        "radar mask W | automask", "viz-r4dyn-li.png"))
    from r4dyn.eval.report import class_bar_chart

    charted = [m for m in order if m in (*MODELS, *roles.values(), ABLATION)]
    per_group = {m: {g: means[m].metrics.get(("all", g), {}) for g in GROUPS if g != "All"} for m in charted}
    (fig_dir / "classes.png").write_bytes(class_bar_chart(per_group, "abs_rel", list(GROUPS[1:]),
                                                          title="AbsRel per class group, test scenes, mean over seeds"))
    figures.append(("AbsRel per class group (test scenes, mean over seeds; n/a: no such object there)", "classes.png"))

    checks_per_run = {m: [scale_check(m, r) for r in rs] for m, rs in val.items()}  # the scale check is on val
    checks = {m: all(ok for ok, _ in c) for m, c in checks_per_run.items()}
    claim_models_ok = all(checks[m] for m in roles.values())
    total = sum(s for s, _ in durations.values())
    photo_path = work / "stamps" / "photometric.json"
    photo = json.loads(photo_path.read_text()) if photo_path.is_file() else None
    n = len(plan.seeds)
    one_seed = n == 1

    # this study's stages only: the sim-to-real study stamps its own (s2r-*) stages in the same folder
    stage_commits = sorted(stamps.commits(durations))
    o = [f"# Synthetic R4Dyn study ({plan.name})", "",
         f"Generated by `python studies/synthetic/run_study.py {' '.join(argv)}`".rstrip() + f" (run started "
         f"{started}, report written {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
         f"code at commit {git_commit()}; the stages ran with {', '.join(stage_commits)}).", "",
         f"Device: {device_line()}. Speed reference: a 3 M-step Python loop took {speed_s:.2f} s in this run "
         "(this VM's speed varies several-fold between days; compare durations only with that in mind).", "",
         f"Plan: `{json.dumps(asdict(plan))}`.", "",
         f"Total time of the stages run: {total / 60:.1f} min"
         + (" (some stages ran earlier; their times are counted)" if any(s for _, s in durations.values()) else "")
         + ".", "",
         "## Protocol and deviations from the paper", "",
         "- Data: a `simradar synth` world, not nuScenes. Training on its day-clear train scenes (camera sweeps as "
         f"targets, every {plan.target_stride}. frame); its val scenes decide the scale check and the radar loss "
         f"weight, its {plan.test_scenes} test scenes (never trained on or selected with; the val split's "
         "conditions) give every claim and table below the grid.",
         f"- Network input {plan.size_wh[0]}x{plan.size_wh[1]} (paper 576x320), batch {plan.batch_size} (paper 16), "
         f"{plan.epochs} epochs (paper 40) with the paper's schedule in proportion: lr 2e-4 halved at every 25 % of "
         "the run, radar supervision from 75 % with the paper's radar lr 1e-5 (halved after 20 % of the run).",
         "- No ImageNet pretraining (the paper's models are ImageNet-initialised; nothing can be downloaded here).",
         f"- Scale-aware initialisation (not the paper's, an explicit option): the depth heads start at "
         f"{plan.init_depth_m:g} m (a prior) and the pose head at {forward_m:.3f} m forward per frame, the training "
         f"set's mean odometry translation per camera frame (p10-p90 {odo['p10_m']:.2f}-{odo['p90_m']:.2f} m). At "
         "this budget the pose head's translation stays at its start (see 'Pose translation' below), so the "
         "velocity supervision's scale enters through this start value; monodepth2 gets the same start. "
         + ("The row `baseline-faithful` keeps Monodepth2's initialisation (the paper's setting) as the ablation."
            if plan.ablation else "The ablation with Monodepth2's initialisation runs in the full plan only."),
         "- `r4dyn-l` is `baseline` forked at the radar start (identical until there, as in the paper where radar "
         "starts on a model that already learned the scale).",
         f"- Seeds: {', '.join(map(str, plan.seeds))}; tables show the mean ± the sample standard deviation over "
         "seeds" + (" (one seed: no spread)" if one_seed else "") + ".",
         "- Evaluation: Monodepth2 protocol (LiDAR GT at the native camera resolution, prediction upsampled, "
         "GT < 80 m, per-image means); median scaling only for monodepth2 (M*).", ""]
    if photo:
        o += ["## Photometric signal: true-depth, true-pose warp per image band", "",
              f"{photo['items']} training frames at {photo['size_wh'][0]}x{photo['size_wh'][1]}, static world only "
              "(pixels of annotated bodies left out), minimum over the two neighbours; the loss can learn where "
              "the warped error is well below the unwarped one.", "",
              md_table(["Band", "warped", "unwarped", "warped / unwarped"],
                       [[b, f"{photo['warped'][b]:.4f}", f"{photo['unwarped'][b]:.4f}", f"{photo['ratio'][b]:.2f}"]
                        for b in ("top", "middle", "road")])]
    if radar_doc.is_file():
        o += ["## Radar supervision at the true depth", "",
              "R4Dyn's target D = D_hat + Delta_j has its zero where the prediction at the radar pixel r_j equals "
              "the radar depth d_j; that is the true depth only when r_j shows the surface the radar hit. On the "
              "training maps themselves (`r4dyn.eval.radar_consistency`; key frames of the train split, the "
              "dataset's own W = 1 pixels), d_j against the truth at r_j: the synthetic world's ray-cast depth "
              "('dense') or the projected LiDAR at r_j or within 1 px ('lidar', the only truth on real data). "
              "Sweeps 7: the paper's t-3..t+3; 1: the reference sweep alone (a diagnostic). The real excerpt links "
              "its radar key frames only (2 Hz), so its 7 sweeps span ±1.5 s instead of nuScenes' ±0.23 s. 'study "
              "world' is this run's train split: the first round's scene seeds and conditions, rendered by the "
              "current simulator, which this issue did not change (the world was not worse than the real sensor), "
              "so the old and the new world are the same here.", "",
              *consistency_tables(json.loads(radar_doc.read_text())), ""]
    o += ["## Scale check (val, before any claim is read)", "",
          f"Every metric model needs an unscaled δ<1.25 >= {D1_MIN} on the val images, and every model a top "
          f"third farther than its bottom quarter on >= {100 * STRUCTURE_MIN:.0f} % of them, in every seed.", ""]
    rows = []
    for m, rs in val.items():
        d1 = [r.value("all", "All", "d1") for r in rs]
        sh = [float((r.info.get("structure") or {}).get("top_farther_share", float("nan"))) for r in rs]
        ratio = [float((r.info.get("structure") or {}).get("top_over_road_median", float("nan"))) for r in rs]
        rows.append([m, ", ".join(f"{x:.3f}" for x in d1), ", ".join(f"{100 * x:.0f} %" for x in sh),
                     ", ".join(f"{x:.2f}" for x in ratio), "; ".join(reason for _, reason in checks_per_run[m])
                     if not checks[m] else "passes", "pass" if checks[m] else "FAIL"])
    o += [md_table(["Model", "unscaled δ<1.25 per seed", "top farther per seed", "top / bottom depth per seed",
                    "problems", "check"], rows)]
    o += ["The paper's own precondition is the scale at the radar start (\"when the correct depth scale had "
          "already been learned\"): `baseline` at the fork step, from the validation log (the val subset):", "",
          md_table(["Seed", "step", "predicted / LiDAR depth", "unscaled δ<1.25", "top farther"],
                   [[str(s), str(r["step"]), f"{r['median_ratio']:.3f}", f"{r['d1']:.3f}",
                     f"{100 * r['top_farther_share']:.0f} %"] for s, r in radar_start_records(plan, work).items()])]
    o += ["Pose translation: the pose net's mean ‖t‖ over the val subset against the ego motion, at the first and "
          "the last validation of each run.", "",
          md_table(["Run", "‖t‖ / ego at the first validation", "at the last", "‖t‖ (m) first -> last"],
                   pose_rows(plan, work, order))]
    o += ["## The budget: has baseline's velocity loss converged at the radar start?", "",
          "The velocity supervision is what gives baseline, and so every r4dyn-l fork, its metric scale; the paper "
          "starts the radar when the scale has been learned. baseline's L_v over its first and its last 50 "
          "training steps before the radar start (the 40-epoch diagnostic, RADAR-BUDGET.md, reached 0.022 m over "
          f"its whole pre-fork window). Declared before the converged plan's run: converged when the last 50 steps' "
          f"mean is at most {LV_CONVERGED_M:g} m.", ""]
    vrows = velocity_rows(plan, work)
    o += [md_table(["Seed", "radar start (step)", "L_v, first 50 steps (m)", "L_v, last 50 steps before it (m)",
                    "pose ‖t‖ / ego there", f"converged (<= {LV_CONVERGED_M:g} m)"], vrows), ""]
    if vrows and any(r[-1] == "no" for r in vrows):
        o += ["**The budget's precondition does not hold** in every seed: the metric scale at the radar start comes "
              "from the scale-aware initialisation more than from a learned L_v, and every claim below is read "
              "with that caveat" + ("" if plan.name == "converged" else
                                     " (the `converged` plan, `--plan converged`, is sized for it)") + ".", ""]
    o += ["## The radar loss weight, selected on val", "",
          f"Declared before any run: grid λ3 in {{{', '.join(f'{w:g}' for w in plan.radar_weights)}}}, each an "
          "r4dyn-l fork of every seed's baseline at the radar start, everything else the paper's; rule: "
          f"{SELECTION_RULE}.", "",
          md_table(["λ3", "unscaled δ<1.25 per seed (val)", "scale check", "val AbsRel", "val Cars AbsRel"],
                   [[k, ", ".join(f"{x:.3f}" for x in g["d1"]), "pass" if g["passes"] else "FAIL",
                     f"{g['abs_rel']:.3f}", f"{g['cars_abs_rel']:.3f}"] for k, g in selection["grid"].items()])]
    sel = selection["selected"]
    if not selection["fallback"]:
        o += ["Every model passes at the paper's λ3 = 0.2: the fallback does not apply and the paper's weight is "
              "kept.", ""]
    elif sel is None:
        o += [f"{', '.join(selection['paper_fails'])} fail the scale check at the paper's λ3, so the fallback "
              "applies, and **no weight of the grid passes in every seed**: nothing is selected, and the claims stay "
              "unread (this is the protocol's result).", ""]
    else:
        o += [f"{', '.join(selection['paper_fails'])} fail the scale check at the paper's λ3, so the fallback "
              f"applies: **λ3 = {sel:g} is selected**; r4dyn-li trains with it (`{roles['r4dyn-li']}`), and the "
              "claims below are read with these two models. The paper's λ3 keeps its rows as a finding.", ""]
    if claim_models_ok:
        o += [f"All four claim models ({', '.join(roles.values())}) pass the scale check: their claims can be read.",
              ""]
    else:
        bad = [m for m in roles.values() if not checks[m]]
        o += [f"**{', '.join(bad)} failed the scale check**: claims involving them are not read; see their "
              "validation curves below.", ""]
    rule = ("Improvement = AbsRel improvement in % on the test scenes (positive = better), paired per seed. Verdict "
            "rule, fixed before the runs: 'agrees' when mean − 2 se > threshold, 'disagrees' when mean + 2 se < "
            "threshold, else 'within the seed spread'" + (" (one seed: the value alone decides)" if one_seed else "")
            + ".")
    head = ["Claim", "paper", "threshold", "measured", "per seed", "verdict"]
    if roles["r4dyn-l"] != "r4dyn-l":
        o += [f"## The paper's claims, test scenes, λ3 = {sel:g} (selected on val)", "", rule, "",
              md_table(head, claim_rows(results, transfer, checks, roles))]
    o += ["## The paper's claims, test scenes, the paper's λ3 = 0.2" + (" (a finding)" if roles["r4dyn-l"] !=
                                                                         "r4dyn-l" else ""), "", rule, "",
          md_table(head, claim_rows(results, transfer, checks))]
    means_val = {m: mean_over_seeds(rs, m) for m, rs in val.items()}
    o += [f"## Test scenes, {subset} (mean ± std over seeds)", "",
          headline_table([means[m] for m in order], subset=subset, baseline="baseline", cars=True), "",
          "### All test images", "", headline_table([means[m] for m in order], baseline="baseline", cars=True), "",
          "### All val images (the split of the scale check and the selection)", "",
          headline_table([means_val[m] for m in order], baseline="baseline", cars=True), "",
          "### AbsRel per class group (all test images)", "",
          class_table([means[m] for m in order], GROUPS, ("abs_rel",), baseline="baseline"), "",
          "### Per condition (AbsRel)", "",
          condition_table([means[m] for m in order],
                          [c for c in ("all", "day-clear", "rain", "night") if any(
                              math.isfinite(means[m].value(c)) for m in order)], groups=("All", "Cars")), ""]
    counts = results["baseline"][0].counts
    o += ["Evaluated test images / GT points per group (one seed): " + ", ".join(
        f"{g} {counts[('all', g)][0]}/{counts[('all', g)][1]}" for g in GROUPS if ("all", g) in counts), ""]
    if plan.ablation:
        o += ["## Ablation: Monodepth2's initialisation against the scale-aware one (baseline)", "",
              headline_table([means["baseline"], means[ABLATION]], baseline="baseline"), "",
              f"Scale check of `{ABLATION}`: {'passes' if checks[ABLATION] else 'fails'} "
              f"({'; '.join(r for _, r in checks_per_run[ABLATION])}).", ""]
    if transfer:
        tm = {m: mean_over_seeds(rs, m) for m, rs in transfer.items() if rs}
        for m, rs in transfer.items():
            if rs:
                tm[m].info.update({k: rs[0].info.get(k) for k in ("supervision", "input")})
        o += ["## Transfer to the KITTI-format world (no fine-tuning, simradar kitti pseudo-radar at 0.03 %)", "",
              "'Cars' includes vans; impr. over monodepth2, as in the paper's table 9.", "",
              headline_table([tm[m] for m in order if m in tm], baseline="monodepth2",
                             info_columns=(("Supervision", "supervision"), ("Input", "input")), cars=True), ""]
    notes = path.parent / f"interpretation-{plan.name}.md"
    if notes.is_file():  # written by a person after reading the numbers
        o += ["## Interpretation", "", notes.read_text().strip(), ""]
    o += ["## Durations", "", md_table(["Stage", "seconds", "when"], [
        [k, f"{s:.0f}", "an earlier call" if skipped else "this call"] for k, (s, skipped) in durations.items()]),
        "", "A training run's seconds add up every call (sitting) it took; a stage other than training runs in one "
        "call.", "",
        "## Equivalent commands (seed 0)", "",
        "The study calls the libraries; these commands reproduce its stages one by one (`r4dyn train` reads the "
        "items itself instead of the study's shared cache, with the same result).", "",
        "```bash", *commands(plan, work, forward_m, radar_start_step(plan, work)), "```", "", "## Figures", ""]
    for title, rel in figures:
        o += [f"{title}:", "", f"![{title}]({fig_dir.name}/{rel})", ""]
    text = "\n".join(o).rstrip() + "\n"
    from simradar.io.atomic import atomic_write_text

    atomic_write_text(path, text)
    return text


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="the small variant (1 seed, <= 10 min on 2 CPU cores)")
    ap.add_argument("--plan", choices=sorted(PLANS), default=None,
                    help="the plan by name (default full; quick = --quick; gpu = --device cuda; converged: full at "
                         "the paper's 40 epochs, about 3.5 h on 2 cores, run in sittings)")
    ap.add_argument("--device", default="cpu", help="cpu (default) or cuda: the GPU plan, sized for one H100")
    ap.add_argument("--sitting", type=float, default=None, metavar="MINUTES",
                    help="end this call after MINUTES at the next training step or stage boundary (checkpointed; "
                         "exit code 3); the same command again continues")
    ap.add_argument("--out", default=None, help="work folder (default /tmp/r4dyn-study-<plan>)")
    ap.add_argument("--report", default=None, help="report path (default studies/synthetic/REPORT[-plan].md)")
    ap.add_argument("--workers", type=int, default=2, help="simradar synth worker processes (default 2)")
    ap.add_argument("--redo", action="store_true", help="run every stage again even when it is stamped done (the "
                    "worlds rendered again with the simulator at hand; without it a resumed study keeps its world)")
    ap.add_argument("--real-scene", default=None, metavar="DATAROOT",
                    help="a real nuScenes dataroot (v1.0-mini tables) for the radar consistency table; default "
                         "$R4DYN_REAL_DATA/nuscenes-scene-0523 when that exists, else none")
    args = ap.parse_args(argv)
    check_device(ap, args.device)
    if args.workers < 1:
        ap.error(f"--workers must be >= 1, got {args.workers}")
    if args.quick and args.device != "cpu":
        ap.error("--quick is the CPU smoke variant; --device cuda selects the GPU plan")
    if args.sitting is not None and not (math.isfinite(args.sitting) and args.sitting > 0):
        ap.error(f"--sitting must be a positive number of minutes, got {args.sitting:g}")
    implied = "quick" if args.quick else ("gpu" if args.device.startswith("cuda") else None)
    if args.plan is not None and implied is not None and args.plan != implied:
        ap.error(f"--plan {args.plan} contradicts {'--quick' if args.quick else '--device ' + args.device} "
                 f"(which selects the {implied} plan)")
    if args.plan == "gpu" and not args.device.startswith("cuda"):
        ap.error("--plan gpu runs on CUDA: pass --device cuda")
    plan = PLANS[args.plan or implied or "full"]
    if plan.device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise user_exit("study: --device cuda needs a CUDA build of torch and a GPU (torch.cuda is unavailable)")
        plan = replace(plan, device=args.device)
    real = Path(args.real_scene) if args.real_scene else None
    if real is None and os.environ.get("R4DYN_REAL_DATA"):
        candidate = Path(os.environ["R4DYN_REAL_DATA"]) / "nuscenes-scene-0523"
        real = candidate if candidate.is_dir() else None
    if real is not None and not (real / "v1.0-mini").is_dir():
        ap.error(f"--real-scene {real}: not a nuScenes dataroot with v1.0-mini tables")
    report = report_file(args.report or HERE / ("REPORT.md" if plan.name == "full" else f"REPORT-{plan.name}.md"),
                         "study")  # checked before the work folder is made: a bad --report leaves nothing behind
    work = work_folder(args.out or f"/tmp/r4dyn-study-{plan.name}", "study")
    started = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    speed_s = speed_reference()
    stamps = Stamps(work, plan, args.redo)
    durations: dict[str, tuple[float, bool]] = {}
    try:
        stages(plan, work, stamps, durations, Sitting.of_minutes(args.sitting), args.workers, real)
    except SittingOver as over:
        again = "the same command without --redo" if args.redo else "the same command"
        log(f"the sitting of {args.sitting:g} min ended before {over.where()} (checkpointed): {again} continues "
            f"there; {len(durations)} stages done so far")
        return 3
    write_report(report, plan, work, stamps, durations, started, argv, speed_s)
    log(f"report: {report}")
    return 0


def stages(plan: StudyPlan, work: Path, stamps: Stamps, durations: dict, sitting: Sitting, workers: int,
           real: Path | None) -> None:
    """Every stage of the study in order, each skipped when stamped done (:class:`SittingOver` at a sitting's end)."""
    timed(stamps, "synth", lambda: synth_worlds(plan, work, workers, rerender=stamps.redo), durations, sitting)
    odo = timed(stamps, "odometry", lambda: odometry(plan, work), durations, sitting)
    forward_m = float(odo["mean_translation_m"])
    timed(stamps, "photometric", lambda: photometric_check(plan, work), durations, sitting)
    timed(stamps, "radar", lambda: radar_consistency(plan, work, real), durations, sitting)
    train_all(plan, work, stamps, durations, forward_m, first_runs(plan), sitting)
    timed(stamps, "eval", lambda: eval_runs(plan, work, first_runs(plan), "val"), durations, sitting)
    selection = timed(stamps, "select", lambda: select_radar_weight(plan, work), durations, sitting)
    if second_runs(selection):
        train_all(plan, work, stamps, durations, forward_m, second_runs(selection), sitting)
        timed(stamps, "eval-selected", lambda: eval_runs(plan, work, second_runs(selection), "val"), durations,
              sitting)
    timed(stamps, "eval-test", lambda: eval_runs(plan, work, all_runs(plan, selection), "test"), durations, sitting)
    transferred = list(dict.fromkeys([*MODELS, *claim_models(selection).values()]))
    timed(stamps, "transfer", lambda: transfer_all(plan, work, transferred), durations, sitting)
    timed(stamps, "viz", lambda: viz(plan, work), durations, sitting)


if __name__ == "__main__":
    from simradar.errors import run_with_boundary

    sys.exit(run_with_boundary("study", main, interrupted="interrupted; a rerun resumes from the stages stamped done"))
