"""Depth metrics of the Monodepth2 protocol used by R4Dyn (SPEC section 5).

Per image, on the GT points with ``min_depth < gt < max_depth`` (GT: one raw LiDAR scan projected):

1. optional median scaling of the prediction by ``median(gt) / median(pred)`` (only the M* methods),
   medians over the image's valid points;
2. clipping of the prediction to ``[min_depth, max_depth]``;
3. ``thresh = max(gt/pred, pred/gt)``; d1, d2, d3 = mean(thresh < 1.25, 1.25**2, 1.25**3);
   abs_rel = mean(|gt - pred| / gt); sq_rel = mean((gt - pred)**2 / gt); rmse = sqrt(mean((gt - pred)**2));
   rmse_log = sqrt(mean((log gt - log pred)**2)).

Datasets report the mean over images of these per-image values (`MetricAccumulator`).
"""

from __future__ import annotations

from collections.abc import Hashable, Iterable, Mapping

import numpy as np
from numpy.typing import ArrayLike

METRICS: tuple[str, ...] = ("abs_rel", "sq_rel", "rmse", "rmse_log", "d1", "d2", "d3")
LOWER_IS_BETTER: frozenset[str] = frozenset({"abs_rel", "sq_rel", "rmse", "rmse_log"})
MIN_DEPTH = 1e-3
MAX_DEPTH = 80.0
ALL = "All"

__all__ = [
    "ALL",
    "LOWER_IS_BETTER",
    "MAX_DEPTH",
    "METRICS",
    "MIN_DEPTH",
    "MetricAccumulator",
    "depth_metrics",
    "eigen_crop_mask",
    "scale_and_clip",
]


def eigen_crop_mask(height: int, width: int) -> np.ndarray:
    """(H, W) bool: the KITTI Eigen (Garg) crop, rows [0.40810811 H, 0.99189189 H), cols [0.03594771 W, 0.96405229 W).

    Bounds are truncated to int as in Monodepth2. KITTI only; not applied on nuScenes.
    """
    r0, r1, c0, c1 = np.array(
        [0.40810811 * height, 0.99189189 * height, 0.03594771 * width, 0.96405229 * width]
    ).astype(np.int32)
    mask = np.zeros((height, width), dtype=bool)
    mask[r0:r1, c0:c1] = True
    return mask


