"""One results type for every evaluation: ``r4dyn eval``, ``eval --compare``, the KITTI transfer and the studies.

A :class:`Results` is one method on one evaluation set: ``metrics[(subset, group)] = {metric: value}`` (subsets
'all', 'day-clear', 'rain', 'night'; groups 'All', 'Cars', ... of :mod:`r4dyn.eval.classes`; metrics
:data:`r4dyn.eval.metrics.METRICS`), the ``(images, points)`` behind each key, free-form ``info`` (preset,
median scaling, split, structure figures, ...) and, for a mean over seeds, the ``spread`` (sample standard
deviation) of every value.

Naming, everywhere: the keys are ``abs_rel, sq_rel, rmse, rmse_log, d1, d2, d3``; tables print them with
:data:`METRIC_LABELS` (AbsRel, SqRel, RMSE, RMSElog, δ<1.25, δ<1.25², δ<1.25³).

Relative change, one convention everywhere (:func:`relative_improvement`): the *improvement* over a baseline in
percent, positive = better. Errors: ``100 (baseline - value) / baseline``; accuracies (δ):
``100 (value - baseline) / baseline``. A 28 % lower Cars AbsRel is ``+28.0 %``.

Documents (JSON, sorted keys, NaN written as null):

* one result (``metrics.json`` of ``r4dyn eval``)::
    {"format": "r4dyn-results/1", "name": NAME, "info": {...},
     "results": {subset: {group: {metric: value}}}, "counts": {subset: {group: {"images": n, "points": n}}},
     "spread": {subset: {group: {metric: std}}}   # only for means over seeds}

* a set of results (``compare.json``, the transfer's ``metrics.json``, the studies)::
    {"format": "r4dyn-results-set/1", "baseline": NAME, "settings": {...}, "entries": [result, ...],
     "improvements": {NAME: {subset: {group: {metric: percent}}}}}
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from r4dyn.eval.metrics import ALL, LOWER_IS_BETTER, METRICS
from simradar.errors import UserError
from simradar.io.atomic import atomic_write_text
from simradar.io.owned import FINGERPRINT_KEY

__all__ = ["FORMAT", "METRIC_LABELS", "SET_FORMAT", "Results", "class_table", "condition_table",
           "fmt_value", "headline_table", "improvements", "mean_over_seeds", "read_results", "read_results_set",
           "relative_improvement", "results_set_document", "write_results", "write_results_set"]

FORMAT = "r4dyn-results/1"
SET_FORMAT = "r4dyn-results-set/1"
METRIC_LABELS: dict[str, str] = {"abs_rel": "AbsRel", "sq_rel": "SqRel", "rmse": "RMSE", "rmse_log": "RMSElog",
                                 "d1": "δ<1.25", "d2": "δ<1.25²", "d3": "δ<1.25³"}
Key = tuple[str, str]




def relative_improvement(value: float, baseline: float, metric: str) -> float:
    """Improvement of ``value`` over ``baseline`` in %, positive = better (module docstring); NaN when undefined."""
    if baseline == 0 or not (math.isfinite(value) and math.isfinite(baseline)):
        return float("nan")
    sign = 1.0 if metric in LOWER_IS_BETTER else -1.0
    return 100.0 * sign * (baseline - value) / abs(baseline) + 0.0  # + 0.0: no "-0.0 %"


def _finite_or_none(v: float) -> float | None:
    return float(v) if math.isfinite(float(v)) else None


def _nested(values: Mapping[Key, Mapping[str, float]]) -> dict[str, dict[str, dict[str, float | None]]]:
    out: dict[str, dict[str, dict[str, float | None]]] = {}
    for (subset, group), m in sorted(values.items()):
        out.setdefault(subset, {})[group] = {k: _finite_or_none(v) for k, v in sorted(m.items())}
    return out


def _flat(doc: Any, what: str) -> dict[Key, dict[str, float]]:
    if not isinstance(doc, dict):
        raise ValueError(f"'{what}' is not an object")
    out: dict[Key, dict[str, float]] = {}
    for subset, per_group in doc.items():
        if not isinstance(per_group, dict):
            raise ValueError(f"{what}[{subset!r}] is not an object")
        for group, metrics in per_group.items():
            if not isinstance(metrics, dict):
                raise ValueError(f"{what}[{subset!r}][{group!r}] is not an object")
            row = {}
            for k, v in metrics.items():
                if v is not None and (isinstance(v, bool) or not isinstance(v, int | float)):
                    raise ValueError(f"{what}[{subset!r}][{group!r}][{k!r}] is not a number")
                row[str(k)] = float("nan") if v is None else float(v)
            out[(str(subset), str(group))] = row
    return dict(sorted(out.items()))


def _clean(x: Any) -> Any:
    if isinstance(x, float):
        return _finite_or_none(x)
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    if isinstance(x, np.generic):
        return _clean(x.item())
    return x


@dataclass
class Results:
    """One method's metrics on one evaluation set (module docstring)."""

    name: str
    metrics: dict[Key, dict[str, float]]
    counts: dict[Key, tuple[int, int]] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)
    spread: dict[Key, dict[str, float]] = field(default_factory=dict)

    def value(self, subset: str, group: str = ALL, metric: str = "abs_rel") -> float:
        """One number (NaN when the key or metric is missing)."""
        return float(self.metrics.get((subset, group), {}).get(metric, float("nan")))

    def std(self, subset: str, group: str = ALL, metric: str = "abs_rel") -> float:
        """Its spread over seeds (NaN for a single run)."""
        return float(self.spread.get((subset, group), {}).get(metric, float("nan")))

    def headline(self, subset: str = "all") -> dict[str, float]:
        """The seven metrics of all points of a subset (the headline row)."""
        return {m: self.value(subset, ALL, m) for m in METRICS}

    def subsets(self) -> list[str]:
        return sorted({s for s, _ in self.metrics})

    def count(self, subset: str, group: str = ALL) -> tuple[int, int]:
        return tuple(self.counts.get((subset, group), (0, 0)))  # type: ignore[return-value]

    def to_document(self) -> dict[str, Any]:
        doc: dict[str, Any] = {"format": FORMAT, "name": self.name, "info": _clean(dict(self.info)),
                               "results": _nested(self.metrics),
                               "counts": {s: {g: {"images": int(c[0]), "points": int(c[1])}
                                              for (s2, g), c in sorted(self.counts.items()) if s2 == s}
                                          for s in sorted({s for s, _ in self.counts})}}
        if self.spread:
            doc["spread"] = _nested(self.spread)
        return doc

    @classmethod
    def from_document(cls, doc: Any) -> Results:
        """ValueError (one line) when ``doc`` is not a results document."""
        if not isinstance(doc, dict) or doc.get("format") != FORMAT:
            raise ValueError(f"not an r4dyn results document (expected \"format\": \"{FORMAT}\")")
        counts: dict[Key, tuple[int, int]] = {}
        for subset, per_group in (doc.get("counts") or {}).items():
            for group, c in per_group.items():
                counts[(str(subset), str(group))] = (int(c.get("images", 0)), int(c.get("points", 0)))
        return cls(name=str(doc.get("name", "")), metrics=_flat(doc.get("results"), "results"), counts=counts,
                   info=dict(doc.get("info") or {}),
                   spread=_flat(doc["spread"], "spread") if doc.get("spread") else {})

    def renamed(self, name: str) -> Results:
        return Results(name, self.metrics, self.counts, self.info, self.spread)


