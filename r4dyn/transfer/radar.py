"""Pseudo-radar for the transfer study: :func:`simradar.convert.convert_kitti`, one cached folder per setting.

A setting is a :class:`simradar.config.SimConfig`; its swept knobs (:data:`KNOBS`: density in % of the 576x320
reference view, ghost fraction, see-through fraction) and seed name its folder ``OUT/radar/<setting_name>/``,
which mirrors the KITTI tree as ``simradar kitti ROOT --out DIR`` writes it (``DIR/DATE/DRIVE/radar_sim/...``;
read back through ``KittiDepth(radar_root=DIR)``). Only the drives being evaluated are simulated, whole (the radar
input needs sweeps t-3..t0). Simradar skips frames already written, so a rerun with the same setting reuses the
folder. The radar field of view and mount are simradar's KITTI defaults (front bumper, the nuScenes RADAR_FRONT
field of view).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path

from simradar.config import SimConfig
from simradar.convert import convert_kitti
from simradar.errors import UserError

__all__ = ["KNOBS", "config_from_meta", "default_config", "ensure_pseudo_radar", "knob_value", "setting_name",
           "with_knob"]

#: The swept knobs and the :class:`simradar.config.SimConfig` fields they set (section.field): the transfer study
#: has no radar config of its own, a setting *is* a SimConfig, checked by simradar's own rules.
KNOBS: dict[str, str] = {"density": "density.density_percent", "ghosts": "artefacts.ghost_fraction",
                         "see-through": "artefacts.see_through_fraction"}


def knob_value(cfg: SimConfig, knob: str) -> float:
    """The value of one :data:`KNOBS` entry in ``cfg``."""
    section, name = KNOBS[knob].split(".")
    return float(getattr(getattr(cfg, section), name))


def with_knob(cfg: SimConfig, knob: str, value: float, source: object | None = None) -> SimConfig:
    """``cfg`` with one :data:`KNOBS` entry set, through :meth:`SimConfig.from_dict` (simradar's type and range
    checks: a :class:`~simradar.errors.UserError` naming the field, e.g. density.density_percent <= 1 %). Setting
    the density clears ``points_in_view`` (a count would override it)."""
    d = cfg.to_dict()
    section, name = KNOBS[knob].split(".")
    d[section][name] = value
    if knob == "density":
        d["density"]["points_in_view"] = None
    return SimConfig.from_dict(d, source)


def setting_name(cfg: SimConfig) -> str:
    """The folder name of a setting, e.g. 'density0.03_ghosts0.25_seethrough0.1_seed0'."""
    return (f"density{knob_value(cfg, 'density'):g}_ghosts{knob_value(cfg, 'ghosts'):g}"
            f"_seethrough{knob_value(cfg, 'see-through'):g}_seed{cfg.seed}")


def default_config(density_percent: float | None = None, ghosts: float | None = None,
                   see_through: float | None = None, seed: int = 0) -> SimConfig:
    """simradar's default :class:`SimConfig` (density by percent, points_in_view None) with the density, ghost and
    see-through fractions and seed given (None keeps the default)."""
    cfg = SimConfig.from_dict({"seed": seed})
    for knob, value in (("density", density_percent), ("ghosts", ghosts), ("see-through", see_through)):
        if value is not None:
            cfg = with_knob(cfg, knob, value)
    return cfg


def config_from_meta(meta_path: Path) -> SimConfig | None:
    """The SimConfig a `simradar kitti` meta.json records (None when the file is missing or unreadable)."""
    try:
        return SimConfig.from_dict(json.loads(Path(meta_path).read_text())["config"], meta_path)
    except (OSError, ValueError, KeyError, TypeError, UserError):
        return None


def ensure_pseudo_radar(kitti_root: str | Path, radar_base: str | Path, cfg: SimConfig,
                        drives: Iterable, workers: int = 1) -> Path:
    """``radar_base/<setting_name(cfg)>`` holding the pseudo-radar of every drive (`RawDrive`) given; returns it.

    Calls :func:`simradar.convert.convert_kitti` once per drive; frames already there are skipped. Its
    :class:`simradar.errors.UserError` (one line) passes through.
    """

    out_dir = Path(radar_base) / setting_name(cfg)
    done: set[tuple[str, str]] = set()
    for d in drives:
        if (d.date, d.drive) in done:
            continue
        done.add((d.date, d.drive))
        convert_kitti(kitti_root, cfg, out=out_dir, date=d.date, drive=d.drive, workers=workers, progress=False)
    return out_dir
