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
import hashlib
import json
import math
import os
import platform
import shutil
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
if str(REPO) not in sys.path:  # run as a script from anywhere: the repository's packages first
    sys.path.insert(0, str(REPO))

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


def log(msg: str) -> None:
    print(f"[study] {msg}", file=sys.stderr, flush=True)


def work_folder(path: str | Path, tool: str) -> Path:
    """``path`` as the work folder (made when missing), checked before any stage runs: one line when it cannot be
    one (SystemExit), not a traceback hours later."""
    from simradar.errors import UserError, os_error_line
    from simradar.io.atomic import check_output_dir

    p = Path(path)
    try:
        check_output_dir(p)
        p.mkdir(parents=True, exist_ok=True)
    except (UserError, OSError) as exc:
        raise SystemExit(f"{tool}: {os_error_line(exc) or exc} (--out names the work folder)") from None
    return p


def report_file(path: str | Path, tool: str) -> Path:
    """``path`` as the report file, checked up front (its folder is made when missing): written last, so a bad path
    would otherwise fail only after every stage ran."""
    p = Path(path)
    if p.is_dir():
        raise SystemExit(f"{tool}: {p}: is a directory (--report names the report file)")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SystemExit(f"{tool}: {p.parent}: cannot make the report's folder ({exc.strerror or exc})") from None
    return p


def check_device(ap: argparse.ArgumentParser, device: str) -> None:
    """``device`` must be cpu, cuda or cuda:N (argparse's one-line usage error otherwise)."""
    import re

    if not re.fullmatch(r"cpu|cuda(:\d+)?", device):
        ap.error(f"--device must be cpu, cuda or cuda:N, got {device!r}")


def run_name(model: str, seed: int) -> str:
    return f"{model}-s{seed}"


def fork_checkpoint(work: Path, seed: int, step: int) -> Path:
    """baseline's checkpoint at ``step`` (the radar start), where r4dyn-l of the same seed forks."""
    from r4dyn.train.checkpoint import checkpoint_path

    return checkpoint_path(work / "runs" / run_name("baseline", seed), step)


def train_resuming(cfg, items, out: Path, device: str, validator, fork_from: Path | None = None,
                   max_steps: int | None = None, stop_after_s: float | None = None) -> dict:
    """Train ``cfg`` on ``items`` into ``out``: continue ``out``'s last checkpoint when it has one (also a fork that
    already started: it is its own run from its first step on), else start fresh, or from ``fork_from``'s weights
    and step. ``max_steps`` stops there (it is then the summary's ``total``); ``stop_after_s`` ends the call earlier
    with a checkpoint (a sitting's end, :func:`r4dyn.train.train`). Returns the summary the stamps hold
    (``steps_this_call``: the steps this call trained; ``stopped``: the sitting ended it before ``total``)."""
    from r4dyn.train import train

    last = out / "checkpoints" / "last.ckpt"
    kw: dict[str, Any] = {"resume": last} if last.is_file() else ({"fork_from": fork_from} if fork_from else {})
    res = train(cfg, items, out, max_steps=max_steps, progress=False, device=device, validator=validator,
                stop_after_s=stop_after_s, **kw)
    return {"step": res["step"], "total": res["total_steps"], "steps_per_epoch": res["steps_per_epoch"],
            "seconds_per_step": res["seconds_per_step"], "steps_this_call": len(res["losses"]),
            "stopped": res["stopped"]}


def train_until(cfg, items, out: Path, device: str, validator, step: int,
                before: Callable[[], None] | None = None) -> Path:
    """``out``'s checkpoint at ``step`` (where a fork starts), training ``out`` up to it first when it is missing
    (:func:`train_resuming` with ``max_steps=step``: an interrupted run continues; ``before()`` is called first,
    for a progress line)."""
    from r4dyn.train.checkpoint import checkpoint_path

    ckpt = checkpoint_path(out, step)
    if not ckpt.is_file():
        if before is not None:
            before()
        train_resuming(cfg, items, out, device, validator, max_steps=step)
    return ckpt


