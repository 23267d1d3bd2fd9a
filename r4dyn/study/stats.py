"""Seed statistics of a study: paired per-seed changes, the verdict of a claim, loss means and Markdown tables."""

from __future__ import annotations

import math

from r4dyn.eval.results import relative_improvement


def _mean(values: list[float]) -> float:
    v = [x for x in values if math.isfinite(x)]
    return sum(v) / len(v) if v else float("nan")


def paired(a: list, b: list, subset: str, group: str) -> list[float]:
    """Per-seed AbsRel improvement of runs ``a`` over runs ``b`` (positive = better), same seeds."""

    return [relative_improvement(x.value(subset, group), y.value(subset, group), "abs_rel") for x, y in
            zip(a, b, strict=True)]


def verdict(values: list[float], threshold: float) -> tuple[float, float, str]:
    """(mean, standard error, verdict) of per-seed improvements against a claim ``improvement > threshold``.

    Fixed rule: 'agrees' when mean - 2 se > threshold, 'disagrees' when mean + 2 se < threshold, else 'within the
    seed spread'; with one seed the mean alone decides (and the report says it is one seed).
    """
    import numpy as np

    v = np.asarray([x for x in values if math.isfinite(x)], dtype=np.float64)
    if v.size == 0:
        return float("nan"), float("nan"), "n/a"
    mean = float(v.mean())
    se = float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else 0.0
    if mean - 2 * se > threshold:
        return mean, se, "agrees"
    if mean + 2 * se < threshold:
        return mean, se, "disagrees"
    return mean, se, "within the seed spread"


def loss_means(records: list[dict], first: int, last: int) -> dict[str, float]:
    """Mean photometric, velocity and radar loss and automask share (of pixels kept) over the logged steps
    ``first..last`` (inclusive) of a training log's records."""
    sel = [r for r in records if first <= r["step"] <= last]
    return {k: sum(r[k] for r in sel) / len(sel) if sel else float("nan")
            for k in ("photometric", "velocity", "radar", "automask_fraction")}


def md_table(head: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join([":---"] + ["---:"] * (len(head) - 2) + [":---"]) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"
