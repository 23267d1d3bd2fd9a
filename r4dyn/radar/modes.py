"""The weak radar supervision variants of the paper's table 2 (L2-L6), one registry read by the dataset (how far the
preparation goes, which keys it adds), the trainer (which target and weight ``L_r`` takes) and the config (which
names are valid).

Each row adds one step to the previous: ``raw`` (L2: every projected radar point supervises its own pixel), ``box``
(L3: only the points kept by the box filters, at their own pixel), ``bilateral`` (L4: + duplication and bilateral
expansion, the loss weighted by the association value w, no threshold), ``binary`` (L5: + binary map
W = [w > gamma]), ``gradient`` (L6 = R4Dyn-L: + the depth-gradient-preserving target). The maps of ``binary`` and
``gradient`` are the same; they differ in the target the trainer builds.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["MODES", "SUPERVISION_MODES", "SupervisionMode", "supervision_mode"]


@dataclass(frozen=True)
class SupervisionMode:
    """One row of table 2. ``stage``: where :func:`r4dyn.radar.prepare_supervision` stops (``raw`` projection,
    ``box`` filters, ``expanded`` duplication + association); ``gamma``: whether the binary threshold applies
    (False: the mask is w > 0); ``weighted``: ``L_r`` weighted by w (the sample carries ``radar_weight``, see
    :func:`r4dyn.losses.terms.required_keys`);
    ``gradient_target``: the target is the depth-gradient-preserving pseudo ground truth, else the radar depth."""

    name: str
    row: str
    stage: str
    gamma: bool
    weighted: bool
    gradient_target: bool


MODES: dict[str, SupervisionMode] = {m.name: m for m in (
    SupervisionMode("raw", "L2", "raw", gamma=False, weighted=False, gradient_target=False),
    SupervisionMode("box", "L3", "box", gamma=False, weighted=False, gradient_target=False),
    SupervisionMode("bilateral", "L4", "expanded", gamma=False, weighted=True, gradient_target=False),
    SupervisionMode("binary", "L5", "expanded", gamma=True, weighted=False, gradient_target=False),
    SupervisionMode("gradient", "L6", "expanded", gamma=True, weighted=False, gradient_target=True),
)}
SUPERVISION_MODES: tuple[str, ...] = tuple(MODES)


def supervision_mode(name: str) -> SupervisionMode:
    """The registry entry of ``name``; ValueError naming the valid ones."""
    if name not in MODES:
        raise ValueError(f"unknown supervision mode {name!r} (choose from {', '.join(SUPERVISION_MODES)})")
    return MODES[name]
