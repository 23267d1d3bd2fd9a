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
from simradar.geometry import matmul_portable, transform_from_quaternion

# nuScenes RADAR_FRONT and LIDAR_TOP calibration (calibrated_sensor.json, ego frame = rear axle on the ground), used
# when a dataset carries no radar calibration of its own (facts of the nuScenes rig, so they live with its tables).
NUSCENES_T_EGO_FROM_RADAR_FRONT = transform_from_quaternion(
    [0.9999974259839071, 0.0, 0.0, -0.0022689260808398757], [3.412, 0.0, 0.5]
)
NUSCENES_T_EGO_FROM_LIDAR_TOP = transform_from_quaternion(
    [0.706749235646644, -0.015300993788500868, 0.01739745181256607, -0.7070846669051719],
    [0.985793, 0.0, 1.84019],
)

__all__ = ["LIDARSEG_INDEX", "LIDARSEG_NAMES", "T_ego_from_sensor", "T_from_pose_record", "T_global_from_ego",
           "T_global_from_sensor", "missing_version_message", "open_nuscenes", "read_lidar_top", "table_versions"]


# The official nuScenes-lidarseg class indices (category.json `index`).
LIDARSEG_INDEX: dict[str, int] = {
    "noise": 0,
    "animal": 1,
    "human.pedestrian.adult": 2,
    "human.pedestrian.child": 3,
    "human.pedestrian.construction_worker": 4,
    "human.pedestrian.personal_mobility": 5,
    "human.pedestrian.police_officer": 6,
    "human.pedestrian.stroller": 7,
    "human.pedestrian.wheelchair": 8,
    "movable_object.barrier": 9,
    "movable_object.debris": 10,
    "movable_object.pushable_pullable": 11,
    "movable_object.trafficcone": 12,
    "static_object.bicycle_rack": 13,
    "vehicle.bicycle": 14,
    "vehicle.bus.bendy": 15,
    "vehicle.bus.rigid": 16,
    "vehicle.car": 17,
    "vehicle.construction": 18,
    "vehicle.emergency.ambulance": 19,
    "vehicle.emergency.police": 20,
    "vehicle.motorcycle": 21,
    "vehicle.trailer": 22,
    "vehicle.truck": 23,
    "flat.driveable_surface": 24,
    "flat.other": 25,
    "flat.sidewalk": 26,
    "flat.terrain": 27,
    "static.manmade": 28,
    "static.other": 29,
    "static.vegetation": 30,
    "vehicle.ego": 31,
}
LIDARSEG_NAMES: tuple[str, ...] = tuple(sorted(LIDARSEG_INDEX, key=LIDARSEG_INDEX.__getitem__))


def table_versions(root: Path) -> list[str]:
    """The nuScenes versions under a dataroot: its sub-folders holding a ``sample_data.json`` table, sorted."""
    return sorted(p.name for p in Path(root).iterdir() if p.is_dir() and (p / "sample_data.json").is_file())


def missing_version_message(root: Path, version: str) -> str:
    """The one line for a ``--version`` whose table folder is not under ``root``, naming the versions that are."""
    return f"no table folder '{version}' (found: {', '.join(table_versions(root)) or 'none'}; wrong --version?)"


def open_nuscenes(dataroot: str | Path, version: str):
    """``NuScenes(version, dataroot)`` with one-line :class:`UserError` for a missing root, a missing table folder
    (naming the versions that are there) or tables the devkit cannot load."""
    root = Path(dataroot)
    if not root.is_dir():
        raise UserError("nuScenes dataroot not found", root)
    if not (root / version).is_dir():
        raise UserError(missing_version_message(root, version), root)
    from nuscenes.nuscenes import NuScenes

    try:
        nusc = NuScenes(version=version, dataroot=str(root), verbose=False)
    except (AssertionError, FileNotFoundError, KeyError, ValueError, TypeError, AttributeError, IndexError) as e:
        bad = _bad_table(root / version)
        if bad is not None:
            raise UserError(bad[1], bad[0]) from None
        check_tables(_raw_tables(root / version), root / version)  # the table and record, where it can say
        raise UserError(f"devkit could not load the tables: {str(e).splitlines()[0] if str(e) else type(e).__name__}",
                        root / version) from None
    check_tables({table: getattr(nusc, table) for table in _CHECKED if hasattr(nusc, table)}, root / version)
    return nusc


#: The links between tables the toolkit follows: (table, field, table the token points into).
_LINKS = (("sample_data", "ego_pose_token", "ego_pose"), ("sample_data", "calibrated_sensor_token",
          "calibrated_sensor"), ("sample_data", "sample_token", "sample"), ("sample", "scene_token", "scene"),
          ("sample_annotation", "instance_token", "instance"), ("sample_annotation", "sample_token", "sample"),
          ("calibrated_sensor", "sensor_token", "sensor"))


