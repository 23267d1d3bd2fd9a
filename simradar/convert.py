"""Whole-dataset conversions, the library behind ``simradar kitti`` and ``simradar nuscenes``.

:func:`convert_kitti` simulates a front bumper radar for every velodyne scan of a KITTI raw tree (or the object
benchmark); :func:`convert_nuscenes` simulates RADAR_FRONT from every LIDAR_TOP sweep of a nuScenes dataroot.
Both take a :class:`simradar.config.SimConfig` and return a :class:`Summary`; the command-line tools, the transfer
study and the synthetic study call them. Output layout, resume, shards and workers: :mod:`simradar.runner`.
Bad input raises :class:`simradar.errors.UserError` (one line naming the file).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from simradar import __version__
from simradar.config import DensityConfig, SimConfig, with_changes
from simradar.errors import UserError
from simradar.geometry import (
    aspect_crop_window,
    crop_resize_intrinsics,
    in_image,
    invert_transform,
    matmul_portable,
    pixel_index,
    project_points,
    transform_from_xyz_yaw,
)
from simradar.io.atomic import atomic_write_text, remove_stale_temps
from simradar.io.derived_tables import (
    check_sim_channel_target,
    check_table_set_name,
    output_channel,
    table_set_name,
    write_sim_channel_tables,
)
from simradar.io.nuscenes import open_nuscenes
from simradar.io.pcd import default_filter_mask
from simradar.io.png import encode_image
from simradar.pipeline import simulate, simulate_naive, sweep_rng
from simradar.runner import (
    FrameJob,
    Timer,
    check_fingerprint,
    frame_summary,
    meta_name,
    run_jobs,
    select_shard,
    summarise,
    write_frame,
    write_meta,
)
from simradar.sources import kitti as kitti_src
from simradar.sources import nuscenes as nuscenes_src
from simradar.stages.mount import kitti_default_T_velo_from_radar
from simradar.sweep import CameraView, EgoMotion

#: The per-folder record of the settings a conversion ran with (:func:`simradar.runner.check_fingerprint`).
RUN_FILE = "run.json"

__all__ = ["RUN_FILE", "Summary", "T_from_mount", "T_velo_from_radar_for", "calib_radar_to_velo_text", "convert_kitti",
           "convert_nuscenes", "depth_png_bytes", "nuscenes_default_config", "reference_view_for"]

DEPTH_LAYOUTS = ("completion", "legacy")
COMPLETION_DIR = Path("proj_depth") / "radar_sim" / "image_02"  # under the drive folder
LEGACY_DIR = "depth_02"  # under radar_sim/


@dataclass(frozen=True)
class Summary:
    """What a conversion did: sweeps in this shard, output folders, the figures of :func:`simradar.runner.summarise`
    (``frames``, ``skipped``, points per sweep, achieved density, artefact shares, seconds) and the meta files."""

    jobs: int
    folders: tuple[Path, ...]
    figures: dict
    meta_paths: tuple[Path, ...] = field(default_factory=tuple)


def T_from_mount(mount: tuple[float, float, float, float]) -> np.ndarray:
    """A ``--mount`` ``(x, y, z, yaw_deg)`` (metres, degrees, in the frame the option names) as the 4x4
    ``T_frame_from_radar``; UserError unless finite."""

    x, y, z, yaw_deg = (float(v) for v in mount)
    if not all(np.isfinite((x, y, z, yaw_deg))):
        raise UserError(f"the radar mount must be finite, got {mount}")
    return transform_from_xyz_yaw(x, y, z, np.radians(yaw_deg))


def T_velo_from_radar_for(mount: tuple[float, float, float, float] | None) -> np.ndarray:
    """The radar mount as ``T_velo_from_radar``: None = the KITTI default (front bumper, 0.5 m above the road), else
    ``(x, y, z, yaw_deg)`` in the velodyne frame (metres, degrees)."""

    return kitti_default_T_velo_from_radar() if mount is None else T_from_mount(mount)


def calib_radar_to_velo_text(T_velo_from_radar: np.ndarray) -> str:
    """KITTI-style calibration text: ``R:`` 9 floats and ``T:`` 3 floats, ``p_velo = R p_radar + T``."""
    R = " ".join(f"{v:.9e}" for v in T_velo_from_radar[:3, :3].ravel())
    t = " ".join(f"{v:.9e}" for v in T_velo_from_radar[:3, 3])
    return f"calib_time: simradar {__version__}\nR: {R}\nT: {t}\n"


def reference_view_for(calib, T_velo_from_radar: np.ndarray, reference_wh: tuple[int, int]):
    """The nuScenes-aspect centre crop of image_02, resized to the reference size."""

    window = aspect_crop_window(calib.image_wh, reference_wh[0] / reference_wh[1])
    K = crop_resize_intrinsics(calib.K_cam2, window, reference_wh)
    T_cam_from_radar = matmul_portable(calib.T_cam2_from_velo, T_velo_from_radar)
    return CameraView(K=K, size_wh=tuple(reference_wh), T_cam_from_radar=T_cam_from_radar)


def depth_png_bytes(records: np.ndarray, calib, T_velo_from_radar: np.ndarray) -> bytes:
    """KITTI depth-completion PNG: uint16 depth_m * 256 at the projected pixels of the clusters the devkit's default
    filters keep (the sensor's flagged ones are left out), nearest wins. Pixel: :func:`simradar.geometry.pixel_index`
    (centres at integers, as OpenCV and r4dyn's ground truth count them)."""

    records = records[default_filter_mask(records)]
    W, H = calib.image_wh
    xyz = np.column_stack([records["x"], records["y"], records["z"]]).astype(np.float64)
    uv, z, _ = project_points(xyz, matmul_portable(calib.T_cam2_from_velo, T_velo_from_radar), calib.K_cam2, (W, H))
    front = np.flatnonzero(z > 0.1)
    pix = pixel_index(uv[front])
    keep = in_image(pix, (W, H))
    idx, pix = front[keep], pix[keep]
    img = np.zeros((H, W), np.uint16)
    order = np.argsort(-z[idx], kind="stable")  # far first, so nearer points overwrite
    img[pix[order, 1], pix[order, 0]] = np.clip(np.round(z[idx][order] * 256.0), 1, 65535).astype(np.uint16)
    return encode_image(img)


@dataclass(frozen=True)
class _KittiPayload:
    layout: str
    drive_index: int  # index into the drive list (raw) or frame list (object)
    frame: int


def _check_run_options(shard: tuple[int, int], workers: int) -> None:
    i, n = shard
    if not (n >= 1 and 0 <= i < n):
        raise UserError(f"bad shard {i}/{n}: need 0 <= I < N")
    if workers < 1:
        raise UserError("--workers must be >= 1")


def convert_kitti(root: str | Path, cfg: SimConfig | None = None, *, out: str | Path | None = None,
                  layout: str = "raw", date: str | None = None, drive: str | None = None,
                  mount: tuple[float, float, float, float] | None = None, depth_png: bool = False,
                  depth_layout: str = "completion",
                  shard: tuple[int, int] = (0, 1), workers: int = 1, overwrite: bool = False,
                  progress: bool = True) -> Summary:
    """Simulate a front radar for every velodyne scan of a KITTI raw tree (``layout='raw'``, optionally one date /
    drive) or object tree (``layout='object'``).

    Per drive (or split) it writes ``radar_sim/data/NNNNNNNNNN.pcd`` (radar frame), ``radar_sim/provenance/*.npy``,
    ``radar_sim/calib_radar_to_velo.txt``, ``radar_sim/meta.json`` and with ``depth_png`` the sparse depth PNGs,
    inside the tree or under ``out`` mirroring it. Frames already written are skipped unless ``overwrite``.

    ``depth_layout``: ``completion`` (default) puts a raw drive's depth PNGs where KITTI depth-completion loaders
    look, ``DRIVE/proj_depth/radar_sim/image_02/NNNNNNNNNN.png`` (beside ``velodyne_raw`` and ``groundtruth``);
    ``legacy`` keeps ``DRIVE/radar_sim/depth_02/``. The object layout has no depth-completion form and always uses
    ``radar_sim/depth_02/``.
    """

    cfg = cfg or SimConfig()
    _check_run_options(shard, workers)
    if layout not in ("raw", "object"):
        raise UserError(f"layout must be raw or object, got {layout!r}")
    if depth_layout not in DEPTH_LAYOUTS:
        raise UserError(f"depth layout must be one of {', '.join(DEPTH_LAYOUTS)}, got {depth_layout!r}")
    root = Path(root)
    T_velo_from_radar = T_velo_from_radar_for(mount)
    T_radar_from_velo = invert_transform(T_velo_from_radar)
    ref_wh = cfg.density.reference_wh

    jobs: list[FrameJob] = []
    groups: dict[Path, list[str]] = {}  # radar_sim folder -> job keys
    depth_dirs: dict[Path, Path] = {}  # radar_sim folder -> its depth PNG folder
    if layout == "raw":
        if (date or drive) and not root.is_dir():
            raise UserError("KITTI raw root not found", root)
        containers = kitti_src.find_raw_drives(root, date=date, drive=drive)
        for d_i, d in enumerate(containers):
            if not any((d.path / "oxts" / "data").glob("*.txt")):  # said once per drive, not without a word
                print(f"simradar kitti: warning: {d.path}: no OXTS packets in oxts/data/: the ego is taken at rest "
                      f"(no ego-motion compensation of the Doppler, vx_comp = vx)", file=sys.stderr)
            rel = d.path.relative_to(root) if d.path.is_relative_to(root) else Path(d.path.name)
            out_dir = (Path(out) / rel if out else d.path) / "radar_sim"
            depth_dir = out_dir.parent / COMPLETION_DIR if depth_layout == "completion" else out_dir / LEGACY_DIR
            depth_dirs[out_dir] = depth_dir
            for name in d.frame_names:
                key = f"{d.name}/{name}"
                jobs.append(FrameJob(key=key, pcd_path=out_dir / "data" / f"{name}.pcd",
                                     provenance_path=out_dir / "provenance" / f"{name}.npy",
                                     payload=_KittiPayload("raw", d_i, int(name)),
                                     depth_png_path=depth_dir / f"{name}.png" if depth_png else None))
                groups.setdefault(out_dir, []).append(key)
    else:
        if date or drive:
            raise UserError("--date/--drive apply to the raw layout only")
        containers = kitti_src.find_object_frames(root)
        for f_i, ref in enumerate(containers):
            split_dir = ref.velodyne_path.parent.parent
            rel = split_dir.relative_to(root) if split_dir.is_relative_to(root) else Path(split_dir.name)
            out_dir = (Path(out) / rel if out else split_dir) / "radar_sim"
            jobs.append(FrameJob(key=ref.key, pcd_path=out_dir / "data" / f"{ref.name}.pcd",
                                 provenance_path=out_dir / "provenance" / f"{ref.name}.npy",
                                 payload=_KittiPayload("object", f_i, 0),
                                 depth_png_path=out_dir / LEGACY_DIR / f"{ref.name}.png" if depth_png else None))
            groups.setdefault(out_dir, []).append(ref.key)
    if not jobs:
        raise UserError("no velodyne scans found", root)
    jobs = select_shard(jobs, shard)
    selected = {j.key for j in jobs}

    def work(job: FrameJob) -> dict:
        pl: _KittiPayload = job.payload
        if pl.layout == "raw":
            frame = kitti_src.load_raw_frame(containers[pl.drive_index], pl.frame)
        else:
            frame = kitti_src.load_object_frame(containers[pl.drive_index])
        ego = (kitti_src.ego_motion_in_frame(frame.oxts, T_radar_from_velo, frame.calib.T_velo_from_imu)
               if frame.oxts is not None else EgoMotion())
        view = reference_view_for(frame.calib, T_velo_from_radar, ref_wh)
        res = simulate(frame.lidar, T_radar_from_velo, ego, view, cfg, sweep_rng(cfg.seed, job.key))
        png = depth_png_bytes(res.records, frame.calib, T_velo_from_radar) if job.depth_png_path else None
        write_frame(job, res, png)
        return frame_summary(res.provenance)

    settings = {"version": __version__, "layout": layout, "config": cfg.to_dict(), "depth_png": bool(depth_png),
                **({"depth_layout": depth_layout} if depth_png and layout == "raw" else {}),
                "T_velo_from_radar": np.round(T_velo_from_radar, 12).tolist()}
    for out_dir, keys in groups.items():
        if selected.intersection(keys):
            check_fingerprint(out_dir, RUN_FILE, settings, overwrite, "simradar kitti")
            depth_dir = depth_dirs.get(out_dir, out_dir / LEGACY_DIR)
            for folder in (out_dir, out_dir / "data", out_dir / "provenance", depth_dir):
                remove_stale_temps(folder)
            atomic_write_text(out_dir / "calib_radar_to_velo.txt", calib_radar_to_velo_text(T_velo_from_radar))
    with Timer() as t:
        summaries, skipped = run_jobs(jobs, work, workers, overwrite, "simradar kitti", progress=progress)
    metas = []
    for out_dir, keys in groups.items():
        mine = [summaries[k] for k in keys if k in summaries]
        if not mine:
            continue
        group_skipped = sum(1 for k in keys if k in skipped)
        meta = {
            "tool": "simradar kitti", "version": __version__, "root": str(root.resolve()),
            "layout": layout, "shard": list(shard), "sweeps_all_shards": len(keys),
            "frame": "radar (x forward, y left, z up)",
            "T_velo_from_radar": T_velo_from_radar.tolist(), "seed": cfg.seed,
            "options": {"date": date, "drive": drive, "depth_png": bool(depth_png), "depth_layout": depth_layout,
                        "workers": workers},
            "config": cfg.to_dict(),
            "summary": summarise(mine, ref_wh, t.seconds * len(mine) / max(len(summaries), 1), group_skipped),
        }
        metas.append(out_dir / meta_name(shard))
        write_meta(metas[-1], meta)
    total = summarise(list(summaries.values()), ref_wh, t.seconds, len(skipped))
    return Summary(len(jobs), tuple(groups), total, tuple(metas))


def nuscenes_default_config(density_percent: float | None = None, static_map: bool = True, seed: int = 0
                            ) -> SimConfig:
    """``simradar nuscenes``' default configuration: no density target, the count follows detection
    (``density_percent`` None, ``--density auto``), with the scene's static map and the boxes the LiDAR misses.

    With the map the density stage's range weighting is off (exponent 0): it was fitted on scene-0523 to make up for
    the LiDAR's missing far supply, which the map now provides (scene-0523 at 0.03 %, measured: range KS 0.047 without
    it, 0.177 with it). ``static_map`` False keeps the weighting (2.0), as for KITTI."""

    density = {"density_percent": density_percent, "points_in_view": None,
               "range_weight_exponent": 0.0 if static_map else DensityConfig().range_weight_exponent}
    detection = {} if static_map else {"static_map_voxel_m": 0.0}
    return with_changes(SimConfig(), seed=seed, density=density, detection=detection)


def convert_nuscenes(dataroot: str | Path, version: str, cfg: SimConfig | None = None, *,
                     out: str | Path | None = None, key_frames_only: bool = False, shard: tuple[int, int] = (0, 1),
                     workers: int = 1, overwrite: bool = False, progress: bool = True,
                     tables: str | None = "", naive: bool = False,
                     mount: tuple[float, float, float, float] | None = None, channel: str | None = None) -> Summary:
    """Simulate RADAR_FRONT from every LIDAR_TOP sweep of a nuScenes dataroot, in the RADAR_FRONT sensor frame of
    the same sample: ``OUT/samples|sweeps/RADAR_FRONT_SIM/<LIDAR_TOP stem>.pcd``, the provenance sidecars in
    ``RADAR_FRONT_SIM_PROVENANCE/`` and ``OUT/RADAR_FRONT_SIM_meta.json`` (``OUT`` = ``out`` or the dataroot).

    ``tables``: the name of the derived table set with RADAR_FRONT_SIM as a sensor
    (:func:`simradar.io.derived_tables.write_sim_channel_tables`; ``""`` = ``<version>-simradar``, None = none). It
    is written when OUT is the dataroot (the devkit reads files relative to it) and every sweep of the run, all
    shards together, exists. The dataset's own tables and files are never modified.

    ``naive``: the naive pseudo-radar (:func:`simradar.pipeline.simulate_naive`) instead of the radar model, as the
    channel ``RADAR_FRONT_NAIVE`` (folders, meta and the default table set ``<version>-naive`` named after it).
    ``mount``: ``(x, y, z, yaw_deg)`` of the radar in the ego frame (metres, degrees; x forward, y left, z up,
    ego origin at the rear axle on the ground) for every sample, instead of its RADAR_FRONT calibration; the
    sweeps are written in that frame and the derived tables carry it as the channel's calibration. ``channel``: the
    output channel's name instead (folders, meta, sensor; default table set ``<version>-<channel in lower case>``),
    so that runs with other settings (another mount, say) live beside the default one."""

    cfg = cfg or nuscenes_default_config()
    _check_run_options(shard, workers)
    channel = output_channel(naive, channel)
    model = simulate_naive if naive else simulate
    T_ego_from_radar = None if mount is None else T_from_mount(mount)
    if tables:
        check_table_set_name(tables)
    nusc = open_nuscenes(dataroot, version)
    out_root = Path(out) if out else Path(dataroot)
    if out_root.resolve() == Path(dataroot).resolve():  # checked now: the sweeps would be written first
        check_sim_channel_target(dataroot, version, channel,
                                 None if tables is None else tables or table_set_name(version, channel),
                                 (s["channel"] for s in nusc.sensor))
    jobs = []
    for tok in nuscenes_src.lidar_tokens(nusc):
        sd = nusc.get("sample_data", tok)
        if key_frames_only and not sd["is_key_frame"]:
            continue
        split = "samples" if sd["is_key_frame"] else "sweeps"
        name = nuscenes_src.sim_file_name(sd["filename"])
        jobs.append(FrameJob(
            key=name,
            pcd_path=out_root / split / channel / name,
            provenance_path=out_root / split / f"{channel}_PROVENANCE" / (name[: -len(".pcd")] + ".npy"),
            payload=tok,
        ))
    all_jobs = jobs
    jobs = select_shard(jobs, shard)
    ref_wh = cfg.density.reference_wh
    settings = {"version": __version__, "table_version": version, "config": cfg.to_dict()}
    if mount is not None:  # only when set: a default run keeps the fingerprint it always had
        settings["mount"] = [float(v) for v in mount]
    if naive:  # a naive run into a channel folder of the radar model (or back) is another run, never a resume
        settings["model"] = "naive"
    check_fingerprint(out_root, f"{channel}_{RUN_FILE}", settings, overwrite, "simradar nuscenes")
    for split in ("samples", "sweeps"):
        for sub in (channel, f"{channel}_PROVENANCE"):
            remove_stale_temps(out_root / split / sub)

    def work(job: FrameJob) -> dict:
        frame = nuscenes_src.load_frame(nusc, job.payload, ref_wh, T_ego_from_radar,
                               static_map_voxel_m=0.0 if naive else cfg.detection.static_map_voxel_m)
        res = model(frame.lidar, frame.T_radar_from_lidar, frame.ego, frame.view, cfg, sweep_rng(cfg.seed, job.key))
        write_frame(job, res)
        return frame_summary(res.provenance)

    with Timer() as t:
        summaries, skipped = run_jobs(jobs, work, workers, overwrite, "simradar nuscenes", progress=progress)
    figures = summarise(list(summaries.values()), ref_wh, t.seconds, len(skipped))
    meta = {
        "tool": "simradar nuscenes", "version": __version__, "dataroot": str(Path(dataroot).resolve()),
        "table_version": version, "shard": list(shard), "sweeps_all_shards": len(all_jobs),
        "frame": "RADAR_FRONT sensor frame" if mount is None else f"radar at --mount {list(mount)} (ego frame)",
        "model": "naive pseudo-radar" if naive else "simradar", "channel": channel,
        "seed": cfg.seed, "options": {"key_frames_only": bool(key_frames_only), "workers": workers},
        "config": cfg.to_dict(), "summary": figures,
    }
    meta_path = out_root / f"{channel}_{meta_name(shard)}"
    folders = [out_root]
    if tables is not None and out_root.resolve() == Path(dataroot).resolve() and all(
            j.pcd_path.is_file() for j in all_jobs):

        files = {j.payload: str(j.pcd_path.relative_to(out_root)) for j in all_jobs}
        derived = tables or table_set_name(version, channel)
        folders.append(write_sim_channel_tables(dataroot, version, files, derived=derived, channel=channel,
                                                T_ego_from_radar=T_ego_from_radar))
        meta["tables"] = folders[-1].name
    write_meta(meta_path, meta)
    return Summary(len(jobs), tuple(folders), figures, (meta_path,))
