"""``r4dyn eval CHECKPOINT --data nuscenes:ROOT``: class-wise and per-condition depth metrics of a checkpoint.

Samples: the CAM_FRONT key frames of the split that :class:`r4dyn.data.NuScenesDepth` yields (``augment=False``,
``day_clear_only=False``, key frames only; like training items they need a prev and next CAM_FRONT record, so
the first and last key frame of each scene are not evaluated), in dataset order, at most ``max_samples``.

Protocol (Monodepth2's, SPEC section 5): the ground truth is the sample's raw LIDAR_TOP sweep projected at the
*original* CAM_FRONT resolution (:func:`r4dyn.eval.groundtruth.native_ground_truth`), so the evaluated point set
does not depend on the network input size. The depth net of the checkpoint (:func:`r4dyn.predict.load_depth_model`)
runs on the item's image (radar-input presets also get the item's ``radar_image``); its depth at the network
resolution is brought to the original resolution by :func:`upsample_depth` (the disparity resized bilinearly,
as Monodepth2 resizes its disparity to the GT size) and read at the GT pixels. Metrics follow SPEC section 5
through :class:`r4dyn.eval.MetricAccumulator` (per-image means; GT range (1e-3, 80), predictions clipped to it)
with the groups of :func:`r4dyn.eval.group_masks`, per subset 'all' and the scene's condition (day-clear | rain |
night). The structure figure (:mod:`r4dyn.eval.structure`: is the top third of the depth map farther than the
bottom quarter?) is tallied over the same images.

Median scaling (the paper's M*): ``median_scaling=None`` ("auto") takes the checkpoint config's ``median_scaling``
field (true for the monodepth2 preset); True / False force it.

Outputs (atomic writes): ``DIR/metrics.json`` (an :mod:`r4dyn.eval.results` document), ``DIR/metrics.md`` (the
seven-metric headline row, the conditions and the class tables, the same text ``r4dyn eval`` prints),
``DIR/classes.png`` (AbsRel per group, missing groups marked n/a).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from r4dyn.data import NuScenesDepth
from r4dyn.data import sample as S
from r4dyn.data.spec import eval_spec
from r4dyn.eval.classes import GROUPS
from r4dyn.eval.conditions import CONDITIONS
from r4dyn.eval.groundtruth import GroundTruth, native_ground_truth
from r4dyn.eval.metrics import ALL, MetricAccumulator
from r4dyn.eval.report import class_bar_chart
from r4dyn.eval.results import METRIC_LABELS, Results, condition_table, headline_table, write_results
from r4dyn.eval.score import add_prediction
from r4dyn.eval.structure import StructureTally
from r4dyn.eval.upsample import upsample_depth
from r4dyn.predict import load_depth_model, run_depth_net
from simradar.errors import UserError
from simradar.io.atomic import atomic_write_bytes, atomic_write_text
from simradar.io.nuscenes import open_nuscenes as open_tables
from simradar.io.owned import check_own_files, with_md_fingerprint, with_png_fingerprint
from simradar.progress import Progress

__all__ = ["GT_KEY", "add_prediction", "evaluate", "net_predictor", "open_nuscenes", "render_markdown",
           "results_from_accumulator", "upsample_depth", "write_outputs"]

TABLE_GROUPS: tuple[str, ...] = GROUPS  # the 10 class groups (All is in the headline row)
TABLE_METRICS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "d1")
SUBSETS = ("all", *CONDITIONS)
GT_KEY = "gt"  # the GroundTruth of the sample, added to the item handed to ``predict_fn``




def net_predictor(net, cfg) -> Callable[[dict], np.ndarray]:
    """``item -> (H, W)`` depth in metres of a dataset item from the depth net (radar presets read ``radar_image``)."""

    def predict(item: dict) -> np.ndarray:
        radar = item.get(S.RADAR_IMAGE)
        radar = None if radar is None else radar.unsqueeze(0)
        return run_depth_net(net, cfg, item[S.IMAGE].unsqueeze(0), radar)[0, 0].numpy()

    return predict


def results_from_accumulator(name: str, acc: MetricAccumulator, info: dict | None = None) -> Results:
    """The :class:`Results` of an accumulator (every key it holds, with its image and point counts)."""
    metrics = {(str(s), g): m for (s, g), m in acc.results().items()}
    counts = {k: acc.count(*k) for k in metrics}
    return Results(name, dict(sorted(metrics.items())), counts, dict(info or {}))


def open_nuscenes(dataroot: str | Path, version: str):
    """The devkit's ``NuScenes`` of ``dataroot`` (:func:`simradar.io.nuscenes.open_nuscenes`: one-line UserError)."""

    return open_tables(dataroot, version)


