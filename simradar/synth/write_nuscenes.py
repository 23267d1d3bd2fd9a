"""Write `SceneRecording`s as nuScenes tables that the official devkit (1.2.0) loads.

`write_nuscenes_tables(dataroot, version, recordings, split_of)` writes

- `dataroot/<version>/*.json`: the 13 tables `NuScenes(...)` requires (attribute, calibrated_sensor,
  category, ego_pose, instance, log, map, sample, sample_annotation, sample_data, scene, sensor,
  visibility) and `lidarseg.json`;
- `dataroot/lidarseg/<version>/<lidar_sample_data_token>_lidarseg.bin` (uint8 per point) for every
  LIDAR_TOP key frame that carries labels; stale `*.bin` files there are removed, because the devkit
  asserts that the folder holds exactly one file per lidarseg record;
- `dataroot/maps/<token>.png`: a small valid PNG for the one `semantic_prior` map record;
- `dataroot/<version>/splits.json`: `{"train": [...], "val": [...]}` scene names (and `"test"` when it has
  scenes), the analogue of
  `nuscenes.utils.splits.create_splits_scenes()`.

The sensor files themselves are written by someone else at `SensorSample.relpath` (relative to
`dataroot`, e.g. 'samples/CAM_FRONT/x.jpg', 'sweeps/LIDAR_TOP/x.pcd.bin'); only their names go into
`sample_data.filename`.

Conventions (as nuScenes):
- tokens are 32 hex digits, sha1 of stable keys (scene name, channel, timestamp, ...), so reruns
  give identical bytes; the ego_pose and lidarseg records share the token of their sample_data
  (the devkit looks lidarseg up by the LiDAR sample_data token);
- a sample_data's `sample_token` is the sample of the nearest key frame of the same channel at or
  after it (sweeps belong to the following sample, which is what `NuScenes.get_boxes` interpolates
  towards); sweeps after a channel's last key frame belong to the last sample;
- quaternions are [w, x, y, z] with w >= 0; a box's rotation is its yaw about world z.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np

from simradar.geometry import is_rigid_transform
from simradar.io.atomic import atomic_write_bytes, atomic_write_text
from simradar.io.nuscenes import LIDARSEG_INDEX, LIDARSEG_NAMES
from simradar.io.png import encode_image
from simradar.synth.record import Box, SceneRecording, SensorCalibration, SensorSample

# The 8 official attributes and their nuScenes descriptions.
ATTRIBUTES: dict[str, str] = {
    "vehicle.moving": "Vehicle is moving.",
    "vehicle.stopped": "Vehicle, with a driver/rider in/on it, is currently stationary but has an intent to move.",
    "vehicle.parked": "Vehicle is stationary (usually for longer duration) with no immediate intent to move.",
    "cycle.with_rider": "There is a rider on the bicycle or motorcycle.",
    "cycle.without_rider": "There is NO rider on the bicycle or motorcycle.",
    "pedestrian.sitting_lying_down": "The human is sitting or lying down.",
    "pedestrian.standing": "The human is standing.",
    "pedestrian.moving": "The human is moving.",
}

# The 4 official visibility levels: token -> (level, description).
VISIBILITY: dict[str, tuple[str, str]] = {
    "1": ("v0-40", "visibility of whole object is between 0 and 40%"),
    "2": ("v40-60", "visibility of whole object is between 40 and 60%"),
    "3": ("v60-80", "visibility of whole object is between 60 and 80%"),
    "4": ("v80-100", "visibility of whole object is between 80 and 100%"),
}

TABLE_NAMES: tuple[str, ...] = (
    "attribute", "calibrated_sensor", "category", "ego_pose", "instance", "log", "map", "sample",
    "sample_annotation", "sample_data", "scene", "sensor", "visibility",
)
SPLITS: tuple[str, ...] = ("train", "val", "test")
LIDAR_CHANNEL = "LIDAR_TOP"
CONDITIONS: tuple[str, ...] = ("clear", "rain", "night")
_MODALITIES = ("camera", "lidar", "radar")
_VEHICLE = "synth"


def token(*keys: object) -> str:
    """A deterministic 32-hex token from stable keys."""
    text = "\x1f".join(["simradar-nuscenes", *(str(k) for k in keys)])
    return hashlib.sha1(text.encode("utf-8")).hexdigest()[:32]


def quaternion_from_rotation(R: np.ndarray) -> list[float]:
    """[w, x, y, z] of a rotation matrix (Shepperd's method), sign fixed so that w >= 0."""
    R = np.asarray(R, dtype=np.float64)[:3, :3]
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    qa = np.asarray(q, dtype=np.float64)
    qa /= np.linalg.norm(qa)
    if qa[0] < 0.0:
        qa = -qa
    return [float(v) + 0.0 for v in qa]  # + 0.0 turns -0.0 into 0.0


def quaternion_from_yaw(yaw_rad: float) -> list[float]:
    """[w, x, y, z] of a rotation by yaw about z."""
    half = 0.5 * float(yaw_rad)
    q = [np.cos(half), 0.0, 0.0, np.sin(half)]
    if q[0] < 0.0:
        q = [-v for v in q]
    return [float(v) + 0.0 for v in q]


def _floats(values: Iterable[float]) -> list[float]:
    return [float(v) + 0.0 for v in values]


def _dumps_table(records: Sequence[Mapping]) -> str:
    """One record per line: compact, diffable and stable."""
    if not records:
        return "[]\n"
    lines = [json.dumps(rec, ensure_ascii=False, allow_nan=False) for rec in records]
    return "[\n" + ",\n".join(lines) + "\n]\n"


def _png_gray(width: int, height: int, value: int) -> bytes:
    """A valid 8-bit grayscale PNG filled with `value` (OpenCV's encoder: deterministic for the same pixels)."""
    return encode_image(np.full((height, width), value, dtype=np.uint8))


def _description(rec: SceneRecording) -> str:
    """The scene description, guaranteed to name the condition the nuScenes way (substring)."""
    if rec.condition not in CONDITIONS:
        raise ValueError(f"scene {rec.name}: condition must be one of {CONDITIONS}, got {rec.condition!r}")
    desc = rec.description.strip()
    low = desc.lower()
    for other in ("rain", "night"):
        if other != rec.condition and other in low:
            raise ValueError(
                f"scene {rec.name}: description {desc!r} contains {other!r} but the condition is {rec.condition!r}; "
                "nuScenes tools classify conditions by substring"
            )
    if rec.condition != "clear" and rec.condition not in low:
        desc = f"{desc}, {rec.condition}" if desc else rec.condition
    return desc


def _check_rigid(T: np.ndarray, what: str) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"{what}: expected a finite (4, 4) transform, got shape {T.shape}")
    if not is_rigid_transform(T):
        raise ValueError(f"{what}: not a rigid transform (R not a proper rotation, or last row not 0 0 0 1)")
    return T


