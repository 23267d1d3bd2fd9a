"""Paper-style result tables (markdown) and a class-wise bar chart (PNG bytes).

Layout as in the R4Dyn tables: one row per method, columns grouped by class group, each group showing
the chosen metrics. Markdown has one header row, so columns are named '<group> <metric>'.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence

from r4dyn.eval.metrics import LOWER_IS_BETTER, METRICS

Results = Mapping[str, Mapping[str, Mapping[str, float]]]

__all__ = ["Results", "class_bar_chart", "markdown_table", "relative_improvement"]


def relative_improvement(value: float, baseline: float, metric: str) -> float:
    """Improvement of ``value`` over ``baseline`` in %, positive = better.

    Errors (abs_rel, sq_rel, rmse, rmse_log): ``100 (baseline - value) / baseline``; accuracies (d1..d3):
    ``100 (value - baseline) / baseline``. NaN when the baseline is 0 or either value is missing.
    """
    if baseline == 0 or not (math.isfinite(value) and math.isfinite(baseline)):
        return float("nan")
    sign = 1.0 if metric in LOWER_IS_BETTER else -1.0
    return 100.0 * sign * (baseline - value) / abs(baseline)


def _get(results: Results, method: str, group: str, metric: str) -> float:
    try:
        return float(results[method][group][metric])
    except KeyError:
        return float("nan")


def markdown_table(
    results: Results,
    groups: Sequence[str],
    metrics: Sequence[str] = ("abs_rel", "sq_rel", "rmse", "rmse_log", "d1"),
    baseline: str | None = None,
    digits: int = 3,
) -> str:
    """Markdown table: rows = methods (in ``results`` order), columns = groups x metrics.

    ``results``: ``{method: {group: {metric: value}}}``. Cells show the value with ``digits`` decimals,
    '-' when missing. With ``baseline`` (a method name in ``results``), every other method's cell also
    shows its relative improvement over the baseline row, e.g. ``0.120 (+20.0%)`` (positive = better,
    see `relative_improvement`).
    """
    if baseline is not None and baseline not in results:
        raise KeyError(f"baseline {baseline!r} not among the methods")
    header = ["Method"] + [f"{g} {m}" for g in groups for m in metrics]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join([":---"] + ["---:"] * (len(header) - 1)) + "|"]
    for method in results:
        cells = [str(method)]
        for g in groups:
            for m in metrics:
                v = _get(results, method, g, m)
                if not math.isfinite(v):
                    cells.append("-")
                    continue
                cell = f"{v:.{digits}f}"
                if baseline is not None and method != baseline:
                    imp = relative_improvement(v, _get(results, baseline, g, m), m)
                    if math.isfinite(imp):
                        cell += f" ({imp:+.1f}%)"
                cells.append(cell)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def class_bar_chart(
    results: Results,
    metric: str = "abs_rel",
    groups: Sequence[str] | None = None,
    title: str | None = None,
) -> bytes:
    """PNG bytes of a grouped bar chart: x = groups, one bar per method, height = ``metric``.

    ``groups`` default: every group present in any method, in first-seen order. Uses the Agg backend
    through `matplotlib.figure.Figure` directly (no pyplot global state).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if metric not in METRICS:
        raise ValueError(f"unknown metric {metric!r}")
    if groups is None:
        seen: dict[str, None] = {}
        for per_group in results.values():
            seen.update(dict.fromkeys(per_group))
        groups = list(seen)
    methods = list(results)
    fig = Figure(figsize=(max(4.0, 0.9 * len(groups) + 2.0), 3.5), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    width = 0.8 / max(1, len(methods))
    for i, method in enumerate(methods):
        xs = [j + (i - (len(methods) - 1) / 2) * width for j in range(len(groups))]
        ys = [_get(results, method, g, metric) for g in groups]
        ys = [y if math.isfinite(y) else 0.0 for y in ys]
        ax.bar(xs, ys, width=width, label=str(method))
    ax.set_xticks(list(range(len(groups))))
    ax.set_xticklabels(list(groups), rotation=30, ha="right")
    ax.set_ylabel(metric)
    if title:
        ax.set_title(title)
    if methods:
        ax.legend(fontsize="small")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()
