"""``r4dyn eval A --compare B [C ...]``: several checkpoints in one table, with relative improvements over A.

Entries: a checkpoint file or run directory (evaluated with :func:`r4dyn.eval.run.evaluate`, its own outputs
written to ``OUT/<name>/`` by :func:`r4dyn.eval.run.write_outputs`) or an existing ``metrics.json`` written by
``r4dyn eval`` (read back with :func:`load_metrics_json`, not re-evaluated). The first entry is the baseline.

Entry names (:func:`entry_names`): the checkpoint file's stem, the run directory's name, or for a metrics.json the
``checkpoint`` name stored in it. Names that occur more than once are replaced by the name of the nearest
ancestor folder that is not a generic one (``checkpoints``, ``eval``, ``compare``, ``viz``), e.g.
``runA/checkpoints/last.ckpt`` -> ``runA``; names still equal then get ``-2``, ``-3``, ... in entry order.

Relative improvements follow :func:`r4dyn.eval.report.relative_improvement` (in %, positive = better: errors
``100 (baseline - value) / baseline``, accuracies ``100 (value - baseline) / baseline``).

Outputs in ``OUT`` (atomic writes):

* ``compare.md``: the class table (subset 'all', the 10 groups x abs_rel, sq_rel, rmse, rmse_log, d1, one row
  per entry, non-baseline cells with ``(+x.x%)``) and the conditions table (group 'All', abs_rel of
  all / day-clear / rain / night, with improvements).
* ``compare.json`` (sorted keys)::

    {"names": [...], "baseline": NAME,
     "entries": {NAME: {"source": PATH, "evaluated": bool, <info: preset, images, ...>,
                        "results": {subset: {group: {metric: value | null}}}}},
     "improvements": {NAME (not the baseline): {subset: {group: {metric: percent | null}}}}}

* ``classes.png``: abs_rel per class group, one bar colour per entry.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from r4dyn.eval.classes import GROUPS
from r4dyn.eval.metrics import ALL
from r4dyn.eval.report import class_bar_chart, markdown_table, relative_improvement
from r4dyn.eval.run import nested_results

__all__ = [
    "GENERIC_DIRS",
    "CompareError",
    "Entry",
    "class_rows",
    "compare_document",
    "condition_rows",
    "default_out_dir",
    "entry_names",
    "improvements",
    "is_metrics_json",
    "load_metrics_json",
    "render_compare",
    "results_from_document",
    "run_compare",
    "write_compare",
]

#: Folder names skipped when an ancestor folder names a duplicated entry.
GENERIC_DIRS = frozenset({"checkpoints", "eval", "compare", "viz"})
TABLE_METRICS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "d1")
SUBSETS = ("all", "day-clear", "rain", "night")

Results = dict[tuple[str, str], dict[str, float]]


class CompareError(Exception):
    """A user mistake (unreadable metrics.json, missing data for an entry that must be evaluated)."""


@dataclass(frozen=True)
class Entry:
    """One compared method: its name, where it came from and its ``{(subset, group): {metric: value}}``."""

    name: str
    source: Path
    results: Results
    evaluated: bool
    info: dict[str, Any] = field(default_factory=dict)


def is_metrics_json(path: str | Path) -> bool:
    """Whether an entry is read from a metrics file (an existing ``*.json`` file) instead of being evaluated."""
    p = Path(path)
    return p.is_file() and p.suffix.lower() == ".json"


def _value(v: Any) -> float:
    if v is None:
        return float("nan")
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise TypeError(f"metric value {v!r} is not a number")
    return float(v)


def results_from_document(doc: Any) -> Results:
    """``Results`` from the ``results`` part of a metrics.json document (``null`` -> NaN), sorted by key.

    Raises ValueError when the document does not have the ``{"results": {subset: {group: {metric: value}}}}``
    layout written by :func:`r4dyn.eval.run.write_outputs`.
    """
    if not isinstance(doc, dict) or not isinstance(doc.get("results"), dict):
        raise ValueError("no 'results' object")
    out: Results = {}
    for subset, per_group in doc["results"].items():
        if not isinstance(per_group, dict):
            raise ValueError(f"results[{subset!r}] is not an object")
        for group, metrics in per_group.items():
            if not isinstance(metrics, dict) or not metrics:
                raise ValueError(f"results[{subset!r}][{group!r}] is not a metrics object")
            try:
                out[(str(subset), str(group))] = {str(k): _value(v) for k, v in metrics.items()}
            except TypeError as exc:
                raise ValueError(f"results[{subset!r}][{group!r}]: {exc}") from None
    return dict(sorted(out.items()))


def load_metrics_json(path: str | Path) -> tuple[Results, dict[str, Any]]:
    """(results, info) of a metrics.json written by ``r4dyn eval``; info is the document without ``results``
    and ``counts``. CompareError (one line, naming the file) when it is unreadable or has another layout."""
    p = Path(path)
    try:
        doc = json.loads(p.read_text())
    except FileNotFoundError:
        raise CompareError(f"metrics file not found: {p}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CompareError(f"cannot read metrics file {p}: {exc}".replace("\n", " ")) from None
    try:
        results = results_from_document(doc)
    except ValueError as exc:
        raise CompareError(f"not an r4dyn metrics.json: {p} ({exc})") from None
    info = {k: v for k, v in doc.items() if k not in ("results", "counts")}
    return results, info


def _base_name(path: Path, info: Mapping[str, Any] | None) -> str:
    if info is not None:
        name = info.get("checkpoint")
        if isinstance(name, str) and name:
            return name
        return path.resolve().parent.name
    p = path.resolve()
    return p.stem if p.is_file() else p.name


def _ancestor_name(path: Path) -> str:
    p = Path(path).resolve()
    for parent in p.parents:
        if parent.name and parent.name not in GENERIC_DIRS:
            return parent.name
    return p.name or "entry"


def entry_names(paths: Sequence[str | Path], infos: Sequence[Mapping[str, Any] | None] | None = None) -> list[str]:
    """Unique display names of the entries (see the module docstring); ``infos[i]`` is the metrics.json
    info of entry ``i`` (None for a checkpoint)."""
    paths = [Path(p) for p in paths]
    infos = list(infos) if infos is not None else [None] * len(paths)
    base = [_base_name(p, i) for p, i in zip(paths, infos, strict=True)]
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


def class_rows(entries: Mapping[str, Results], subset: str = "all") -> dict[str, dict[str, dict[str, float]]]:
    """``{name: {group: metrics}}`` of one subset (the rows of the class table), in entry order."""
    return {name: {g: m for (s, g), m in res.items() if s == subset} for name, res in entries.items()}


def condition_rows(entries: Mapping[str, Results], group: str = ALL) -> dict[str, dict[str, dict[str, float]]]:
    """``{name: {subset: metrics}}`` of one group (the rows of the conditions table), in entry order."""
    return {name: {s: m for (s, g), m in res.items() if g == group} for name, res in entries.items()}


def improvements(entries: Mapping[str, Results], baseline: str) -> dict[str, Results]:
    """``{name: {(subset, group): {metric: percent}}}`` over the baseline for every other entry (NaN where the
    baseline lacks the key or metric)."""
    if baseline not in entries:
        raise KeyError(f"baseline {baseline!r} not among the entries")
    base = entries[baseline]
    out: dict[str, Results] = {}
    for name, res in entries.items():
        if name == baseline:
            continue
        out[name] = {key: {k: relative_improvement(v, base.get(key, {}).get(k, float("nan")), k)
                           for k, v in m.items()} for key, m in res.items()}
    return out


def render_compare(entries: Mapping[str, Results], baseline: str) -> str:
    """compare.md: the class table and the conditions table, improvements relative to ``baseline``."""
    classes = markdown_table(class_rows(entries), GROUPS, TABLE_METRICS, baseline=baseline)
    conditions = markdown_table(condition_rows(entries), SUBSETS, ("abs_rel",), baseline=baseline)
    return (f"# Comparison (baseline: {baseline})\n\n"
            f"## Class-wise depth metrics (subset all)\n\n{classes}\n"
            f"## Conditions (All points)\n\n{conditions}")


def compare_document(entries: Sequence[Entry]) -> dict[str, Any]:
    """The compare.json object (see the module docstring); the first entry is the baseline."""
    if not entries:
        raise ValueError("nothing to compare")
    by_name = {e.name: e.results for e in entries}
    baseline = entries[0].name
    doc_entries = {}
    for e in entries:
        info = {k: v for k, v in e.info.items() if k not in ("checkpoint", "results", "counts")}
        doc_entries[e.name] = {**info, "source": str(e.source), "evaluated": e.evaluated,
                               "results": nested_results(e.results)}
    return {"names": [e.name for e in entries], "baseline": baseline, "entries": doc_entries,
            "improvements": {n: nested_results(r) for n, r in improvements(by_name, baseline).items()}}


def write_compare(out_dir: str | Path, entries: Sequence[Entry]) -> dict[str, Path]:
    """Write compare.md, compare.json and classes.png into ``out_dir``; returns their paths."""
    from simradar.io.atomic import atomic_write_bytes, atomic_write_text

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"md": out / "compare.md", "json": out / "compare.json", "png": out / "classes.png"}
    by_name = {e.name: e.results for e in entries}
    atomic_write_text(paths["json"], json.dumps(compare_document(entries), indent=2, sort_keys=True) + "\n")
    atomic_write_text(paths["md"], render_compare(by_name, entries[0].name))
    per_group = {n: {g: m for g, m in rows.items() if g != ALL} for n, rows in class_rows(by_name).items()}
    png = class_bar_chart(per_group, "abs_rel", list(GROUPS), title=f"abs_rel per class (baseline {entries[0].name})")
    atomic_write_bytes(paths["png"], png)
    return paths


def run_compare(
    sources: Sequence[str | Path],
    out_dir: str | Path | None = None,
    evaluate_fn: Callable[[Path], tuple[Results, dict[str, Any]]] | None = None,
) -> tuple[list[Entry], dict[str, Path]]:
    """Read or evaluate every entry, write the per-entry and the comparison outputs; returns (entries, paths).

    ``evaluate_fn(path) -> (results, info)`` evaluates a checkpoint entry (e.g. :func:`r4dyn.eval.run.evaluate`
    bound to a dataroot); it may be None only when every entry is a metrics.json. All metrics files are read
    before anything is evaluated, so a bad file fails fast. Paths: ``md``, ``json``, ``png`` of the comparison
    and ``<name>/json`` etc. of each evaluated entry.
    """
    from r4dyn.eval.run import write_outputs

    paths_in = [Path(p) for p in sources]
    if not paths_in:
        raise CompareError("nothing to compare")
    for p in paths_in:
        if not p.exists():
            raise CompareError(f"checkpoint not found: {p}")
    loaded: list[tuple[Results, dict[str, Any]] | None] = [
        load_metrics_json(p) if is_metrics_json(p) else None for p in paths_in]
    pending = [p for p, got in zip(paths_in, loaded, strict=True) if got is None]
    if pending and evaluate_fn is None:
        raise CompareError(f"--data is required to evaluate {pending[0]} (only metrics.json entries need no data)")
    names = entry_names(paths_in, [got[1] if got is not None else None for got in loaded])
    out = Path(out_dir) if out_dir is not None else default_out_dir(paths_in[0])
    entries: list[Entry] = []
    written: dict[str, Path] = {}
    for name, p, got in zip(names, paths_in, loaded, strict=True):
        if got is None:
            assert evaluate_fn is not None
            results, info = evaluate_fn(p)
            for k, v in write_outputs(out / name, name, results, info).items():
                written[f"{name}/{k}"] = v
            info = {k: v for k, v in info.items() if k != "counts"}
            entries.append(Entry(name, p, dict(results), True, info))
        else:
            entries.append(Entry(name, p, got[0], False, got[1]))
    written.update(write_compare(out, entries))
    return entries, written