def study_config(plan: StudyPlan, model: str, seed: int, forward_m: float):
    """The TrainConfig of one run (preset + the plan; the ablation is baseline with Monodepth2's initialisation;
    a :func:`variant` name sets the radar loss weight).

    ``forward_m``: the initial forward translation per frame (the training set's mean odometry translation, see
    :func:`odometry`)."""
    from r4dyn.train import load_preset
    from r4dyn.train.config import paper_schedule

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
    from r4dyn.train import load_preset

    preset = split_variant(model)[0]
    base = load_preset("baseline" if preset == ABLATION else preset).flat()
    cfg = study_config(plan, model, seed, forward_m).flat()
    out = []
    for k, v in cfg.items():
        if v != base[k] and k not in ("preset", "notes"):
            out.append(f"{k}={json.dumps(v) if isinstance(v, list) else v}")
    return out


# ------------------------------------------------------------------------------------------------ stages


class SittingOver(Exception):
    """The sitting's time ran out before ``stage`` (or in it, at training step ``step``); a rerun resumes there."""

    def __init__(self, stage: str, step: int | None = None, total: int | None = None) -> None:
        super().__init__(stage)
        self.stage, self.step, self.total = stage, step, total

    def where(self) -> str:
        return self.stage + (f" at step {self.step} of {self.total}" if self.step is not None else "")


@dataclass(frozen=True)
class Sitting:
    """A call's time budget: ``deadline`` on :func:`time.monotonic` (None: no limit)."""

    deadline: float | None = None

    @classmethod
    def of_minutes(cls, minutes: float | None) -> Sitting:
        return cls(None if minutes is None else time.monotonic() + 60.0 * minutes)

    def left_s(self) -> float | None:
        return None if self.deadline is None else max(0.0, self.deadline - time.monotonic())

    def check(self, stage: str) -> None:
        """SittingOver when the time is up (a stage not yet begun is left to the next sitting)."""
        if self.left_s() == 0.0:
            raise SittingOver(stage)


class Stamps:
    """Done-marks of the stages, each holding the plan fingerprint (a rerun with another plan is refused)."""

    def __init__(self, work: Path, plan: StudyPlan, redo: bool, context: dict | None = None) -> None:
        self.dir = work / "stamps"
        self.plan = asdict(plan) | ({"context": context} if context else {})  # context: e.g. the dataroot read
        self.fingerprint = hashlib.sha1(json.dumps(self.plan, sort_keys=True).encode()).hexdigest()[:12]
        self.redo = redo
        self.dir.mkdir(parents=True, exist_ok=True)
        for p in self.dir.glob("*.json"):
            doc = json.loads(p.read_text())
            if doc.get("fingerprint") != self.fingerprint and not redo:
                other = doc.get("plan", {}).get("name")
                raise SystemExit(f"study: {work} holds a run of another plan or data ({p.name}: plan {other}); "
                                 "pass --redo to start over there, or choose another --out")

    def done(self, stage: str) -> dict | None:
        p = self.dir / f"{stage}.json"
        if self.redo or not p.is_file():
            return None
        return json.loads(p.read_text())

    def mark(self, stage: str, seconds: float, **extra: Any) -> None:
        from simradar.io.atomic import atomic_write_text

        doc = {"fingerprint": self.fingerprint, "plan": self.plan, "seconds": seconds, "commit": git_commit(),
               **extra}
        atomic_write_text(self.dir / f"{stage}.json", json.dumps(doc, indent=1) + "\n")

    def commits(self, stages: Iterable[str]) -> dict[str, list[str]]:
        """Commit -> those of ``stages`` whose done-mark names it, in the order given (unmarked stages are left out;
        read from the files, also under ``redo``: a report names the marks its stages left)."""
        out: dict[str, list[str]] = {}
        for stage in stages:
            p = self.dir / f"{stage}.json"
            if p.is_file():
                out.setdefault(str(json.loads(p.read_text()).get("commit", "?")), []).append(stage)
        return out


