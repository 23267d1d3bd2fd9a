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
import sys
from pathlib import Path

from r4dyn import __version__
from simradar.errors import UserError, os_error_line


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
    if version is not None:
        if not (root / version).is_dir():
            raise UserError(f"version folder not found: {root / version}")
        return version
    found = sorted(p.name for p in root.glob("v1.0-*") if p.is_dir())
    if len(found) == 1:
        return found[0]
    if "v1.0-trainval" in found:
        return "v1.0-trainval"
    raise UserError(f"cannot choose a version in {root} (found {found or 'none'}): pass --version")


#: Config fields a resumed run may change (how long and how it logs, not what it trains).
RESUME_FIELDS = frozenset({"epochs", "num_workers", "checkpoint_every", "keep_last", "log_every", "image_every",
                           "val_every", "val_samples", "tensorboard", "notes"})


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
    from r4dyn.data import NuScenesDepth
    from r4dyn.train import TrainConfig, load_checkpoint, load_preset, train

    kind, root = _parse_data(args.data)
    version = _pick_version(root, args.version) if kind == "nuscenes" else None
    if args.max_steps is not None and args.max_steps < 1:
        raise UserError(f"--max-steps must be >= 1, got {args.max_steps}")
    ckpt = load_checkpoint(args.resume) if args.resume is not None else None
    if ckpt is not None and "optimizer" not in ckpt:
        raise UserError(f"{args.resume} holds exported weights, not a training state: training cannot resume from it")
    try:
        if ckpt is not None:
            cfg = TrainConfig.from_dict(ckpt["config"])
            if args.preset is not None and args.preset != cfg.preset:
                raise UserError(f"--preset {args.preset} does not match the checkpoint's preset {cfg.preset}")
        else:
            cfg = load_preset(args.preset or "baseline")
        changes = _parse_overrides(args.set)
        if args.val_every is not None:
            changes["val_every"] = args.val_every
        for name in ("epochs", "batch_size", "num_workers"):
            if getattr(args, name) is not None:
                changes[name] = getattr(args, name)
        if ckpt is not None:
            fixed = sorted(k for k in changes if k not in RESUME_FIELDS and changes[k] != getattr(cfg, k, None))
            if fixed:
                raise UserError(f"--resume continues the checkpoint's run: {', '.join(fixed)} cannot change (the "
                                f"networks and the data were built for the stored values); start a new run, or fork "
                                f"with --fork-from")
        cfg = cfg.replace(**changes)
        if cfg.pretrained == "imagenet":  # fetch (or find cached) before any data is read; offline: one line
            from r4dyn.models.resnet import imagenet_weights_path

            imagenet_weights_path()
    except (ValueError, TypeError) as exc:
        raise UserError(str(exc)) from None
    from r4dyn.data.spec import data_spec
    from r4dyn.train.loop import check_dataset

    try:  # config, detector boxes file, device: fail here with one line, not inside the loop
        cfg.check_runnable()
        if kind == "kitti":
            from r4dyn.data import KittiDepth

            if cfg.radar_supervision or cfg.lidar_supervision:
                raise UserError("KITTI has no radar or LiDAR supervision: those presets need nuscenes data")
            dataset = KittiDepth(root, data_spec(cfg))
        else:
            dataset = NuScenesDepth(root, version, split=args.split, spec=data_spec(cfg))
        print(f"r4dyn: {dataset.summary()}", file=sys.stderr)
        if len(dataset) == 0:
            raise UserError(f"no training items in {root} ({version or kind}, split {args.split})")
        check_dataset(dataset, cfg)
        if args.device is not None:
            import torch

            if torch.device(args.device).type == "cuda" and not torch.cuda.is_available():
                cuda = torch.version.cuda
                raise ValueError(f"--device {args.device}: CUDA is not available"
                                 + ("" if cuda else f" (this torch {torch.__version__} is a CPU-only build)"))
    except (ValueError, FileNotFoundError, RuntimeError) as exc:
        raise UserError(str(exc)) from None
    validator = None
    if cfg.val_every > 0:
        if kind != "nuscenes":
            print("r4dyn: warning: --val-every needs nuscenes data (LiDAR ground truth); no validation",
                  file=sys.stderr)
        else:
            from r4dyn.train.validate import Validator

            validator = Validator.from_nuscenes(root, version, cfg, nusc=dataset.nusc, split=args.val_split)
            if validator is None:
                print(f"r4dyn: warning: split {args.val_split} has no key frame with LiDAR: no validation",
                      file=sys.stderr)
            else:
                print(f"r4dyn: validation every {cfg.val_every} steps on {len(validator)} {args.val_split} key frames",
                      file=sys.stderr)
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
    print(f"r4dyn: step {result['step']} loss {result['loss']} checkpoint {result['checkpoint']}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="r4dyn", description="R4Dyn training and single-image depth prediction.")
    parser.add_argument("--version", action="version", version=f"r4dyn {__version__}")
    sub = parser.add_subparsers(dest="command")
    t = sub.add_parser("train", help="self-supervised depth training on nuScenes CAM_FRONT")
    t.add_argument("--preset", default=None, metavar="NAME|FILE.yaml",
                   help="monodepth2 | baseline | r4dyn-l | r4dyn-li | lidar-supervised | l1..l7 | i1..i6 (paper "
                        "ablations), or a YAML file with 'base: PRESET' and the fields that differ (default baseline)")
    t.add_argument("--data", required=True, help="nuscenes:DATAROOT or kitti:ROOT (KITTI raw)")
    t.add_argument("--version", dest="version", default=None, help="nuScenes version (default: the one present)")
    t.add_argument("--epochs", type=int, default=None)
    t.add_argument("--max-steps", type=int, default=None)
    t.add_argument("--split", choices=("train", "val", "all"), default="train",
                   help="scenes to train on (default train; 'all' e.g. for the single real scene in shared/)")
    t.add_argument("--batch-size", type=int, default=None)
    t.add_argument("--num-workers", type=int, default=None)
    t.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field, value parsed as YAML (e.g. size_wh=[128,64])")
    t.add_argument("--val-every", type=int, default=None, metavar="N",
                   help="every N steps (and at the end) score cfg.val_samples val key frames against LiDAR: depth "
                        "scale, AbsRel, d1, |t| against the ego motion, structure (val_log.jsonl, TensorBoard val/, "
                        "one stderr line each); default: the config's val_every (0 = off)")
    t.add_argument("--val-split", choices=("train", "val", "all"), default="val",
                   help="scenes the validation frames come from (default val)")
    t.add_argument("--resume", default=None, help="checkpoint file or run directory")
    t.add_argument("--fork-from", default=None, metavar="CKPT",
                   help="continue another run's checkpoint into --out with this run's config, which may differ "
                        "only in the radar supervision and logging fields (e.g. r4dyn-l from a baseline checkpoint "
                        "at the radar start epoch: the same result as training r4dyn-l from step 0)")
    t.add_argument("--out", required=True, help="run directory")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.add_argument("--device", default=None,
                   help="cpu, cuda, cuda:1, ... (default: CUDA when available; cuda:LOCAL_RANK under torchrun)")
    p = sub.add_parser("predict", help="depth of one image with a trained checkpoint")
    p.add_argument("checkpoint", help="checkpoint file or run directory")
    p.add_argument("image", help="camera image (any size; resized to the checkpoint's size_wh)")
    p.add_argument("--radar", nargs="+", default=[], metavar="PCD",
                   help="radar PCD files, the current sweep first (radar-input presets)")
    p.add_argument("--calib", default=None, metavar="JSON",
                   help='{"K": 3x3 at the original image size, "T_cam_from_radar": 4x4} (needed with --radar)')
    p.add_argument("--out", required=True, help="output directory")
    e = sub.add_parser("eval", help="class-wise and per-condition depth metrics of a checkpoint on nuScenes")
    e.add_argument("checkpoint", help="checkpoint file or run directory (with --compare also a metrics.json)")
    e.add_argument("--data", default=None,
                   help="nuscenes:DATAROOT (needed unless every entry is a metrics.json)")
    e.add_argument("--version", dest="version", default=None, help="nuScenes version (default: the one present)")
    e.add_argument("--split", choices=("train", "val", "all"), default="val", help="scenes to evaluate (default val)")
    e.add_argument("--max-samples", type=int, default=None, help="evaluate at most N samples")
    e.add_argument("--compare", nargs="+", default=None, metavar="ENTRY",
                   help="more checkpoints / run dirs / metrics.json files to compare with CHECKPOINT (the baseline)")
    e.add_argument("--median-scaling", choices=("auto", "on", "off"), default="auto",
                   help="per-image median scaling of the predictions (the paper's M* rows); auto = the checkpoint "
                        "config's median_scaling field (default auto)")
    e.add_argument("--out", default=None,
                   help="output directory (default: CHECKPOINT's folder / eval, or / compare with --compare)")
    x = sub.add_parser("export", help="a weights-only copy of a checkpoint (config + depth net) for inference",
                       description="Write the config and depth network of a checkpoint (no optimiser, scheduler or "
                                   "RNG state) to one small file that predict, eval and viz read like a checkpoint.",
                       epilog="example:\n  r4dyn export runs/li --out li.weights.pt",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    x.add_argument("checkpoint", help="checkpoint file or run directory")
    x.add_argument("--out", required=True, help="output file")
    x.add_argument("--with-pose", action="store_true", help="also keep the pose network")
    v = sub.add_parser("viz", help="per key frame PNG: image | depth | error | radar | radar mask | automask")
    v.add_argument("checkpoint", help="checkpoint file or run directory")
    v.add_argument("--data", default=None, help="nuscenes:DATAROOT")
    v.add_argument("--version", dest="version", default=None, help="nuScenes version (default: the one present)")
    v.add_argument("--split", choices=("train", "val", "all"), default="val", help="scenes to show (default val)")
    v.add_argument("--max-samples", type=int, default=None, help="at most N key frames")
    v.add_argument("--out", default=None, help="output directory (default: CHECKPOINT's folder / viz)")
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
    from r4dyn.eval.compare import is_metrics_json, run_compare
    from r4dyn.eval.run import evaluate, open_nuscenes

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
                           median_scaling=_median_flag(args.median_scaling), nusc=shared["nusc"], name=name)
            print(f"r4dyn: {path}: {res.info['images']} images evaluated", file=sys.stderr)
            return res

    try:
        entries, paths = run_compare(sources, args.out, evaluate_fn)
    except UserError as exc:
        raise UserError(str(exc)) from None
    print(paths["md"].read_text(), end="")
    print(f"r4dyn: {len(entries)} entries compared (baseline {entries[0].name}) -> {paths['md']}", file=sys.stderr)
    return 0


def _eval(args: argparse.Namespace) -> int:
    from r4dyn.eval.run import evaluate, render_markdown, write_outputs

    if args.max_samples is not None and args.max_samples < 1:
        raise UserError("--max-samples must be >= 1")
    if args.compare:
        return _eval_compare(args)
    root, version = _eval_data(args)
    ckpt = Path(args.checkpoint)
    if not ckpt.exists():
        raise UserError(f"checkpoint not found: {ckpt}")
    try:
        results = evaluate(ckpt, root, version, split=args.split, max_samples=args.max_samples,
                           median_scaling=_median_flag(args.median_scaling))
    except UserError as exc:
        raise UserError(str(exc)) from None
    out = Path(args.out) if args.out is not None else (ckpt.parent if ckpt.is_file() else ckpt) / "eval"
    paths = write_outputs(out, results)
    print(render_markdown(results), end="")
    print(f"r4dyn: {results.info['images']} images evaluated -> {paths['json']}", file=sys.stderr)
    return 0


def _viz(args: argparse.Namespace) -> int:
    from r4dyn.viz import visualize

    if args.max_samples is not None and args.max_samples < 1:
        raise UserError("--max-samples must be >= 1")
    root, version = _eval_data(args, "viz")
    ckpt = Path(args.checkpoint)
    if not ckpt.exists():
        raise UserError(f"checkpoint not found: {ckpt}")
    try:
        paths = visualize(ckpt, root, version, split=args.split, max_samples=args.max_samples, out_dir=args.out,
                          warn=lambda msg: print(msg, file=sys.stderr))
    except UserError as exc:
        raise UserError(str(exc)) from None
    print(f"r4dyn: {len(paths)} frames -> {paths[0].parent}")
    return 0


def _export(args: argparse.Namespace) -> int:
    from r4dyn.train.checkpoint import export_weights

    src = Path(args.checkpoint)
    out = export_weights(src, args.out, with_pose=args.with_pose)
    size = src.stat().st_size if src.is_file() else (src / "checkpoints" / "last.ckpt").stat().st_size
    print(f"r4dyn: exported {out} ({out.stat().st_size / 1e6:.1f} MB, from {size / 1e6:.1f} MB)")
    return 0


def _predict(args: argparse.Namespace) -> int:
    from r4dyn.predict import predict

    try:
        res = predict(args.checkpoint, args.image, args.out, radar=args.radar, calib=args.calib,
                      warn=lambda msg: print(msg, file=sys.stderr))
    except UserError as exc:
        raise UserError(str(exc)) from None
    d = res.depth
    print(f"r4dyn: depth {d.shape[1]}x{d.shape[0]} {d.min():.2f}..{d.max():.2f} m -> {res.paths['png']}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_usage(sys.stderr)
        print("r4dyn: error: a command is required (train, predict, eval, viz, export)", file=sys.stderr)
        return 2
    handlers = {"predict": _predict, "eval": _eval, "train": _train, "viz": _viz, "export": _export}
    try:
        return handlers[args.command](args)
    except UserError as exc:
        print(f"r4dyn: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        line = os_error_line(exc)
        if line is None:
            raise
        print(f"r4dyn: error: {line}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
