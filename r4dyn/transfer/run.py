"""Evaluation of nuScenes-trained checkpoints on KITTI raw without fine-tuning (the paper's table 9).

Per checkpoint (:func:`r4dyn.predict.load_depth_model`): the frames are read through
:class:`r4dyn.data.kitti.KittiDepth` at the checkpoint's ``size_wh`` (image_02 cropped to the nuScenes aspect and
resized, intrinsics ``item["K"]`` adjusted; radar-input presets get the pseudo-radar image from ``radar_root``),
the depth net runs as in ``r4dyn eval`` (``disp_to_depth`` with the config's depth range) and, as there (the
Monodepth2 protocol), its depth map is upsampled to the crop window's *native* resolution
(:func:`r4dyn.eval.run.upsample_depth`) and read at the velodyne ground-truth pixels of
:func:`transfer.groundtruth.kitti_ground_truth` (<= 80 m, inside the crop, projected at native resolution), so the
scored points do not depend on the network size. Metrics: :class:`r4dyn.eval.MetricAccumulator` (per-image
means, GT range (1e-3, 80), predictions clipped) with the groups of :func:`r4dyn.eval.group_masks`; median scaling
from the checkpoint config's ``median_scaling`` field (the paper's M*). KITTI 'Cars' includes vans.

Results: one :class:`r4dyn.eval.results.Results` per checkpoint (``info``: checkpoint, preset, supervision,
input, median_scaling, images). Table columns (:func:`markdown_rows`): method, supervision in the paper's notation
(M: monocular sequences, *: median scaling, v: weak velocity, r: weak radar, GT: LiDAR; all on nuScenes), input
(Im, or Im+R with the pseudo-radar), the seven metrics, Cars AbsRel and the AbsRel improvements over the first
checkpoint (positive = better).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from r4dyn.data import sample as S
from r4dyn.data.kitti import KittiDepth
from r4dyn.eval.groundtruth import GroundTruth
from r4dyn.eval.metrics import MetricAccumulator
from r4dyn.eval.results import Results, headline_table, results_set_document
from r4dyn.eval.run import add_prediction, results_from_accumulator
from r4dyn.eval.run import net_predictor as eval_net_predictor
from r4dyn.eval.structure import StructureTally
from r4dyn.predict import load_depth_model
from r4dyn.transfer.frames import Frame
from r4dyn.transfer.groundtruth import kitti_ground_truth
from simradar.errors import UserError
from simradar.progress import Progress

__all__ = ["GT_KEY", "Model", "evaluate_model", "load_models", "markdown_rows", "metrics_document",
           "supervision_label"]

GT_KEY = "gt"  # the frame's GroundTruth, added to the item handed to a predict function
CARS = "Cars"
INFO_COLUMNS = (("Supervision", "supervision"), ("Input", "input"))

PredictFn = Callable[[dict], np.ndarray]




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
        return bool(self.cfg.data.radar_input)

    @property
    def median_scaling(self) -> bool:
        return bool(self.cfg.eval.median_scaling)

    @property
    def supervision(self) -> str:
        return supervision_label(self.cfg, self.median_scaling)

    @property
    def input(self) -> str:
        return "Im+R" if self.radar_input else "Im"


def supervision_label(cfg, median_scaling: bool) -> str:
    """Paper notation: 'GT' (LiDAR-supervised), else 'M' + '*' (median scaling) + 'v' (velocity) + 'r' (radar)."""
    if cfg.data.lidar_supervision:
        return "GT"
    return "M" + ("*" if median_scaling else "") + ("v" if cfg.loss.velocity else "") + \
        ("r" if cfg.data.radar_supervision else "")


def _names(checkpoints: Sequence[Path], presets: Sequence[str]) -> list[str]:
    """Preset names where unique among the checkpoints, else file stems (numbered if those collide too)."""
    names = [p if presets.count(p) == 1 else Path(c).stem for c, p in zip(checkpoints, presets, strict=True)]
    out = []
    for i, n in enumerate(names):
        out.append(n if names.count(n) == 1 else f"{n}-{i + 1}")
    return out


def load_models(checkpoints: Sequence[str | Path]) -> list[Model]:
    """Load every checkpoint (UserError naming the first unreadable one)."""

    loaded = []
    for c in checkpoints:
        try:
            loaded.append((Path(c), *load_depth_model(c)))
        except UserError as exc:
            raise UserError(str(exc)) from None
        except Exception as exc:  # e.g. UnpicklingError / KeyError from a file that is no torch checkpoint
            raise UserError(f"cannot read checkpoint {c}: {type(exc).__name__}: {exc}") from None
    names = _names([c for c, _, _ in loaded], [str(cfg.preset) for _, _, cfg in loaded])
    return [Model(c, n, net, cfg) for (c, net, cfg), n in zip(loaded, names, strict=True)]


def net_predictor(model: Model) -> PredictFn:
    """item -> (H, W) depth in metres from the model's depth net (radar presets take item radar_image)."""

    return eval_net_predictor(model.net, model.cfg)


