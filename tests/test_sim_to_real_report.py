"""The sim-to-real study's logic on crafted results: configs per channel, the loss and recovery figures, the rule
that nothing is read before the scale check passes."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest
from scripts import load_script

from r4dyn.eval.results import Results

SCRIPT = Path(__file__).resolve().parents[1] / "studies" / "sim_to_real" / "run.py"


@pytest.fixture(scope="module")
def s2r():
    return load_script(SCRIPT, "sim_to_real_run")


def _res(abs_rel: dict[str, float], d1: float = 0.8, share: float = 1.0) -> Results:
    m = {(s, g): {"abs_rel": v, "d1": d1} for s in ("all", "day-clear") for g, v in abs_rel.items()}
    return Results("x", m, info={"structure": {"top_farther_share": share}})


def test_channel_configs_differ_from_the_synthetic_study_only_in_the_channel(s2r):
    study = s2r.study
    plan = study.PLANS["full"]
    for model in s2r.MODELS:
        base = study.study_config(plan, model, 1, 0.8).flat()
        for label, (channel, _) in s2r.channels(s2r.VERSION).items():
            cfg = s2r.channel_config(study, plan, model, label, 1, 0.8)
            assert cfg.data.radar_supervision_channel == cfg.data.radar_input_channel == channel
            changed = {k for k, v in cfg.flat().items() if v != base[k]}
            assert changed == (set() if label == "real" else {"data.radar_supervision_channel",
                                                               "data.radar_input_channel"})
    # every channel's r4dyn-l can fork from the one baseline checkpoint
    from r4dyn.train.loop import check_fork

    for label in s2r.LABELS:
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
    study = s2r.study
    metric_rows, loss_rows = s2r.analysis_rows(study, _results(s2r, True), "day-clear")
    assert len(metric_rows) == 6 and all(r[-1] == "3/3" for r in metric_rows)
    row = {(r[0], r[1]): r for r in loss_rows}
    li_cars = row[("r4dyn-li", "Cars")]
    assert li_cars[2].startswith("+10.0 %") and li_cars[3].startswith("+30.0 %")  # sim, naive losses
    assert li_cars[4].startswith("+20.0 (") and li_cars[5] == "67 %" and li_cars[6] == "agrees"
    _, loss_rows = s2r.analysis_rows(study, _results(s2r, False), "day-clear")
    assert all(r[6].startswith("not read:") and "failed the scale check" in r[6] for r in loss_rows)
    # one seed of three fails: the bracket gives that seed's reason (not the first seed's "passes")
    mixed = _results(s2r, True)
    mixed[("r4dyn-l", "sim")][1] = _res({"All": 0.21, "Cars": 0.33, "Pedestrians": 0.21}, d1=0.49)
    metric_rows, _ = s2r.analysis_rows(study, mixed, "day-clear")
    assert {(r[0], r[1]): r[-1] for r in metric_rows}[("r4dyn-l", "sim")] == "2/3 (unscaled d1 0.490 < 0.5)"


def _tree_hashes(folder: Path) -> dict[str, str]:
    import hashlib

    return {str(p.relative_to(folder)): hashlib.sha1(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def test_the_study_command_runs_on_a_nuscenes_dataroot(s2r, real_data, tmp_path, capsys, monkeypatch):
    """``run.py --dataroot ROOT --version V`` on a copy of the real scene-0523, RADAR_FRONT as the real channel: the
    channels are simulated into the dataroot, every run trains on its channel and is evaluated with RADAR_FRONT."""
    import json
    import shutil

    from nuscenes.nuscenes import NuScenes

    from r4dyn.eval.results import read_results

    root = Path(shutil.copytree(real_data / "nuscenes-scene-0523", tmp_path / "scene"))
    # the excerpt's one scene is an official val scene: name it in both splits (the documented splits.json)
    (root / "v1.0-mini" / "splits.json").write_text(json.dumps({"train": ["scene-0523"], "val": ["scene-0523"]}))
    tables = _tree_hashes(root / "v1.0-mini")
    work = tmp_path / "work"
    args = ["--dataroot", str(root), "--version", "v1.0-mini", "--plan", "smoke", "--out", str(work),
            "--max-eval", "3", "--workers", "1"]
    # sittings: one over before the first stage ends the call at once (exit 3, nothing stamped); one that ends in
    # the first training leaves that run's checkpoint and seconds to the next call
    assert s2r.main([*args, "--sitting", "1e-9"]) == 3
    assert "the sitting of 1e-09 min ended before odometry" in capsys.readouterr().err
    assert not list((work / "stamps").glob("*.json"))
    train_resuming = s2r.study.train_resuming

    def one_step_sitting(*a, stop_after_s=None, **kw):
        return train_resuming(*a, stop_after_s=0.0, **kw)

    monkeypatch.setattr(s2r.study, "train_resuming", one_step_sitting)
    assert s2r.main([*args, "--sitting", "60"]) == 3
    assert re.search(r"ended before train-s2r-\S+ at step 1 of \d+ \(checkpointed\)", capsys.readouterr().err)
    parts = list((work / "stamps").glob("part-train-*.json"))
    assert len(parts) == 1 and json.loads(parts[0].read_text())["step"] == 1
    monkeypatch.setattr(s2r.study, "train_resuming", train_resuming)
    assert s2r.main(args) == 0
    assert _tree_hashes(root / "v1.0-mini") == tables  # the dataset's own tables are never touched
    for version, channel in (("v1.0-mini-simradar", "RADAR_FRONT_SIM"), ("v1.0-mini-naive", "RADAR_FRONT_NAIVE")):
        nusc = NuScenes(version, str(root), verbose=False)
        assert all(channel in s["data"] for s in nusc.sample)
    results = {}
    for label, (channel, _) in s2r.channels("v1.0-mini").items():
        for model in s2r.MODELS:
            run = work / "runs" / s2r.run_name(model, label, 0)
            text = (run / "config.yaml").read_text()
            assert f"radar_supervision_channel: {channel}" in text and "use_sweeps: false" in text
            log = [json.loads(x) for x in (run / "train_log.jsonl").read_text().splitlines()]
            assert log[-1]["radar"] > 0  # the last epoch is past the radar start
            res = read_results(work / "eval" / run.name / "metrics.json")
            assert res.info["radar_input_channel" if model == "r4dyn-li" else "split"] == \
                ("RADAR_FRONT" if model == "r4dyn-li" else "val")
            results[(model, label)] = res
    first = next(iter(results.values()))
    assert first.counts[("all", "All")][0] == 3  # images
    assert all(r.counts == first.counts for r in results.values())  # the same ground truth for every run
    report = (work / "REPORT.md").read_text()
    assert "Real radar: its `RADAR_FRONT`" in report and "first 3 key frames only" in report
    for model in s2r.MODELS:  # a metric row per channel, a loss row per class
        assert all(f"| {model} | {label} |" in report for label in s2r.LABELS)
        assert all(f"| {model} | {group} |" in report for group in s2r.GROUPS)
    assert "--version v1.0-mini-simradar --radar-channel RADAR_FRONT_SIM" in report
    # a rerun resumes (every stage stamped); the same work folder with other data is refused
    capsys.readouterr()
    assert s2r.main(args) == 0
    assert "train s2r-" not in capsys.readouterr().err
    other = tmp_path / "other"
    (other / "v1.0-mini").mkdir(parents=True)
    with pytest.raises(SystemExit) as exc:
        s2r.main(["--dataroot", str(other), *args[2:]])
    assert exc.value.code == 2 and re.search("another plan or data", capsys.readouterr().err)
    with pytest.raises(SystemExit) as exc:
        s2r.main(["--dataroot", str(other), "--version", "v1.0-trainval", "--out", str(work)])
    assert exc.value.code == 2 and re.search("no table set folder v1.0-trainval", capsys.readouterr().err)


def test_the_report_names_the_commits_of_earlier_stages(s2r, tmp_path):
    import json

    study = s2r.study
    stamps = study.Stamps(tmp_path, study.PLANS["quick"], redo=False)
    for stage, commit in (("a", "c1"), ("b", "c1"), ("c", "c2"), ("d", "c3")):
        stamps.mark(stage, 1.0)
        doc = json.loads((tmp_path / "stamps" / f"{stage}.json").read_text()) | {"commit": commit}
        (tmp_path / "stamps" / f"{stage}.json").write_text(json.dumps(doc))
    # the synthetic study's report names every stage's commit, the sim-to-real one those of earlier runs only
    assert stamps.commits(["a", "b", "c", "d", "never-ran"]) == {"c1": ["a", "b"], "c2": ["c"], "c3": ["d"]}
    line = s2r.earlier_commits(stamps, {"a": (1.0, True), "b": (2.0, True), "c": (3.0, True), "d": (4.0, False)})
    assert line == " Stages of an earlier run ran at commit c1 (2 stages: a, b); c2 (1 stage: c); this report was " \
                   "written later."
    assert s2r.earlier_commits(stamps, {"d": (4.0, False)}) == ""


def test_bad_options_are_refused_before_any_stage(s2r, tmp_path, capsys):
    a_file = tmp_path / "a-file"
    a_file.write_text("not a folder")
    with pytest.raises(SystemExit) as exc:
        s2r.main(["--quick", "--out", str(a_file)])
    assert exc.value.code == 2 and re.search("exists and is not a directory", capsys.readouterr().err)
    for argv, needle in ((["--quick", "--workers", "0"], "--workers must be >= 1"),
                         (["--quick", "--converged"], "--quick and --converged are two plans"),
                         (["--converged", "--sitting", "0"], "--sitting must be a positive number of minutes"),
                         (["--dataroot", str(tmp_path), "--converged"], "plans of the synthetic world"),
                         (["--dataroot", str(tmp_path), "--device", "tpu"], "--device must be cpu, cuda or cuda:N"),
                         (["--quick", "--max-eval", "0"], "--max-eval must be >= 1")):
        with pytest.raises(SystemExit) as exc:
            s2r.main(argv)
        assert exc.value.code == 2 and needle in capsys.readouterr().err


def test_the_synthetic_source_follows_the_synthetic_studys_selection_and_test_split(s2r, tmp_path):
    """lambda_3 is the synthetic study's declared selection (its select stamp in the shared work folder), the tables
    are on the world's test scenes, the scale check on val."""
    import json

    study = s2r.study
    plan = study.PLANS["full"]
    src = s2r.synthetic_source(study, plan, tmp_path)  # no selection yet: the paper's weight
    assert src.radar_weight == 0.2 and src.models == ("r4dyn-l", "r4dyn-li") and src.table_split == "test"
    (tmp_path / "stamps").mkdir()
    (tmp_path / "stamps" / "select.json").write_text(json.dumps({"selected": None}))
    assert s2r.synthetic_source(study, plan, tmp_path).radar_weight == 0.2  # nothing selected
    (tmp_path / "stamps" / "select.json").write_text(json.dumps({"selected": 0.02}))
    src = s2r.synthetic_source(study, plan, tmp_path)
    assert src.models == ("r4dyn-l-w0.02", "r4dyn-li-w0.02")
    cfg = s2r.channel_config(study, plan, src.models[0], "sim", 0, 0.8, src)
    assert cfg.loss.radar.weight == 0.02 and cfg.data.radar_supervision_channel == "RADAR_FRONT_SIM"
    assert s2r.run_name(src.models[1], "naive", 2) == "s2r-r4dyn-li-w0.02-naive-s2"
    assert "loss.radar.weight=0.02" in s2r.config_overrides(study, plan, src.models[0], 0, 0.8, src)
    # the scale check reads val: passing test numbers with failing val runs stay unread
    _, rows = s2r.analysis_rows(study, _results(s2r, True), "day-clear", _results(s2r, False))
    assert all(r[6].startswith("not read:") for r in rows)
    _, rows = s2r.analysis_rows(study, _results(s2r, False), "day-clear", _results(s2r, True))
    assert not any(r[6].startswith("not read:") for r in rows)


