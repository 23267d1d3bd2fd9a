"""Radar sensor description: beams, accuracies, quantisation (all SI units inside).

Defaults are the Continental ARS 408-21 figures of SPEC.md section 2 (vendor figures marked
approximate there, hence every number is a field that can be changed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class BeamSpec:
    """One antenna beam of a 2-D automotive radar.

    `azimuth_limits` gives the range limit over azimuth: (|azimuth| rad, max_range_m) knots sorted
    by angle, linearly interpolated between knots, no coverage past the last knot.
    """

    name: str
    azimuth_limits: tuple[tuple[float, float], ...]
    range_resolution_m: float
    range_accuracy_m: float
    # (|azimuth| rad, azimuth std rad) pairs, linearly interpolated, held constant past the ends.
    azimuth_accuracy: tuple[tuple[float, float], ...]
    # Width of one azimuth resolution cell, (|azimuth| rad, width rad) pairs, interpolated.
    azimuth_resolution: tuple[tuple[float, float], ...]

    @property
    def half_azimuth_rad(self) -> float:
        return max(a for a, _ in self.azimuth_limits)

    @property
    def max_range_m(self) -> float:
        return max(r for _, r in self.azimuth_limits)


@dataclass(frozen=True)
class QuantisationSpec:
    """CAN message quantisation of the ARS 408 cluster list."""

    position_m: float = 0.2
    velocity_mps: float = 0.25
    rcs_dbsm: float = 0.5
    rcs_min_dbsm: float = -64.0
    rcs_max_dbsm: float = 63.5


@dataclass(frozen=True)
class RadarSpec:
    """A complete radar: beams, limits and measurement model."""

    name: str
    near: BeamSpec
    far: BeamSpec
    min_range_m: float = 0.2
    # Half-width of the elevation acceptance, about the radar's x-y plane.
    elevation_half_fov_rad: float = math.radians(7.0)
    max_detections: int = 125
    velocity_accuracy_mps: float = 0.1
    cycle_s: float = 0.072
    quantisation: QuantisationSpec = field(default_factory=QuantisationSpec)

    @property
    def beams(self) -> tuple[BeamSpec, BeamSpec]:
        return (self.near, self.far)

    @property
    def half_azimuth_rad(self) -> float:
        """Half the azimuth field of view (rad) of the widest beam."""
        return max(b.half_azimuth_rad for b in self.beams)

    @property
    def max_range_m(self) -> float:
        """The farthest range (m) either beam reaches."""
        return max(b.max_range_m for b in self.beams)


def _deg_pairs(pairs: tuple[tuple[float, float], ...], scale_second: bool) -> tuple[tuple[float, float], ...]:
    return tuple(
        (math.radians(a), math.radians(b) if scale_second else b) for a, b in pairs
    )


def ars408() -> RadarSpec:
    """The Continental ARS 408-21 as mounted on nuScenes (RADAR_FRONT)."""
    far = BeamSpec(
        name="far",
        azimuth_limits=_deg_pairs(((0.0, 250.0), (9.0, 250.0)), scale_second=False),
        range_resolution_m=1.79,
        range_accuracy_m=0.40,
        azimuth_accuracy=_deg_pairs(((0.0, 0.1), (9.0, 0.1)), scale_second=True),
        azimuth_resolution=_deg_pairs(((0.0, 1.6), (9.0, 1.6)), scale_second=True),
    )
    near = BeamSpec(
        name="near",
        # Datasheet: 0.2-100 m at boresight and 70 m at +-45 deg, 20 m at +-60 deg (the real
        # RADAR_FRONT sweeps of scene-0523 do reach ~90 m at 10-30 deg).
        azimuth_limits=_deg_pairs(((0.0, 100.0), (45.0, 70.0), (60.0, 20.0)), scale_second=False),
        range_resolution_m=0.39,
        range_accuracy_m=0.10,
        azimuth_accuracy=_deg_pairs(((0.0, 0.3), (45.0, 1.0), (60.0, 5.0)), scale_second=True),
        azimuth_resolution=_deg_pairs(((0.0, 3.2), (45.0, 4.5), (60.0, 12.3)), scale_second=True),
    )
    return RadarSpec(name="ars408", near=near, far=far)


PRESETS = {"ars408": ars408}


def interp_table(table: tuple[tuple[float, float], ...], x):
    """Piecewise-linear lookup of a (x, y) table, clamped at both ends; x may be an array."""
    xs = np.array([a for a, _ in table], dtype=np.float64)
    ys = np.array([b for _, b in table], dtype=np.float64)
    return np.interp(np.abs(x), xs, ys)