@dataclass
class EvalResult:
    """The :class:`Results` of one model (subset 'all') and the kept depth maps and images (qualitative figure)."""

    results: Results
    kept: dict[str, np.ndarray] = field(default_factory=dict)  # token -> (H, W) depth metres
    kept_images: dict[str, np.ndarray] = field(default_factory=dict)  # token -> (H, W, 3) RGB in [0, 1]

    @property
    def images(self) -> int:
        return int(self.results.info.get("images", 0))


def _datasets(frames: Sequence[Frame], kitti_root: Path, size_wh: tuple[int, int], radar_input: bool,
              radar_root: Path | None) -> dict[str, tuple[Any, dict[int, int]]]:
    """Per drive name: (KittiDepth of that drive, frame -> item index)."""

    out: dict[str, tuple[Any, dict[int, int]]] = {}
    for f in frames:
        d = f.drive
        if d.name in out:
            continue
        try:
            ds = KittiDepth(kitti_root, size_wh=size_wh, date=d.date, drive=d.drive, radar_input=radar_input,
                            augment=False, radar_root=radar_root)
        except FileNotFoundError as exc:
            raise UserError(str(exc)) from None
        out[d.name] = (ds, {frame: i for i, (_, frame) in enumerate(ds.items)})
    return out


def evaluate_model(model: Model, frames: Sequence[Frame], kitti_root: str | Path, radar_root: str | Path | None = None,
                   predict_fn: PredictFn | None = None, median_scaling: bool | None = None,
                   keep: Sequence[str] = (), gt_cache: dict | None = None, progress: bool = False) -> EvalResult:
    """Metrics of one model over ``frames`` (see the module docstring).

    ``radar_root``: the mirror tree holding the pseudo-radar (None: each drive's own radar_sim/).
    ``predict_fn(item) -> (H, W) depth``: replaces the net (tests); the item is KittiDepth's plus ``item[GT_KEY]``.
    ``keep``: tokens whose depth map and image are returned (the qualitative figure). ``gt_cache``: a dict shared
    between models, keyed by (token, crop aspect) (the GT is at native resolution); None recomputes the GT.
    ``progress``: :class:`simradar.progress.Progress` over the frames.
    """

    size_wh = tuple(int(v) for v in model.cfg.data.size_wh)
    if median_scaling is None:
        median_scaling = model.median_scaling
    if predict_fn is None:
        predict_fn = net_predictor(model)
    datasets = _datasets(frames, Path(kitti_root), size_wh, model.radar_input,
                         None if radar_root is None else Path(radar_root))
    acc = MetricAccumulator(median_scaling=median_scaling)
    structure = StructureTally()
    kept: dict[str, np.ndarray] = {}
    kept_images: dict[str, np.ndarray] = {}
    keep = set(keep)
    bar = Progress(len(frames), f"transfer {model.name}", "frame", enabled=progress)
    for f in frames:
        ds, index = datasets[f.drive.name]
        key = (f.token, round(size_wh[0] / size_wh[1], 6))
        gt: GroundTruth | None = None if gt_cache is None else gt_cache.get(key)
        if gt is None:
            gt = kitti_ground_truth(f.drive, f.frame, size_wh, native=True)
            if gt_cache is not None:
                gt_cache[key] = gt
        if len(gt) == 0 or f.frame not in index:
            bar.update()
            continue
        item = dict(ds[index[f.frame]])
        item[GT_KEY] = gt
        depth = np.asarray(predict_fn(item), dtype=np.float64)
        add_prediction(acc, gt, depth, structure=structure)
        if f.token in keep:
            kept[f.token] = depth.astype(np.float32)
            kept_images[f.token] = item[S.IMAGE].permute(1, 2, 0).numpy().copy()
        bar.update()
    bar.close()
    info = {"checkpoint": str(model.checkpoint), "preset": model.preset, "supervision": model.supervision,
            "input": model.input, "median_scaling": bool(median_scaling), "images": len(acc.ratios),
            "size_wh": list(size_wh), "gt_resolution": "native", "structure": structure.result()}
    return EvalResult(results_from_accumulator(model.name, acc, info), kept, kept_images)


def markdown_rows(entries: Sequence[Results], digits: int = 4) -> str:
    """Table 9 as markdown (:func:`r4dyn.eval.results.headline_table`): supervision, input, the seven metrics,
    Cars AbsRel and the improvements over ``entries[0]`` (positive = better)."""
    return headline_table(entries, baseline=entries[0].name if entries else None, info_columns=INFO_COLUMNS,
                          cars=True, digits=digits)


def metrics_document(settings: dict[str, Any], entries: Sequence[Results]) -> dict[str, Any]:
    """The transfer's metrics.json object: a results set (:mod:`r4dyn.eval.results`) with the study settings."""
    return results_set_document(list(entries), settings=settings)