_CHECKED = ("sample_data", "ego_pose", "calibrated_sensor", "sample", "sample_annotation", "instance", "scene",
            "sensor")


def check_tables(tables: dict[str, list[dict]], folder: Path) -> None:
    """UserError (one line naming the table file and the record) for tables that would give wrong answers or
    tracebacks later: a token twice in a table (the devkit's index keeps one: a sweep is lost), a link to a token
    that is not there, a pose with NaN / inf or a zero quaternion, a sample_data record without a ``filename`` or
    with a timestamp that is not an integer. ``tables``: the records by table name (a loaded devkit's, or the raw
    JSON files when the devkit failed on them)."""
    index: dict[str, set[str]] = {}
    for table in _CHECKED:
        seen: set[str] = set()
        for r in tables.get(table, []):
            if r.get("token") in seen:
                raise UserError(f"token {r['token']} appears twice (the devkit keeps one record)",
                                folder / f"{table}.json")
            seen.add(r.get("token"))
        index[table] = seen
    for table, field, target in _LINKS:
        if target not in tables:
            continue
        for r in tables.get(table, []):
            if r.get(field) not in index[target]:
                raise UserError(f"record {r.get('token')}: {field} {r.get(field)} is not in {target}.json",
                                folder / f"{table}.json")
    for table in ("ego_pose", "calibrated_sensor"):
        for r in tables.get(table, []):
            try:
                values = np.asarray([*r.get("translation", []), *r.get("rotation", [])], dtype=np.float64)
            except (TypeError, ValueError):
                values = np.zeros(0)
            if values.shape != (7,) or not np.isfinite(values).all():
                raise UserError(f"record {r.get('token')}: translation and rotation must be 3 + 4 finite numbers",
                                folder / f"{table}.json")
            if np.linalg.norm(values[3:]) < 1e-6:
                raise UserError(f"record {r.get('token')}: the rotation quaternion is zero", folder / f"{table}.json")
    for r in tables.get("sample_data", []):
        if not isinstance(r.get("filename"), str) or not r["filename"]:
            raise UserError(f"record {r.get('token')}: no filename", folder / "sample_data.json")
        if isinstance(r.get("timestamp"), bool) or not isinstance(r.get("timestamp"), int):
            raise UserError(f"record {r.get('token')}: timestamp {r.get('timestamp')!r} is not an integer "
                            f"(microseconds)", folder / "sample_data.json")


def _raw_tables(folder: Path) -> dict[str, list[dict]]:
    """The checked tables as plain JSON records (those that parse as lists of records)."""
    import json

    out = {}
    for table in _CHECKED:
        try:
            data = json.loads((folder / f"{table}.json").read_text())
        except (OSError, UnicodeDecodeError, ValueError):
            continue
        if isinstance(data, list) and all(isinstance(r, dict) for r in data):
            out[table] = data
    return out


def _bad_table(folder: Path) -> tuple[Path, str] | None:
    """(file, problem) of the first table JSON that does not parse or is not a list of records, else None."""
    import json

    for path in sorted(folder.glob("*.json")):
        try:
            data = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            return path, f"not a readable JSON table ({str(e).splitlines()[0]})"
        if path.name != "splits.json" and not (isinstance(data, list) and all(isinstance(r, dict) for r in data)):
            return path, f"a nuScenes table must be a JSON list of records, got {type(data).__name__}"
    return None


def read_lidar_top(path: str | Path) -> np.ndarray:
    """The points of a LIDAR_TOP ``.pcd.bin`` as an (N, 5) float32 array (x, y, z in metres in the sensor frame,
    intensity, ring index), the layout the devkit's ``LidarPointCloud.from_file`` reads. A missing file, a size that
    is not a whole number of 20-byte points, or a NaN/inf coordinate is a :class:`UserError` naming the file (the
    devkit would raise 'cannot reshape array' or pass the NaN on)."""
    path = Path(path)
    if not path.is_file():
        raise UserError("LIDAR_TOP file listed in sample_data is missing", path)
    size = path.stat().st_size
    if size == 0 or size % 20:
        raise UserError("LIDAR_TOP .pcd.bin size is not a multiple of 20 bytes (5 float32)", path)
    points = np.fromfile(path, dtype=np.float32).reshape(-1, 5)
    if not np.isfinite(points[:, :3]).all():
        raise UserError("LIDAR_TOP sweep contains NaN/inf points", path)
    return points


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
    return matmul_portable(T_global_from_ego(nusc, rec), T_ego_from_sensor(nusc, rec))