def timed(stamps: Stamps, stage: str, fn, durations: dict[str, tuple[float, bool]],
          sitting: Sitting = Sitting()) -> Any:
    """``fn()``'s extra stamp fields for ``stage``: run and stamped, or read from the stamp of an earlier call.
    A stage is not split: it starts only while the sitting has time left, and then runs to its end."""
    prev = stamps.done(stage)
    if prev is not None:
        durations[stage] = (float(prev["seconds"]), True)
        return prev
    sitting.check(stage)
    log(f"{stage} ...")
    t0 = time.perf_counter()
    extra = fn() or {}
    dt = time.perf_counter() - t0
    stamps.mark(stage, dt, **extra)
    durations[stage] = (dt, False)
    log(f"{stage}: {dt:.0f} s")
    return stamps.done(stage) or extra


def synth_worlds(plan: StudyPlan, work: Path, workers: int) -> dict:
    from simradar.synth.dataset import synthesize

    s = synthesize(work / "data", "nuscenes", plan.scenes, plan.seconds, plan.world_seed, plan.synth_preset,
                   plan.conditions, workers=workers, test_scenes=plan.test_scenes)
    k = synthesize(work / "kitti_world", "kitti", plan.kitti_drives, plan.kitti_seconds, plan.world_seed + 1,
                   "tiny", ("clear",), workers=workers)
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

    from r4dyn.data import NuScenesDepth

    ds = NuScenesDepth(root or work / "data" / "nuscenes", version, split="train", size_wh=plan.size_wh,
                       use_sweeps=use_sweeps, target_stride=plan.target_stride)
    norms = []
    for token, _ in ds.items:
        nxt = ds.nusc.get("sample_data", token)["next"]
        norms.append(float(np.linalg.norm(ds._relative_translation(token, nxt).numpy())))
    return {"mean_translation_m": float(np.mean(norms)), "p10_m": float(np.percentile(norms, 10)),
            "p90_m": float(np.percentile(norms, 90)), "items": len(norms)}


def photometric_check(plan: StudyPlan, work: Path) -> dict:
    from r4dyn.data import NuScenesDepth
    from r4dyn.eval.photometric_check import true_warp_check
    from r4dyn.train.validate import val_indices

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
    from r4dyn.data import NuScenesDepth
    from r4dyn.eval.radar_consistency import key_frames, measure
    from r4dyn.radar import SUPERVISION_SWEEP_OFFSETS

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


def first_runs(plan: StudyPlan) -> list[str]:
    """The variants trained before the selection, in training order per seed: monodepth2, baseline, the r4dyn-l
    grid (forks of baseline at the radar start), r4dyn-li at the paper's weight, the ablation."""
    return ["monodepth2", "baseline", *(variant("r4dyn-l", w) for w in plan.radar_weights), "r4dyn-li",
            *((ABLATION,) if plan.ablation else ())]


def train_all(plan: StudyPlan, work: Path, stamps: Stamps, durations: dict, forward_m: float,
              variants: list[str] | None = None, sitting: Sitting = Sitting()) -> None:
    """Every run of ``variants`` (default :func:`first_runs`) of every seed (resuming), in an order that lets the
    r4dyn-l variants fork from baseline at the radar start. Each run checkpoints at every quarter of its schedule
    (a crash loses at most a quarter run) and where the ``sitting`` ends (:class:`SittingOver`); a run's stamp holds
    its seconds summed over the sittings it took (``part-<stage>`` stamps carry them between calls)."""
    import torch

    from r4dyn.data import NuScenesDepth
    from r4dyn.data.cache import CachedItems
    from r4dyn.train.loop import steps_per_epoch
    from r4dyn.train.validate import Validator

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
        raise SystemExit(f"study: no val key frame with LiDAR in {root}")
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
    from r4dyn.eval.run import evaluate, open_nuscenes, write_outputs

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


