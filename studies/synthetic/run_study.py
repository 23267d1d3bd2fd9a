"""The synthetic R4Dyn study in one command: data, four trainings, class-wise evaluation, transfer, REPORT.md.

    python studies/synthetic/run_study.py [--quick] [--out DIR] [--seed S] [--workers N]

Stages (each skipped when its outputs exist, so a rerun resumes; ``--redo`` forces them again):

1. ``simradar synth`` a nuScenes-format world (``--preset study``; full: 15 scenes x 20 s, conditions
   clear/rain/night cycling, every fifth scene in val, so val holds one scene per condition) and, with
   another seed, a KITTI-format world of day-clear drives for the transfer study.
2. ``r4dyn train`` of monodepth2, baseline, r4dyn-l and r4dyn-li on the day-clear training scenes, with the
   paper's schedule scaled to the epoch budget (see :func:`train_overrides`), camera sweeps as extra targets
   (``use_sweeps``) because the synthetic world has them and the CPU budget needs the data.
3. ``r4dyn eval`` of each run on the val scenes (all conditions), class-wise and per condition.
4. ``r4dyn viz`` of r4dyn-li on two val frames (the automask figure), then ``python transfer/eval_kitti.py``
   of the four checkpoints on the KITTI-format world with ``simradar kitti`` pseudo-radar at 0.03 %
   (generated on the fly), no fine-tuning, and the same for r4dyn-li with one simulator knob varied at a time
   (density 0.01-0.12 %, ghosts 0-0.3, see-through 0-0.3).
5. ``REPORT.md`` (in ``--report``, default ``studies/synthetic/REPORT.md`` for the full run and
   ``studies/synthetic/REPORT-quick.md`` for ``--quick``): tables, figures (copied next to the report), the
   exact commands, seeds, durations and the device, and the paper's claims checked against the numbers.

The work folder (``--out``, default ``/tmp/r4dyn-study[-quick]``) holds data, runs and raw outputs.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shlex
import shutil
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
MODELS = ("monodepth2", "baseline", "r4dyn-l", "r4dyn-li")
GROUPS = ("All", "Cars", "NP-Cars", "Vehicles", "NP-Vehicles", "Pedestrians", "Objects", "Other")
CONDITIONS = ("all", "day-clear", "rain", "night")
SWEEP = ("density=0.01%,0.03%,0.06%,0.12%", "ghosts=0,0.1,0.3", "see-through=0,0.1,0.3")


@dataclass(frozen=True)
class StudyPlan:
    """Sizes of one study variant (data, training, evaluation)."""

    name: str
    scenes: int
    seconds: float
    conditions: str
    kitti_drives: int
    kitti_seconds: float
    size_wh: tuple[int, int]
    batch_size: int
    epochs: int
    eval_max_samples: int | None
    transfer_max_frames: int | None
    synth_preset: str = "study"


FULL = StudyPlan("full", scenes=15, seconds=15.0, conditions="clear,rain,night", kitti_drives=2, kitti_seconds=12.0,
                 size_wh=(192, 96), batch_size=4, epochs=4, eval_max_samples=None, transfer_max_frames=60)
QUICK = StudyPlan("quick", scenes=5, seconds=6.0, conditions="clear", kitti_drives=1, kitti_seconds=4.0,
                  size_wh=(128, 64), batch_size=4, epochs=2, eval_max_samples=None, transfer_max_frames=16,
                  synth_preset="tiny")


def train_overrides(plan: StudyPlan) -> list[str]:
    """``--set`` items: the paper's schedule shape scaled to ``plan.epochs``.

    Paper: 40 epochs, lr 2e-4 halved every 10; radar supervision from epoch 30 with lr 1e-5 halved every 8.
    Here: lr halved every ``epochs // 4`` epochs; radar supervision from ``epochs // 2`` on. Deviation: the radar
    runs keep the learning rate the schedule has at that epoch (``radar_lr`` = 2e-4 * 0.5^k, halved at the same
    steps) instead of dropping to 1e-5, because a few CPU epochs at 1e-5 would leave the networks almost
    unchanged; so r4dyn-l and baseline differ only by the radar loss.
    """
    e = plan.epochs
    step = max(1, e // 4)
    start = max(1, e // 2)
    radar_lr = 2e-4 * 0.5 ** (start // step)
    return [f"size_wh=[{plan.size_wh[0]},{plan.size_wh[1]}]", "use_sweeps=true", f"lr_step_epochs={step}",
            f"radar_start_epoch={start}", f"radar_lr={radar_lr:g}", f"radar_lr_step_epochs={step}"]


# ------------------------------------------------------------------------------------------------ running


@dataclass
class Step:
    name: str
    argv: list[str]
    seconds: float = float("nan")
    skipped: bool = False
    commit: str = ""  # code the stage ran with ('' when not recorded)


def _tool(name: str) -> str:
    exe = Path(sys.executable).parent / name
    return str(exe) if exe.exists() else name


def _display(argv: list[str]) -> str:
    out = list(argv)
    if out and out[0].endswith(("/simradar", "/r4dyn")):
        out[0] = Path(out[0]).name
    if out and out[0] == sys.executable:
        out[0] = "python"
    return " ".join(shlex.quote(a) for a in out)


def run_step(step: Step, done: Path, log_dir: Path, redo: bool) -> Step:
    """Run ``step.argv`` unless it finished before (its stamp ``log_dir/NAME.json`` and ``done`` exist).

    stdout/stderr go to ``log_dir/NAME.log``; an interrupted training resumes from its last checkpoint.
    """
    log_dir.mkdir(parents=True, exist_ok=True)
    stamp = log_dir / f"{step.name}.json"
    if stamp.is_file() and done.exists() and not redo:
        prev = json.loads(stamp.read_text())
        return replace(step, seconds=float(prev.get("seconds", float("nan"))), skipped=True,
                       commit=str(prev.get("commit", "")))
    argv = list(step.argv)
    if step.name.startswith("train-") and done.exists() and not redo:
        argv += ["--resume", str(done)]
    print(f"[study] {step.name}: {_display(step.argv)}", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    with open(log_dir / f"{step.name}.log", "w") as log:
        rc = subprocess.run(argv, cwd=REPO, stdout=log, stderr=subprocess.STDOUT).returncode
    dt = time.perf_counter() - t0
    if rc != 0:
        tail = (log_dir / f"{step.name}.log").read_text().strip().splitlines()[-3:]
        raise SystemExit(f"study: step {step.name} failed (exit {rc}): {' / '.join(tail)}")
    stamp.write_text(json.dumps({"seconds": dt, "argv": step.argv, "commit": git_commit()}) + "\n")
    print(f"[study] {step.name}: {dt:.0f} s", file=sys.stderr, flush=True)
    return replace(step, seconds=dt, commit=git_commit())


def plan_steps(plan: StudyPlan, work: Path, seed: int, workers: int) -> list[tuple[Step, Path]]:
    """Every command of the study with the file whose existence marks it done."""
    data, kitti_data, runs, evals = work / "data", work / "kitti_world", work / "runs", work / "eval"
    simradar, r4dyn = _tool("simradar"), _tool("r4dyn")
    steps: list[tuple[Step, Path]] = [
        (Step("synth-nuscenes", [simradar, "synth", str(data), "--format", "nuscenes", "--preset", plan.synth_preset,
                                 "--scenes", str(plan.scenes), "--seconds", str(plan.seconds), "--seed", str(seed),
                                 "--conditions", plan.conditions, "--workers", str(workers)]),
         data / "nuscenes" / "v1.0-synth" / "scene.json"),
        (Step("synth-kitti", [simradar, "synth", str(kitti_data), "--format", "kitti", "--preset", plan.synth_preset,
                              "--scenes", str(plan.kitti_drives), "--seconds", str(plan.kitti_seconds), "--seed",
                              str(seed + 1), "--conditions", "clear", "--workers", str(workers)]),
         kitti_data / "kitti"),
    ]
    for model in MODELS:
        argv = [r4dyn, "train", "--preset", model, "--data", f"nuscenes:{data / 'nuscenes'}", "--out",
                str(runs / model), "--epochs", str(plan.epochs), "--batch-size", str(plan.batch_size), "--quiet"]
        for item in [*train_overrides(plan), f"seed={seed}"]:
            argv += ["--set", item]
        steps.append((Step(f"train-{model}", argv), runs / model / "checkpoints" / "last.ckpt"))
    for model in MODELS:
        argv = [r4dyn, "eval", str(runs / model), "--data", f"nuscenes:{data / 'nuscenes'}", "--split", "val",
                "--out", str(evals / model)]
        if plan.eval_max_samples:
            argv += ["--max-samples", str(plan.eval_max_samples)]
        steps.append((Step(f"eval-{model}", argv), evals / model / "metrics.json"))
    steps.append((Step("viz-r4dyn-li", [r4dyn, "viz", str(runs / "r4dyn-li"), "--data", f"nuscenes:{data / 'nuscenes'}",
                                        "--split", "val", "--max-samples", "2", "--out", str(work / "viz")]),
                  work / "viz"))
    argv = [sys.executable, "transfer/eval_kitti.py", "--kitti-root", str(kitti_data / "kitti"), "--checkpoints",
            *[str(runs / m) for m in MODELS], "--density", "0.03%", "--out", str(work / "transfer"), "--figure", "3"]
    if plan.transfer_max_frames:
        argv += ["--max-frames", str(plan.transfer_max_frames)]
    steps.append((Step("transfer", argv), work / "transfer" / "metrics.json"))
    # How much does the r4dyn-li transfer depend on the simulator's choices? One knob at a time.
    argv = [sys.executable, "transfer/eval_kitti.py", "--kitti-root", str(kitti_data / "kitti"), "--checkpoints",
            str(runs / "r4dyn-li"), "--density", "0.03%", "--out", str(work / "transfer_sweep"), "--figure", "0",
            "--sweep", *SWEEP]
    if plan.transfer_max_frames:
        argv += ["--max-frames", str(plan.transfer_max_frames)]
    steps.append((Step("transfer-sweep", argv), work / "transfer_sweep" / "sweep.json"))
    return steps


# ------------------------------------------------------------------------------------------------ report


def load_eval(path: Path) -> dict:
    """``metrics.json`` of ``r4dyn eval``: ``{subset: {group: {metric: value or None}}}`` plus counts."""
    return json.loads(path.read_text())


def value(doc: dict, subset: str, group: str, metric: str = "abs_rel") -> float:
    v = doc.get("results", {}).get(subset, {}).get(group, {}).get(metric)
    return float(v) if v is not None else float("nan")


def rel_change(new: float, base: float) -> float:
    """Relative change of an error in % (negative = lower error = better, as the paper states its gains)."""
    if not (math.isfinite(new) and math.isfinite(base)) or base == 0:
        return float("nan")
    return 100.0 * (new - base) / base


def fmt(v: float, digits: int = 3) -> str:
    return "-" if not math.isfinite(v) else f"{v:.{digits}f}"


def fmt_pct(v: float) -> str:
    return "-" if not math.isfinite(v) else f"{v:+.1f} %"


def class_table(evals: dict[str, dict], baseline: str = "baseline") -> str:
    head = "| Method | " + " | ".join(GROUPS) + " |"
    lines = [head, "|:---|" + "---:|" * len(GROUPS)]
    for name, doc in evals.items():
        cells = []
        for g in GROUPS:
            v = value(doc, "all", g)
            cell = fmt(v)
            if name != baseline and baseline in evals:
                cell += f" ({fmt_pct(rel_change(v, value(evals[baseline], 'all', g)))})"
            cells.append(cell)
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def full_metrics_table(evals: dict[str, dict], subset: str = "all", group: str = "All") -> str:
    metrics = ("abs_rel", "sq_rel", "rmse", "rmse_log", "d1", "d2", "d3")
    lines = ["| Method | " + " | ".join(metrics) + " |", "|:---|" + "---:|" * len(metrics)]
    for name, doc in evals.items():
        lines.append(f"| {name} | " + " | ".join(fmt(value(doc, subset, group, m)) for m in metrics) + " |")
    return "\n".join(lines) + "\n"


def condition_table(evals: dict[str, dict]) -> str:
    present = [c for c in CONDITIONS if any(math.isfinite(value(d, c, "All")) for d in evals.values())]
    lines = ["| Method | " + " | ".join(f"{c} AbsRel" for c in present) + " | " +
             " | ".join(f"{c} Cars" for c in present) + " |", "|:---|" + "---:|" * (2 * len(present))]
    for name, doc in evals.items():
        lines.append(f"| {name} | " + " | ".join(fmt(value(doc, c, "All")) for c in present) + " | " +
                     " | ".join(fmt(value(doc, c, "Cars")) for c in present) + " |")
    return "\n".join(lines) + "\n"


def transfer_rows(doc: dict) -> dict[str, dict]:
    """``{name: {group: {metric: value}}}`` of ``transfer/eval_kitti.py``'s metrics.json."""
    return {row["name"]: row.get("metrics", {}) for row in doc.get("rows", [])}