def scale_and_clip(gt: ArrayLike, pred: ArrayLike, median_scaling: bool = False, min_depth: float = MIN_DEPTH,
                   max_depth: float = MAX_DEPTH) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Apply the GT range filter, optional median scaling and clipping to one image's points.

    Returns ``(valid, gt_v, pred_v, ratio)``: the (N,) bool mask of GT points in ``(min_depth, max_depth)``,
    the valid GT and the scaled, clipped prediction at those points, and the scale ratio (1.0 without
    median scaling). The ratio is computed before clipping, over all valid points of the image.
    """
    gt = np.asarray(gt, dtype=np.float64).ravel()
    pred = np.asarray(pred, dtype=np.float64).ravel()
    if gt.shape != pred.shape:
        raise ValueError(f"gt shape {gt.shape} != pred shape {pred.shape}")
    valid = np.isfinite(gt) & (gt > min_depth) & (gt < max_depth)
    gt_v = gt[valid]
    pred_v = pred[valid]
    ratio = 1.0
    if median_scaling and gt_v.size:
        ratio = float(np.median(gt_v) / np.median(pred_v))
        pred_v = pred_v * ratio
    pred_v = np.clip(pred_v, min_depth, max_depth)
    return valid, gt_v, pred_v, ratio


def _sums(gt: np.ndarray, pred: np.ndarray) -> np.ndarray:
    """Per-point sums, in the order of ``_SUM_KEYS``, for already filtered/clipped points."""
    thresh = np.maximum(gt / pred, pred / gt)
    diff = gt - pred
    log_diff = np.log(gt) - np.log(pred)
    return np.array(
        [
            np.sum(np.abs(diff) / gt),
            np.sum(diff**2 / gt),
            np.sum(diff**2),
            np.sum(log_diff**2),
            np.sum(thresh < 1.25),
            np.sum(thresh < 1.25**2),
            np.sum(thresh < 1.25**3),
            gt.size,
        ],
        dtype=np.float64,
    )


def _from_sums(s: np.ndarray) -> dict[str, float]:
    n = s[7]
    return {
        "abs_rel": float(s[0] / n),
        "sq_rel": float(s[1] / n),
        "rmse": float(np.sqrt(s[2] / n)),
        "rmse_log": float(np.sqrt(s[3] / n)),
        "d1": float(s[4] / n),
        "d2": float(s[5] / n),
        "d3": float(s[6] / n),
    }


def depth_metrics(gt: ArrayLike, pred: ArrayLike, median_scaling: bool = False, min_depth: float = MIN_DEPTH,
                  max_depth: float = MAX_DEPTH) -> dict[str, float]:
    """The 7 `METRICS` of one image from its GT and predicted depths at the LiDAR points (N,).

    GT outside ``(min_depth, max_depth)`` is dropped; the prediction is median-scaled (optional), then
    clipped to ``[min_depth, max_depth]``. Raises ValueError when no point is valid.
    """
    _, gt_v, pred_v, _ = scale_and_clip(gt, pred, median_scaling, min_depth, max_depth)
    if gt_v.size == 0:
        raise ValueError("no valid ground-truth point")
    return _from_sums(_sums(gt_v, pred_v))


class MetricAccumulator:
    """Collects images and averages their metrics per key ``(subset, group)``.

    ``mode='image'`` (default, the paper's protocol): each key's value is the mean over the images
    that have at least one valid point of that group of the per-image metrics computed on those
    points. So a class-wise row such as ``('all', 'Cars')`` is the mean over images showing cars, and
    an image with 3 car points weighs as much as one with 3000.

    ``mode='points'`` (alternative): all points of a key are pooled over the dataset, as if one big
    image (rmse = sqrt of the pooled mean squared error); images then weigh by their point counts.

    The median-scaling ratio is always computed from the whole image (all valid points), never per group.
    Group ``ALL`` ('All', every valid point) is always added; other groups come from ``masks``.
    """

    def __init__(
        self,
        median_scaling: bool = False,
        min_depth: float = MIN_DEPTH,
        max_depth: float = MAX_DEPTH,
        mode: str = "image",
    ) -> None:
        if mode not in ("image", "points"):
            raise ValueError(f"mode must be 'image' or 'points', not {mode!r}")
        self.median_scaling = median_scaling
        self.min_depth = min_depth
        self.max_depth = max_depth
        self.mode = mode
        # key -> summed per-image metric vector (image mode) or summed per-point sums (points mode)
        self._sum: dict[tuple[Hashable, str], np.ndarray] = {}
        self._images: dict[tuple[Hashable, str], int] = {}
        self._points: dict[tuple[Hashable, str], int] = {}
        self.ratios: list[float] = []
        #: per image median(GT) / median(prediction) before any scaling (the model's own scale; 1 = metric)
        self.raw_ratios: list[float] = []

    def add(
        self,
        gt: ArrayLike,
        pred: ArrayLike,
        masks: Mapping[str, ArrayLike] | None = None,
        subsets: Iterable[Hashable] = ("all",),
    ) -> float:
        """Add one image: GT and predicted depth (N,) at its LiDAR points, optional group masks (N,) bool.

        ``subsets``: the subset keys the image counts in, e.g. ``('all', condition_of(description))``.
        Returns the median-scaling ratio used (1.0 without scaling). Images without any valid GT
        point are ignored (ratio NaN).
        """
        valid, gt_v, pred_v, ratio = scale_and_clip(gt, pred, self.median_scaling, self.min_depth, self.max_depth)
        if gt_v.size == 0:
            return float("nan")
        self.ratios.append(ratio)
        raw_pred = np.asarray(pred, dtype=np.float64).ravel()[valid]
        self.raw_ratios.append(float(np.median(gt_v) / np.median(raw_pred)))
        groups: dict[str, np.ndarray] = {ALL: np.ones(gt_v.size, dtype=bool)}
        for name, m in (masks or {}).items():
            m = np.asarray(m, dtype=bool).ravel()
            if m.shape != valid.shape:
                raise ValueError(f"mask {name!r} shape {m.shape} != points {valid.shape}")
            groups[name] = m[valid]
        subsets = tuple(subsets)
        for name, m in groups.items():
            count = int(m.sum())
            if count == 0:
                continue
            sums = _sums(gt_v[m], pred_v[m])
            vec = sums if self.mode == "points" else np.array([_from_sums(sums)[k] for k in METRICS])
            for subset in subsets:
                key = (subset, name)
                self._sum[key] = self._sum.get(key, 0.0) + vec
                self._images[key] = self._images.get(key, 0) + 1
                self._points[key] = self._points.get(key, 0) + count
        return ratio

    def keys(self) -> list[tuple[Hashable, str]]:
        """The ``(subset, group)`` keys with at least one image."""
        return list(self._sum)

    def count(self, subset: Hashable, group: str = ALL) -> tuple[int, int]:
        """``(images, points)`` behind a key (0, 0 when absent)."""
        key = (subset, group)
        return self._images.get(key, 0), self._points.get(key, 0)

    def metrics(self, subset: Hashable = "all", group: str = ALL) -> dict[str, float]:
        """The averaged metrics of one key; NaN for every metric when the key has no image."""
        key = (subset, group)
        if key not in self._sum:
            return {k: float("nan") for k in METRICS}
        if self.mode == "points":
            return _from_sums(self._sum[key])
        mean = self._sum[key] / self._images[key]
        return {k: float(v) for k, v in zip(METRICS, mean, strict=True)}

    def result(self, subset: Hashable = "all") -> dict[str, dict[str, float]]:
        """``{group: {metric: value}}`` for one subset (the shape `report.markdown_table` takes per method)."""
        return {g: self.metrics(s, g) for s, g in self._sum if s == subset}

    def results(self) -> dict[tuple[Hashable, str], dict[str, float]]:
        """``{(subset, group): {metric: value}}`` for every key."""
        return {key: self.metrics(*key) for key in self._sum}
