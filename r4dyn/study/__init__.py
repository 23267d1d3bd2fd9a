"""The orchestration of this project's studies, importable and tested (``studies/`` holds their commands and
reports, which import this package and nothing by path).

* :mod:`r4dyn.study.stages`: the work folder, stamped resumable stages, sittings;
* :mod:`r4dyn.study.runs`: run names, resuming a run, training up to a fork step, the runs' logs;
* :mod:`r4dyn.study.stats`: paired per-seed changes and verdicts, tables;
* :mod:`r4dyn.study.machine`: the machine, commit and speed lines of a report;
* :mod:`r4dyn.study.synthetic`: the synthetic study's declared plans and stages (world, trainings with forks, scale
  check, selection of lambda_3, evaluations, transfer), reused by the sim-to-real study and the diagnostics;
* :mod:`r4dyn.study.fork`: the radar-start fork of a finished study, for the radar-phase diagnostics.

The names below are re-exported so that a study script reads ``study.<name>``.
"""

from r4dyn.study.machine import device_line, git_commit, speed_reference
from r4dyn.study.runs import fork_checkpoint, read_jsonl, run_name, train_resuming, train_until, val_log
from r4dyn.study.stages import (
    NO_LIMIT,
    Sitting,
    SittingOver,
    Stamps,
    check_device,
    log,
    report_file,
    timed,
    user_exit,
    work_folder,
)
from r4dyn.study.stats import loss_means, md_table, paired, verdict
from r4dyn.study.synthetic import (
    ABLATION,
    CONSISTENCY_SIZES,
    D1_MIN,
    GROUPS,
    LV_CONVERGED_M,
    METRIC_MODELS,
    MODELS,
    ONE_SWEEP,
    PAPER_WEIGHT,
    PLANS,
    RADAR_WEIGHTS,
    SELECTION_RULE,
    STRUCTURE_MIN,
    VERSION,
    StudyPlan,
    all_runs,
    claim_models,
    eval_dir,
    eval_runs,
    first_runs,
    load_results,
    load_transfer,
    odometry,
    overrides,
    photometric_check,
    radar_consistency,
    radar_start_records,
    radar_start_step,
    results_subset,
    scale_check,
    second_runs,
    select_radar_weight,
    split_variant,
    study_config,
    synth_worlds,
    train_all,
    transfer_all,
    variant,
    viz,
)

__all__ = [
    "ABLATION", "CONSISTENCY_SIZES", "D1_MIN", "GROUPS", "LV_CONVERGED_M", "METRIC_MODELS", "MODELS", "NO_LIMIT",
    "ONE_SWEEP", "PAPER_WEIGHT", "PLANS", "RADAR_WEIGHTS", "SELECTION_RULE", "STRUCTURE_MIN", "Sitting",
    "SittingOver", "Stamps", "StudyPlan", "VERSION", "all_runs", "check_device", "claim_models", "device_line",
    "eval_dir", "eval_runs", "first_runs", "fork_checkpoint", "git_commit", "load_results", "load_transfer", "log",
    "loss_means", "md_table", "odometry", "overrides", "paired", "photometric_check", "radar_consistency",
    "radar_start_records", "radar_start_step", "read_jsonl", "report_file", "results_subset", "run_name",
    "scale_check", "second_runs", "select_radar_weight", "speed_reference", "split_variant", "study_config",
    "synth_worlds", "timed", "train_all", "train_resuming", "train_until", "transfer_all", "user_exit", "val_log",
    "variant", "verdict", "viz", "work_folder",
]
