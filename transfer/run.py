"""Evaluation of nuScenes-trained checkpoints on KITTI raw without fine-tuning (the paper's table 9).

Per checkpoint (:func:`r4dyn.predict.load_depth_model`): the frames are read through
:class:`r4dyn.data.kitti.KittiDepth` at the checkpoint's ``size_wh`` (image_02 cropped to the nuScenes aspect and
resized, intrinsics ``item["K"]`` adjusted; radar-input presets get the pseudo-radar image from ``radar_root``),
the depth net runs as in ``r4dyn eval`` (``disp_to_depth`` with the config's depth range) and its depth map is read
at the velodyne ground-truth pixels of :func:`transfer.groundtruth.kitti_ground_truth` (<= 80 m, inside the
crop). Metrics: :class:`r4dyn.eval.MetricAccumulator` (per-image means, GT range (1e-3, 80), predictions clipped)
with the groups of :func:`r4dyn.eval.group_masks`; median scaling iff the preset is in
``r4dyn.eval.run.MEDIAN_SCALING_PRESETS`` (monodepth2, the paper's M*). KITTI 'Cars' includes vans.

Table columns: method, supervision in the paper's notation (M: monocular sequences, *: median scaling, v: weak
velocity, r: weak radar, GT: LiDAR; all on nuScenes), input (Im, or Im+R with the pseudo-radar), AbsRel, SqRel, RMSE,
RMSElog, d1, d2, d3, AbsRel Cars and the relative AbsRel improvement over the first checkpoint (the baseline).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from r4dyn.eval.groundtruth import GroundTruth
from r4dyn.eval.metrics import ALL, METRICS, MetricAccumulator
from r4dyn.eval.report import relative_improvement
from r4dyn.eval.run import add_prediction
from transfer.frames import Frame
from transfer.groundtruth import kitti_ground_truth

__all__ = ["GT_KEY", "Model", "TransferError", "evaluate_model", "load_models", "markdown_rows", "metrics_document",
           "row_for", "supervision_label"]

GT_KEY = "gt"  # the frame's GroundTruth, added to the item handed to a predict function
CARS = "Cars"
TABLE_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("AbsRel", ALL, "abs_rel"), ("SqRel", ALL, "sq_rel"), ("RMSE", ALL, "rmse"), ("RMSElog", ALL, "rmse_log"),
    ("d1", ALL, "d1"), ("d2", ALL, "d2"), ("d3", ALL, "d3"), ("AbsRel Cars", CARS, "abs_rel"),
)

PredictFn = Callable[[dict], np.ndarray]


class TransferError(Exception):
    """A user mistake (unreadable checkpoint, missing radar, nothing to evaluate)."""


@dataclass
class Model:
    """A loaded checkpoint: path, table name, depth net and its TrainConfig."""

    checkpoint: Path
    name: str
    net: Any
    cfg: Any

    @property
    def preset(self) -> str:
        return str(self.cfg.preset)

    @property
    def radar_input(self) -> bool:
        return bool(self.cfg.radar_input)

    @property
    def median_scaling(self) -> bool:
        from r4dyn.eval.run import MEDIAN_SCALING_PRESETS

        return self.preset in MEDIAN_SCALING_PRESETS

    @property
    def supervision(self) -> str:
        return supervision_label(self.cfg, self.median_scaling)

    @property
    def input(self) -> str:
        return "Im+R" if self.radar_input else "Im"


def supervision_label(cfg, median_scaling: bool) -> str:
    """Paper notation: 'GT' (LiDAR-supervised), else 'M' + '*' (median scaling) + 'v' (velocity) + 'r' (radar)."""
    if getattr(cfg, "lidar_supervision", False):
        return "GT"
    return "M" + ("*" if median_scaling else "") + ("v" if cfg.velocity_loss else "") + \
        ("r" if cfg.radar_supervision else "")


def _names(checkpoints: Sequence[Path], presets: Sequence[str]) -> list[str]:
    """Preset names where unique among the checkpoints, else file stems (numbered if those collide too)."""
    names = [p if presets.count(p) == 1 else Path(c).stem for c, p in zip(checkpoints, presets, strict=True)]
    out = []
    for i, n in enumerate(names):
        out.append(n if names.count(n) == 1 else f"{n}-{i + 1}")
    return out


def load_models(checkpoints: Sequence[str | Path]) -> list[Model]:
    """Load every checkpoint (TransferError naming the first unreadable one)."""
    from r4dyn.predict import PredictError, load_depth_model

    loaded = []
    for c in checkpoints:
        try:
            loaded.append((Path(c), *load_depth_model(c)))
        except PredictError as exc:
            raise TransferError(str(exc)) from None
        except Exception as exc:  # e.g. UnpicklingError / KeyError from a file that is no torch checkpoint
            raise TransferError(f"cannot read checkpoint {c}: {type(exc).__name__}: {exc}") from None
    names = _names([c for c, _, _ in loaded], [str(cfg.preset) for _, _, cfg in loaded])
    return [Model(c, n, net, cfg) for (c, net, cfg), n in zip(loaded, names, strict=True)]


def net_predictor(model: Model) -> PredictFn:
    """item -> (H, W) depth in metres from the model's depth net (radar presets take item radar_image)."""
    from r4dyn.eval.run import net_predictor as eval_net_predictor

    return eval_net_predictor(model.net, model.cfg)