def claims(evals: dict[str, dict], transfer: dict[str, dict] | None) -> list[tuple[str, str, str, str]]:
    """(claim, paper, measured, verdict) rows; nuScenes claims on the day-clear val images like the paper's
    table 1 (all val images when no day-clear result exists)."""
    out = []
    sub = "day-clear" if all(math.isfinite(value(d, "day-clear", "All")) for d in evals.values()) and evals else "all"

    def check(label: str, paper: str, measured: float, ok: bool | None) -> None:
        verdict = "n/a" if ok is None else ("agrees" if ok else "disagrees")
        out.append((label, paper, fmt_pct(measured), verdict))

    base = evals.get("baseline")
    for model, paper, paper_all in (("r4dyn-l", "-28 %", "-1.4 %"), ("r4dyn-li", "-33 %", "-4.3 %")):
        if base is None or model not in evals:
            continue
        d = rel_change(value(evals[model], sub, "Cars"), value(base, sub, "Cars"))
        check(f"{model} lowers Cars AbsRel vs baseline ({sub})", paper, d, None if not math.isfinite(d) else d < -5.0)
        d_all = rel_change(value(evals[model], sub, "All"), value(base, sub, "All"))
        check(f"{model} overall AbsRel not worse than baseline ({sub})", paper_all, d_all,
              None if not math.isfinite(d_all) else d_all <= 1.0)
        # The paper's point: the gain is concentrated on cars (dynamic objects), not a global rescaling.
        gap = d - d_all if math.isfinite(d) and math.isfinite(d_all) else float("nan")
        check(f"{model}: Cars gain exceeds the overall gain (Cars change minus All change, {sub})",
              f"{float(paper.split()[0]) - float(paper_all.split()[0]):+.1f} %".replace("+-", "-"), gap,
              None if not math.isfinite(gap) else gap < -5.0)
    if transfer and "monodepth2" in transfer and "r4dyn-li" in transfer:
        t0 = transfer["monodepth2"].get("All", {}).get("abs_rel")
        t1 = transfer["r4dyn-li"].get("All", {}).get("abs_rel")
        d = rel_change(float(t1 if t1 is not None else "nan"), float(t0 if t0 is not None else "nan"))
        check("r4dyn-li beats monodepth2 on KITTI-format transfer (AbsRel)", "-11.5 %", d,
              None if not math.isfinite(d) else d < 0.0)
    return out


