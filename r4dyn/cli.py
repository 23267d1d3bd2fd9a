"""`r4dyn` entry point: ``r4dyn train`` (self-supervised depth training on nuScenes), ``r4dyn predict`` (depth of one
image, see :mod:`r4dyn.predict`), ``r4dyn eval`` (class-wise metrics, see :mod:`r4dyn.eval.run`; with
``--compare`` several checkpoints or metrics.json files in one table, see :mod:`r4dyn.eval.compare`),
``r4dyn viz`` (per-frame panel PNGs, see :mod:`r4dyn.viz`) and ``r4dyn --version``.

User errors (missing dataroot or version folder, unknown preset, bad ``--data`` spec or ``--set`` override,
empty training split, unreadable checkpoint; for ``predict`` also a missing or unreadable image, radar file or
calib) print one line ``r4dyn: error: ...`` and exit with status 2.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from r4dyn import __version__
from simradar.cli.common import HelpFormatter
from simradar.errors import UserError, run_with_boundary
from simradar.io.atomic import check_output_dir


def _parse_data(spec: str) -> tuple[str, Path]:
    """'nuscenes:DATAROOT' or 'kitti:ROOT' -> (kind, path)."""
    kind, sep, root = spec.partition(":")
    if not sep or kind not in ("nuscenes", "kitti") or not root:
        raise UserError(f"bad --data spec {spec!r}: expected nuscenes:DATAROOT or kitti:ROOT")
    path = Path(root)
    if not path.is_dir():
        raise UserError(f"dataroot not found: {path}")
    return kind, path


def _pick_version(root: Path, version: str | None) -> str:
    from simradar.io.nuscenes import missing_version_message, table_versions

    if version is not None:
        if not (root / version).is_dir():
            raise UserError(missing_version_message(root, version), root)
        return version
    found = table_versions(root)
    if len(found) == 1:
        return found[0]
    if "v1.0-trainval" in found:
        return "v1.0-trainval"
    raise UserError(f"cannot choose a version in {root} (found {found or 'none'}): pass --version")


def _parse_overrides(items: list[str]) -> dict:
    import yaml

    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise UserError(f"bad --set {item!r}: expected KEY=VALUE")
        try:
            out[key.strip()] = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            raise UserError(f"bad --set {item!r}: the value is not YAML ({str(exc).splitlines()[0]})") from None
    return out


def _train(args: argparse.Namespace) -> int:
    from r4dyn.train import load_checkpoint, train
    from r4dyn.train.checkpoint import require_training_state
    from r4dyn.train.session import run_config, run_validator, training_data

    check_output_dir(args.out)
    kind, root = _parse_data(args.data)
    version = _pick_version(root, args.version) if kind == "nuscenes" else None
    if args.max_steps is not None and args.max_steps < 1:
        raise UserError(f"--max-steps must be >= 1, got {args.max_steps}")
    ckpt = (require_training_state(load_checkpoint(args.resume), args.resume, "resume")
            if args.resume is not None else None)
    if args.fork_from is not None:  # refused before the data is read
        require_training_state(load_checkpoint(args.fork_from), args.fork_from, "fork")
    changes = _parse_overrides(args.set)
    if args.val_every is not None:
        changes["run.val_every"] = args.val_every
    for name, key in (("epochs", "schedule.epochs"), ("batch_size", "optim.batch_size"),
                      ("num_workers", "run.num_workers")):
        if getattr(args, name) is not None:
            changes[key] = getattr(args, name)
    if args.radar_channel is not None:
        changes.update({"data.radar_supervision_channel": args.radar_channel,
                        "data.radar_input_channel": args.radar_channel})
    try:
        cfg = run_config(args.preset, None if ckpt is None else ckpt["config"], changes)
        if cfg.model.pretrained == "imagenet":  # fetch (or find cached) before any data is read; offline: one line
            from r4dyn.models.resnet import imagenet_weights_path

            imagenet_weights_path()
    except (ValueError, TypeError) as exc:
        raise UserError(str(exc)) from None
    try:  # config, detector boxes file, device: fail here with one line, not inside the loop
        dataset = training_data(kind, root, version, cfg, split=args.split)
        lead = int(os.environ.get("RANK", "0")) == 0  # under torchrun only rank 0 speaks
        if args.cache is not None:
            if kind != "nuscenes":
                raise UserError("--cache reads a prepared cache of nuscenes data (built by `r4dyn cache`)")
            from r4dyn.data.prepared import PreparedItems

            dataset = PreparedItems(dataset, args.cache)
        if lead:
            print(f"r4dyn: {dataset.summary()}", file=sys.stderr)
        if args.device is not None:
            import torch

            if torch.device(args.device).type == "cuda" and not torch.cuda.is_available():
                cuda = torch.version.cuda
                raise ValueError(f"--device {args.device}: CUDA is not available"
                                 + ("" if cuda else f" (this torch {torch.__version__} is a CPU-only build)"))
    except (ValueError, FileNotFoundError, RuntimeError) as exc:
        raise UserError(str(exc)) from None
    validator, what = run_validator(kind, root, version, cfg, split=args.val_split,
                                    nusc=getattr(dataset, "nusc", None))
    if cfg.run.val_every > 0 and lead:
        print(f"r4dyn: {'warning: ' if validator is None else ''}{what}", file=sys.stderr)
    if args.fork_from is not None and args.resume is not None:
        raise UserError("--fork-from and --resume exclude each other")
    try:
        result = train(cfg, dataset, args.out, max_steps=args.max_steps, resume=args.resume,
                       progress=not args.quiet, device=args.device, validator=validator, fork_from=args.fork_from)
    except FileNotFoundError as exc:
        raise UserError(str(exc)) from None
    except ValueError as exc:
        if "cannot fork" not in str(exc):
            raise
        raise UserError(str(exc)) from None
    if not lead:
        return 0
    if result["checkpoint"] is None:  # a rerun of a finished run: nothing trained, nothing written
        print(f"r4dyn: step {result['step']}: {args.out} is already trained that far")
    else:
        loss = "n/a" if result["loss"] is None else f"{result['loss']:.4g}"
        print(f"r4dyn: step {result['step']} loss {loss} checkpoint {result['checkpoint']}")
    return 0


def _cache(args: argparse.Namespace) -> int:
    from r4dyn.data import NuScenesDepth
    from r4dyn.data.prepared import check_cache_out, write_cache
    from r4dyn.train.session import run_config
    from simradar.io.atomic import folder_lock
    from simradar.io.owned import refuse_input_overlap

    check_output_dir(args.out)
    kind, root = _parse_data(args.data)
    if kind != "nuscenes":
        raise UserError(f"--data {args.data}: the prepared cache is built from nuscenes data (KITTI: not yet)")
    refuse_input_overlap(args.out, [root], "--out")
    version = _pick_version(root, args.version)
    changes = _parse_overrides(args.set)
    if args.size is not None:
        w, sep, h = args.size.lower().partition("x")
        if not sep or not w.isdigit() or not h.isdigit() or int(w) < 1 or int(h) < 1:
            raise UserError(f"bad --size {args.size!r}: expected WxH in pixels, e.g. 576x320")
        changes["data.size_wh"] = (int(w), int(h))
    if args.radar_channel is not None:
        changes.update({"data.radar_supervision_channel": args.radar_channel,
                        "data.radar_input_channel": args.radar_channel})
    try:
        cfg = run_config(args.preset, None, changes)
        dataset = NuScenesDepth(root, version, split=args.split, spec=cfg.data)
    except (ValueError, FileNotFoundError) as exc:
        raise UserError(str(exc)) from None
    if len(dataset) == 0:
        raise UserError(f"no items in {root} ({version}, split {args.split}: {dataset.summary()})")
    manifest = check_cache_out(dataset, args.out)  # refused before any line of progress
    print(f"r4dyn cache: {dataset.summary()}; preset {cfg.preset}, {cfg.data.size_wh[0]}x{cfg.data.size_wh[1]}",
          file=sys.stderr)

    def progress(done: int, total: int, written: int) -> None:
        if not args.quiet and (done == total or done % 50 == 0):
            print(f"r4dyn cache: {done}/{total} items ({written} written)", file=sys.stderr)

    with folder_lock(args.out, "r4dyn cache"):
        counts = write_cache(dataset, args.out, args.split, progress, manifest=manifest)  # rechecked under the lock
    print(f"r4dyn cache: {counts['items']} items in {args.out} ({counts['written']} written, {counts['kept']} "
          f"already there)")
    return 0


def _data_options(p: argparse.ArgumentParser, data_help: str, channel_help: str, required: bool = False,
                  metavar: str | None = None) -> None:
    """--data, --version and --radar-channel, as every dataset-reading subcommand takes them."""
    p.add_argument("--data", required=required, default=None, metavar=metavar, help=data_help)
    p.add_argument("--version", dest="version", default=None, help="nuScenes version (default: the one present)")
    p.add_argument("--radar-channel", default=None, metavar="CHANNEL", help=channel_help)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="r4dyn", formatter_class=HelpFormatter,
                                     description="R4Dyn: radar-aided self-supervised monocular depth. Train, predict, "
                                                 "evaluate, visualise and export.",
                                     epilog="examples:\n  r4dyn train --preset r4dyn-li --data nuscenes:/data/nuscenes "
                                            "--out runs/li\n  r4dyn eval runs/li --data nuscenes:/data/nuscenes\n"
                                            "  r4dyn predict runs/li frame.jpg --out pred/")
    parser.add_argument("--version", action="version", version=f"r4dyn {__version__}")
    sub = parser.add_subparsers(dest="command")
    t = sub.add_parser("train", help="self-supervised depth training on nuScenes CAM_FRONT (or KITTI raw)",
                       formatter_class=HelpFormatter,
                       description="Train the depth and pose networks with the R4Dyn losses (photometric, smoothness, "
                                   "velocity, radar) from a preset; checkpoints, config.yaml, logs and TensorBoard "
                                   "events go to --out. Config fields: r4dyn/train/config.py TrainConfig.",
                       epilog="examples:\n"
                              "  simradar synth /tmp/synth --scenes 2 --seconds 10 --preset study\n"
                              "  r4dyn train --preset baseline --data nuscenes:/tmp/synth/nuscenes --max-steps 1000 "
                              "--out runs/baseline\n"
                              "  r4dyn train --preset r4dyn-l --data nuscenes:/tmp/synth/nuscenes --fork-from "
                              "runs/baseline/checkpoints/step_0000750.ckpt --out runs/l\n"
                              "  r4dyn train --resume runs/baseline --data nuscenes:/tmp/synth/nuscenes "
                              "--out runs/baseline\n"
                              "  r4dyn train --preset my.yaml --data nuscenes:/data/nuscenes --set 'size_wh=[576,320]' "
                              "--val-every 500 --out runs/mine")
    t.add_argument("--preset", default=None, metavar="NAME|FILE.yaml",
                   help="monodepth2 | baseline | r4dyn-l | r4dyn-li | lidar-supervised | l1..l7 | i1..i6 (paper "
                        "ablations), or a YAML file with 'base: PRESET' and the fields that differ (default baseline: "
                        "image-only with velocity supervision; r4dyn-li is the full method)")
    _data_options(t, "nuscenes:DATAROOT or kitti:ROOT (KITTI raw)",
                  "radar channel of the supervision and the input, e.g. RADAR_FRONT_SIM with --version V-simradar "
                  "(sets radar_supervision_channel and radar_input_channel; default RADAR_FRONT)", required=True)
    t.add_argument("--epochs", type=int, default=None, help="epochs (default: the preset's, 40 as the paper)")
    t.add_argument("--max-steps", type=int, default=None, help="stop after N optimiser steps (default: all epochs)")
    t.add_argument("--split", choices=("train", "val", "all"), default="train",
                   help="scenes to train on (default train; 'all' e.g. for the single real scene in shared/)")
    t.add_argument("--batch-size", type=int, default=None, help="images per step (default: the preset's, 16)")
    t.add_argument("--workers", "--num-workers", dest="num_workers", type=int, default=None,
                   help="data-loading worker processes (default: the preset's)")
    t.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field, value parsed as YAML (e.g. size_wh=[128,64])")
    t.add_argument("--val-every", type=int, default=None, metavar="N",
                   help="every N steps (and at the end) score cfg.run.val_samples val key frames against LiDAR: depth "
                        "scale, AbsRel, d1, |t| against the ego motion, structure (val_log.jsonl, TensorBoard val/, "
                        "one stderr line each); default: the config's val_every (0 = off)")
    t.add_argument("--val-split", choices=("train", "val", "all"), default="val",
                   help="scenes the validation frames come from (default val)")
    t.add_argument("--resume", default=None, help="continue a run exactly: its checkpoint file or run directory")
    t.add_argument("--fork-from", default=None, metavar="CKPT",
                   help="continue another run's checkpoint into --out with this run's config, which may differ "
                        "only in the radar supervision and logging fields (e.g. r4dyn-l from a baseline checkpoint "
                        "at the radar start epoch: the same result as training r4dyn-l from step 0)")
    t.add_argument("--cache", default=None, metavar="DIR",
                   help="read the base items (images at network size, radar maps) from a prepared cache of `r4dyn "
                        "cache` instead of decoding JPEGs and PCDs: the same items, several times faster to load; "
                        "refused when it was built from other data or for other settings")
    t.add_argument("--out", required=True, help="run directory")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.add_argument("--device", default=None,
                   help="cpu, cuda, cuda:1, ... (default: CUDA when available; cuda:LOCAL_RANK under torchrun)")
    c = sub.add_parser("cache", help="a prepared cache of training items at network resolution (read by train --cache)",
                       formatter_class=HelpFormatter,
                       description="Compute once the base items of a nuScenes dataset (the three CAM_FRONT images "
                                   "resized, intrinsics, odometry, radar supervision and input maps, boxes) and write "
                                   "them under --out, one file per sample, keyed by the data settings that decide "
                                   "their bytes; `r4dyn train --cache DIR` then reads them instead of the JPEGs and "
                                   "radar PCDs (augmentation is still drawn per epoch). Resumable: a rerun writes "
                                   "only the missing items.",
                       epilog="examples:\n"
                              "  r4dyn cache --data nuscenes:/data/nuscenes --size 576x320 --out /scratch/c\n"
                              "  r4dyn train --preset r4dyn-li --data nuscenes:/data/nuscenes --cache /scratch/c "
                              "--out runs/li")
    c.add_argument("--preset", default="r4dyn-li", metavar="NAME|FILE.yaml",
                   help="the preset whose data section shapes the items (default r4dyn-li: radar supervision and "
                        "input, whose cache also serves baseline, r4dyn-l and the ablations of the same settings)")
    _data_options(c, "nuscenes:DATAROOT", "radar channel of the supervision and the input (default RADAR_FRONT)",
                  required=True)
    c.add_argument("--split", choices=("train", "val", "all"), default="train", help="scenes to cache (default train)")
    c.add_argument("--size", default=None, metavar="WxH", help="network resolution (default: the preset's, 576x320)")
    c.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field of the data section, value parsed as YAML")
    c.add_argument("--out", required=True, help="cache folder (new, or a cache of the same settings to complete)")
    c.add_argument("--quiet", action="store_true", help="no progress lines")
    p = sub.add_parser("predict", help="depth of images with a trained checkpoint",
                       description="Depth of camera images, written at each image's own resolution (PNG metres x "
                                   "256, float32 .npy metres, a colour preview; optionally the disparity).",
                       epilog="examples:\n  r4dyn predict runs/li frame.jpg --radar sweep.pcd --calib calib.json "
                              "--out pred/\n"
                              "  r4dyn predict runs/baseline samples/CAM_FRONT --save-disp npz --out pred/\n"
                              "  r4dyn predict runs/li --data nuscenes:/data/nuscenes --sample TOKEN --out pred/",
                       formatter_class=HelpFormatter)
    p.add_argument("checkpoint", help="checkpoint file, run directory or exported weights")
    p.add_argument("image", nargs="*", help="camera images or folders of .jpg / .png (any size; resized to the "
                                            "checkpoint's size_wh for the network)")
    p.add_argument("--radar", nargs="+", default=[], metavar="PCD",
                   help="radar PCD files, the current sweep first (radar-input presets; one image only)")
    p.add_argument("--calib", default=None, metavar="JSON",
                   help='{"K": 3x3 at the original image size, "T_cam_from_radar": 4x4} (needed with --radar)')
    p.add_argument("--radar-poses", default=None, metavar="JSON",
                   help='[{"T_world_from_radar": 4x4, "timestamp_us": int}, ...] one per --radar file: the sweeps are '
                        "aligned to the first with ego motion and Doppler, as in training")
    p.add_argument("--resolution", choices=("input", "network"), default="input",
                   help="size of the written depth: the image's own (default) or the network's")
    p.add_argument("--save-disp", choices=("npz", "npy"), default=None,
                   help="also write the disparity 1/depth (<stem>_disp.npz with array 'disp', or .npy)")
    _data_options(p, "with --sample: predict a key frame of this dataroot, its radar input built as in training",
                  "with --sample: radar input channel (default: the checkpoint's)", metavar="nuscenes:ROOT")
    p.add_argument("--sample", default=None, metavar="TOKEN",
                   help="sample token (or CAM_FRONT sample_data token) of the key frame to predict, instead of images")
    p.add_argument("--out", required=True, help="output directory")
    e = sub.add_parser("eval", help="class-wise and per-condition depth metrics of a checkpoint on nuScenes",
                       description="The seven depth metrics on the Monodepth2 protocol (LiDAR GT at the native "
                                   "CAM_FRONT resolution), per class group and condition, of a checkpoint or of a "
                                   "folder of predictions made elsewhere.",
                       epilog="examples:\n  r4dyn eval runs/li --data nuscenes:/data/nuscenes --split val\n"
                              "  r4dyn eval --pred-dir md2_disps --pred-kind disp --data nuscenes:/data/nuscenes\n"
                              "  r4dyn eval runs/baseline --compare runs/li --data nuscenes:/data/nuscenes",
                       formatter_class=HelpFormatter)
    e.add_argument("checkpoint", nargs="?", default=None,
                   help="checkpoint file or run directory (with --compare also a metrics.json); not with --pred-dir")
    e.add_argument("--pred-dir", default=None, metavar="DIR|FILE",
                   help="score the predictions in DIR instead of a checkpoint: one file per key frame named by the "
                        "CAM_FRONT image stem or sample token (r4dyn predict's outputs are read as they are)")
    e.add_argument("--pred-order", default=None, metavar="LIST",
                   help="with --pred-dir FILE.npy|.npz (an (N, H, W) stack, as Monodepth2's --save_pred_disps): "
                        "the image stem or sample token of each map, one per line")
    e.add_argument("--pred-kind", choices=("depth", "disp", "png"), default="depth",
                   help="depth: .npy/.npz metres; disp: .npy/.npz 1/depth (Monodepth2's); png: uint16 metres x 256 "
                        "(default depth)")
    _data_options(e, "nuscenes:DATAROOT (needed unless every entry is a metrics.json)",
                  "radar channel of the input, e.g. RADAR_FRONT for a model trained on RADAR_FRONT_SIM (default: the "
                  "checkpoint's radar_input_channel)")
    e.add_argument("--split", choices=("train", "val", "test", "all"), default="val",
                   help="scenes to evaluate (default val; test: the synthetic world's test scenes)")
    e.add_argument("--max-frames", "--max-samples", dest="max_samples", type=int, default=None,
                   help="evaluate at most N key frames")
    e.add_argument("--compare", nargs="+", default=None, metavar="ENTRY",
                   help="more checkpoints / run dirs / metrics.json files to compare with CHECKPOINT (the baseline)")
    e.add_argument("--median-scaling", choices=("auto", "on", "off"), default="auto",
                   help="per-image median scaling of the predictions (the paper's M* rows); auto = the checkpoint "
                        "config's median_scaling field, with --pred-dir on for disp and off otherwise (default auto)")
    e.add_argument("--out", default=None,
                   help="output directory (default: CHECKPOINT's folder / eval, or / compare with --compare)")
    x = sub.add_parser("export", help="a weights-only copy of a checkpoint (config + depth net) for inference",
                       description="Write the config and depth network of a checkpoint (no optimiser, scheduler or "
                                   "RNG state) to one small file that predict, eval and viz read like a checkpoint.",
                       epilog="examples:\n  r4dyn export runs/li --out li.weights.pt\n"
                              "  r4dyn export runs/li --format onnx --out li.onnx",
                       formatter_class=HelpFormatter)
    x.add_argument("checkpoint", help="checkpoint file or run directory")
    x.add_argument("--out", required=True, help="output file")
    x.add_argument("--with-pose", action="store_true", help="also keep the pose network")
    x.add_argument("--format", choices=("weights", "onnx"), default="weights",
                   help="weights: the file predict / eval / viz read (default); onnx: the depth network as an ONNX "
                        "graph, image (and radar image) in, depth in metres out (r4dyn/onnx_export.py)")
    u = sub.add_parser("upgrade-checkpoint", help="convert a checkpoint of an older r4dyn to the safe layout",
                       description="Checkpoints are read with torch.load(weights_only=True): tensors and plain values "
                                   "only, so a crafted file cannot run code. Older r4dyn stored its RNG state as "
                                   "pickled numpy objects; this writes such a file's content, in the safe layout, to a "
                                   "new file (the old one is not touched). It runs the old file's pickle once: only "
                                   "for files you trust.",
                       epilog="example:\n  r4dyn upgrade-checkpoint runs/old/checkpoints/step_0001000.ckpt "
                              "--out runs/old/checkpoints/step_0001000.safe.ckpt",
                       formatter_class=HelpFormatter)
    u.add_argument("checkpoint", help="checkpoint file or run directory (its last.ckpt)")
    u.add_argument("--out", required=True, help="the new file to write (refused when it exists)")
    v = sub.add_parser("viz", help="per key frame PNG: image | depth | error | radar | radar mask | automask",
                       formatter_class=HelpFormatter,
                       description="One labelled panel grid per key frame: image, depth, AbsRel error against LiDAR, "
                                   "radar input and supervision points, the radar supervision mask and the automask.",
                       epilog="example:\n  r4dyn viz runs/li --data nuscenes:/data/nuscenes --max-frames 8")
    v.add_argument("checkpoint", help="checkpoint file or run directory")
    _data_options(v, "nuscenes:DATAROOT", "radar channel of the panels and the input (default: the checkpoint's)")
    v.add_argument("--split", choices=("train", "val", "test", "all"), default="val",
                   help="scenes to show (default val)")
    v.add_argument("--max-frames", "--max-samples", dest="max_samples", type=int, default=None,
                   help="at most N key frames")
    v.add_argument("--out", default=None, help="output directory (default: CHECKPOINT's folder / viz)")
    v.add_argument("--panel-scale", type=int, default=None, metavar="S",
                   help="integer upscale of the network-size panels, 1..16 (default: panels at least 384 px wide)")
    from r4dyn.transfer.eval_kitti import add_arguments as add_transfer_arguments

    tr = sub.add_parser("transfer", help="the nuScenes -> KITTI transfer study (the paper's table 9)",
                        formatter_class=HelpFormatter,
                        description="Run nuScenes-trained checkpoints on KITTI raw without fine-tuning (image_02 "
                                    "cropped to the nuScenes aspect, simradar pseudo-radar for radar-input "
                                    "checkpoints, velodyne GT <= 80 m); writes OUT/table.md, metrics.json, "
                                    "qualitative.png. The same as `python transfer/eval_kitti.py`; details there.",
                        epilog="examples:\n"
                               "  r4dyn transfer --kitti-root /data/kitti_raw --checkpoints runs/md2 runs/li "
                               "--max-frames 200 --out runs/kitti_transfer\n"
                               "  r4dyn transfer --kitti-root /data/kitti_raw --checkpoints runs/md2 runs/li "
                               "--split eigen_zhou_val --split-dir monodepth2/splits")
    add_transfer_arguments(tr)
    return parser


def _eval_data(args: argparse.Namespace, command: str = "eval") -> tuple[Path, str]:
    """(dataroot, version) of ``--data nuscenes:ROOT`` (UserError when missing or not nuScenes)."""
    if args.data is None:
        raise UserError(f"{command} needs --data nuscenes:DATAROOT")
    kind, root = _parse_data(args.data)
    if kind != "nuscenes":
        raise UserError(f"{command} needs nuscenes data, not {kind}")
    return root, _pick_version(root, args.version)


def _median_flag(value: str) -> bool | None:
    return {"auto": None, "on": True, "off": False}[value]


def _eval_compare(args: argparse.Namespace) -> int:
    from r4dyn.eval.compare import is_metrics_json, run_compare, scaling_note
    from r4dyn.eval.run import evaluate, open_nuscenes

    check_output_dir(args.out)
    sources = [Path(args.checkpoint), *(Path(p) for p in args.compare)]
    for p in sources:
        if not p.exists():
            raise UserError(f"checkpoint not found: {p}")
    pending = [p for p in sources if not is_metrics_json(p)]
    evaluate_fn = None
    if pending:
        if args.data is None:
            raise UserError(f"--data nuscenes:DATAROOT is required to evaluate {pending[0]}")
        root, version = _eval_data(args)
        shared: dict = {}

        def evaluate_fn(path: Path, name: str):
            if "nusc" not in shared:
                shared["nusc"] = open_nuscenes(root, version)
            res = evaluate(path, root, version, split=args.split, max_samples=args.max_samples,
                           median_scaling=_median_flag(args.median_scaling), nusc=shared["nusc"], name=name,
                           progress=True, radar_channel=args.radar_channel)
            print(f"r4dyn: {path}: {res.info['images']} images evaluated", file=sys.stderr)
            return res

    try:
        entries, paths = run_compare(sources, args.out, evaluate_fn)
    except UserError as exc:
        raise UserError(str(exc)) from None
    print(paths["md"].read_text(), end="")
    note = scaling_note(entries)
    if note is not None:
        print(f"r4dyn: warning: {note}", file=sys.stderr)
    print(f"r4dyn: {len(entries)} entries compared (baseline {entries[0].name}) -> {paths['md']}", file=sys.stderr)
    return 0


def _eval(args: argparse.Namespace) -> int:
    from r4dyn.eval.run import check_outputs, evaluate, render_markdown, write_outputs

    if args.max_samples is not None and args.max_samples < 1:
        raise UserError("--max-frames must be >= 1")
    if args.compare:
        if args.checkpoint is None or args.pred_dir is not None:
            raise UserError("--compare needs a CHECKPOINT (or metrics.json) first, and takes no --pred-dir")
        return _eval_compare(args)
    if args.checkpoint is not None and args.pred_dir is None:
        from r4dyn.eval.compare import is_metrics_json

        if is_metrics_json(args.checkpoint):  # scores already computed: only --compare reads them
            raise UserError(f"a metrics.json is not a checkpoint: compare it with others by r4dyn eval "
                            f"{args.checkpoint} --compare ENTRY ...", args.checkpoint)
    root, version = _eval_data(args)
    if args.pred_dir is not None:
        return _eval_pred_dir(args, root, version)
    if args.checkpoint is None:
        raise UserError("eval needs a CHECKPOINT or --pred-dir DIR")
    ckpt = Path(args.checkpoint)
    if not ckpt.exists():
        raise UserError(f"checkpoint not found: {ckpt}")
    out = Path(args.out) if args.out is not None else (ckpt.parent if ckpt.is_file() else ckpt) / "eval"
    check_output_dir(out)
    check_outputs(out)  # before the evaluation: a user's file of an output's name is not written over
    try:
        results = evaluate(ckpt, root, version, split=args.split, max_samples=args.max_samples,
                           median_scaling=_median_flag(args.median_scaling), progress=True,
                           radar_channel=args.radar_channel)
    except UserError as exc:
        raise UserError(str(exc)) from None
    paths = write_outputs(out, results)
    print(render_markdown(results), end="")
    print(f"r4dyn: {results.info['images']} images evaluated -> {paths['json']}", file=sys.stderr)
    return 0


def _eval_pred_dir(args: argparse.Namespace, root: Path, version: str) -> int:
    from r4dyn.eval.external import evaluate_predictions
    from r4dyn.eval.run import check_outputs, render_markdown, write_outputs

    if args.checkpoint is not None:
        raise UserError("give a CHECKPOINT or --pred-dir, not both")
    src = Path(args.pred_dir)
    out = Path(args.out) if args.out is not None else (src.parent / f"{src.stem}_eval" if src.is_file()
                                                        else src / "eval")
    check_output_dir(out)
    check_outputs(out)  # before the evaluation: a user's file of an output's name is not written over
    results = evaluate_predictions(args.pred_dir, args.pred_kind, root, version, split=args.split,
                                   max_samples=args.max_samples, median_scaling=_median_flag(args.median_scaling),
                                   progress=True, order=args.pred_order)
    paths = write_outputs(out, results)
    print(render_markdown(results), end="")
    print(f"r4dyn: {results.info['images']} images evaluated -> {paths['json']}", file=sys.stderr)
    return 0


#: Largest --panel-scale: 16 x a 576x320 network is a 9216x5120 panel, six of them about 0.85 GB; beyond, the grid
#: outgrows memory (100000 asked numpy for 1.3 PiB).
MAX_PANEL_SCALE = 16


def _viz(args: argparse.Namespace) -> int:
    from r4dyn.viz import visualize

    if args.max_samples is not None and args.max_samples < 1:
        raise UserError("--max-frames must be >= 1")
    if args.panel_scale is not None and not 1 <= args.panel_scale <= MAX_PANEL_SCALE:
        raise UserError(f"--panel-scale must be between 1 and {MAX_PANEL_SCALE} (an integer upscale of the "
                        f"network-size panels), got {args.panel_scale}")
    check_output_dir(args.out)
    root, version = _eval_data(args, "viz")
    ckpt = Path(args.checkpoint)
    if not ckpt.exists():
        raise UserError(f"checkpoint not found: {ckpt}")
    try:
        paths = visualize(ckpt, root, version, split=args.split, max_samples=args.max_samples, out_dir=args.out,
                          warn=lambda msg: print(msg, file=sys.stderr), progress=True, scale=args.panel_scale,
                          radar_channel=args.radar_channel)
    except UserError as exc:
        raise UserError(str(exc)) from None
    print(f"r4dyn: {len(paths)} frames -> {paths[0].parent}")
    return 0


def _export(args: argparse.Namespace) -> int:
    from r4dyn.train.checkpoint import export_weights

    src = Path(args.checkpoint)
    if args.format == "onnx":
        from r4dyn.onnx_export import export_onnx

        if args.with_pose:
            raise UserError("--with-pose: the ONNX graph is the depth network only")
        if Path(args.out).exists():  # a graph is not a file we fingerprint: never write over an existing path
            raise UserError(f"--out {args.out} exists: it is not overwritten (choose another path)")
        out = export_onnx(src, args.out)
        print(f"r4dyn: exported the depth network as ONNX: {out} ({out.stat().st_size / 1e6:.1f} MB)")
        return 0
    out = export_weights(src, args.out, with_pose=args.with_pose)
    if src.is_file() or (src / "checkpoints" / "last.ckpt").is_file():
        size = src.stat().st_size if src.is_file() else (src / "checkpoints" / "last.ckpt").stat().st_size
        print(f"r4dyn: exported {out} ({out.stat().st_size / 1e6:.1f} MB, from {size / 1e6:.1f} MB)")
    else:  # a Monodepth2 model folder
        print(f"r4dyn: exported {out} ({out.stat().st_size / 1e6:.1f} MB, from the Monodepth2 folder {src})")
    return 0


def _upgrade(args: argparse.Namespace) -> int:
    from r4dyn.train.checkpoint import upgrade_checkpoint

    out = upgrade_checkpoint(args.checkpoint, args.out)
    print(f"r4dyn: {args.checkpoint}: " + (f"written in the safe layout to {out}" if out is not None
                                           else "already loads safely, nothing written"))
    return 0


def _predict(args: argparse.Namespace) -> int:
    from r4dyn.predict import image_files, predict, predict_many

    warn = lambda msg: print(msg, file=sys.stderr)  # noqa: E731
    check_output_dir(args.out)
    if args.sample is not None:
        from r4dyn.predict import predict_sample

        if args.image or args.radar or args.calib or args.radar_poses:
            raise UserError("--sample predicts a dataset key frame: give no images, --radar, --radar-poses or --calib")
        root, version = _eval_data(args, "predict --sample")
        res = predict_sample(args.checkpoint, root, version, args.sample, args.out, resolution=args.resolution,
                             save_disp=args.save_disp, radar_channel=args.radar_channel)
        d = res.depth
        print(f"r4dyn: depth {d.shape[1]}x{d.shape[0]} {d.min():.2f}..{d.max():.2f} m, {res.radar_points} radar "
              f"pixels -> {res.paths['png']}")
        return 0
    if not args.image:
        raise UserError("predict needs images (files or folders) or --data nuscenes:ROOT --sample TOKEN")
    single = len(args.image) == 1 and not Path(args.image[0]).is_dir()
    if not single:
        if args.radar:
            raise UserError("--radar takes one image; give the images one by one")
        from simradar.progress import Progress

        files = image_files(args.image)
        with Progress(len(files), "r4dyn predict", "image") as bar:
            res = predict_many(args.checkpoint, args.image, args.out, warn=warn, resolution=args.resolution,
                               save_disp=args.save_disp, progress=lambda i, n, f: bar.update())
        print(f"r4dyn: {len(res)} depth maps -> {Path(args.out)}")
        return 0
    res = predict(args.checkpoint, args.image[0], args.out, radar=args.radar, calib=args.calib, warn=warn,
                  resolution=args.resolution, save_disp=args.save_disp, radar_poses=args.radar_poses)
    d = res.depth
    print(f"r4dyn: depth {d.shape[1]}x{d.shape[0]} {d.min():.2f}..{d.max():.2f} m -> {res.paths['png']}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_usage(sys.stderr)
        print("r4dyn: error: a command is required (train, predict, eval, viz, export, cache, transfer)",
              file=sys.stderr)
        return 2
    if args.command == "transfer":
        from r4dyn.transfer.eval_kitti import INTERRUPTED
        from r4dyn.transfer.eval_kitti import run as run_transfer

        def transfer() -> int:
            check_output_dir(args.out)  # before the whole study, not at its first write
            return run_transfer(args)

        return run_with_boundary("r4dyn transfer", transfer, interrupted=INTERRUPTED)
    handlers = {"predict": _predict, "eval": _eval, "train": _train, "viz": _viz, "export": _export,
                "upgrade-checkpoint": _upgrade, "cache": _cache}
    return run_with_boundary("r4dyn", lambda: handlers[args.command](args), interrupted=INTERRUPTED_LINES[args.command])


#: The Ctrl-C line of each command (exit 130). Every file is written to a temporary name and renamed, so what an
#: interrupted command leaves is whole; train's rerun continues from its last checkpoint.
INTERRUPTED_LINES = {
    "train": "interrupted inside a step (a second Ctrl-C): no checkpoint of that step; the same command resumes "
             "from the last checkpoint written, if any",
    "cache": "interrupted; the items already written are kept, rerun the same command to complete the cache",
    "predict": "interrupted; the depth maps already written are kept",
    "eval": "interrupted; its files are written whole or not at all: rerun it",
    "viz": "interrupted; the panels already written are kept",
    "export": "interrupted; its file is written whole or not at all: rerun it",
    "upgrade-checkpoint": "interrupted; the new file is written whole or not at all: rerun it",
}


if __name__ == "__main__":
    sys.exit(main())