def _sample_token_of(channel_samples: list[SensorSample], kf_tokens: list[str]) -> list[str]:
    """Per time-ordered sample of one channel: the sample of the next key frame at or after it, else the last."""
    out = [""] * len(channel_samples)
    following = kf_tokens[-1]
    for i in range(len(channel_samples) - 1, -1, -1):
        s = channel_samples[i]
        if s.is_key_frame:
            following = kf_tokens[s.key_frame_index]
        out[i] = following
    return out


def _validate(rec: SceneRecording) -> None:
    if not rec.name:
        raise ValueError("a scene needs a name")
    if not rec.key_frames:
        raise ValueError(f"scene {rec.name}: no key frames")
    kf_ts = [int(k.timestamp_us) for k in rec.key_frames]
    if any(b <= a for a, b in zip(kf_ts, kf_ts[1:], strict=False)):
        raise ValueError(f"scene {rec.name}: key frame timestamps must strictly increase")
    channels = [c.channel for c in rec.calibrations]
    if len(set(channels)) != len(channels):
        raise ValueError(f"scene {rec.name}: duplicate calibration channels")
    for c in rec.calibrations:
        if c.modality not in _MODALITIES:
            raise ValueError(f"scene {rec.name} {c.channel}: modality must be one of {_MODALITIES}")
        _check_rigid(c.T_ego_from_sensor, f"scene {rec.name} {c.channel} T_ego_from_sensor")
        if c.modality == "camera":
            if c.K is None or np.asarray(c.K).shape != (3, 3) or c.size_wh is None:
                raise ValueError(f"scene {rec.name} {c.channel}: a camera needs K (3, 3) and size_wh")
    n_kf = len(rec.key_frames)
    seen: set[tuple[str, int]] = set()
    key_of: dict[str, list[int]] = {}
    for s in rec.samples:
        what = f"scene {rec.name} {s.channel} @ {s.timestamp_us}"
        if s.channel not in channels:
            raise ValueError(f"{what}: no calibration for channel {s.channel}")
        if (s.channel, int(s.timestamp_us)) in seen:
            raise ValueError(f"{what}: duplicate timestamp in one channel")
        seen.add((s.channel, int(s.timestamp_us)))
        if not s.relpath or os.path.isabs(s.relpath) or "\\" in s.relpath:
            raise ValueError(f"{what}: relpath must be relative to the dataroot with '/' separators")
        if s.key_frame_index >= n_kf:
            raise ValueError(f"{what}: key_frame_index {s.key_frame_index} >= {n_kf} key frames")
        _check_rigid(s.T_world_from_ego, f"{what} T_world_from_ego")
        if s.is_key_frame:
            key_of.setdefault(s.channel, []).append(s.key_frame_index)
        if s.lidarseg is not None:
            if s.channel != LIDAR_CHANNEL or not s.is_key_frame:
                raise ValueError(f"{what}: lidarseg labels only belong to {LIDAR_CHANNEL} key frames")
            labels = np.asarray(s.lidarseg)
            if labels.ndim != 1 or labels.size == 0:
                raise ValueError(f"{what}: lidarseg must be a non-empty (N,) array")
            if not np.issubdtype(labels.dtype, np.integer) or labels.min() < 0:
                raise ValueError(f"{what}: lidarseg must hold non-negative integer class indices")
            if int(labels.max()) >= len(LIDARSEG_INDEX):
                raise ValueError(f"{what}: lidarseg index {int(labels.max())} is not a nuScenes class")
    for channel, kfs in key_of.items():
        if sorted(kfs) != list(range(n_kf)):
            raise ValueError(
                f"scene {rec.name} {channel}: needs exactly one key frame per sample "
                f"(0..{n_kf - 1}), got indices {sorted(kfs)}"
            )
        ordered = sorted((s for s in rec.samples if s.channel == channel), key=lambda s: s.timestamp_us)
        kf_order = [s.key_frame_index for s in ordered if s.is_key_frame]
        if kf_order != list(range(n_kf)):
            raise ValueError(f"scene {rec.name} {channel}: key frames are not in time order")
    instances: dict[int, str] = {}
    for k, kf in enumerate(rec.key_frames):
        ids = [b.instance_id for b in kf.boxes]
        if len(set(ids)) != len(ids):
            raise ValueError(f"scene {rec.name} key frame {k}: duplicate instance ids")
        for b in kf.boxes:
            what = f"scene {rec.name} key frame {k} instance {b.instance_id}"
            if b.instance_id < 1:
                raise ValueError(f"{what}: instance_id must be >= 1")
            if b.category not in LIDARSEG_INDEX:
                raise ValueError(f"{what}: {b.category!r} is not a nuScenes category")
            if instances.setdefault(b.instance_id, b.category) != b.category:
                raise ValueError(f"{what}: category changes within one instance")
            if b.attribute and b.attribute not in ATTRIBUTES:
                raise ValueError(f"{what}: {b.attribute!r} is not a nuScenes attribute")
            if str(b.visibility) not in VISIBILITY:
                raise ValueError(f"{what}: visibility must be 1..4, got {b.visibility!r}")
            if np.asarray(b.center_m).shape != (3,) or len(b.size_wlh_m) != 3:
                raise ValueError(f"{what}: centre must be (3,) and size (w, l, h)")


