"""`simradar nuscenes`: simulate RADAR_FRONT from every LIDAR_TOP sweep of a nuScenes dataroot."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from simradar import __version__
from simradar.cli.common import add_sim_options, sim_config_from_args
from simradar.runner import (
    FrameJob,
    Timer,
    format_summary,
    frame_summary,
    meta_name,
    parse_shard,
    run_jobs,
    select_shard,
    summarise,
    write_frame,
    write_meta,
)

EPILOG = """Writes OUT/samples/RADAR_FRONT_SIM/<LIDAR_TOP file stem>.pcd (sweeps/ for non-key frames), in
the RADAR_FRONT sensor frame of the same sample, plus OUT/samples/RADAR_FRONT_SIM_PROVENANCE/*.npy
(per-point provenance: real / ghost / see-through / clutter) and OUT/RADAR_FRONT_SIM_meta.json.
The dataset's own tables and files are never modified.

examples:
  simradar nuscenes /data/nuscenes --version v1.0-mini
  simradar nuscenes /data/nuscenes --version v1.0-trainval --out /scratch/sim --workers 8 --density 0.06%
"""


def register(sub) -> None:
    p = sub.add_parser("nuscenes", help="simulate RADAR_FRONT from nuScenes LIDAR_TOP sweeps",
                       description=__doc__, epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dataroot", help="nuScenes dataroot (holds samples/, sweeps/ and the table folder)")
    p.add_argument("--version", default="v1.0-mini", help="table folder, e.g. v1.0-trainval (default v1.0-mini)")
    p.add_argument("--out", default=None, help="output root (default: the dataroot itself)")
    p.add_argument("--key-frames-only", action="store_true", help="skip LIDAR_TOP sweeps between samples")
    add_sim_options(p)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from simradar.pipeline import simulate, sweep_rng
    from simradar.sources import nuscenes as src

    cfg = sim_config_from_args(args)
    shard = parse_shard(args.shard)
    nusc = src.open_nuscenes(args.dataroot, args.version)
    out = Path(args.out) if args.out else Path(args.dataroot)
    jobs = []
    for tok in src.lidar_tokens(nusc):
        sd = nusc.get("sample_data", tok)
        if args.key_frames_only and not sd["is_key_frame"]:
            continue
        split = "samples" if sd["is_key_frame"] else "sweeps"
        name = src.sim_file_name(sd["filename"])
        jobs.append(FrameJob(
            key=name,
            pcd_path=out / split / "RADAR_FRONT_SIM" / name,
            provenance_path=out / split / "RADAR_FRONT_SIM_PROVENANCE" / (name[: -len(".pcd")] + ".npy"),
            payload=tok,
        ))
    jobs = select_shard(jobs, shard)
    ref_wh = cfg.density.reference_wh

    def work(job: FrameJob) -> dict:
        frame = src.load_frame(nusc, job.payload, ref_wh)
        res = simulate(frame.lidar, frame.T_radar_from_lidar, frame.ego, frame.view, cfg,
                       sweep_rng(cfg.seed, job.key))
        write_frame(job, res)
        return frame_summary(res.provenance)

    with Timer() as t:
        summaries, skipped = run_jobs(jobs, work, args.workers, args.overwrite, "nuscenes")
    summary = summarise(list(summaries.values()), ref_wh, t.seconds, len(skipped))
    meta = {
        "tool": "simradar nuscenes", "version": __version__, "dataroot": str(Path(args.dataroot).resolve()),
        "table_version": args.version, "shard": list(shard), "frame": "RADAR_FRONT sensor frame",
        "seed": cfg.seed, "options": {"key_frames_only": bool(args.key_frames_only), "workers": args.workers},
        "config": cfg.to_dict(), "summary": summary,
    }
    write_meta(out / f"RADAR_FRONT_SIM_{meta_name(shard)}", meta)
    print(f"simradar nuscenes: {len(jobs)} LIDAR_TOP sweeps -> {out}", file=sys.stderr)
    print(format_summary(summary, cfg.density.density_percent))
    return 0
