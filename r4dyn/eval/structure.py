"""Does a depth map have the structure of a road scene? Far above, near below.

A driving image shows far structure and sky in its upper third and the near road in its bottom quarter, so a
depth map that has learned anything about the scene is deeper at the top than at the bottom. A model that has
not (constant depth) or has inverted it (radar fixing box pixels before the photometric loss shaped the scene)
fails this test. Bands are rows of the predicted map at network resolution (:func:`band_rows`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["StructureTally", "band_medians", "band_rows"]


def band_rows(height: int) -> dict[str, slice]:
    """Row slices of an image ``height`` rows tall: ``top`` third, ``middle``, ``road`` = bottom quarter."""
    top = height // 3
    road = height - height // 4
    return {"top": slice(0, top), "middle": slice(top, road), "road": slice(road, height)}


def band_medians(depth_m: np.ndarray) -> tuple[float, float]:
    """(median depth of the top third, median depth of the bottom quarter) of an (H, W) depth map, metres."""
    d = np.asarray(depth_m, dtype=np.float64)
    rows = band_rows(d.shape[0])
    return float(np.median(d[rows["top"]])), float(np.median(d[rows["road"]]))


class StructureTally:
    """Counts, over images, how often the top third is farther than the bottom quarter."""

    def __init__(self) -> None:
        self.top_over_road: list[float] = []

    def add(self, depth_m: np.ndarray) -> None:
        top, road = band_medians(depth_m)
        self.top_over_road.append(top / road if road > 0 else float("inf"))

    def result(self) -> dict[str, float | int]:
        """``images``, ``top_farther_share`` (share with top median > bottom median) and the median of
        ``top_over_road`` (ratio of the two medians); NaN without images."""
        r = np.asarray(self.top_over_road, dtype=np.float64)
        if r.size == 0:
            return {"images": 0, "top_farther_share": float("nan"), "top_over_road_median": float("nan")}
        return {"images": int(r.size), "top_farther_share": float(np.mean(r > 1.0)),
                "top_over_road_median": float(np.median(r))}