def _check_lidar_file(dataroot: Path, s: SensorSample) -> None:
    """If the LiDAR file already exists, its point count must match the labels."""
    path = dataroot / s.relpath
    if s.lidarseg is None or not path.name.endswith(".pcd.bin") or not path.is_file():
        return
    n_points = path.stat().st_size // (5 * 4)
    if n_points != len(s.lidarseg):
        raise ValueError(f"{path}: {n_points} points but {len(s.lidarseg)} lidarseg labels")


def write_nuscenes_tables(
    dataroot: str | os.PathLike,
    version: str,
    recordings: Sequence[SceneRecording],
    split_of: Mapping[str, str],
) -> None:
    """Write the nuScenes tables, lidarseg labels, map PNG and splits.json for `recordings` (see module doc).

    `split_of` maps every recorded scene name to 'train', 'val' or 'test' (splits.json lists 'test' only when
    it has a scene). Recordings are written in order of
    scene name, so the output does not depend on the order they are passed in.
    """
    root = Path(dataroot)
    if not version or "/" in version or version in (".", ".."):
        raise ValueError(f"bad version name {version!r}")
    recs = sorted(recordings, key=lambda r: r.name)
    if not recs:
        raise ValueError("no recordings to write")
    names = [r.name for r in recs]
    if len(set(names)) != len(names):
        raise ValueError(f"scene names must be unique, got {names}")
    splits: dict[str, list[str]] = {s: [] for s in SPLITS}
    for r in recs:
        split = split_of.get(r.name)
        if split not in SPLITS:
            raise ValueError(f"scene {r.name}: split must be one of {SPLITS}, got {split!r}")
        splits[split].append(r.name)
        _validate(r)

    # Sensors are shared over scenes (one record per channel).
    modality_of: dict[str, str] = {}
    for r in recs:
        for c in r.calibrations:
            if modality_of.setdefault(c.channel, c.modality) != c.modality:
                raise ValueError(f"channel {c.channel} has modalities {modality_of[c.channel]} and {c.modality}")
    tables: dict[str, list[dict]] = {name: [] for name in TABLE_NAMES}
    tables["sensor"] = [
        {"token": token("sensor", ch), "channel": ch, "modality": modality_of[ch]} for ch in sorted(modality_of)
    ]
    tables["category"] = [
        {"token": token("category", name), "name": name, "description": _category_description(name),
         "index": LIDARSEG_INDEX[name]}
        for name in LIDARSEG_NAMES
    ]
    tables["attribute"] = [
        {"token": token("attribute", name), "name": name, "description": desc} for name, desc in ATTRIBUTES.items()
    ]
    tables["visibility"] = [
        {"description": desc, "token": tok, "level": level} for tok, (level, desc) in VISIBILITY.items()
    ]
    lidarseg: list[dict] = []
    labels_of: dict[str, np.ndarray] = {}

    for r in recs:
        _write_scene(root, version, r, tables, lidarseg, labels_of)

    map_token = token("map", version)
    map_rel = f"maps/{map_token}.png"
    tables["map"] = [{
        "category": "semantic_prior",
        "token": map_token,
        "filename": map_rel,
        "log_tokens": [log["token"] for log in tables["log"]],
    }]

    # Files: labels and map first, tables last, so a table never names a file that is not there yet.
    seg_dir = root / "lidarseg" / version
    seg_dir.mkdir(parents=True, exist_ok=True)
    wanted = {f"{t}_lidarseg.bin" for t in labels_of}
    for sd_token, labels in sorted(labels_of.items()):
        atomic_write_bytes(seg_dir / f"{sd_token}_lidarseg.bin", np.ascontiguousarray(labels, np.uint8).tobytes())
    for stale in sorted(seg_dir.iterdir()):
        if stale.is_file() and stale.name.endswith(".bin") and stale.name not in wanted:
            stale.unlink()
    atomic_write_bytes(root / map_rel, _png_gray(8, 8, 255))

    table_root = root / version
    table_root.mkdir(parents=True, exist_ok=True)
    for name in TABLE_NAMES:
        atomic_write_text(table_root / f"{name}.json", _dumps_table(tables[name]))
    atomic_write_text(table_root / "lidarseg.json", _dumps_table(lidarseg))
    if not splits["test"]:  # worlds without a test split keep their splits.json as before
        del splits["test"]
    atomic_write_text(table_root / "splits.json", json.dumps(splits, indent=1) + "\n")


