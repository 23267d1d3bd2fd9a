"""Robustness sweep: how much does the radar-input result depend on the simulator's choices?

``--sweep density=0.01%,0.03%,0.06% ghosts=0,0.1,0.3 see-through=0,0.1,0.3`` varies one knob at a time around the
base setting (the table's: density 0.03 %, simradar's ghost and see-through defaults unless given) and evaluates
every radar-input checkpoint under each pseudo-radar setting. Outputs: ``sweep.json``
``{"settings": base setting, "sweep": {checkpoint name: {knob: [{"value", "setting", "All", "Cars"}]}}}`` (AbsRel;
null where a group has no point), ``sweep.md`` (one table per knob) and ``sweep.png`` (one subplot per knob, AbsRel
All solid and Cars dashed against the knob value).
"""

from __future__ import annotations

import io
import json
import math
from collections.abc import Callable, Sequence
from typing import Any

from r4dyn.transfer.radar import KNOBS, setting_name, with_knob
from simradar.config import SimConfig
from simradar.errors import UserError

__all__ = ["KNOB_ALIASES", "parse_sweep", "run_sweep", "sweep_json", "sweep_markdown", "sweep_png"]

KNOB_ALIASES: dict[str, str] = {"density": "density", "ghosts": "ghosts", "see-through": "see-through",
                                "see_through": "see-through", "seethrough": "see-through"}




def _value(knob: str, text: str) -> float:
    t = text.strip()
    if knob == "density":
        t = t.rstrip("%")
    try:
        v = float(t)
    except ValueError:
        raise UserError(f"bad --sweep value {text!r} for {knob}: not a number") from None
    if not math.isfinite(v):
        raise UserError(f"bad --sweep value {text!r} for {knob}: not finite")
    try:  # simradar's own range for the SimConfig field the knob sets
        with_knob(SimConfig(), knob, v)
    except UserError as exc:
        raise UserError(f"bad --sweep value {text!r} for {knob}: {exc}") from None
    return v


def parse_sweep(specs: Sequence[str]) -> dict[str, list[float]]:
    """{knob: values} from specs like 'density=0.01%,0.03%' 'ghosts=0,0.1' (knobs: density, ghosts, see-through)."""
    out: dict[str, list[float]] = {}
    for spec in specs:
        name, sep, values = spec.partition("=")
        knob = KNOB_ALIASES.get(name.strip().lower())
        if not sep or knob is None:
            raise UserError(f"bad --sweep spec {spec!r}: expected KNOB=V1,V2,... with KNOB one of {', '.join(KNOBS)}")
        if knob in out:
            raise UserError(f"bad --sweep spec {spec!r}: {knob} given twice")
        items = [v for v in values.split(",") if v.strip()]
        if not items:
            raise UserError(f"bad --sweep spec {spec!r}: no values")
        vals = [_value(knob, v) for v in items]
        out[knob] = list(dict.fromkeys(vals))  # drop repeats, keep order
    return out


def run_sweep(names: Sequence[str], base: SimConfig, knobs: dict[str, list[float]],
              evaluate: Callable[[SimConfig], dict[str, dict[str, float | None]]]) -> dict[str, Any]:
    """The sweep document's "sweep" part: {name: {knob: [{"value", "setting", "All", "Cars"}]}}.

    ``evaluate(cfg) -> {name: {"All": abs_rel, "Cars": abs_rel}}`` evaluates every swept checkpoint under one
    setting (``base`` with one knob changed, :func:`transfer.radar.with_knob`); results are cached per setting, so
    the base setting shared by several knobs runs once.
    """
    cache: dict[str, dict[str, dict[str, float | None]]] = {}
    out: dict[str, Any] = {n: {} for n in names}
    for knob, values in knobs.items():
        for v in values:
            cfg = with_knob(base, knob, v)
            name = setting_name(cfg)
            if name not in cache:
                cache[name] = evaluate(cfg)
            for n in names:
                res = cache[name].get(n, {})
                out[n].setdefault(knob, []).append({"value": float(v), "setting": name,
                                                    "All": res.get("All"), "Cars": res.get("Cars")})
    return out


def _clean(x):
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_clean(v) for v in x]
    return x


def sweep_json(base: SimConfig, sweep: dict[str, Any], tool: str | None = None) -> str:
    """sweep.json text (sorted keys, NaN -> null); "settings" is the base SimConfig (its own field names) and its
    setting name; ``tool``: the fingerprint of the command writing it (``"written_by"``)."""
    settings = {"name": setting_name(base), "config": base.to_dict()}
    doc = {"settings": settings, "sweep": sweep, **({"written_by": tool} if tool else {})}
    return json.dumps(_clean(doc), indent=2, sort_keys=True) + "\n"


def _fmt(v: float | None, digits: int = 4) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"


def sweep_markdown(sweep: dict[str, Any], base: SimConfig) -> str:
    """One markdown table per knob: rows = values, columns = '<checkpoint> AbsRel' and '<checkpoint> AbsRel Cars'."""
    names = list(sweep)
    knobs = list(dict.fromkeys(k for n in names for k in sweep[n]))
    parts = [f"Base setting: {setting_name(base)}\n"]
    for knob in knobs:
        header = [knob] + [f"{n} {c}" for n in names for c in ("AbsRel", "AbsRel Cars")]
        lines = [f"### {knob}", "", "| " + " | ".join(header) + " |", "|" + "|".join(["---:"] * len(header)) + "|"]
        values = [e["value"] for e in sweep[names[0]].get(knob, [])]
        for i, v in enumerate(values):
            cells = [f"{v:g}" + ("%" if knob == "density" else "")]
            for n in names:
                e = sweep[n][knob][i]
                cells += [_fmt(e["All"]), _fmt(e["Cars"])]
            lines.append("| " + " | ".join(cells) + " |")
        parts.append("\n".join(lines) + "\n")
    return "\n".join(parts)


def sweep_png(sweep: dict[str, Any]) -> bytes:
    """PNG bytes: one subplot per knob, AbsRel All (solid) and Cars (dashed) per checkpoint against the value."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    names = list(sweep)
    knobs = list(dict.fromkeys(k for n in names for k in sweep[n]))
    fig = Figure(figsize=(4.0 * max(1, len(knobs)), 3.2), dpi=100)
    FigureCanvasAgg(fig)
    for j, knob in enumerate(knobs):
        ax = fig.add_subplot(1, max(1, len(knobs)), j + 1)
        for i, n in enumerate(names):
            entries = sweep[n].get(knob, [])
            xs = [e["value"] for e in entries]
            colour = f"C{i % 10}"
            for group, style in (("All", "-o"), ("Cars", "--s")):
                ys = [e[group] if e[group] is not None else math.nan for e in entries]
                ax.plot(xs, ys, style, color=colour, label=f"{n} {group}")
        ax.set_xlabel(knob + (" (%)" if knob == "density" else " (fraction)"))
        ax.set_ylabel("AbsRel")
        ax.set_title(f"AbsRel vs {knob}")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="x-small")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()
