"""nuScenes table access and poses, the one place both packages read them from (through the devkit).

Frames: a ``sample_data`` record's sensor frame, its ego frame at the record's timestamp (``ego_pose``) and the
nuScenes global frame. ``T_ego_from_sensor`` comes from ``calibrated_sensor``, ``T_global_from_ego`` from
``ego_pose``; quaternions are nuScenes' (w, x, y, z) and become matrices in one function,
:func:`simradar.geometry.transform_from_quaternion`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from simradar.errors import UserError
from simradar.geometry import transform_from_quaternion

__all__ = ["T_ego_from_sensor", "T_from_pose_record", "T_global_from_ego", "T_global_from_sensor", "open_nuscenes"]


def open_nuscenes(dataroot: str | Path, version: str):
    """``NuScenes(version, dataroot)`` with one-line :class:`UserError` for a missing root, a missing table folder
    (naming the versions that are there) or tables the devkit cannot load."""
    root = Path(dataroot)
    if not root.is_dir():
        raise UserError("nuScenes dataroot not found", root)
    if not (root / version).is_dir():
        found = sorted(p.name for p in root.iterdir() if p.is_dir() and (p / "sample_data.json").is_file())
        raise UserError(f"no table folder '{version}' (found: {', '.join(found) or 'none'}; wrong --version?)", root)
    from nuscenes.nuscenes import NuScenes

    try:
        return NuScenes(version=version, dataroot=str(root), verbose=False)
    except (AssertionError, FileNotFoundError, KeyError, ValueError, TypeError, AttributeError) as e:
        raise UserError(f"devkit could not load the tables: {str(e).splitlines()[0] if str(e) else type(e).__name__}",
                        root / version) from None


def T_from_pose_record(rec: dict[str, Any]) -> np.ndarray:
    """4x4 float64 ``[R | t]`` of an ``ego_pose`` or ``calibrated_sensor`` record (metres)."""
    return transform_from_quaternion(rec["rotation"], rec["translation"])


def _sample_data(nusc, sd: str | dict) -> dict:
    return nusc.get("sample_data", sd) if isinstance(sd, str) else sd


def T_ego_from_sensor(nusc, sd: str | dict) -> np.ndarray:
    """Sensor frame -> ego frame of a ``sample_data`` record (token or record)."""
    rec = _sample_data(nusc, sd)
    return T_from_pose_record(nusc.get("calibrated_sensor", rec["calibrated_sensor_token"]))


def T_global_from_ego(nusc, sd: str | dict) -> np.ndarray:
    """Ego frame at the record's timestamp -> global frame."""
    rec = _sample_data(nusc, sd)
    return T_from_pose_record(nusc.get("ego_pose", rec["ego_pose_token"]))


def T_global_from_sensor(nusc, sd: str | dict) -> np.ndarray:
    """Sensor frame -> global frame of a ``sample_data`` record: ``T_global_from_ego @ T_ego_from_sensor``."""
    rec = _sample_data(nusc, sd)
    return T_global_from_ego(nusc, rec) @ T_ego_from_sensor(nusc, rec)
