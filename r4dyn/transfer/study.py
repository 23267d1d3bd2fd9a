"""The whole nuScenes -> KITTI transfer study behind ``python transfer/eval_kitti.py`` (see that script).

Steps: select frames (`transfer.frames`), load checkpoints, provide pseudo-radar for the radar-input ones
(``--radar-dir`` or `transfer.radar.ensure_pseudo_radar` into ``OUT/radar/<setting>/``), evaluate every
checkpoint (`transfer.run.evaluate_model`), write ``OUT/table.md``, ``OUT/metrics.json``, ``OUT/qualitative.png``
and, with a sweep, ``OUT/sweep.{json,md,png}`` (`transfer.sweep`). Every output is written atomically.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from r4dyn.data.kitti import radar_dir_for
from r4dyn.eval.results import write_results_set
from r4dyn.transfer.figure import figure_tokens, qualitative_png
from r4dyn.transfer.frames import parse_split_lines, select_frames, split_file, subsample, usable_frames
from r4dyn.transfer.radar import config_from_meta, default_config, ensure_pseudo_radar, knob_value, setting_name
from r4dyn.transfer.run import (
    CARS,
    Model,
    PredictFn,
    evaluate_model,
    load_models,
    markdown_rows,
)
from r4dyn.transfer.sweep import run_sweep, sweep_json, sweep_markdown, sweep_png
from simradar.config import SimConfig
from simradar.errors import UserError
from simradar.io.atomic import atomic_write_bytes, atomic_write_text
from simradar.io.owned import check_own_files, refuse_input_overlap, with_md_fingerprint, with_png_fingerprint

__all__ = ["StudyOptions", "run_study"]

PredictFactory = Callable[[Model], PredictFn]
GT_CACHE_MAX_FRAMES = 200  # GT is kept in memory between checkpoints up to this many frames (~2 MB each)


@dataclass
class StudyOptions:
    """What the command line asks for (see ``transfer/eval_kitti.py --help``)."""

    kitti_root: Path
    checkpoints: list[Path]
    out: Path
    files: Path | None = None
    split: str | None = None
    split_dir: Path | None = None
    max_frames: int | None = None
    density: float | None = None
    ghosts: float | None = None
    see_through: float | None = None
    seed: int = 0
    radar_dir: Path | None = None
    sweep: dict[str, list[float]] = field(default_factory=dict)
    figure: int = 3
    workers: int = 1
    progress: bool = False  # a bar on a terminal, a line every 30 s in a log, per model


def _log(msg: str) -> None:
    print(f"eval_kitti: {msg}", file=sys.stderr)


def _frames(opts: StudyOptions):
    try:
        usable = usable_frames(opts.kitti_root)
    except UserError as exc:
        raise UserError(str(exc)) from None
    wanted, selection = None, "all"
    if opts.files is not None or opts.split is not None:
        path = opts.files if opts.files is not None else split_file(opts.split, opts.split_dir)
        try:
            text = Path(path).read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise UserError(f"cannot read frame list {path}: {getattr(exc, 'strerror', None) or exc}") from None
        wanted = parse_split_lines(text, str(path))
        selection = f"split:{opts.split}" if opts.files is None else f"files:{path}"
    frames, missing = select_frames(usable, wanted)
    if missing:
        _log(f"{missing} listed frame(s) not usable (no such drive/frame, or no t-1/t+1/OXTS): skipped")
    frames = subsample(frames, opts.max_frames)
    if not frames:
        raise UserError(f"no usable frames to evaluate under {opts.kitti_root} ({selection})")
    return frames, selection


def _summary(res) -> dict[str, float | None]:
    return {g: res.results.metrics.get(("all", g), {}).get("abs_rel") for g in ("All", CARS)}


#: The fingerprint of the files the transfer study writes, and their names under --out.
TOOL = "transfer/eval_kitti.py"
OUTPUT_NAMES = ("table.md", "metrics.json", "qualitative.png", "sweep.json", "sweep.md", "sweep.png")


def run_study(opts: StudyOptions, predict_factory: PredictFactory | None = None, out=None) -> dict[str, Any]:
    """Run the study and write its outputs; returns {"rows" (one Results per checkpoint), "settings", "paths",
    "sweep"} (sweep None without)."""

    out = out or sys.stdout
    if not Path(opts.kitti_root).is_dir():
        raise UserError(f"KITTI raw root not found: {opts.kitti_root}")
    # before any work: --out never inside an input, and no user file of an output's name is written over
    refuse_input_overlap(opts.out, (opts.kitti_root, opts.radar_dir), "--out", may_hold_inputs=True)
    check_own_files((Path(opts.out) / n for n in OUTPUT_NAMES), "--out", TOOL)
    frames, selection = _frames(opts)
    models = load_models(opts.checkpoints)
    radar_models = [m for m in models if m.radar_input]
    if opts.sweep and not radar_models:
        raise UserError("--sweep needs at least one radar-input checkpoint (e.g. preset r4dyn-li)")
    drives = list({f.drive.name: f.drive for f in frames}.values())
    base = default_config(opts.density, opts.ghosts, opts.see_through, opts.seed)
    radar_base = Path(opts.out) / "radar"

    table_setting: SimConfig | None = base
    radar_root: Path | None = None
    if radar_models:
        if opts.radar_dir is not None:
            if not Path(opts.radar_dir).is_dir():
                raise UserError(f"radar dir not found: {opts.radar_dir}")

            radar_root = Path(opts.radar_dir)
            table_setting = config_from_meta(radar_dir_for(opts.kitti_root, drives[0].path, radar_root) / "meta.json")
        else:
            _log(f"pseudo-radar {setting_name(base)} for {len(drives)} drive(s)")
            radar_root = ensure_pseudo_radar(opts.kitti_root, radar_base, base, drives, opts.workers)

    tokens = figure_tokens([f.token for f in frames], opts.figure)
    gt_cache: dict | None = {} if len(frames) <= GT_CACHE_MAX_FRAMES else None
    rows, images, depths, results = [], {}, {}, {}  # rows: one Results per checkpoint
    for m in models:
        _log(f"{m.name}: {len(frames)} frame(s)")
        fn = predict_factory(m) if predict_factory is not None else None
        res = evaluate_model(m, frames, opts.kitti_root, radar_root if m.radar_input else None, predict_fn=fn,
                             keep=tokens, gt_cache=gt_cache, progress=opts.progress)
        results[m.name] = res
        rows.append(res.results)
        images.update(res.kept_images)
        depths[m.name] = res.kept

    settings = {
        "kitti_root": str(Path(opts.kitti_root).resolve()), "frames": len(frames), "selection": selection,
        "max_frames": opts.max_frames, "radar_dir": None if radar_root is None else str(radar_root),
        "radar_generated": bool(radar_models) and opts.radar_dir is None,
        "density": None if table_setting is None else knob_value(table_setting, "density"),
        "ghosts": None if table_setting is None else knob_value(table_setting, "ghosts"),
        "see_through": None if table_setting is None else knob_value(table_setting, "see-through"),
        "seed": None if table_setting is None else table_setting.seed,
    }
    out_dir = Path(opts.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"table": out_dir / "table.md", "metrics": out_dir / "metrics.json"}
    radar_note = "no radar input"
    if radar_models:
        radar_note = (f"pseudo-radar {setting_name(table_setting)}" if table_setting
                      else f"pseudo-radar from {radar_root}")
    title = (f"## nuScenes -> KITTI transfer (no fine-tuning): {len(frames)} frames, {radar_note}\n\n"
             "'Cars' includes KITTI vans; impr. = improvement over the first row (positive = better).\n\n")
    table = title + markdown_rows(rows)
    atomic_write_text(paths["table"], with_md_fingerprint(table, TOOL))
    write_results_set(paths["metrics"], rows, settings=settings, tool=TOOL)
    print(table, file=out)
    if tokens and images:
        paths["figure"] = out_dir / "qualitative.png"
        atomic_write_bytes(paths["figure"], with_png_fingerprint(qualitative_png(tokens, images, depths), TOOL))

    sweep = None
    if opts.sweep:
        names = [m.name for m in radar_models]

        def evaluate(setting: SimConfig) -> dict[str, dict[str, float | None]]:
            if setting == table_setting and opts.radar_dir is None:
                return {n: _summary(results[n]) for n in names}
            _log(f"sweep: pseudo-radar {setting_name(setting)}")
            root = ensure_pseudo_radar(opts.kitti_root, radar_base, setting, drives, opts.workers)
            res = {}
            for m in radar_models:
                fn = predict_factory(m) if predict_factory is not None else None
                res[m.name] = _summary(evaluate_model(m, frames, opts.kitti_root, root, predict_fn=fn,
                                                      gt_cache=gt_cache))
            return res

        sweep = run_sweep(names, base, opts.sweep, evaluate)
        paths.update({"sweep_json": out_dir / "sweep.json", "sweep_md": out_dir / "sweep.md",
                      "sweep_png": out_dir / "sweep.png"})
        md = "## Pseudo-radar robustness sweep (AbsRel)\n\n" + sweep_markdown(sweep, base)
        atomic_write_text(paths["sweep_json"], sweep_json(base, sweep, TOOL))
        atomic_write_text(paths["sweep_md"], with_md_fingerprint(md, TOOL))
        atomic_write_bytes(paths["sweep_png"], with_png_fingerprint(sweep_png(sweep), TOOL))
        print(md, file=out)
    return {"rows": rows, "settings": settings, "paths": paths, "sweep": sweep}
