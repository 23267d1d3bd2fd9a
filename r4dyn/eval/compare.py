"""``r4dyn eval A --compare B [C ...]``: several checkpoints in one table, with relative improvements over A.

Entries: a checkpoint file or run directory (evaluated with :func:`r4dyn.eval.run.evaluate`, its own outputs
written to ``OUT/<name>/`` by :func:`r4dyn.eval.run.write_outputs`) or an existing ``metrics.json`` written by
``r4dyn eval`` (read back with :func:`r4dyn.eval.results.read_results`, not re-evaluated). The first entry is the
baseline.

Entry names (:func:`entry_names`): the checkpoint file's stem, the run directory's name, or for a metrics.json the
name stored in it. Names that occur more than once are replaced by the name of the nearest ancestor folder that is
not a generic one (``checkpoints``, ``eval``, ``compare``, ``viz``), e.g. ``runA/checkpoints/last.ckpt`` ->
``runA``; names still equal then get ``-2``, ``-3``, ... in entry order.

Relative improvements: :func:`r4dyn.eval.results.relative_improvement` (in %, positive = better).

Outputs in ``OUT`` (atomic writes):

* ``compare.md``: the seven-metric headline table (all points, with the AbsRel improvement over the baseline), the
  class table (subset 'all', the 10 groups x AbsRel, SqRel, RMSE, RMSElog, δ<1.25, non-baseline cells with
  ``(+x.x %)``) and the conditions table (group 'All', AbsRel of all / day-clear / rain / night);
* ``compare.json``: a results set (:mod:`r4dyn.eval.results`), every entry's ``info`` holding ``source`` and
  ``evaluated``;
* ``classes.png``: AbsRel per class group, one bar colour per entry.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path

from r4dyn.eval.classes import GROUPS
from r4dyn.eval.metrics import ALL
from r4dyn.eval.report import class_bar_chart
from r4dyn.eval.results import (
    Results,
    class_table,
    condition_table,
    headline_table,
    read_results,
    write_results_set,
)
from r4dyn.eval.run import write_outputs
from simradar.errors import UserError
from simradar.io.atomic import atomic_write_bytes, atomic_write_text
from simradar.io.owned import check_own_files, with_md_fingerprint, with_png_fingerprint

__all__ = ["GENERIC_DIRS", "MEDIAN_MARK", "default_out_dir", "entry_names", "is_metrics_json", "load_metrics_json",
           "marked", "median_scaled", "render_compare", "run_compare", "scaling_note", "write_compare"]

#: Folder names skipped when an ancestor folder names a duplicated entry.
GENERIC_DIRS = frozenset({"checkpoints", "eval", "compare", "viz"})
TABLE_METRICS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "d1")
SUBSETS = ("all", "day-clear", "rain", "night")




def is_metrics_json(path: str | Path) -> bool:
    """Whether an entry is read from a metrics file (an existing ``*.json`` file) instead of being evaluated."""
    p = Path(path)
    return p.is_file() and p.suffix.lower() == ".json"


def load_metrics_json(path: str | Path) -> Results:
    """The :class:`Results` of a metrics.json written by ``r4dyn eval``; UserError (one line, naming the file)
    when it is unreadable or has another layout."""
    try:
        return read_results(path)
    except UserError as exc:
        raise UserError(str(exc)) from None


def _base_name(path: Path, stored: Results | None) -> str:
    if stored is not None:
        return stored.name or path.resolve().parent.name
    p = path.resolve()
    return p.stem if p.is_file() else p.name


def _ancestor_name(path: Path) -> str:
    p = Path(path).resolve()
    for parent in p.parents:
        if parent.name and parent.name not in GENERIC_DIRS:
            return parent.name
    return p.name or "entry"


def entry_names(paths: Sequence[str | Path], stored: Sequence[Results | None] | None = None) -> list[str]:
    """Unique display names of the entries (see the module docstring); ``stored[i]`` is the metrics.json
    result of entry ``i`` (None for a checkpoint)."""
    paths = [Path(p) for p in paths]
    stored = list(stored) if stored is not None else [None] * len(paths)
    base = [_base_name(p, r) for p, r in zip(paths, stored, strict=True)]
    counts = Counter(base)
    named = [_ancestor_name(p) if counts[b] > 1 else b for p, b in zip(paths, base, strict=True)]
    out: list[str] = []
    used: set[str] = set()
    for n in named:
        cand, k = n, 1
        while cand in used:
            k += 1
            cand = f"{n}-{k}"
        used.add(cand)
        out.append(cand)
    return out


def default_out_dir(first: str | Path) -> Path:
    """``<first entry's folder>/compare``: a file's parent folder, or the run directory itself."""
    p = Path(first)
    return (p.parent if p.is_file() else p) / "compare"


#: The paper's mark of a median-scaled row (per-image scale from the ground truth's median; the M* rows of R4Dyn's
#: tables): appended to the names of such entries in every table and chart.
MEDIAN_MARK = " (M*)"


def median_scaled(entry: Results) -> bool | None:
    """Whether an entry was scored with per-image median scaling (None: the entry does not say)."""
    v = entry.info.get("median_scaling")
    return None if v is None else bool(v)


def marked(entries: Sequence[Results]) -> list[Results]:
    """The entries with :data:`MEDIAN_MARK` on the names of the median-scaled ones (for display)."""
    return [e.renamed(e.name + MEDIAN_MARK) if median_scaled(e) else e for e in entries]


def scaling_note(entries: Sequence[Results]) -> str | None:
    """One line when the comparison mixes median-scaled and unscaled entries (their relative improvements then
    compare two protocols: a median-scaled entry is given the true scale per image), else None."""
    scaled = [e.name for e in entries if median_scaled(e)]
    plain = [e.name for e in entries if median_scaled(e) is False]
    if scaled and plain:
        return (f"mixed scaling: {', '.join(scaled)} median-scaled (M*), {', '.join(plain)} not: the improvements "
                "between them compare two protocols (evaluate all with the same --median-scaling)")
    return None


def render_compare(entries: Sequence[Results]) -> str:
    """compare.md: headline, class and conditions tables, improvements relative to the first entry; median-scaled
    entries carry the paper's M* mark, and a comparison that mixes them with unscaled ones says so first."""
    note = scaling_note(entries)
    entries = marked(entries)
    baseline = entries[0].name
    present = [c for c in SUBSETS if any(k[0] == c for e in entries for k in e.metrics)]
    return (f"# Comparison (baseline: {baseline})\n\n"
            + (f"**Warning: {note}.**\n\n" if note else "")
            + f"## All points\n\n{headline_table(entries, baseline=baseline, cars=True)}\n"
            f"## Class-wise depth metrics (subset all)\n\n"
            f"{class_table(entries, GROUPS, TABLE_METRICS, baseline=baseline)}\n"
            f"## Conditions (All points)\n\n{condition_table(entries, present, baseline=baseline)}")


