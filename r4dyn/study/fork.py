"""The radar-start fork of a finished synthetic study, shared by the radar-phase diagnostics
(``studies/synthetic/radar_phase.py``, ``radar_trace.py``): the checkpoint where r4dyn-l forks from baseline, its
config, and the synthetic world's dense ground truth."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from r4dyn import study
from r4dyn.data import NuScenesDepth
from r4dyn.eval.photometric_check import synth_gt_paths
from r4dyn.study.stages import user_exit
from r4dyn.study.synthetic import VERSION

__all__ = ["RadarFork", "dense_gt_m", "radar_fork"]


@dataclass(frozen=True)
class RadarFork:
    """Seed 0 of a finished study: its plan, world, the r4dyn-l config and baseline's checkpoint at the radar start
    (``step`` = radar_start_epoch x steps per epoch), the fork every diagnostic variant starts from."""

    study: object
    plan: object
    root: Path
    config: object
    step: int
    checkpoint: Path


def radar_fork(work: str | Path, plan_name: str, tool: str) -> RadarFork:
    """The :class:`RadarFork` of the study in ``work`` (``SystemExit`` naming ``tool`` when it is not there)."""

    work, plan = Path(work), study.PLANS[plan_name]
    root = work / "data" / "nuscenes"
    odometry = work / "stamps" / "odometry.json"
    flag = " --quick" if plan_name == "quick" else ""
    if not odometry.is_file():
        raise user_exit(f"{tool}: {work} holds no finished study (no {odometry}; run run_study.py{flag} first)")
    forward_m = float(json.loads(odometry.read_text())["mean_translation_m"])
    cfg = study.study_config(plan, "r4dyn-l", 0, forward_m)
    step = cfg.schedule.radar_start_epoch * (len(NuScenesDepth(root, VERSION, spec=cfg.data)) // plan.batch_size)
    ckpt = study.fork_checkpoint(work, 0, step)
    if not ckpt.is_file():
        raise user_exit(f"{tool}: no fork checkpoint {ckpt} (run run_study.py{flag} first)")
    return RadarFork(study, plan, root, cfg, step, ckpt)


def dense_gt_m(ds, cam_token: str, size_wh: tuple[int, int]):
    """(H, W) float64 dense ground-truth depth in metres (0 = none) of a synthetic CAM_FRONT record at the network
    size (nearest-neighbour resize of the renderer's uint16 depth PNG, metres x 256)."""
    import cv2
    import numpy as np


    gt_path, _ = synth_gt_paths(ds.dataroot, ds.nusc.get("sample_data", cam_token)["filename"])
    return cv2.resize(cv2.imread(str(gt_path), cv2.IMREAD_UNCHANGED), tuple(size_wh),
                      interpolation=cv2.INTER_NEAREST).astype(np.float64) / 256.0
