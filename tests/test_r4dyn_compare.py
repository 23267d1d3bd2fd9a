"""`r4dyn eval A --compare B ...`: hand-written metrics files with known improvements, the metrics.json round
trip, a mixed checkpoint + metrics.json comparison, entry names and the CLI error cases."""

from __future__ import annotations

import json
import math

import pytest

from r4dyn.cli import main
from r4dyn.eval.compare import entry_names, load_metrics_json
from r4dyn.eval.results import Results
from r4dyn.eval.run import evaluate, write_outputs

SIZE = (128, 64)
VERSION = "v1.0-synth"
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """Tiny synthetic nuScenes (1 scene, 1.5 s: 2 evaluable key frames) and an untrained baseline checkpoint."""
    import torch
    from nuscenes.nuscenes import NuScenes

    from r4dyn.train import load_preset
    from r4dyn.train.checkpoint import save_checkpoint
    from r4dyn.train.loop import build_models
    from simradar.synth.dataset import synthesize

    out = tmp_path_factory.mktemp("r4dyn_compare")
    synthesize(out, "nuscenes", 1, 1.5, 0, "tiny", ("clear",))
    root = out / "nuscenes"
    cfg = load_preset("baseline").replace(size_wh=SIZE)
    torch.manual_seed(0)
    depth_net, pose_net = build_models(cfg)
    run = out / "run"
    save_checkpoint(run, {"step": 0, "depth_net": depth_net.state_dict(), "pose_net": pose_net.state_dict(),
                          "config": cfg.to_dict()})
    nusc = NuScenes(version=VERSION, dataroot=str(root), verbose=False)
    return root, run, nusc


def _metrics(abs_rel, rmse=5.0, d1=0.8):
    return {"abs_rel": abs_rel, "sq_rel": 1.0, "rmse": rmse, "rmse_log": 0.3, "d1": d1, "d2": 0.9, "d3": 0.95}


def _write_doc(path, name, results, median_scaling=None):
    path.parent.mkdir(parents=True, exist_ok=True)
    info = {"preset": "baseline", "images": 3}
    if median_scaling is not None:
        info["median_scaling"] = median_scaling
    path.write_text(json.dumps({"format": "r4dyn-results/1", "name": name, "info": info, "results": results}))
    return path


def test_compare_marks_median_scaled_entries_and_warns_when_it_mixes_them(tmp_path, capsys):
    """A median-scaled entry (the paper's M*) is given the true scale per image: its row carries the mark, and a
    comparison of scaled with unscaled entries says first that its improvements compare two protocols."""
    res = {"all": {"All": _metrics(0.25)}}
    plain = _write_doc(tmp_path / "a" / "metrics.json", "plain", res, median_scaling=False)
    scaled = _write_doc(tmp_path / "b" / "metrics.json", "scaled", {"all": {"All": _metrics(0.125)}},
                        median_scaling=True)
    assert main(["eval", str(plain), "--compare", str(scaled), "--out", str(tmp_path / "mixed")]) == 0
    captured = capsys.readouterr()
    md = (tmp_path / "mixed" / "compare.md").read_text()
    assert "| scaled (M*) | 0.125 |" in md and "| plain | 0.250 |" in md
    assert md.index("**Warning: mixed scaling: scaled median-scaled (M*), plain not") < md.index("## All points")
    assert "r4dyn: warning: mixed scaling" in captured.err
    also = _write_doc(tmp_path / "c" / "metrics.json", "also", res, median_scaling=True)
    assert main(["eval", str(scaled), "--compare", str(also), "--out", str(tmp_path / "same")]) == 0
    captured = capsys.readouterr()
    md = (tmp_path / "same" / "compare.md").read_text()
    assert "# Comparison (baseline: scaled (M*))" in md and "Warning" not in md and "warning" not in captured.err