@dataclass
class EvalResult:
    """Metrics ``{group: {metric: v}}`` (groups with points), per-group (images, points), kept depth maps."""

    metrics: dict[str, dict[str, float]]
    counts: dict[str, tuple[int, int]]
    images: int
    kept: dict[str, np.ndarray] = field(default_factory=dict)  # token -> (H, W) depth metres
    kept_images: dict[str, np.ndarray] = field(default_factory=dict)  # token -> (H, W, 3) RGB in [0, 1]


def _datasets(frames: Sequence[Frame], kitti_root: Path, size_wh: tuple[int, int], radar_input: bool,
              radar_root: Path | None) -> dict[str, tuple[Any, dict[int, int]]]:
    """Per drive name: (KittiDepth of that drive, frame -> item index)."""
    from r4dyn.data.kitti import KittiDepth

    out: dict[str, tuple[Any, dict[int, int]]] = {}
    for f in frames:
        d = f.drive
        if d.name in out:
            continue
        try:
            ds = KittiDepth(kitti_root, size_wh=size_wh, date=d.date, drive=d.drive, radar_input=radar_input,
                            augment=False, radar_root=radar_root)
        except FileNotFoundError as exc:
            raise TransferError(str(exc)) from None
        out[d.name] = (ds, {frame: i for i, (_, frame) in enumerate(ds.items)})
    return out


