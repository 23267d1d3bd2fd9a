"""The class-wise bar chart of the paper's class histogram figure (PNG bytes). Tables: :mod:`r4dyn.eval.results`."""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence

from r4dyn.eval.metrics import METRICS
from r4dyn.eval.results import METRIC_LABELS

Results = Mapping[str, Mapping[str, Mapping[str, float]]]

__all__ = ["class_bar_chart", "tick_labels"]


def _get(results: Results, method: str, group: str, metric: str) -> float:
    try:
        return float(results[method][group][metric])
    except KeyError:
        return float("nan")


def tick_labels(groups: Sequence[str], points: dict[str, int] | None = None) -> list[str]:
    """The chart's x labels: each group, with its GT point count under it when ``points`` is given."""
    return [f"{g}\nn={points.get(g, 0)}" if points is not None else str(g) for g in groups]


def class_bar_chart(
    results: Results,
    metric: str = "abs_rel",
    groups: Sequence[str] | None = None,
    title: str | None = None,
    points: dict[str, int] | None = None,
) -> bytes:
    """PNG bytes of a grouped bar chart: x = groups, one bar per method, height = ``metric``.

    ``results``: ``{method: {group: {metric: value}}}``. ``groups`` default: every group present in any method, in
    first-seen order. A missing value gets no bar but an "n/a" mark (so it does not read as 0). ``points``: GT
    points per group, shown under its tick label (``n=...``) so a reader sees how much each bar rests on. Uses the Agg
    backend through `matplotlib.figure.Figure` directly (no pyplot global state).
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
        bars = ax.bar(xs, [y if math.isfinite(y) else 0.0 for y in ys], width=width, label=str(method))
        for x, y in zip(xs, ys, strict=True):
            if not math.isfinite(y):
                ax.text(x, 0.0, "n/a", rotation=90, ha="center", va="bottom", fontsize="x-small",
                        color=bars.patches[0].get_facecolor() if bars.patches else "grey")
    ax.set_xticks(list(range(len(groups))))
    ax.set_xticklabels(tick_labels(groups, points), rotation=30, ha="right")
    ax.set_xlabel("class group")
    ax.set_ylabel(f"{METRIC_LABELS.get(metric, metric)} (lower is better)" if metric.startswith(("abs", "sq", "rmse"))
                  else METRIC_LABELS.get(metric, metric))
    if title:
        ax.set_title(title)
    if methods:
        ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()
