"""Stage 6, density subsampling to a target count of points inside the reference camera view.

The paper's 0.03 % is radar points projecting into the image per pixel of the 576x320 network
input (about 55 points). Points outside the view are kept in a fixed proportion of those inside.
"""

from __future__ import annotations

import math

import numpy as np

from simradar.sweep import RadarPoints


def weighted_sample_without_replacement(weights: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of k items drawn without replacement with probability proportional to weights
    (Efraimidis-Spirakis keys u^(1/w), computed in log space); sorted ascending."""
    n = len(weights)
    if k >= n:
        return np.arange(n)
    if k <= 0:
        return np.zeros(0, dtype=np.int64)
    w = np.maximum(np.asarray(weights, float), 1e-12)
    keys = np.log(rng.random(n)) / w
    return np.sort(np.argpartition(-keys, k - 1)[:k])


def real_detection_targets(target_in_view: float, out_of_view_ratio: float, ghost_fraction: float,
                           see_through_fraction: float, clutter_in_view: float,
                           clutter_out_of_view: float) -> tuple[float, float]:
    """How many real detections to keep inside / outside the view so that after adding
    see-through returns (a share s of the final in-view points), ghosts (g per detection) and
    clutter, the totals meet the target: R_in = (T_in - C_in)(1 - s)/(1 + g)."""
    g, s = ghost_fraction, see_through_fraction
    t_out = target_in_view * out_of_view_ratio
    r_in = max(target_in_view - clutter_in_view, 0.0) * (1.0 - s) / (1.0 + g)
    r_out = max(t_out - clutter_out_of_view, 0.0) / (1.0 + g)
    return r_in, r_out


def subsample_to_targets(points: RadarPoints, in_view: np.ndarray, n_in: float, n_out: float,
                         rng: np.random.Generator, detected: np.ndarray | None = None,
                         p_detect: np.ndarray | None = None, range_weight_exponent: float = 0.0) -> RadarPoints:
    """Keep about n_in points inside the view and n_out outside, stronger returns preferred
    (weights = amplitude 10^(rcs/20)). Fractional targets round stochastically so that the mean
    over sweeps is exact; with too few candidates all are kept.

    With `detected` given, detected candidates come first; undetected ones only fill a target the
    detected cells cannot meet, weighted by their detection probability `p_detect`."""
    weights = 10.0 ** (points.rcs_dbsm / 20.0)
    if range_weight_exponent:
        weights = weights * (np.maximum(points.range_m, 1.0) / 10.0) ** range_weight_exponent
    if detected is not None:
        p = np.ones(len(points)) if p_detect is None else p_detect
        # Exponential keys: a 1e12 weight ratio puts every detected cell ahead of the others.
        weights = np.where(detected, weights * 1e12, weights * np.maximum(p, 1e-9))
    keep = np.zeros(len(points), dtype=bool)
    for mask, target in ((in_view, n_in), (~in_view, n_out)):
        idx = np.flatnonzero(mask)
        if not math.isfinite(target):
            keep[idx] = True if detected is None else detected[idx]
            continue
        k = int(math.floor(target) + (rng.random() < target - math.floor(target)))
        keep[idx[weighted_sample_without_replacement(weights[idx], k, rng)]] = True
    return points.take(keep)