def evaluate_model(model: Model, frames: Sequence[Frame], kitti_root: str | Path, radar_root: str | Path | None = None,
                   predict_fn: PredictFn | None = None, median_scaling: bool | None = None,
                   keep: Sequence[str] = (), gt_cache: dict | None = None) -> EvalResult:
    """Metrics of one model over ``frames`` (see the module docstring).

    ``radar_root``: the mirror tree holding the pseudo-radar (None: each drive's own radar_sim/).
    ``predict_fn(item) -> (H, W) depth``: replaces the net (tests); the item is KittiDepth's plus ``item[GT_KEY]``.
    ``keep``: tokens whose depth map and image are returned (the qualitative figure). ``gt_cache``: a dict shared
    between models, keyed by (token, size_wh) (about 2 MB per frame at 576x320); None recomputes the GT.
    """
    from r4dyn.data import sample as S

    size_wh = tuple(int(v) for v in model.cfg.size_wh)
    if median_scaling is None:
        median_scaling = model.median_scaling
    if predict_fn is None:
        predict_fn = net_predictor(model)
    datasets = _datasets(frames, Path(kitti_root), size_wh, model.radar_input,
                         None if radar_root is None else Path(radar_root))
    acc = MetricAccumulator(median_scaling=median_scaling)
    result = EvalResult(metrics={}, counts={}, images=0)
    keep = set(keep)
    for f in frames:
        ds, index = datasets[f.drive.name]
        key = (f.token, size_wh)
        gt: GroundTruth | None = None if gt_cache is None else gt_cache.get(key)
        if gt is None:
            gt = kitti_ground_truth(f.drive, f.frame, size_wh, half_pixel=ds.half_pixel)
            if gt_cache is not None:
                gt_cache[key] = gt
        if len(gt) == 0 or f.frame not in index:
            continue
        item = dict(ds[index[f.frame]])
        item[GT_KEY] = gt
        depth = np.asarray(predict_fn(item), dtype=np.float64)
        add_prediction(acc, gt, depth)
        if f.token in keep:
            result.kept[f.token] = depth.astype(np.float32)
            result.kept_images[f.token] = item[S.IMAGE].permute(1, 2, 0).numpy().copy()
    result.metrics = acc.result("all")
    result.counts = {g: acc.count("all", g) for g in result.metrics}
    result.images = len(acc.ratios)
    return result


def _clean(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def row_for(model: Model, res: EvalResult) -> dict[str, Any]:
    """One metrics.json row: name, checkpoint, preset, supervision, input, median_scaling, images, metrics, counts."""
    ordered = [ALL] + sorted(g for g in res.metrics if g != ALL)
    return {
        "name": model.name, "checkpoint": str(model.checkpoint), "preset": model.preset,
        "supervision": model.supervision, "input": model.input, "median_scaling": model.median_scaling,
        "images": res.images,
        "metrics": {g: {m: _clean(res.metrics[g][m]) for m in METRICS} for g in ordered if g in res.metrics},
        "counts": {g: {"images": res.counts[g][0], "points": res.counts[g][1]} for g in ordered if g in res.counts},
    }


def _value(row: dict, group: str, metric: str) -> float:
    v = row.get("metrics", {}).get(group, {}).get(metric)
    return float("nan") if v is None else float(v)


def markdown_rows(rows: Sequence[dict[str, Any]], digits: int = 4) -> str:
    """Table 9 as markdown, one line per row; 'rel. impr.' = AbsRel improvement over rows[0] (positive = better)."""
    header = ["Method", "Supervision", "Input", *(c[0] for c in TABLE_COLUMNS), "rel. impr."]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join([":---"] * 3 + ["---:"] * (len(header) - 3)) + "|"]
    base = _value(rows[0], ALL, "abs_rel") if rows else float("nan")
    for i, row in enumerate(rows):
        cells = [str(row["name"]), f"nuScenes: {row['supervision']}", str(row["input"])]
        for _, group, metric in TABLE_COLUMNS:
            v = _value(row, group, metric)
            cells.append(f"{v:.{digits}f}" if math.isfinite(v) else "-")
        imp = relative_improvement(_value(row, ALL, "abs_rel"), base, "abs_rel")
        cells.append("baseline" if i == 0 else (f"{imp:+.1f}%" if math.isfinite(imp) else "-"))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def metrics_document(settings: dict[str, Any], rows: Sequence[dict[str, Any]]) -> str:
    """metrics.json text: {"settings": ..., "rows": [...]}, sorted keys, NaN -> null."""
    def clean(x):
        if isinstance(x, float):
            return _clean(x)
        if isinstance(x, dict):
            return {str(k): clean(v) for k, v in x.items()}
        if isinstance(x, list | tuple):
            return [clean(v) for v in x]
        return x

    return json.dumps(clean({"settings": dict(settings), "rows": list(rows)}), indent=2, sort_keys=True) + "\n"
