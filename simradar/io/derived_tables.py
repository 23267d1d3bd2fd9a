"""A derived nuScenes table set with the simulated radar as a sensor of its own, so the devkit finds it.

``simradar nuscenes`` writes one PCD per LIDAR_TOP sweep under ``samples|sweeps/RADAR_FRONT_SIM/``; these files are
outside the dataset's tables. :func:`write_sim_channel_tables` writes ``DATAROOT/<version>-simradar/`` (the name is
settable): every table of ``<version>`` copied unchanged, plus

- ``sensor``: one row ``{channel: RADAR_FRONT_SIM, modality: radar}``;
- ``calibrated_sensor``: for every RADAR_FRONT calibration of the dataset, a copy for the new sensor (the simulated
  sweeps are written in the RADAR_FRONT frame of the same sample; a sample without RADAR_FRONT falls back to the
  rig's default mount, :data:`simradar.io.nuscenes.NUSCENES_T_EGO_FROM_RADAR_FRONT`);
- ``sample_data``: one row per simulated sweep, with the LiDAR sweep's sample, ego pose, timestamp and key-frame
  flag (the sweep is simulated at the LiDAR time, from the LiDAR points), ``fileformat: pcd``, and ``prev`` /
  ``next`` chaining the channel's sweeps of each scene in time.

``NuScenes('<version>-simradar', DATAROOT)`` then loads, ``sample['data']['RADAR_FRONT_SIM']`` is the key frame's
sweep and ``RadarPointCloud.from_file_multisweep(..., 'RADAR_FRONT_SIM', ...)`` accumulates them. Tokens are
derived from the LiDAR tokens (md5), rows keep the original order with the new ones appended, and every file is
written atomically, so a rerun writes the same bytes. The original table folder is never touched. Where the
dataset has lidarseg / panoptic labels, ``DATAROOT/lidarseg/<derived>`` is a relative link to ``<version>`` (the
devkit counts the label files of the loaded version's folder).
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import numpy as np

from simradar.errors import UserError
from simradar.io.atomic import atomic_write_text
from simradar.io.nuscenes import NUSCENES_T_EGO_FROM_RADAR_FRONT

__all__ = ["NAIVE_CHANNEL", "SIM_CHANNEL", "derived_token", "output_channel", "table_set_name",
           "write_sim_channel_tables"]

SIM_CHANNEL = "RADAR_FRONT_SIM"
#: The channel of the naive pseudo-radar (``simradar nuscenes --naive``), the study baseline simradar is measured
#: against.
NAIVE_CHANNEL = "RADAR_FRONT_NAIVE"
TABLES = ("attribute", "calibrated_sensor", "category", "ego_pose", "instance", "log", "map", "sample",
          "sample_annotation", "sample_data", "scene", "sensor", "visibility")


def output_channel(naive: bool = False, channel: str | None = None) -> str:
    """The channel ``simradar nuscenes`` writes: ``channel`` when given (checked: upper-case letters, digits and
    '_'), else RADAR_FRONT_NAIVE for the naive pseudo-radar and RADAR_FRONT_SIM for the radar model."""
    name = channel or (NAIVE_CHANNEL if naive else SIM_CHANNEL)
    if not re.fullmatch(r"[A-Z][A-Z0-9_]{0,63}", name):
        raise UserError(f"a channel name is upper-case letters, digits and '_' (e.g. RADAR_FRONT_SIM), got {name!r}")
    return name


def table_set_name(version: str, channel: str) -> str:
    """The default derived table set of ``channel``: ``<version>-simradar``, ``<version>-naive`` or
    ``<version>-<channel in lower case>``."""
    suffix = {SIM_CHANNEL: "simradar", NAIVE_CHANNEL: "naive"}.get(channel, channel.lower())
    return f"{version}-{suffix}"


def check_table_set_name(name: str) -> str:
    """``name`` if it is a plain folder name (the derived table set lives beside VERSION inside the dataroot), else a
    UserError: a path such as ``../../escape`` would write the tables outside the dataroot."""
    if name in (".", "..") or "/" in name or "\\" in name or "\0" in name or not name.strip():
        raise UserError(f"--tables must be a plain folder name inside the dataroot (no '/', not '.' or '..'), got "
                        f"{name!r}")
    return name


def check_sim_channel_target(dataroot: str | Path, version: str, channel: str, derived: str | None,
                             sensor_channels) -> None:
    """Refuse, before anything is written into the dataroot, a run that would put simulated sweeps into a channel
    folder of the dataset itself (``channel`` already a sensor of ``version``) or whose derived table set
    ``derived`` (None: no tables) would replace ``version`` or leave the dataroot (:func:`check_table_set_name`).
    :func:`write_sim_channel_tables` makes them too; ``simradar nuscenes`` makes them before the first sweep."""
    root = Path(dataroot)
    if derived is not None and (root / check_table_set_name(derived)).resolve() == (root / version).resolve():
        raise UserError(f"the derived table set must not replace {version}", root / derived)
    if channel in set(sensor_channels):
        raise UserError(f"{version} already has a sensor {channel}; give --channel another name", root / version /
                        "sensor.json")


def derived_token(*parts: str) -> str:
    """A 32-hex token (the nuScenes format) derived from ``parts``: the same parts give the same token."""
    return hashlib.md5("/".join(parts).encode()).hexdigest()


def _load(folder: Path, name: str) -> list[dict]:
    path = folder / f"{name}.json"
    try:
        rows = json.loads(path.read_text())
    except FileNotFoundError:
        raise UserError("nuScenes table not found", path) from None
    except (OSError, ValueError) as exc:
        raise UserError(f"not a readable JSON table ({exc})", path) from None
    if not isinstance(rows, list):
        raise UserError("a nuScenes table must be a JSON list", path)
    return rows


def _dump(rows: list[dict]) -> str:
    return json.dumps(rows, indent=0) + "\n"


def write_sim_channel_tables(dataroot: str | Path, version: str, files: dict[str, str], derived: str | None = None,
                             channel: str = SIM_CHANNEL, T_ego_from_radar: np.ndarray | None = None) -> Path:
    """Write the derived table set (see the module docstring); returns its folder.

    ``files``: LIDAR_TOP sample_data token -> the simulated sweep's file name relative to the dataroot (e.g.
    ``samples/RADAR_FRONT_SIM/X.pcd``), for the sweeps that were simulated (all, or the key frames only).
    ``derived``: the folder name (default :func:`table_set_name`). ``T_ego_from_radar`` (4x4, ego frame, metres):
    the mount the sweeps were simulated at (``simradar nuscenes --mount``); it becomes the channel's one
    calibration instead of the copies of RADAR_FRONT's.
    """

    root = Path(dataroot)
    src = root / version
    derived_name = derived or table_set_name(version, channel)
    out = root / derived_name
    tables = {t: _load(src, t) for t in TABLES}
    sensor_channel = {s["token"]: s["channel"] for s in tables["sensor"]}
    check_sim_channel_target(root, version, channel, derived_name, sensor_channel.values())
    calib = {c["token"]: c for c in tables["calibrated_sensor"]}
    channel_of = {sd["token"]: sensor_channel.get(calib[sd["calibrated_sensor_token"]]["sensor_token"])
                  for sd in tables["sample_data"]}
    sd_by_token = {sd["token"]: sd for sd in tables["sample_data"]}
    radar_of_sample = {sd["sample_token"]: sd for sd in tables["sample_data"]
                       if channel_of[sd["token"]] == "RADAR_FRONT" and sd["is_key_frame"]}

    sensor_token = derived_token(channel, "sensor")
    new_sensor = {"token": sensor_token, "channel": channel, "modality": "radar"}
    new_calibs: dict[str, dict] = {}

    def calibration_for(sample_token: str) -> str:
        radar = radar_of_sample.get(sample_token) if T_ego_from_radar is None else None
        base = calib[radar["calibrated_sensor_token"]] if radar is not None else None
        key = base["token"] if base is not None else ("default" if T_ego_from_radar is None else "mount")
        if key not in new_calibs:
            if base is not None:
                row = {**base, "sensor_token": sensor_token}
            else:
                from scipy.spatial.transform import Rotation

                T = NUSCENES_T_EGO_FROM_RADAR_FRONT if T_ego_from_radar is None else T_ego_from_radar
                x, y, z, w = Rotation.from_matrix(T[:3, :3]).as_quat()
                row = {"sensor_token": sensor_token, "translation": [float(v) for v in T[:3, 3]],
                       "rotation": [float(w), float(x), float(y), float(z)], "camera_intrinsic": []}
            row["token"] = derived_token(channel, "calibrated_sensor", key)
            new_calibs[key] = row
        return new_calibs[key]["token"]

    sample_scene = {s["token"]: s["scene_token"] for s in tables["sample"]}
    rows = []
    for lidar_token, filename in files.items():
        lidar = sd_by_token.get(lidar_token)
        if lidar is None or channel_of.get(lidar_token) != "LIDAR_TOP":
            raise UserError(f"{lidar_token} is not a LIDAR_TOP sample_data token of {version}", src)
        rows.append({"token": derived_token(channel, lidar_token), "sample_token": lidar["sample_token"],
                     "ego_pose_token": lidar["ego_pose_token"],
                     "calibrated_sensor_token": calibration_for(lidar["sample_token"]),
                     "timestamp": lidar["timestamp"], "fileformat": "pcd", "is_key_frame": lidar["is_key_frame"],
                     "height": 0, "width": 0, "filename": filename, "prev": "", "next": ""})
    by_scene: dict[str, list[dict]] = {}
    for r in rows:
        by_scene.setdefault(sample_scene[r["sample_token"]], []).append(r)
    for chain in by_scene.values():
        chain.sort(key=lambda r: (r["timestamp"], r["token"]))
        for a, b in zip(chain, chain[1:], strict=False):
            a["next"], b["prev"] = b["token"], a["token"]
    rows.sort(key=lambda r: (r["timestamp"], r["token"]))
    tables["sensor"] = [*tables["sensor"], new_sensor]
    tables["calibrated_sensor"] = [*tables["calibrated_sensor"], *new_calibs.values()]
    tables["sample_data"] = [*tables["sample_data"], *rows]
    for name in TABLES:
        atomic_write_text(out / f"{name}.json", _dump(tables[name]))
    for extra in sorted(src.glob("*.json")):  # lidarseg, panoptic, splits ...: carried over unchanged
        if extra.stem not in TABLES:
            atomic_write_text(out / extra.name, extra.read_text())
    for task in ("lidarseg", "panoptic"):  # the devkit lists DATAROOT/<task>/<version>/: point it at the labels
        labels, link = root / task / version, root / task / out.name
        if (src / f"{task}.json").is_file() and labels.is_dir() and not link.exists():
            link.symlink_to(version, target_is_directory=True)
    n_keys = sum(bool(r["is_key_frame"]) for r in rows)
    atomic_write_text(out / f"{channel}_tables.json", json.dumps(
        {"source_version": version, "channel": channel, "sample_data_rows": len(rows), "key_frames": n_keys,
         "calibrations": len(new_calibs)}, indent=1) + "\n")
    return out