def _write_scene(
    root: Path,
    version: str,
    r: SceneRecording,
    tables: dict[str, list[dict]],
    lidarseg: list[dict],
    labels_of: dict[str, np.ndarray],
) -> None:
    scene_token = token("scene", r.name)
    log_token = token("log", r.name)
    date = r.date_captured
    tables["log"].append({
        "token": log_token,
        "logfile": f"{_VEHICLE}-{date}-{r.name}",
        "vehicle": _VEHICLE,
        "date_captured": date,
        "location": r.log_location,
    })

    # Samples (key frames).
    kf_tokens = [token("sample", r.name, int(kf.timestamp_us)) for kf in r.key_frames]
    for k, kf in enumerate(r.key_frames):
        tables["sample"].append({
            "token": kf_tokens[k],
            "timestamp": int(kf.timestamp_us),
            "prev": kf_tokens[k - 1] if k > 0 else "",
            "next": kf_tokens[k + 1] if k + 1 < len(kf_tokens) else "",
            "scene_token": scene_token,
        })
    tables["scene"].append({
        "token": scene_token,
        "log_token": log_token,
        "nbr_samples": len(kf_tokens),
        "first_sample_token": kf_tokens[0],
        "last_sample_token": kf_tokens[-1],
        "name": r.name,
        "description": _description(r),
    })

    # Calibrated sensors, one per scene and channel.
    calib: dict[str, SensorCalibration] = {}
    for c in sorted(r.calibrations, key=lambda c: c.channel):
        calib[c.channel] = c
        T = np.asarray(c.T_ego_from_sensor, dtype=np.float64)
        tables["calibrated_sensor"].append({
            "token": token("calibrated_sensor", r.name, c.channel),
            "sensor_token": token("sensor", c.channel),
            "translation": _floats(T[:3, 3]),
            "rotation": quaternion_from_rotation(T[:3, :3]),
            "camera_intrinsic": [_floats(row) for row in np.asarray(c.K, dtype=np.float64)]
            if c.modality == "camera" else [],
        })

    # Sample data and ego poses, linked per channel in time order.
    by_channel: dict[str, list[SensorSample]] = {}
    for s in r.samples:
        by_channel.setdefault(s.channel, []).append(s)
    rows: list[tuple[int, str, dict, dict]] = []
    for channel in sorted(by_channel):
        chan = sorted(by_channel[channel], key=lambda s: int(s.timestamp_us))
        c = calib[channel]
        sd_tokens = [token("sample_data", r.name, channel, int(s.timestamp_us)) for s in chan]
        sample_tokens = _sample_token_of(chan, kf_tokens)
        for i, s in enumerate(chan):
            T = np.asarray(s.T_world_from_ego, dtype=np.float64)
            is_cam = c.modality == "camera"
            width, height = (int(c.size_wh[0]), int(c.size_wh[1])) if is_cam and c.size_wh else (0, 0)
            sd = {
                "token": sd_tokens[i],
                "sample_token": sample_tokens[i],
                "ego_pose_token": sd_tokens[i],
                "calibrated_sensor_token": token("calibrated_sensor", r.name, channel),
                "timestamp": int(s.timestamp_us),
                "fileformat": _fileformat(s.relpath, c.modality),
                "is_key_frame": bool(s.is_key_frame),
                "height": height,
                "width": width,
                "filename": s.relpath,
                "prev": sd_tokens[i - 1] if i > 0 else "",
                "next": sd_tokens[i + 1] if i + 1 < len(chan) else "",
            }
            pose = {
                "token": sd_tokens[i],
                "timestamp": int(s.timestamp_us),
                "rotation": quaternion_from_rotation(T[:3, :3]),
                "translation": _floats(T[:3, 3]),
            }
            rows.append((int(s.timestamp_us), channel, sd, pose))
            if s.lidarseg is not None:
                _check_lidar_file(root, s)
                labels_of[sd_tokens[i]] = np.asarray(s.lidarseg).astype(np.uint8)
                lidarseg.append({
                    "token": sd_tokens[i],
                    "sample_data_token": sd_tokens[i],
                    "filename": f"lidarseg/{version}/{sd_tokens[i]}_lidarseg.bin",
                })
    rows.sort(key=lambda row: (row[0], row[1]))
    tables["sample_data"].extend(row[2] for row in rows)
    tables["ego_pose"].extend(row[3] for row in rows)

    # Annotations and instances, linked per instance in key frame order.
    per_instance: dict[int, list[tuple[int, Box]]] = {}
    for k, kf in enumerate(r.key_frames):
        for b in sorted(kf.boxes, key=lambda b: b.instance_id):
            per_instance.setdefault(b.instance_id, []).append((k, b))
    anns: list[tuple[int, int, dict]] = []
    for inst_id in sorted(per_instance):
        chain = per_instance[inst_id]
        inst_token = token("instance", r.name, inst_id)
        ann_tokens = [token("sample_annotation", r.name, inst_id, int(r.key_frames[k].timestamp_us)) for k, _ in chain]
        for j, (k, b) in enumerate(chain):
            anns.append((k, inst_id, {
                "token": ann_tokens[j],
                "sample_token": kf_tokens[k],
                "instance_token": inst_token,
                "visibility_token": str(b.visibility),
                "attribute_tokens": [token("attribute", b.attribute)] if b.attribute else [],
                "translation": _floats(np.asarray(b.center_m, dtype=np.float64)),
                "size": _floats(b.size_wlh_m),
                "rotation": quaternion_from_yaw(b.yaw_rad),
                "prev": ann_tokens[j - 1] if j > 0 else "",
                "next": ann_tokens[j + 1] if j + 1 < len(chain) else "",
                "num_lidar_pts": int(b.num_lidar_pts),
                "num_radar_pts": int(b.num_radar_pts),
            }))
        tables["instance"].append({
            "token": inst_token,
            "category_token": token("category", chain[0][1].category),
            "nbr_annotations": len(chain),
            "first_annotation_token": ann_tokens[0],
            "last_annotation_token": ann_tokens[-1],
        })
    anns.sort(key=lambda a: (a[0], a[1]))
    tables["sample_annotation"].extend(a[2] for a in anns)