def _mean(values: list[float]) -> float:
    v = [x for x in values if math.isfinite(x)]
    return sum(v) / len(v) if v else float("nan")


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
    from transfer.radar import default_config, setting_name
    from transfer.study import StudyOptions, run_study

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
    from r4dyn.viz import visualize

    paths = visualize(work / "runs" / run_name("r4dyn-li", plan.seeds[0]), work / "data" / "nuscenes", VERSION,
                      split="val", max_samples=2, out_dir=work / "viz")
    return {"frames": len(paths)}


# ------------------------------------------------------------------------------------------------ analysis


def load_results(plan: StudyPlan, work: Path, split: str, variants: list[str]) -> dict[str, list]:
    """``{variant: [Results per seed]}`` of the evaluations on ``split`` (seed order of the plan)."""
    from r4dyn.eval.results import read_results

    return {m: [read_results(eval_dir(work, split) / run_name(m, s) / "metrics.json").renamed(m) for s in plan.seeds]
            for m in variants}


def load_transfer(plan: StudyPlan, work: Path) -> dict[str, list]:
    """``{variant: [Results per seed]}`` of the transfer, each entry named by its run folder (``<variant>-s<seed>``)."""
    from r4dyn.eval.results import read_results_set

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


def _subset(results: dict[str, list]) -> str:
    return "day-clear" if all(math.isfinite(r.value("day-clear")) for rs in results.values() for r in rs) else "all"


def paired(a: list, b: list, subset: str, group: str) -> list[float]:
    """Per-seed AbsRel improvement of runs ``a`` over runs ``b`` (positive = better), same seeds."""
    from r4dyn.eval.results import relative_improvement

    return [relative_improvement(x.value(subset, group), y.value(subset, group), "abs_rel") for x, y in
            zip(a, b, strict=True)]


def verdict(values: list[float], threshold: float) -> tuple[float, float, str]:
    """(mean, standard error, verdict) of per-seed improvements against a claim ``improvement > threshold``.

    Fixed rule: 'agrees' when mean - 2 se > threshold, 'disagrees' when mean + 2 se < threshold, else 'within the
    seed spread'; with one seed the mean alone decides (and the report says it is one seed).
    """
    import numpy as np

    v = np.asarray([x for x in values if math.isfinite(x)], dtype=np.float64)
    if v.size == 0:
        return float("nan"), float("nan"), "n/a"
    mean = float(v.mean())
    se = float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else 0.0
    if mean - 2 * se > threshold:
        return mean, se, "agrees"
    if mean + 2 * se < threshold:
        return mean, se, "disagrees"
    return mean, se, "within the seed spread"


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
    subset = _subset(results)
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


def read_jsonl(path: Path) -> list[dict]:
    """The records of a run's JSON-lines log (``train_log.jsonl``, ``val_log.jsonl``); none when it is not there."""
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()] if path.is_file() else []


def _val_log(work: Path, name: str) -> list[dict]:
    return read_jsonl(work / "runs" / name / "val_log.jsonl")


def radar_start_records(plan: StudyPlan, work: Path) -> dict[int, dict]:
    """Per seed, baseline's validation record at the radar start: the last record before the radar epochs in
    r4dyn-l's log (its steps up to the fork are baseline's, carried over)."""
    out = {}
    start = plan.epochs * 3 // 4
    for s in plan.seeds:
        before = [r for r in _val_log(work, run_name("r4dyn-l", s)) if r["epoch"] < start]
        if before:
            out[s] = before[-1]
    return out