def sanity(evals: dict[str, dict], d1_floor: float = 0.2) -> list[str]:
    """Models whose d1 (all points) is below ``d1_floor``: they have not learned the depth scale, so comparisons
    against them measure scale learning, not the dynamic-object effect the paper is about."""
    out = []
    for name, doc in evals.items():
        d1 = value(doc, "all", "All", "d1")
        if math.isfinite(d1) and d1 < d1_floor:
            out.append(f"{name}: d1 {d1:.3f}, RMSElog {fmt(value(doc, 'all', 'All', 'rmse_log'))}")
    return out


def device_line() -> str:
    import torch

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no GPU"
    return (f"{cpu}, {os.cpu_count()} cores visible, torch {torch.__version__} ({torch.get_num_threads()} threads), "
            f"{gpu}, Python {platform.python_version()}")


def git_commit() -> str:
    try:
        sha = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True,
                             check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO,
                               capture_output=True, text=True).stdout.strip()
        return sha + (" (with uncommitted changes)" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def dataset_counts(log: Path) -> str:
    """The dataset summary line ``r4dyn train`` printed (train items per condition)."""
    if not log.is_file():
        return "-"
    for line in log.read_text().splitlines():
        if "items" in line and ("nuScenes" in line or "scenes" in line):
            return line.strip()
    return "-"


def _demote(markdown: str) -> str:
    """Headings of an embedded Markdown file one level down, below the report's own '##' sections."""
    return "\n".join("#" + line if line.startswith("#") else line for line in markdown.splitlines()) + "\n"


def write_report(path: Path, plan: StudyPlan, seed: int, work: Path, steps: list[Step], started: str) -> str:
    evals = {m: load_eval(work / "eval" / m / "metrics.json") for m in MODELS
             if (work / "eval" / m / "metrics.json").is_file()}
    tdoc = json.loads((work / "transfer" / "metrics.json").read_text()) \
        if (work / "transfer" / "metrics.json").is_file() else None
    transfer = transfer_rows(tdoc) if tdoc else None
    fig_dir = path.parent / f"figures-{plan.name}"
    fig_dir.mkdir(parents=True, exist_ok=True)
    figures = []
    for m in MODELS:
        src = work / "eval" / m / "classes.png"
        if src.is_file():
            shutil.copyfile(src, fig_dir / f"classes-{m}.png")
            figures.append((f"Per-class AbsRel, {m}", f"{fig_dir.name}/classes-{m}.png"))
    viz = sorted((work / "viz").glob("*.png")) if (work / "viz").is_dir() else []
    if viz:
        shutil.copyfile(viz[0], fig_dir / "viz-r4dyn-li.png")
        figures.append(("r4dyn viz of r4dyn-li on a val frame: image | inverse depth | AbsRel error / radar overlay | "
                        "radar mask W | automask", f"{fig_dir.name}/viz-r4dyn-li.png"))
    for src_name, title in (("compare/classes.png", "Per-class AbsRel, all models"),
                            ("transfer/qualitative.png", "KITTI-format transfer: image and predictions"),
                            ("transfer_sweep/sweep.png", "Transfer AbsRel of r4dyn-li against each simulator knob")):
        src = work / src_name
        if src.is_file():
            dst = fig_dir / src_name.replace("/", "-")
            shutil.copyfile(src, dst)
            figures.append((title, f"{fig_dir.name}/{dst.name}"))

    total = sum(s.seconds for s in steps if math.isfinite(s.seconds))
    commits = sorted({s.commit for s in steps if s.commit})
    out = [f"# Synthetic R4Dyn study ({plan.name})", "",
           f"Generated by `python studies/synthetic/run_study.py{' --quick' if plan.name == 'quick' else ''} "
           f"--seed {seed}` (report written {started}, code at commit {git_commit()}; the stages ran with "
           f"{', '.join(commits) if commits else 'commits not recorded in their stamps'}).", "",
           f"Device: {device_line()}.", "",
           f"Plan: {json.dumps(asdict(plan))}; training overrides: `{' '.join(train_overrides(plan))}`.", "",
           f"Total time of the stages run: {total / 60:.1f} min.", "",
           "## Claims of the paper, checked", "",
           "| Claim | Paper | Measured | Verdict |", "|:---|---:|---:|:---|"]
    for row in claims(evals, transfer):
        out.append("| " + " | ".join(row) + " |")
    out += ["", "Verdict thresholds: 'lowers Cars AbsRel' needs a change below -5 %; 'not worse' allows +1 %; "
            "'Cars gain exceeds the overall gain' needs the Cars change 5 points below the All change; the "
            "transfer needs any improvement. A single seed: differences of a few percent are within the "
            "run-to-run spread of such short trainings.", ""]
    bad = sanity(evals)
    if bad:
        out += ["**Scale check failed** (d1 below 0.2: the model has not learned the metric depth scale, "
                "so the claims above compare scale learning rather than dynamic-object depth): " + "; ".join(bad)
                + ".", ""]
    if evals:
        out += ["## Class-wise AbsRel on the val scenes (all conditions; change vs baseline)", "", class_table(evals),
                "## All metrics, all points, val scenes", "", full_metrics_table(evals),
                "## Per condition (AbsRel, all points and Cars)", "", condition_table(evals)]
        counts = next(iter(evals.values())).get("counts", {}).get("all", {})
        if counts:
            out += ["Evaluated images / GT points per group (subset all): " +
                    ", ".join(f"{g} {c['images']}/{c['points']}" for g, c in counts.items() if g in GROUPS), ""]
    if tdoc:
        out += ["## Transfer to the KITTI-format world (no fine-tuning, simradar kitti pseudo-radar)", "",
                _demote((work / "transfer" / "table.md").read_text()) if (work / "transfer" / "table.md").is_file()
                else "",
                f"Settings: `{json.dumps(tdoc.get('settings', {}), sort_keys=True)}`", ""]
    notes = path.parent / f"interpretation-{plan.name}.md"
    if notes.is_file():  # written by a person after reading the numbers; kept apart from the generated tables
        out += ["## Interpretation", "", notes.read_text().strip(), ""]
    if (work / "transfer_sweep" / "sweep.md").is_file():
        out += ["## Transfer robustness: r4dyn-li under other pseudo-radar settings", "",
                "One simulator knob varied at a time around density 0.03 % and the simradar defaults; AbsRel "
                "on the KITTI-format frames, all points and Cars.", "",
                _demote((work / "transfer_sweep" / "sweep.md").read_text()), ""]
    out += ["## Training data", ""]
    for m in MODELS:
        out.append(f"- {m}: {dataset_counts(work / 'logs' / f'train-{m}.log')}")
    out += ["", "## Commands and durations", "", "| Stage | Seconds | Command |", "|:---|---:|:---|"]
    for s in steps:
        secs = fmt(s.seconds, 0) + (" (earlier run)" if s.skipped else "")
        out.append(f"| {s.name} | {secs} | `{_display(s.argv)}` |")
    if figures:
        out += ["", "## Figures", ""]
        for title, rel in figures:
            out += [f"{title}:", "", f"![{title}]({rel})", ""]
    text = "\n".join(out).rstrip() + "\n"
    tmp = path.with_suffix(".md.tmp")
    tmp.write_text(text)
    tmp.replace(path)
    return text


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="the small variant (under 15 min on 2 CPU cores)")
    ap.add_argument("--out", default=None, help="work folder (default /tmp/r4dyn-study[-quick])")
    ap.add_argument("--report", default=None, help="report path (default studies/synthetic/REPORT[-quick].md)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2, help="simradar synth worker processes")
    ap.add_argument("--epochs", type=int, default=None, help="override the plan's training epochs")
    ap.add_argument("--redo", action="store_true", help="run every stage again even when its outputs exist")
    ap.add_argument("--stages", default="all", help="comma list of stage prefixes to run (synth,train,eval,transfer)")
    args = ap.parse_args(argv)
    plan = QUICK if args.quick else FULL
    if args.epochs is not None:
        plan = replace(plan, epochs=args.epochs)
    work = Path(args.out or f"/tmp/r4dyn-study{'-quick' if args.quick else ''}")
    report = Path(args.report) if args.report else HERE / ("REPORT-quick.md" if args.quick else "REPORT.md")
    started = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    wanted = None if args.stages == "all" else tuple(s.strip() for s in args.stages.split(",") if s.strip())
    steps = []
    for step, done in plan_steps(plan, work, args.seed, args.workers):
        if wanted is not None and not step.name.startswith(wanted):
            steps.append(replace(step, skipped=True))
            continue
        steps.append(run_step(step, done, work / "logs", args.redo))
        if step.name == "eval-r4dyn-li":
            _compare(work)
    write_report(report, plan, args.seed, work, steps, started)
    print(f"[study] report: {report}", file=sys.stderr)
    return 0


def _compare(work: Path) -> None:
    """All four models in one table and one class chart via ``r4dyn eval --compare`` on the metrics files."""
    files = [work / "eval" / m / "metrics.json" for m in MODELS]
    if not all(f.is_file() for f in files):
        return
    argv = [_tool("r4dyn"), "eval", str(files[1]), "--compare", str(files[0]), *map(str, files[2:]),
            "--out", str(work / "compare")]
    rc = subprocess.run(argv, cwd=REPO, capture_output=True, text=True)
    if rc.returncode != 0:
        print(f"[study] compare skipped: {rc.stderr.strip().splitlines()[-1:]}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
