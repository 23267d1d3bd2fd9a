"""The sim-to-real study's logic on crafted results: configs per channel, the loss and recovery figures, the rule
that nothing is read before the scale check passes."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import pytest

from r4dyn.eval.results import Results

SCRIPT = Path(__file__).resolve().parents[1] / "studies" / "sim_to_real" / "run.py"


@pytest.fixture(scope="module")
def s2r():
    spec = importlib.util.spec_from_file_location("sim_to_real_run", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["sim_to_real_run"] = mod
    spec.loader.exec_module(mod)
    return mod


def _res(abs_rel: dict[str, float], d1: float = 0.8, share: float = 1.0) -> Results:
    m = {(s, g): {"abs_rel": v, "d1": d1} for s in ("all", "day-clear") for g, v in abs_rel.items()}
    return Results("x", m, info={"structure": {"top_farther_share": share}})


def test_channel_configs_differ_from_the_synthetic_study_only_in_the_channel(s2r):
    study = s2r.load_study()
    plan = study.PLANS["full"]
    for model in s2r.MODELS:
        base = study.study_config(plan, model, 1, 0.8).to_dict()
        for label, (channel, _) in s2r.CHANNELS.items():
            cfg = s2r.channel_config(study, plan, model, label, 1, 0.8)
            assert cfg.radar_supervision_channel == cfg.radar_input_channel == channel
            changed = {k for k, v in cfg.to_dict().items() if v != base[k]}
            assert changed == (set() if label == "real" else {"radar_supervision_channel", "radar_input_channel"})
    # every channel's r4dyn-l can fork from the one baseline checkpoint
    from r4dyn.train.loop import check_fork

    for label in s2r.CHANNELS:
        check_fork(study.study_config(plan, "baseline", 0, 0.8), s2r.channel_config(study, plan, "r4dyn-l", label,
                                                                                     0, 0.8), 30, 10)


def test_loss_and_recovered_share(s2r):
    assert s2r.relative_loss(0.25, 0.20) == pytest.approx(25.0)  # 25 % worse than the real-channel run
    assert s2r.relative_loss(0.15, 0.20) == pytest.approx(-25.0)
    assert math.isnan(s2r.relative_loss(float("nan"), 0.2))
    # naive loses 20 %, simradar 5 %: simradar recovers 75 % of the naive loss
    assert s2r.recovered_share([4.0, 6.0], [18.0, 22.0]) == pytest.approx(75.0)
    assert math.isnan(s2r.recovered_share([1.0], [-2.0]))  # naive loses nothing: nothing to recover


def _results(s2r, passing: bool):
    """Three seeds; real AbsRel 0.20 (Cars 0.30), sim 0.21 (Cars 0.33), naive 0.24 (Cars 0.39), small spread."""
    out = {}
    for m in s2r.MODELS:
        for c, (a, cars) in {"real": (0.20, 0.30), "sim": (0.21, 0.33), "naive": (0.24, 0.39)}.items():
            out[(m, c)] = [_res({"All": a + e, "Cars": cars + e, "Pedestrians": a + e}, d1=0.8 if passing else 0.2)
                           for e in (0.0, 0.001, -0.001)]
    return out


def test_rows_read_only_after_the_scale_check(s2r):
    study = s2r.load_study()
    metric_rows, loss_rows = s2r.analysis_rows(study, _results(s2r, True), "day-clear")
    assert len(metric_rows) == 6 and all(r[-1] == "3/3" for r in metric_rows)
    row = {(r[0], r[1]): r for r in loss_rows}
    li_cars = row[("r4dyn-li", "Cars")]
    assert li_cars[2].startswith("+10.0 %") and li_cars[3].startswith("+30.0 %")  # sim, naive losses
    assert li_cars[4].startswith("+20.0 %") and li_cars[5] == "67 %" and li_cars[6] == "agrees"
    _, loss_rows = s2r.analysis_rows(study, _results(s2r, False), "day-clear")
    assert all(r[6].startswith("not read:") and "failed the scale check" in r[6] for r in loss_rows)