def test_compare_hand_written_metrics(tmp_path, capsys):
    base = _write_doc(tmp_path / "a" / "metrics.json", "base", {
        "all": {"All": _metrics(0.25), "Cars": _metrics(0.5, rmse=10.0, d1=0.5)},
        "day-clear": {"All": _metrics(0.25)}, "night": {"All": _metrics(0.4)}})
    new = _write_doc(tmp_path / "b" / "metrics.json", "new", {
        "all": {"All": _metrics(0.2, rmse=6.0, d1=0.9), "Cars": _metrics(0.25, rmse=12.0, d1=0.6)},
        "day-clear": {"All": _metrics(0.3)}, "rain": {"All": _metrics(0.1)}, "night": {"All": _metrics(0.2)}})
    # no --data: nothing has to be evaluated; default out = first entry's folder / compare
    assert main(["eval", str(base), "--compare", str(new)]) == 0
    printed = capsys.readouterr().out
    out = tmp_path / "a" / "compare"
    assert sorted(p.name for p in out.iterdir()) == ["classes.png", "compare.json", "compare.md"]
    md = (out / "compare.md").read_text()
    assert printed == md
    assert "# Comparison (baseline: base)" in md
    headers = [line for line in md.splitlines() if line.startswith("| Method |")]
    head_new, class_new, cond_new = [line for line in md.splitlines() if line.startswith("| new |")]
    assert len(headers) == 3
    # headline: all seven metrics of all points, Cars AbsRel, improvements 0.2 vs 0.25 -> +20.0 %, cars +50.0 %
    assert headers[0].startswith("| Method | AbsRel | SqRel | RMSE | RMSElog | δ<1.25 | δ<1.25² | δ<1.25³ | Cars")
    assert head_new == ("| new | 0.200 | 1.000 | 6.000 | 0.300 | 0.900 | 0.900 | 0.950 | 0.250 | +20.0 % | "
                        "+50.0 % |")
    # class table: Cars abs_rel 0.25 vs 0.5 -> +50.0 %, rmse 12 vs 10 -> -20.0 %, d1 0.6 vs 0.5 -> +20.0 %
    assert class_new.startswith("| new | 0.250 (+50.0 %) | 1.000 (+0.0 %) | 12.000 (-20.0 %) | 0.300 (+0.0 %) | "
                                "0.600 (+20.0 %) | - |")  # NP-Cars missing in both
    assert headers[1].startswith("| Method | Cars AbsRel | Cars SqRel |")
    assert headers[2] == "| Method | all AbsRel | day-clear AbsRel | rain AbsRel | night AbsRel |"
    # conditions: all 0.2 vs 0.25 -> +20.0 %, day-clear 0.3 vs 0.25 -> -20.0 %, rain no baseline, night +50 %
    assert cond_new == "| new | 0.200 (+20.0 %) | 0.300 (-20.0 %) | 0.100 | 0.200 (+50.0 %) |"
    assert "| base | 0.250 | 0.250 | - | 0.400 |" in md
    doc = json.loads((out / "compare.json").read_text())
    assert doc["format"] == "r4dyn-results-set/1" and doc["baseline"] == "base"
    entries = {e["name"]: e for e in doc["entries"]}
    assert [e["name"] for e in doc["entries"]] == ["base", "new"] and entries["new"]["info"]["evaluated"] is False
    assert entries["new"]["info"]["source"] == str(new) and entries["base"]["info"]["preset"] == "baseline"
    assert entries["new"]["results"]["rain"]["All"]["abs_rel"] == 0.1
    assert set(doc["improvements"]) == {"new"}
    imp = doc["improvements"]["new"]
    assert imp["all"]["All"]["abs_rel"] == pytest.approx(20.0)
    assert imp["all"]["All"]["rmse"] == pytest.approx(-20.0)
    assert imp["all"]["All"]["d1"] == pytest.approx(12.5)
    assert imp["all"]["Cars"]["abs_rel"] == pytest.approx(50.0)
    assert imp["day-clear"]["All"]["abs_rel"] == pytest.approx(-20.0)
    assert imp["rain"]["All"]["abs_rel"] is None  # the baseline has no rain images
    assert (out / "classes.png").read_bytes()[:8] == PNG


def test_metrics_json_round_trip(scene, tmp_path):
    root, run, nusc = scene
    results = evaluate(run, root, VERSION, split="all", nusc=nusc, name="run")
    assert ("all", "All") in results.metrics and results.info["images"] == 2
    paths = write_outputs(tmp_path / "ev", results)
    back = load_metrics_json(paths["json"])
    assert back.metrics == results.metrics and list(back.metrics) == list(results.metrics)
    assert back.counts == results.counts
    assert back.name == "run" and back.info["images"] == 2 and back.info["preset"] == "baseline"


