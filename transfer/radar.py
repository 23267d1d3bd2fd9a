"""Pseudo-radar for the transfer study: :func:`simradar.convert.convert_kitti`, one cached folder per setting.

A `RadarSetting` (density in % of the 576x320 reference view, ghost fraction, see-through fraction, seed) names
its folder ``OUT/radar/<setting.name>/``, which mirrors the KITTI tree as ``simradar kitti ROOT --out DIR``
writes it (``DIR/DATE/DRIVE/radar_sim/...``; read back through ``KittiDepth(radar_root=DIR)``). Only the drives
being evaluated are simulated, whole (the radar input needs sweeps t-3..t0). Simradar skips frames already
written, so a rerun with the same setting reuses the folder. The radar field of view and mount are simradar's
KITTI defaults (front bumper, the nuScenes RADAR_FRONT field of view).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import asdict, dataclass, replace
from pathlib import Path

__all__ = ["KNOBS", "RadarSetting", "default_setting", "ensure_pseudo_radar", "setting_from_meta", "sim_config"]

KNOBS: dict[str, str] = {"density": "density_percent", "ghosts": "ghosts", "see-through": "see_through"}




@dataclass(frozen=True)
class RadarSetting:
    """Simulator knobs: density_percent (% of reference-view pixels), ghosts and see_through fractions in [0, 1)."""

    density_percent: float
    ghosts: float
    see_through: float
    seed: int = 0

    @property
    def name(self) -> str:
        """Folder name, e.g. 'density0.03_ghosts0.25_seethrough0.1_seed0'."""
        return (f"density{self.density_percent:g}_ghosts{self.ghosts:g}_seethrough{self.see_through:g}"
                f"_seed{self.seed}")

    def with_knob(self, knob: str, value: float) -> RadarSetting:
        """A copy with one `KNOBS` entry ('density', 'ghosts', 'see-through') changed."""
        return replace(self, **{KNOBS[knob]: float(value)})

    def as_dict(self) -> dict:
        return asdict(self)


def default_setting(density_percent: float | None = None, ghosts: float | None = None,
                    see_through: float | None = None, seed: int = 0) -> RadarSetting:
    """The setting with simradar's defaults (`simradar.config.SimConfig`) for every knob left None."""
    from simradar.config import SimConfig

    cfg = SimConfig()
    return RadarSetting(
        density_percent=float(cfg.density.density_percent if density_percent is None else density_percent),
        ghosts=float(cfg.artefacts.ghost_fraction if ghosts is None else ghosts),
        see_through=float(cfg.artefacts.see_through_fraction if see_through is None else see_through),
        seed=int(seed),
    )


def setting_from_meta(meta_path: Path) -> RadarSetting | None:
    """The setting a `simradar kitti` meta.json records (None when the file is missing or unreadable)."""
    try:
        meta = json.loads(Path(meta_path).read_text())
        cfg = meta["config"]
        return RadarSetting(density_percent=cfg["density"]["density_percent"],
                            ghosts=float(cfg["artefacts"]["ghost_fraction"]),
                            see_through=float(cfg["artefacts"]["see_through_fraction"]), seed=int(meta["seed"]))
    except (OSError, ValueError, KeyError, TypeError):
        return None


def sim_config(setting: RadarSetting):
    """The :class:`simradar.config.SimConfig` of a setting (simradar's defaults for everything else)."""
    from simradar.config import SimConfig, with_changes

    return with_changes(SimConfig(), seed=setting.seed,
                        density={"density_percent": setting.density_percent, "points_in_view": None},
                        artefacts={"ghost_fraction": setting.ghosts, "see_through_fraction": setting.see_through})


def ensure_pseudo_radar(kitti_root: str | Path, radar_base: str | Path, setting: RadarSetting,
                        drives: Iterable, workers: int = 1) -> Path:
    """``radar_base/<setting.name>`` holding the pseudo-radar of every drive (`RawDrive`) given; returns it.

    Calls :func:`simradar.convert.convert_kitti` once per drive; frames already there are skipped. Its
    :class:`simradar.errors.UserError` (one line) passes through.
    """
    from simradar.convert import convert_kitti

    out_dir = Path(radar_base) / setting.name
    cfg = sim_config(setting)
    done: set[tuple[str, str]] = set()
    for d in drives:
        if (d.date, d.drive) in done:
            continue
        done.add((d.date, d.drive))
        convert_kitti(kitti_root, cfg, out=out_dir, date=d.date, drive=d.drive, workers=workers, progress=False)
    return out_dir
