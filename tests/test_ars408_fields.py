"""studies/ars408_fields/measure.py: the validity model's fit recovers known parameters, the package's tables are what
the script measures on scene-0523, and several dataroots pool their sweeps."""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from scripts import load_script

SCRIPT = Path(__file__).resolve().parents[1] / "studies" / "ars408_fields" / "measure.py"


@pytest.fixture(scope="module")
def measure():
    return load_script(SCRIPT, "ars408_fields_measure")


def test_fit_validity_recovers_known_logistic_parameters(measure):
    """Clusters drawn from a known model (a logit per range x RCS bin, -0.6 per stronger neighbour, -1.0 at the
    beam's edge, -3.0 outside it): the maximum-likelihood fit gives them back within a few standard errors."""
    g = np.random.default_rng(0)
    n = 200_000
    r = g.uniform(1.0, 150.0, n)
    rcs = g.uniform(-10.0, 25.0, n)
    stronger = g.integers(0, 7, n)
    az = g.uniform(-75.0, 75.0, n)
    cells = np.linspace(-1.5, 2.5, 20).reshape(5, 4)
    i = np.clip(np.searchsorted(measure.VALID_SHARE_RANGE_M, r, side="right") - 1, 0, 4)
    j = np.clip(np.searchsorted(measure.VALID_SHARE_RCS_DBSM, rcs, side="right") - 1, 0, 3)
    a = np.abs(az)
    z = cells[i, j] - 0.6 * np.minimum(stronger, measure.NEIGHBOUR_CAP) - 1.0 * ((a > 45) & (a <= 60)) - 3.0 * (a > 60)
    kept = g.random(n) < 1.0 / (1.0 + np.exp(-z))
    fit = measure.fit_validity(r, rcs, stronger, az, kept)
    assert abs(fit["logit_per_neighbour"] + 0.6) < 0.02
    assert abs(fit["logit_edge"] + 1.0) < 0.06 and abs(fit["logit_outside"] + 3.0) < 0.15
    np.testing.assert_allclose(np.asarray(fit["logit"]), cells, atol=0.12)
    assert fit["clusters"] == n and fit["neighbour_radius_m"] == measure.NEIGHBOUR_RADIUS_M


def test_package_tables_are_measured_on_scene_0523_and_roots_pool(measure, real_data, tmp_path, capsys):
    scene = real_data / "nuscenes-scene-0523"
    one, two = tmp_path / "one.json", tmp_path / "two.json"
    assert measure.main([str(scene), "--out", str(one), "--doc", str(tmp_path / "one.md")]) == 0
    package = json.loads(resources.files("simradar").joinpath("data/ars408_fields.json").read_text())
    got = json.loads(one.read_text())
    fitted = ("valid_model",)
    assert {k: v for k, v in got.items() if k not in fitted} == {k: v for k, v in package.items() if k not in fitted}
    for key in ("logit_per_neighbour", "logit_edge", "logit_outside"):  # the optimiser's last digits aside
        assert got["valid_model"][key] == pytest.approx(package["valid_model"][key], abs=2e-3)
    np.testing.assert_allclose(got["valid_model"]["logit"], package["valid_model"]["logit"], atol=2e-3)
    # the same scene twice: every count doubles, the shares and the fitted model stay
    assert measure.main([str(scene), str(scene), "--out", str(two), "--doc", str(tmp_path / "two.md")]) == 0
    both = json.loads(two.read_text())
    assert both["clusters"] == 2 * got["clusters"] and both["sweeps"] == 2 * got["sweeps"]
    assert both["filtered_per_kept"] == pytest.approx(got["filtered_per_kept"])
    assert [row[-1] for row in both["invalid"]] == [2 * row[-1] for row in got["invalid"]]
    assert both["valid_model"]["logit_per_neighbour"] == pytest.approx(got["valid_model"]["logit_per_neighbour"],
                                                                       abs=2e-3)
    assert "fitted on these scenes" in both["source"] and "fitted on this one scene" in got["source"]
    with pytest.raises(SystemExit) as exc:
        measure.main([str(scene), str(tmp_path / "none"), "--out", str(tmp_path / "x.json")])
    assert exc.value.code == 2 and "no RADAR_FRONT sweeps under" in capsys.readouterr().err


FIT = SCRIPT.with_name("fit_structure.py")


def _row(model, sigma0, *scenes):
    """A fit_structure row: per scene (count value, RCS KS value, every other check passing?)."""
    out = []
    for count, ks, rest_pass in scenes:
        checks = [{"value": 0.0, "tolerance": 0.1, "passed": rest_pass} for _ in range(12)]
        checks[0] = {"value": count, "tolerance": 0.25, "passed": count <= 0.25}
        checks[11] = {"value": ks, "tolerance": 0.25, "passed": ks <= 0.25}
        out.append({"scene": "s", "checks": checks})
    return {"model": model, "sigma0": sigma0, "scenes": out}


def test_structure_fit_selects_by_the_declared_rule():
    """Of the extent rows passing every check on every scene, the smallest max over scenes of max(count, RCS KS)
    (both over 0.25); the point-target row never; a row failing any check on any scene is out."""
    fit = load_script(FIT, "ars408_fit_structure")
    rows = [_row("point", None, (0.0, 0.0, True)),  # best figures, but the reference row
            _row("extent", 0.0, (0.10, 0.05, True), (0.05, 0.20, True)),  # worst scene 0.20 -> score 0.8
            _row("extent", 5.0, (0.02, 0.07, True), (0.15, 0.10, True)),  # worst scene 0.15 -> score 0.6
            _row("extent", 7.5, (0.01, 0.01, True), (0.01, 0.01, False)),  # fails another check on scene 2
            _row("extent", 10.0, (0.30, 0.01, True), (0.01, 0.01, True))]  # count fails on scene 1
    assert fit.select_sigma0(rows) == 5.0
    assert fit.select_sigma0(rows[:1] + rows[3:]) is None


def test_structure_fit_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    fit = load_script(FIT, "ars408_fit_structure")
    for argv, said in (([str(tmp_path / "missing")], "dataroot not found"),
                       ([str(tmp_path), "--grid", "5,x"], "--grid must be"),
                       ([str(tmp_path), "--grid", "500"], "--grid values")):
        with pytest.raises(SystemExit) as e:
            fit.main(argv)
        assert e.value.code == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and said in err, err
