"""The synthetic study's report logic: relative changes, tables and the paper's claims on crafted metrics."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "studies" / "synthetic" / "run_study.py"


@pytest.fixture(scope="module")
def study():
    spec = importlib.util.spec_from_file_location("run_study", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["run_study"] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def _doc(all_abs: float, cars_abs: float, rain: float | None = None) -> dict:
    res = {"all": {"All": {"abs_rel": all_abs}, "Cars": {"abs_rel": cars_abs}},
           "day-clear": {"All": {"abs_rel": all_abs}, "Cars": {"abs_rel": cars_abs}}}
    if rain is not None:
        res["rain"] = {"All": {"abs_rel": rain}, "Cars": {"abs_rel": None}}
    return {"results": res}


def test_rel_change_sign_and_missing(study):
    assert study.rel_change(0.075, 0.1) == pytest.approx(-25.0)
    assert study.rel_change(0.11, 0.1) == pytest.approx(10.0)
    assert math.isnan(study.rel_change(float("nan"), 0.1))
    assert math.isnan(study.rel_change(0.1, 0.0))


def test_claims_on_crafted_metrics(study):
    evals = {"baseline": _doc(0.20, 0.40), "r4dyn-l": _doc(0.19, 0.30), "r4dyn-li": _doc(0.22, 0.39)}
    rows = {r[0]: r for r in study.claims(evals, {"monodepth2": {"All": {"abs_rel": 0.2}},
                                                  "r4dyn-li": {"All": {"abs_rel": 0.18}}})}
    assert rows["r4dyn-l lowers Cars AbsRel vs baseline (day-clear)"][2:] == ("-25.0 %", "agrees")
    assert rows["r4dyn-li lowers Cars AbsRel vs baseline (day-clear)"][2:] == ("-2.5 %", "disagrees")  # above -5 %
    assert rows["r4dyn-l overall AbsRel not worse than baseline (day-clear)"][2:] == ("-5.0 %", "agrees")
    assert rows["r4dyn-li overall AbsRel not worse than baseline (day-clear)"][2:] == ("+10.0 %", "disagrees")
    # Cars -25 % against All -5 %: the gain is on cars (gap -20 points); r4dyn-li: -2.5 - 10 = -12.5
    gap = "r4dyn-l: Cars gain exceeds the overall gain (Cars change minus All change, day-clear)"
    assert rows[gap][1:] == ("-26.6 %", "-20.0 %", "agrees")  # paper: -27.9 % - (-1.4 %)
    assert rows["r4dyn-li beats monodepth2 on KITTI-format transfer (AbsRel)"][2:] == ("-10.0 %", "agrees")


def test_sanity_flags_models_without_depth_scale(study):
    ok = {"results": {"all": {"All": {"abs_rel": 0.2, "d1": 0.7, "rmse_log": 0.3}}}}
    collapsed = {"results": {"all": {"All": {"abs_rel": 0.98, "d1": 0.0, "rmse_log": 4.0}}}}
    assert study.sanity({"a": ok, "b": collapsed}) == ["b: d1 0.000, RMSElog 4.000"]


def test_tables_show_values_changes_and_present_conditions(study):
    evals = {"baseline": _doc(0.20, 0.40, rain=0.3), "r4dyn-l": _doc(0.19, 0.30)}
    table = study.class_table(evals)
    assert "| r4dyn-l | 0.190 (-5.0 %) | 0.300 (-25.0 %) |" in table
    assert "| baseline | 0.200 | 0.400 |" in table
    cond = study.condition_table(evals)
    assert "rain AbsRel" in cond and "night" not in cond  # only conditions with results get columns
    assert "| r4dyn-l | 0.190 | 0.190 | - | 0.300 | 0.300 | - |" in cond


def test_train_overrides_scale_the_paper_schedule(study):
    plan = study.FULL.__class__(**{**study.FULL.__dict__, "epochs": 40})
    items = dict(s.split("=", 1) for s in study.train_overrides(plan))
    assert items["lr_step_epochs"] == "10" and items["radar_start_epoch"] == "20"
    assert float(items["radar_lr"]) == pytest.approx(5e-5)  # 2e-4 halved twice by epoch 20
    assert items["radar_lr_step_epochs"] == "10" and items["use_sweeps"] == "true"
    quick = dict(s.split("=", 1) for s in study.train_overrides(study.QUICK))
    assert quick["radar_start_epoch"] == "1" and float(quick["radar_lr"]) == pytest.approx(1e-4)
