"""``r4dyn eval CHECKPOINT --data nuscenes:ROOT``: class-wise and per-condition depth metrics of a checkpoint.

Samples: the CAM_FRONT key frames of the split that :class:`r4dyn.data.NuScenesDepth` yields (``augment=False``,
``day_clear_only=False``, key frames only; like training items they need a prev and next CAM_FRONT record, so
the first and last key frame of each scene are not evaluated), in dataset order, at most ``max_samples``.

Per sample: the depth net of the checkpoint (:func:`r4dyn.predict.load_depth_model`) runs on the item's image
(radar-input presets also get the item's ``radar_image``), ``disp_to_depth`` with the config's min/max depth
gives depth at the network resolution, which is read at the GT pixels of
:func:`r4dyn.eval.groundtruth.lidar_ground_truth`. Metrics follow SPEC section 5 through
:class:`r4dyn.eval.MetricAccumulator` (per-image means; GT range (1e-3, 80), predictions clipped to it) with the
groups of :func:`r4dyn.eval.group_masks`, per subset 'all' and the scene's condition (day-clear | rain | night).

Median scaling (the paper's M*): :class:`r4dyn.train.TrainConfig` has no field for it, so it is decided by the
preset name: on iff the checkpoint's preset is 'monodepth2' (overridable with ``median_scaling=``).

Outputs (atomic writes): ``DIR/metrics.json`` (sorted keys), ``DIR/metrics.md`` (class table and conditions
table), ``DIR/classes.png`` (abs_rel per group).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from r4dyn.eval.classes import GROUPS, group_masks
from r4dyn.eval.conditions import CONDITIONS
from r4dyn.eval.groundtruth import GroundTruth, lidar_ground_truth
from r4dyn.eval.metrics import ALL, MetricAccumulator
from r4dyn.eval.report import class_bar_chart, markdown_table

__all__ = ["GT_KEY", "MEDIAN_SCALING_PRESETS", "EvalError", "add_prediction", "evaluate", "nested_results",
           "net_predictor", "open_nuscenes", "render_markdown", "write_outputs"]

MEDIAN_SCALING_PRESETS = ("monodepth2",)
TABLE_GROUPS: tuple[str, ...] = GROUPS  # the 10 class groups (All is in the conditions table)
TABLE_METRICS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "d1")
SUBSETS = ("all", *CONDITIONS)
GT_KEY = "gt"  # the GroundTruth of the sample, added to the item handed to ``predict_fn``

Results = dict[tuple[str, str], dict[str, float]]


class EvalError(Exception):
    """A user mistake (unreadable checkpoint, missing data, no samples)."""


def net_predictor(net, cfg) -> Callable[[dict], np.ndarray]:
    """``item -> (H, W)`` depth in metres of a dataset item from the depth net (radar presets read ``radar_image``)."""
    from r4dyn.data import sample as S
    from r4dyn.predict import run_depth_net

    def predict(item: dict) -> np.ndarray:
        radar = item[S.RADAR_IMAGE].unsqueeze(0) if cfg.radar_input else None
        return run_depth_net(net, cfg, item[S.IMAGE].unsqueeze(0), radar)[0, 0].numpy()

    return predict


def add_prediction(acc: MetricAccumulator, gt: GroundTruth, depth: np.ndarray, subsets=("all",)) -> None:
    """Score one predicted depth map ``(H, W)`` metres (network size ``gt.size_wh``) at its GT pixels, with the
    class-group masks of the GT points, into ``acc`` under ``subsets``."""
    depth = np.asarray(depth, dtype=np.float64)
    w, h = gt.size_wh
    if depth.shape != (h, w):
        raise ValueError(f"prediction shape {depth.shape} != network size {(h, w)}")
    acc.add(gt.depth, depth[gt.uv[:, 1], gt.uv[:, 0]], group_masks(gt.categories, gt.attributes), subsets=subsets)


def open_nuscenes(dataroot: str | Path, version: str, error: type[Exception] = EvalError):
    """The devkit's ``NuScenes`` of ``dataroot``; a table it cannot load raises ``error`` with one line."""
    from nuscenes.nuscenes import NuScenes

    try:
        return NuScenes(version=version, dataroot=str(dataroot), verbose=False)
    except (AssertionError, FileNotFoundError, OSError, ValueError) as exc:
        raise error(f"cannot load nuScenes {version} from {dataroot}: {exc}") from None