def test_cli_compare_checkpoint_and_metrics_json(scene, tmp_path, capsys):
    root, run, nusc = scene
    # the same checkpoint evaluated before, stored under another name: every improvement must be 0
    ref = write_outputs(tmp_path / "ref", evaluate(run, root, VERSION, split="all", nusc=nusc, name="earlier"))["json"]
    out = tmp_path / "cmp"
    assert main(["eval", str(run), "--data", f"nuscenes:{root}", "--split", "all", "--compare", str(ref),
                 "--out", str(out)]) == 0
    capsys.readouterr()
    assert sorted(p.name for p in out.iterdir()) == ["classes.png", "compare.json", "compare.md", "run"]
    assert sorted(p.name for p in (out / "run").iterdir()) == ["classes.png", "metrics.json", "metrics.md"]
    doc = json.loads((out / "compare.json").read_text())
    entries = {e["name"]: e for e in doc["entries"]}
    assert list(entries) == ["run", "earlier"] and doc["baseline"] == "run"
    assert entries["run"]["info"]["evaluated"] is True and entries["earlier"]["info"]["evaluated"] is False
    assert entries["run"]["results"] == entries["earlier"]["results"]
    values = [v for per_group in doc["improvements"]["earlier"].values() for m in per_group.values()
              for v in m.values() if v is not None]
    assert values and all(v == 0.0 for v in values)
    assert load_metrics_json(out / "run" / "metrics.json").metrics == load_metrics_json(ref).metrics
    assert "| earlier | " in (out / "compare.md").read_text()


def test_entry_names(tmp_path):
    paths = []
    for run in ("runA", "runB"):
        (tmp_path / run / "checkpoints").mkdir(parents=True)
        paths.append(tmp_path / run / "checkpoints" / "last.ckpt")
        paths[-1].write_bytes(b"")
    single = tmp_path / "step_0000005.ckpt"
    single.write_bytes(b"")
    assert entry_names([paths[0], paths[1], single]) == ["runA", "runB", "step_0000005"]
    assert entry_names([paths[0], paths[0]]) == ["runA", "runA-2"]
    assert entry_names([tmp_path / "runA", tmp_path / "runB"]) == ["runA", "runB"]  # run directories
    # metrics.json entries are named by their stored checkpoint name; equal names -> folder above eval/
    jsons = [tmp_path / r / "eval" / "metrics.json" for r in ("runA", "runB")]
    stored = [Results(n, {}) for n in ("last", "last")]
    assert entry_names(jsons, stored) == ["runA", "runB"]
    assert entry_names(jsons, [Results("x", {}), Results("y", {})]) == ["x", "y"]


@pytest.mark.parametrize("case", ["no-data", "missing", "not-metrics", "bad-json", "bad-value", "kitti"])
def test_cli_compare_errors(scene, tmp_path, capsys, case):
    root, run, _ = scene
    good = _write_doc(tmp_path / "good" / "metrics.json", "good", {"all": {"All": _metrics(0.2)}})
    other = tmp_path / "other.json"
    other.write_text({"not-metrics": '{"results": [1, 2]}', "bad-json": "{nope", "bad-value":
                      '{"format": "r4dyn-results/1", "results": {"all": {"All": {"abs_rel": "x"}}}}'}.get(case, "{}"))
    args = {
        "no-data": [str(good), "--compare", str(run)],
        "missing": [str(good), "--compare", str(tmp_path / "nope.ckpt")],
        "not-metrics": [str(good), "--compare", str(other)],
        "bad-json": [str(other), "--compare", str(good)],
        "bad-value": [str(good), "--compare", str(other)],
        "kitti": [str(run), "--data", f"kitti:{root}", "--compare", str(good)],
    }[case]
    assert main(["eval", *args, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("r4dyn: error: "), err
    expected = {"no-data": "--data", "missing": "nope.ckpt", "not-metrics": "other.json", "bad-json": "other.json",
                "bad-value": "other.json", "kitti": "nuscenes"}[case]
    assert expected in err[0]
    assert not (tmp_path / "o").exists()  # nothing written on a user error


def test_round_trip_keeps_nan(tmp_path):
    path = _write_doc(tmp_path / "m.json", "m", {"all": {"All": {**_metrics(0.2), "rmse": None}}})
    back = load_metrics_json(path)
    assert math.isnan(back.value("all", "All", "rmse")) and back.value("all", "All", "abs_rel") == 0.2
