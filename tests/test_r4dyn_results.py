"""The one results type (r4dyn.eval.results): documents round trip, tables, improvements, means over seeds."""

from __future__ import annotations

import json
import math

import pytest

from r4dyn.eval.results import (
    METRIC_LABELS,
    Results,
    class_table,
    condition_table,
    headline_table,
    improvements,
    mean_over_seeds,
    read_results,
    read_results_set,
    relative_improvement,
    write_results,
    write_results_set,
)
from simradar.errors import UserError

SEVEN = ("abs_rel", "sq_rel", "rmse", "rmse_log", "d1", "d2", "d3")


def _res(name: str, abs_rel: float, cars: float | None = None, d1: float = 0.8) -> Results:
    metrics = {("all", "All"): {"abs_rel": abs_rel, "sq_rel": 1.0, "rmse": 5.0, "rmse_log": 0.2, "d1": d1,
                                "d2": 0.9, "d3": 0.95}}
    if cars is not None:
        metrics[("all", "Cars")] = {"abs_rel": cars, "d1": 0.5}
    return Results(name, metrics, {("all", "All"): (3, 300)}, {"preset": name, "supervision": "Mv"})


def test_relative_improvement_sign_convention() -> None:
    # errors: lower is better, 0.25 -> 0.2 is 20 % better; accuracies: higher is better
    assert relative_improvement(0.2, 0.25, "abs_rel") == pytest.approx(20.0)
    assert relative_improvement(0.25, 0.2, "abs_rel") == pytest.approx(-25.0)
    assert relative_improvement(0.6, 0.5, "d1") == pytest.approx(20.0)
    assert relative_improvement(0.4, 0.5, "d1") == pytest.approx(-20.0)
    assert math.isnan(relative_improvement(0.4, 0.0, "abs_rel"))
    assert math.isnan(relative_improvement(float("nan"), 0.2, "abs_rel"))


def test_document_round_trip(tmp_path) -> None:
    r = _res("a", 0.1, cars=0.2)
    r.metrics[("night", "All")] = {"abs_rel": float("nan")}
    path = write_results(tmp_path / "m.json", r)
    doc = json.loads(path.read_text())
    assert doc["format"] == "r4dyn-results/1"
    assert doc["results"]["night"]["All"]["abs_rel"] is None  # NaN written as null
    assert doc["counts"]["all"]["All"] == {"images": 3, "points": 300}
    back = read_results(path)
    assert back.name == "a" and back.value("all", "Cars") == 0.2 and back.count("all") == (3, 300)
    assert math.isnan(back.value("night"))
    assert back.headline() == {m: r.value("all", "All", m) for m in SEVEN}


def test_bad_documents_name_the_file(tmp_path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(UserError, match="bad.json"):
        read_results(bad)
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"rows": []}))
    with pytest.raises(UserError, match="other.json"):
        read_results(other)
    with pytest.raises(UserError, match="missing.json"):
        read_results(tmp_path / "missing.json")


def test_results_set_round_trip_and_improvements(tmp_path) -> None:
    a, b = _res("a", 0.2, cars=0.4), _res("b", 0.15, cars=0.2)
    imp = improvements([a, b], "a")
    assert imp["b"][("all", "All")]["abs_rel"] == pytest.approx(25.0)
    assert imp["b"][("all", "Cars")]["abs_rel"] == pytest.approx(50.0)
    path = write_results_set(tmp_path / "set.json", [a, b], settings={"frames": 3})
    doc = json.loads(path.read_text())
    assert doc["improvements"]["b"]["all"]["All"]["abs_rel"] == pytest.approx(25.0)
    entries, base, settings = read_results_set(path)
    assert [e.name for e in entries] == ["a", "b"] and base == "a" and settings == {"frames": 3}


def test_headline_table_has_the_seven_metrics_and_improvements() -> None:
    a, b = _res("a", 0.2, cars=0.4), _res("b", 0.15, cars=0.3)
    md = headline_table([a, b], baseline="a", cars=True, info_columns=(("Supervision", "supervision"),))
    lines = md.strip().split("\n")
    assert lines[0] == ("| Method | Supervision | " + " | ".join(METRIC_LABELS[m] for m in SEVEN)
                        + " | Cars AbsRel | AbsRel impr. | Cars impr. |")
    assert lines[2].startswith("| a | Mv | 0.200 | 1.000 | 5.000 | 0.200 | 0.800 | 0.900 | 0.950 | 0.400 | baseline")
    assert lines[3].endswith("| 0.300 | +25.0 % | +25.0 % |")


def test_class_and_condition_tables() -> None:
    a, b = _res("a", 0.2, cars=0.2), _res("b", 0.1, cars=0.15)
    md = class_table([a, b], ["Cars", "All"], ["abs_rel", "d1"], baseline="a")
    lines = md.strip().split("\n")
    assert lines[0] == "| Method | Cars AbsRel | Cars δ<1.25 | All AbsRel | All δ<1.25 |"
    assert lines[3] == "| b | 0.150 (+25.0 %) | 0.500 (+0.0 %) | 0.100 (+50.0 %) | 0.800 (+0.0 %) |"
    md = condition_table([a, b], ["all", "night"])
    assert md.strip().split("\n")[2] == "| a | 0.200 | - |"
    with pytest.raises(KeyError):
        class_table([a], ["Cars"], baseline="missing")


def test_mean_over_seeds_and_spread() -> None:
    runs = [_res("x", v) for v in (0.1, 0.2, 0.3)]
    m = mean_over_seeds(runs, "x")
    assert m.value("all") == pytest.approx(0.2)
    assert m.std("all") == pytest.approx(0.1)  # sample std of 0.1, 0.2, 0.3
    assert m.count("all") == (9, 900)
    assert "0.200 ± 0.100" in headline_table([m])
    one = mean_over_seeds(runs[:1])
    assert math.isnan(one.std("all")) and "±" not in headline_table([one])