def _dump(doc: Any) -> str:
    return json.dumps(_clean(doc), indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def write_results(path: str | Path, results: Results, tool: str | None = None) -> Path:
    """Write one results document atomically (``tool``: the command's fingerprint, ``"written_by"``)."""

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    doc = results.to_document()
    if tool is not None:
        doc[FINGERPRINT_KEY] = tool
    atomic_write_text(p, _dump(doc))
    return p


def _load_json(path: str | Path) -> Any:
    p = Path(path)
    try:
        return json.loads(p.read_text())
    except FileNotFoundError:
        raise UserError(f"results file not found: {p}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UserError(f"cannot read results file {p}: {exc}".replace("\n", " ")) from None


def read_results(path: str | Path) -> Results:
    """One results document (``metrics.json`` of ``r4dyn eval``); UserError naming the file."""
    try:
        return Results.from_document(_load_json(path))
    except UserError:
        raise
    except (ValueError, TypeError, AttributeError) as exc:
        raise UserError(f"{path}: {exc}") from None


def improvements(entries: Sequence[Results], baseline: str) -> dict[str, dict[Key, dict[str, float]]]:
    """``{name: {(subset, group): {metric: percent}}}`` of every entry but the baseline (positive = better)."""
    base = next((e for e in entries if e.name == baseline), None)
    if base is None:
        raise KeyError(f"baseline {baseline!r} not among the entries")
    out: dict[str, dict[Key, dict[str, float]]] = {}
    for e in entries:
        if e.name == baseline:
            continue
        out[e.name] = {key: {k: relative_improvement(v, base.metrics.get(key, {}).get(k, float("nan")), k)
                             for k, v in m.items()} for key, m in e.metrics.items()}
    return out


def results_set_document(entries: Sequence[Results], baseline: str | None = None,
                         settings: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The results-set object (module docstring); ``baseline`` defaults to the first entry."""
    if not entries:
        raise ValueError("no results")
    baseline = entries[0].name if baseline is None else baseline
    return {"format": SET_FORMAT, "baseline": baseline, "settings": dict(settings or {}),
            "entries": [e.to_document() for e in entries],
            "improvements": {n: _nested(r) for n, r in improvements(entries, baseline).items()}}


def write_results_set(path: str | Path, entries: Sequence[Results], baseline: str | None = None,
                      settings: Mapping[str, Any] | None = None, tool: str | None = None) -> Path:
    """Write one results-set document atomically (``tool``: the command's fingerprint, ``"written_by"``)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    doc = results_set_document(entries, baseline, settings)
    if tool is not None:
        doc[FINGERPRINT_KEY] = tool
    atomic_write_text(p, _dump(doc))
    return p


def read_results_set(path: str | Path) -> tuple[list[Results], str, dict[str, Any]]:
    """(entries, baseline name, settings) of a results-set document; UserError naming the file."""
    doc = _load_json(path)
    try:
        if not isinstance(doc, dict) or doc.get("format") != SET_FORMAT:
            raise ValueError(f"not an r4dyn results set (expected \"format\": \"{SET_FORMAT}\")")
        entries = [Results.from_document(e) for e in doc.get("entries", [])]
        return entries, str(doc.get("baseline", entries[0].name if entries else "")), dict(doc.get("settings") or {})
    except (ValueError, TypeError, AttributeError) as exc:
        raise UserError(f"{path}: {exc}") from None


def mean_over_seeds(runs: Sequence[Results], name: str | None = None) -> Results:
    """Mean of every value over runs (e.g. seeds) with the sample standard deviation as ``spread``.

    A key or metric missing (or NaN) in some runs is averaged over the others. ``info['runs']`` holds the count.
    """
    if not runs:
        raise ValueError("no runs to average")
    keys = sorted({k for r in runs for k in r.metrics})
    mean: dict[Key, dict[str, float]] = {}
    spread: dict[Key, dict[str, float]] = {}
    for key in keys:
        names = sorted({m for r in runs for m in r.metrics.get(key, {})})
        mean[key], spread[key] = {}, {}
        for m in names:
            vals = np.array([r.metrics.get(key, {}).get(m, float("nan")) for r in runs], dtype=np.float64)
            vals = vals[np.isfinite(vals)]
            mean[key][m] = float(vals.mean()) if vals.size else float("nan")
            spread[key][m] = float(vals.std(ddof=1)) if vals.size > 1 else float("nan")
    counts = {k: tuple(int(x) for x in np.sum([r.counts.get(k, (0, 0)) for r in runs], axis=0)) for k in keys}
    info = {"runs": len(runs)}
    return Results(name or runs[0].name, mean, counts, info, spread)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------------------ tables


def fmt_value(v: float, std: float = float("nan"), digits: int = 3) -> str:
    """``0.123``, ``0.123 ± 0.004`` with a spread, ``-`` when missing."""
    if not math.isfinite(v):
        return "-"
    return f"{v:.{digits}f}" + (f" ± {std:.{digits}f}" if math.isfinite(std) else "")


def _fmt_pct(p: float) -> str:
    return f"{p:+.1f} %" if math.isfinite(p) else "-"


def _row(cells: Iterable[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _base(entries: Sequence[Results], baseline: str | None) -> Results | None:
    if baseline is None:
        return None
    for e in entries:
        if e.name == baseline:
            return e
    raise KeyError(f"baseline {baseline!r} not among the entries")


def headline_table(entries: Sequence[Results], subset: str = "all", baseline: str | None = None,
                   info_columns: Sequence[tuple[str, str]] = (), cars: bool = False, digits: int = 3) -> str:
    """The headline table: one row per entry, all seven metrics of all points of ``subset``.

    ``info_columns``: ``(header, info key)`` pairs printed after the name (e.g. supervision, input). ``cars``: add
    the Cars AbsRel column. ``baseline``: add an 'AbsRel impr.' column (and 'Cars impr.' with ``cars``) with the
    improvement over that entry (positive = better).
    """
    base = _base(entries, baseline)
    head = ["Method", *(h for h, _ in info_columns), *(METRIC_LABELS[m] for m in METRICS)]
    if cars:
        head.append("Cars AbsRel")
    if base is not None:
        head += ["AbsRel impr."] + (["Cars impr."] if cars else [])
    lines = [_row(head), "|" + "|".join([":---"] * (1 + len(info_columns)) + ["---:"] * (len(head) - 1 -
                                                                                   len(info_columns))) + "|"]
    for e in entries:
        cells = [e.name, *(str(e.info.get(k, "-")) for _, k in info_columns)]
        cells += [fmt_value(e.value(subset, ALL, m), e.std(subset, ALL, m), digits) for m in METRICS]
        if cars:
            cells.append(fmt_value(e.value(subset, "Cars"), e.std(subset, "Cars"), digits))
        if base is not None:
            groups = (ALL, "Cars") if cars else (ALL,)
            for g in groups:
                if e is base:
                    cells.append("baseline")
                else:
                    cells.append(_fmt_pct(relative_improvement(e.value(subset, g), base.value(subset, g), "abs_rel")))
        lines.append(_row(cells))
    return "\n".join(lines) + "\n"


def _grid(entries: Sequence[Results], head: list[str], columns: list[tuple[str, str, str]], baseline: str | None,
          digits: int) -> str:
    """One row per entry, one cell per ``(subset, group, metric)`` column; with a baseline every other cell also
    shows its improvement, e.g. ``0.120 (+20.0 %)``."""
    base = _base(entries, baseline)
    lines = [_row(head), "|" + "|".join([":---"] + ["---:"] * (len(head) - 1)) + "|"]
    for e in entries:
        cells = [e.name]
        for subset, group, metric in columns:
            v = e.value(subset, group, metric)
            cell = fmt_value(v, e.std(subset, group, metric), digits)
            if base is not None and e is not base and math.isfinite(v):
                imp = relative_improvement(v, base.value(subset, group, metric), metric)
                if math.isfinite(imp):
                    cell += f" ({imp:+.1f} %)"
            cells.append(cell)
        lines.append(_row(cells))
    return "\n".join(lines) + "\n"


def class_table(entries: Sequence[Results], groups: Sequence[str], metrics: Sequence[str] = ("abs_rel",),
                subset: str = "all", baseline: str | None = None, digits: int = 3) -> str:
    """Rows = entries, columns = groups x metrics (``'<group> <label>'``), improvements over ``baseline``."""
    multi = len(metrics) > 1
    head = ["Method"] + [f"{g} {METRIC_LABELS[m]}" if multi else g for g in groups for m in metrics]
    return _grid(entries, head, [(subset, g, m) for g in groups for m in metrics], baseline, digits)


def condition_table(entries: Sequence[Results], subsets: Sequence[str], groups: Sequence[str] = (ALL,),
                    metric: str = "abs_rel", baseline: str | None = None, digits: int = 3) -> str:
    """Rows = entries, columns = subsets (conditions) x groups of one metric, improvements over ``baseline``."""
    head = ["Method"] + [f"{s} {METRIC_LABELS[metric]}" + ("" if g == ALL else f" {g}") for g in groups
                         for s in subsets]
    return _grid(entries, head, [(s, g, metric) for g in groups for s in subsets], baseline, digits)