def pose_rows(plan: StudyPlan, work: Path, variants: list[str]) -> list[list[str]]:
    rows = []
    for s in plan.seeds:
        for m in variants:
            recs = [r for r in _val_log(work, run_name(m, s)) if "t_ratio" in r]
            if recs:
                a, b = recs[0], recs[-1]
                rows.append([run_name(m, s), f"{a['t_ratio']:.3f} (step {a['step']})",
                             f"{b['t_ratio']:.3f} (step {b['step']})", f"{a['t_pred_m']:.3f} -> {b['t_pred_m']:.3f}"])
    return rows


def loss_means(records: list[dict], first: int, last: int) -> dict[str, float]:
    """Mean photometric, velocity and radar loss and automask share (of pixels kept) over the logged steps
    ``first..last`` (inclusive) of a training log's records."""
    sel = [r for r in records if first <= r["step"] <= last]
    return {k: sum(r[k] for r in sel) / len(sel) if sel else float("nan")
            for k in ("photometric", "velocity", "radar", "automask_fraction")}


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


def md_table(head: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join([":---"] + ["---:"] * (len(head) - 2) + [":---"]) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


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
                recs = _val_log(work, run_name(m, s))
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
    """The checkout's HEAD commit (short), read from the .git files ('unknown' outside a git checkout)."""
    git = REPO / ".git"
    try:
        if git.is_file():  # a worktree: "gitdir: PATH"
            git = Path(git.read_text().split(":", 1)[1].strip())
        head = (git / "HEAD").read_text().strip()
        if head.startswith("ref: "):
            ref = head[5:]
            common = Path((git / "commondir").read_text().strip()) if (git / "commondir").is_file() else None
            roots = [git] + ([git / common if not common.is_absolute() else common] if common else [])
            for root in roots:
                if (root / ref).is_file():
                    return (root / ref).read_text().strip()[:7]
                packed = root / "packed-refs"
                if packed.is_file():
                    for line in packed.read_text().splitlines():
                        if line.endswith(" " + ref):
                            return line.split()[0][:7]
            return "unknown"
        return head[:7]
    except (OSError, IndexError):
        return "unknown"


def speed_reference() -> float:
    """Seconds of a fixed 3 M-step Python loop now (this VM's speed varies several-fold between days)."""
    t = time.perf_counter()
    x = 0
    for i in range(3_000_000):
        x += i & 7
    return time.perf_counter() - t


def radar_start_step(plan: StudyPlan, work: Path) -> int | None:
    """The radar start step of seed 0, where r4dyn-l forks (None before baseline's training is stamped)."""
    from r4dyn.train.config import paper_schedule

    stamp = work / "stamps" / f"train-{run_name('baseline', plan.seeds[0])}.json"
    if not stamp.is_file():
        return None
    spe = int(json.loads(stamp.read_text())["steps_per_epoch"])
    return paper_schedule(plan.epochs)["schedule.radar_start_epoch"] * spe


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
    subset = _subset(results)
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
    ap.add_argument("--redo", action="store_true", help="run every stage again even when it is stamped done")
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
            raise SystemExit("study: --device cuda needs a CUDA build of torch and a GPU (torch.cuda is unavailable)")
        plan = replace(plan, device=args.device)
    real = Path(args.real_scene) if args.real_scene else None
    if real is None and os.environ.get("R4DYN_REAL_DATA"):
        candidate = Path(os.environ["R4DYN_REAL_DATA"]) / "nuscenes-scene-0523"
        real = candidate if candidate.is_dir() else None
    if real is not None and not (real / "v1.0-mini").is_dir():
        ap.error(f"--real-scene {real}: not a nuScenes dataroot with v1.0-mini tables")
    work = work_folder(args.out or f"/tmp/r4dyn-study-{plan.name}", "study")
    report = report_file(args.report or HERE / ("REPORT.md" if plan.name == "full" else f"REPORT-{plan.name}.md"),
                         "study")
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
    timed(stamps, "synth", lambda: synth_worlds(plan, work, workers), durations, sitting)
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