#: The fingerprint of the files r4dyn eval --compare writes.
TOOL = "r4dyn eval --compare"


def write_compare(out_dir: str | Path, entries: Sequence[Results]) -> dict[str, Path]:
    """Write compare.md, compare.json and classes.png into ``out_dir``; returns their paths."""

    if not entries:
        raise ValueError("nothing to compare")
    out = Path(out_dir)
    paths = {"md": out / "compare.md", "json": out / "compare.json", "png": out / "classes.png"}
    check_own_files(paths.values(), "--out", TOOL)  # a user's file of these names is not written over
    out.mkdir(parents=True, exist_ok=True)
    write_results_set(paths["json"], entries, tool=TOOL)
    atomic_write_text(paths["md"], with_md_fingerprint(render_compare(entries), TOOL))
    entries = marked(entries)
    per_group = {e.name: {g: m for (s, g), m in e.metrics.items() if s == "all" and g != ALL} for e in entries}
    counted = [{g: e.count("all", g) for g in (ALL, *GROUPS)} for e in entries]
    same = all(c == counted[0] for c in counted)  # the usual case: every entry scored on the same frames
    where = (f"all {counted[0][ALL][0]} images; n = GT points" if same
             else "the entries were scored on different frames")
    png = class_bar_chart(per_group, "abs_rel", list(GROUPS),
                          points={g: counted[0][g][1] for g in GROUPS} if same else None,
                          title=f"AbsRel per class group ({where}; baseline {entries[0].name})")
    atomic_write_bytes(paths["png"], with_png_fingerprint(png, TOOL))
    return paths


def run_compare(
    sources: Sequence[str | Path],
    out_dir: str | Path | None = None,
    evaluate_fn: Callable[[Path, str], Results] | None = None,
) -> tuple[list[Results], dict[str, Path]]:
    """Read or evaluate every entry, write the per-entry and the comparison outputs; returns (entries, paths).

    ``evaluate_fn(path, name) -> Results`` evaluates a checkpoint entry (e.g. :func:`r4dyn.eval.run.evaluate`
    bound to a dataroot); it may be None only when every entry is a metrics.json. All metrics files are read
    before anything is evaluated, so a bad file fails fast. Paths: ``md``, ``json``, ``png`` of the comparison
    and ``<name>/json`` etc. of each evaluated entry.
    """

    paths_in = [Path(p) for p in sources]
    if not paths_in:
        raise UserError("nothing to compare")
    for p in paths_in:
        if not p.exists():
            raise UserError(f"checkpoint not found: {p}")
    stored: list[Results | None] = [load_metrics_json(p) if is_metrics_json(p) else None for p in paths_in]
    pending = [p for p, got in zip(paths_in, stored, strict=True) if got is None]
    if pending and evaluate_fn is None:
        raise UserError(f"--data is required to evaluate {pending[0]} (only metrics.json entries need no data)")
    names = entry_names(paths_in, stored)
    out = Path(out_dir) if out_dir is not None else default_out_dir(paths_in[0])
    entries: list[Results] = []
    written: dict[str, Path] = {}
    for name, p, got in zip(names, paths_in, stored, strict=True):
        if got is None:
            assert evaluate_fn is not None
            res = evaluate_fn(p, name).renamed(name)
            for k, v in write_outputs(out / name, res).items():
                written[f"{name}/{k}"] = v
            res.info.update({"source": str(p), "evaluated": True})
        else:
            res = got.renamed(name)
            res.info.update({"source": str(p), "evaluated": False})
        entries.append(res)
    written.update(write_compare(out, entries))
    return entries, written