def evaluate(checkpoint: str | Path, dataroot: str | Path, version: str, split: str = "val",
             max_samples: int | None = None, predict_fn: Callable[[dict], np.ndarray] | None = None,
             median_scaling: bool | None = None, nusc=None, info: dict | None = None) -> Results:
    """``{(subset, group): {metric: value}}`` of a checkpoint on a nuScenes split (see the module docstring).

    ``predict_fn(item) -> (H, W) depth``: replaces the network (tests); ``item`` is the dataset item plus
    ``item[GT_KEY]``, the sample's :class:`GroundTruth`. ``info``: when a dict, filled with the preset, the
    median-scaling flag, the sample count and the per-key ``(images, points)`` counts.
    """
    from r4dyn.data import NuScenesDepth
    from r4dyn.data import sample as S
    from r4dyn.predict import PredictError, load_depth_model

    try:
        net, cfg = load_depth_model(checkpoint)
    except PredictError as exc:
        raise EvalError(str(exc)) from None
    if median_scaling is None:
        median_scaling = cfg.preset in MEDIAN_SCALING_PRESETS
    if predict_fn is None:
        predict_fn = net_predictor(net, cfg)
    if nusc is None:
        nusc = open_nuscenes(dataroot, version)
    ds = NuScenesDepth(dataroot, version, split=split, size_wh=cfg.size_wh, day_clear_only=False, augment=False,
                       radar_input=cfg.radar_input, nusc=nusc)
    n = len(ds) if max_samples is None else min(len(ds), max(0, int(max_samples)))
    if n == 0:
        raise EvalError(f"no samples to evaluate in {dataroot} ({version}, split {split})")
    acc = MetricAccumulator(median_scaling=median_scaling)
    for i in range(n):
        item = dict(ds[i])
        gt: GroundTruth = lidar_ground_truth(nusc, item[S.SAMPLE_TOKEN], cfg.size_wh)
        if len(gt) == 0:
            continue
        item[GT_KEY] = gt
        add_prediction(acc, gt, predict_fn(item), subsets=("all", item[S.CONDITION]))
    results = {(str(s), g): m for (s, g), m in acc.results().items()}
    if info is not None:
        info.update({"preset": cfg.preset, "median_scaling": bool(median_scaling), "samples": n,
                     "images": len(acc.ratios), "split": split, "version": version,
                     "counts": {k: acc.count(*k) for k in results}})
    return dict(sorted(results.items()))


def nested_results(results: Results) -> dict[str, dict[str, dict[str, float | None]]]:
    """``{subset: {group: {metric: value}}}`` with sorted keys and NaN as None (the metrics.json layout)."""
    out: dict[str, dict[str, dict[str, float | None]]] = {}
    for (subset, group), m in sorted(results.items()):
        out.setdefault(subset, {})[group] = {k: (v if math.isfinite(v) else None) for k, v in sorted(m.items())}
    return out


def render_markdown(name: str, results: Results) -> str:
    """The class table (row ``name``, 10 groups x 5 metrics) and the conditions table (abs_rel)."""
    per_group = {name: {g: m for (s, g), m in results.items() if s == "all"}}
    per_cond = {name: {s: m for (s, g), m in results.items() if g == ALL}}
    return (f"## Class-wise depth metrics (subset all)\n\n{markdown_table(per_group, TABLE_GROUPS, TABLE_METRICS)}"
            f"\n## Conditions (All points)\n\n{markdown_table(per_cond, SUBSETS, ('abs_rel',))}")


def write_outputs(out_dir: str | Path, name: str, results: Results, info: dict | None = None) -> dict[str, Path]:
    """Write metrics.json, metrics.md and classes.png into ``out_dir``; returns their paths."""
    from simradar.io.atomic import atomic_write_bytes, atomic_write_text

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"json": out / "metrics.json", "md": out / "metrics.md", "png": out / "classes.png"}
    info = dict(info or {})
    counts = info.pop("counts", {})
    doc: dict[str, Any] = {"checkpoint": name, **info, "results": nested_results(results)}
    if counts:
        doc["counts"] = {s: {g: {"images": c[0], "points": c[1]} for (s2, g), c in sorted(counts.items()) if s2 == s}
                         for s in sorted({s for s, _ in counts})}
    atomic_write_text(paths["json"], json.dumps(doc, indent=2, sort_keys=True) + "\n")
    atomic_write_text(paths["md"], render_markdown(name, results))
    per_group = {name: {g: m for (s, g), m in results.items() if s == "all" and g != ALL}}
    atomic_write_bytes(paths["png"], class_bar_chart(per_group, "abs_rel", list(GROUPS), title=f"{name} abs_rel"))
    return paths