def evaluate(checkpoint: str | Path, dataroot: str | Path, version: str, split: str = "val",
             max_samples: int | None = None, predict_fn: Callable[[dict], np.ndarray] | None = None,
             median_scaling: bool | None = None, nusc=None, name: str | None = None, model=None,
             gt_cache: dict | None = None, progress: bool = False, radar_channel: str | None = None) -> Results:
    """The :class:`Results` of a checkpoint on a nuScenes split (see the module docstring).

    ``radar_channel``: the channel the radar input is read from (None: the config's ``radar_input_channel``), e.g.
    ``RADAR_FRONT`` for a model trained on ``RADAR_FRONT_SIM``.

    ``predict_fn(item) -> (H, W) depth``: replaces the network (tests); ``item`` is the dataset item plus
    ``item[GT_KEY]``, the sample's :class:`GroundTruth`. ``median_scaling``: None = the config's field.
    ``model``: an already loaded ``(depth net, TrainConfig)`` (then ``checkpoint`` only names it). ``gt_cache``: a
    dict shared between evaluations on the same dataroot (ground truth by camera token). ``progress``: a bar on a
    terminal, a line every 30 s otherwise (:class:`simradar.progress.Progress`). ``info`` of the
    result: preset, median_scaling, samples, images, split, version, size_wh, gt_resolution, structure.
    """

    if model is None:
        try:
            model = load_depth_model(checkpoint)
        except UserError as exc:
            raise UserError(str(exc)) from None
    net, cfg = model
    if median_scaling is None:
        median_scaling = bool(cfg.eval.median_scaling)
    if predict_fn is None:
        predict_fn = net_predictor(net, cfg)
    if nusc is None:
        nusc = open_nuscenes(dataroot, version)
    ds = NuScenesDepth(dataroot, version, split=split, spec=eval_spec(cfg, radar_channel), nusc=nusc)
    n = len(ds) if max_samples is None else min(len(ds), max(0, int(max_samples)))
    if n == 0:
        raise UserError(f"no samples to evaluate in {dataroot} ({version}, split {split})")

    acc = MetricAccumulator(median_scaling=median_scaling)
    structure = StructureTally()
    if name is None:
        p = Path(checkpoint)
        name = p.stem if p.is_file() else p.name
    bar = Progress(n, f"r4dyn eval {name}", "image", enabled=progress)
    for i in range(n):
        item = dict(ds[i])
        token = item[S.SAMPLE_TOKEN]
        gt: GroundTruth | None = None if gt_cache is None else gt_cache.get(token)
        if gt is None:
            gt = native_ground_truth(nusc, token)
            if gt_cache is not None:
                gt_cache[token] = gt
        if len(gt) > 0:
            item[GT_KEY] = gt
            add_prediction(acc, gt, predict_fn(item), subsets=("all", item[S.CONDITION]), structure=structure)
        bar.update()
    bar.close()
    info = {"preset": cfg.preset, "median_scaling": bool(median_scaling), "samples": n, "images": len(acc.ratios),
            "split": split, "version": version, "size_wh": list(cfg.data.size_wh), "gt_resolution": "native",
            "structure": structure.result(), "scale_median": _scale_median(acc)}
    if cfg.data.radar_input:  # which sensor the radar input came from (a model trained on another channel)
        info["radar_input_channel"] = radar_channel or cfg.data.radar_input_channel
    return results_from_accumulator(name, acc, info)


def _scale_median(acc) -> float | None:
    """The median over images of median(LiDAR depth) / median(predicted depth), before median scaling."""
    return float(np.median(acc.raw_ratios)) if acc.raw_ratios else None