def _fileformat(relpath: str, modality: str) -> str:
    if modality != "camera":
        return "pcd"
    suffix = Path(relpath).suffix.lower().lstrip(".")
    return "jpg" if suffix in ("jpg", "jpeg", "") else suffix


_GROUP_DESCRIPTIONS = {
    "noise": "Any lidar return that does not correspond to a physical object, such as dust, vapor, noise, fog.",
    "animal": "All animals, e.g. cats, rats, dogs, deer, birds.",
    "vehicle.ego": "The vehicle on which the sensors are mounted, visible in the point cloud.",
    "flat.driveable_surface": "All paved or unpaved surfaces that a car can drive on with no concern of traffic rules.",
    "flat.other": "All other forms of horizontal ground-level structures that do not belong to the other flat classes.",
    "flat.sidewalk": "Sidewalk, pedestrian walkways, bike paths, etc. Part of the ground designated for pedestrians.",
    "flat.terrain": "Natural horizontal surfaces such as ground level horizontal vegetation (< 20 cm tall), grass.",
    "static.manmade": "Includes man-made structures but not limited to: buildings, walls, guard rails, fences, poles.",
    "static.other": "Points in the background that are not distinguishable, or objects that do not match any class.",
    "static.vegetation": "Any vegetation in the frame that is higher than the ground, including bushes, plants, trees.",
}


def _category_description(name: str) -> str:
    return _GROUP_DESCRIPTIONS.get(name, f"nuScenes category {name}.")