def test_channels_replace_the_worlds_own_but_never_a_dataroots(s2r, tmp_path, monkeypatch):
    """simulate_channels: on the synthetic world (the study's own) a conversion of another simulator version is
    replaced (overwrite); on a user's nuScenes dataroot nothing is written over (the conversion refuses instead)."""
    import simradar.convert as convert
    from simradar.convert import Summary

    seen = []

    def fake(root, version, cfg, **kw):
        seen.append((kw["naive"], kw["overwrite"]))
        return Summary(jobs=1, folders=(tmp_path / "t",), figures={"points_mean": 1.0})

    monkeypatch.setattr(convert, "convert_nuscenes", fake)
    plan = s2r.study.PLANS["quick"]
    for synthetic in (True, False):
        seen.clear()
        s2r.simulate_channels(s2r.Source(tmp_path, "v1.0-synth", synthetic=synthetic), plan, 1)
        assert seen == [(False, synthetic), (True, synthetic)]


def test_the_report_says_where_its_radar_weight_came_from(s2r, tmp_path):
    """The synthetic source falls back to the paper's lambda_3 without a selection; the report must say why."""
    study, plan = s2r.study, s2r.study.PLANS["converged"]
    (tmp_path / "stamps").mkdir()
    src = s2r.synthetic_source(study, plan, tmp_path)
    assert src.radar_weight == study.PAPER_WEIGHT
    assert "has not run" in src.radar_weight_origin
    (tmp_path / "stamps" / "select.json").write_text('{"selected": null}')
    assert "chose no value" in s2r.synthetic_source(study, plan, tmp_path).radar_weight_origin
    (tmp_path / "stamps" / "select.json").write_text('{"selected": 0.006}')
    src = s2r.synthetic_source(study, plan, tmp_path)
    assert src.radar_weight == 0.006 and src.radar_weight_origin == " (the synthetic study's selection on val)"
    assert s2r.Source(tmp_path, "v1.0-mini", synthetic=False).radar_weight_origin == " (the paper's)"
