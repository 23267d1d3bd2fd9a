"""Stage 5, elevation collapse: a 2-D radar reports z = 0 in its own frame."""

from __future__ import annotations

from simradar.sweep import RadarPoints


def collapse_elevation(points: RadarPoints, keep: bool = False) -> RadarPoints:
    """z := 0 (radar frame); `elevation_m` keeps the true height. keep=True models a 4-D radar."""
    if keep:
        return points
    xyz = points.xyz_m.copy()
    xyz[:, 2] = 0.0
    return points.with_(xyz_m=xyz)