def class_rows(results: Results, groups: Sequence[str] = TABLE_GROUPS, metrics: Sequence[str] = TABLE_METRICS,
               subset: str = "all") -> str:
    """One result's class-wise metrics with the class groups as rows (and their image and point counts)."""
    head = ["Class", *(METRIC_LABELS[m] for m in metrics), "images", "points"]
    lines = ["| " + " | ".join(head) + " |", "|:---|" + "---:|" * (len(head) - 1)]
    for g in groups:
        images, points = results.count(subset, g)
        vals = [results.value(subset, g, m) for m in metrics]
        cells = ["-" if not np.isfinite(v) else f"{v:.3f}" for v in vals]
        lines.append(f"| {g} | " + " | ".join([*cells, str(images), str(points)]) + " |")
    return "\n".join(lines) + "\n"


def render_markdown(results: Results) -> str:
    """metrics.md: the seven-metric headline row, the model's own depth scale, the conditions table and the class
    table (classes as rows) of one result."""
    info = results.info
    present = [s for s in SUBSETS if any(k[0] == s for k in results.metrics)]
    st = info.get("structure") or {}
    source = (f"{info['pred_kind']} predictions read from {info['predictions']}" if info.get("predictions")
              else f"prediction upsampled from {info.get('size_wh', '?')}")
    lines = [f"# Depth metrics: {results.name}", "",
             f"{info.get('images', '?')} images of split {info.get('split', '?')}; ground truth at the native "
             f"camera resolution, {source}; median scaling {'on' if info.get('median_scaling') else 'off'}."]
    if info.get("scale_median") is not None:
        lines.append(f"Scale: median(LiDAR) / median(prediction) per image, median over images "
                     f"{info['scale_median']:.2f} before any scaling (1 = metric; above 1 the depth is too near).")
    if st.get("images"):
        lines.append(f"Structure: top third of the image farther than its bottom quarter on "
                     f"{100 * st['top_farther_share']:.0f} % of {st['images']} images (median top / bottom depth "
                     f"{st['top_over_road_median']:.2f}; a check of the map's layout, not of its scale).")
    return "\n".join(lines) + "\n\n" + (
        f"## All points\n\n{headline_table([results])}\n"
        f"## Conditions (All points)\n\n{condition_table([results], present)}\n"
        f"## Class-wise depth metrics (subset all)\n\n{class_rows(results)}")


#: The fingerprint of the files r4dyn eval writes.
TOOL = "r4dyn eval"


def output_paths(out_dir: str | Path) -> dict[str, Path]:
    """The files r4dyn eval writes into ``out_dir``; call :func:`check_outputs` before a long evaluation."""
    out = Path(out_dir)
    return {"json": out / "metrics.json", "md": out / "metrics.md", "png": out / "classes.png"}


def check_outputs(out_dir: str | Path) -> None:
    """UserError (one line) when ``out_dir`` holds a file of an output's name that r4dyn eval did not write."""
    check_own_files(output_paths(out_dir).values(), "--out", TOOL)


def write_outputs(out_dir: str | Path, results: Results) -> dict[str, Path]:
    """Write metrics.json, metrics.md and classes.png into ``out_dir``; returns their paths."""

    out = Path(out_dir)
    paths = output_paths(out)
    check_outputs(out)  # a user's file of these names is not written over
    out.mkdir(parents=True, exist_ok=True)
    write_results(paths["json"], results, TOOL)
    atomic_write_text(paths["md"], with_md_fingerprint(render_markdown(results), TOOL))
    per_group = {results.name: {g: m for (s, g), m in results.metrics.items() if s == "all" and g != ALL}}
    images = results.count("all", ALL)[0]
    points = {g: results.count("all", g)[1] for g in GROUPS}
    atomic_write_bytes(paths["png"], with_png_fingerprint(class_bar_chart(
        per_group, "abs_rel", list(GROUPS), points=points,
        title=f"{results.name}: AbsRel per class group (all {images} images; n = GT points)"), TOOL))
    return paths
