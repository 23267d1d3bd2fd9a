"""The synthetic study's logic on crafted results: configs, the scale check, the verdict rule and the claims."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import pytest
from scripts import load_script

import r4dyn.study as study
from r4dyn.eval.results import Results

SCRIPT = Path(__file__).resolve().parents[1] / "studies" / "synthetic" / "run_study.py"


@pytest.fixture(scope="module")
def script():
    """The study's command and report (a script: loaded from its file; the orchestration is r4dyn.study)."""
    return load_script(SCRIPT, "run_study")


def _res(all_abs: float, cars_abs: float, d1: float = 0.8, share: float = 1.0) -> Results:
    m = {(s, g): {"abs_rel": v, "d1": d1} for s in ("all", "day-clear") for g, v in (("All", all_abs),
                                                                                       ("Cars", cars_abs))}
    return Results("x", m, info={"structure": {"top_farther_share": share, "top_over_road_median": 2.0}})


def test_study_configs_follow_the_plan(script):
    plan = study.PLANS["full"]
    li = study.study_config(plan, "r4dyn-li", 2, 0.8)
    s = li.schedule  # the paper's schedule in proportion
    assert (s.epochs, s.lr_step_epochs, s.radar_start_epoch, li.optim.radar_lr) == (4, 1, 3, 1e-5)
    assert li.seed == 2 and li.data.size_wh == plan.size_wh and li.model.init_depth_m == plan.init_depth_m
    assert li.model.init_forward_m == 0.8
    assert li.data.radar_input and li.data.target_stride == plan.target_stride and li.data.use_sweeps
    ab = study.study_config(plan, study.ABLATION, 0, 0.8)
    assert ab.model.init_depth_m is None and ab.model.init_forward_m is None
    assert ab.loss.velocity and not ab.data.radar_supervision
    md = study.study_config(plan, "monodepth2", 0, 0.8)
    assert md.eval.median_scaling and not md.loss.velocity
    sets = study.overrides(plan, "baseline", 0, 0.8)
    assert "schedule.epochs=4" in sets and "model.init_depth_m=10.0" in sets and "model.init_forward_m=0.8" in sets
    assert "data.size_wh=[128, 64]" in sets
    # the r4dyn-l fork is legal: baseline and r4dyn-l differ only in fork fields
    from r4dyn.train.loop import check_fork

    check_fork(study.study_config(plan, "baseline", 0, 0.8), study.study_config(plan, "r4dyn-l", 0, 0.8), 30, 10)
    for p in study.PLANS.values():
        assert p.epochs % 4 == 0 and len(p.seeds) >= (1 if p.name == "quick" else 3)


def test_equivalent_commands_parse_and_name_the_table_set(script, tmp_path):
    """The report's r4dyn commands are valid for r4dyn's own parser and name the study's table set: the sim-to-real
    study adds V-simradar / V-naive tables to the same dataroot, so without --version r4dyn could not choose."""
    import shlex

    from r4dyn.cli import build_parser

    cmds = [c for c in script.commands(study.PLANS["quick"], tmp_path, 0.8, 87) if c.startswith("r4dyn ")]
    assert [shlex.split(c)[1] for c in cmds] == ["train"] * 5 + ["eval"]
    parsed = [build_parser().parse_args(shlex.split(c)[1:]) for c in cmds]
    assert all(a.version == study.VERSION for a in parsed)
    base, fork, rest = parsed[1:4]  # baseline stops at the radar start, r4dyn-l forks there, baseline resumes
    assert base.preset == "baseline" and base.max_steps == 87 and base.resume is None
    assert fork.preset == "r4dyn-l" and fork.fork_from == str(Path(base.out) / "checkpoints" / "step_0000087.ckpt")
    assert rest.resume == str(Path(base.out) / "checkpoints" / "last.ckpt") and rest.out == base.out
    assert rest.max_steps is None and not rest.set  # the stored config continues unchanged
    assert "FORK_STEP" in script.commands(study.PLANS["quick"], tmp_path, 0.8)[3]  # not known yet: a placeholder


def test_scale_check(script):
    assert study.scale_check("baseline", _res(0.2, 0.3)) == (True, "passes")
    ok, why = study.scale_check("baseline", _res(0.9, 0.9, d1=0.1))
    assert not ok and "unscaled d1 0.100 < 0.5" in why
    ok, why = study.scale_check("monodepth2", _res(0.9, 0.9, d1=0.1))  # median-scaled: no metric requirement
    assert ok
    ok, why = study.scale_check("r4dyn-l", _res(0.2, 0.3, share=0.5))
    assert not ok and "50 %" in why


def test_verdict_rule(script):
    assert study.verdict([10.0, 12.0, 14.0], 5.0) == pytest.approx((12.0, 2 / math.sqrt(3), "agrees"))
    assert study.verdict([1.0, 2.0, 3.0], 5.0)[2] == "disagrees"
    assert study.verdict([0.0, 10.0, 20.0], 5.0)[2] == "within the seed spread"
    assert study.verdict([6.0], 5.0) == (6.0, 0.0, "agrees")  # one seed: the value decides
    assert study.verdict([float("nan")], 5.0)[2] == "n/a"


def test_claims_on_crafted_results(script):
    base = [_res(0.20, 0.40), _res(0.21, 0.40), _res(0.19, 0.40)]
    results = {"monodepth2": base, "baseline": base,
               "r4dyn-l": [_res(0.19, 0.30), _res(0.20, 0.29), _res(0.18, 0.31)],
               "r4dyn-li": [_res(0.22, 0.39), _res(0.23, 0.39), _res(0.21, 0.39)]}
    checks = dict.fromkeys(results, True)
    rows = {r[0]: r for r in script.claim_rows(results, {}, checks)}
    cars_l = rows["r4dyn-l lowers Cars AbsRel vs baseline (day-clear)"]
    assert cars_l[1:3] == ["+27.9 %", "> +5.0 %"] and cars_l[4] == "+25.0, +27.5, +22.5" and cars_l[5] == "agrees"
    assert rows["r4dyn-li lowers Cars AbsRel vs baseline (day-clear)"][5] == "disagrees"  # +2.5 % every seed
    assert rows["r4dyn-li overall AbsRel not worse than baseline (day-clear)"][5] == "disagrees"  # -10 % each
    gap = rows["r4dyn-l: the Cars gain exceeds the overall gain (points) (day-clear)"]
    assert gap[5] == "agrees"
    checks["r4dyn-li"] = False
    rows = {r[0]: r for r in script.claim_rows(results, {}, checks)}
    assert rows["r4dyn-li lowers Cars AbsRel vs baseline (day-clear)"][5].startswith("not read: r4dyn-li")
    assert rows["r4dyn-l lowers Cars AbsRel vs baseline (day-clear)"][5] == "agrees"
    transfer = {"monodepth2": [_res(0.5, 0.5)], "r4dyn-li": [_res(0.4, 0.5)]}
    checks["r4dyn-li"] = True
    rows = {r[0]: r for r in script.claim_rows({k: v[:1] for k, v in results.items()}, transfer, checks)}
    assert rows[script.TRANSFER_CLAIM[0]][3:] == ["+20.0 %", "+20.0", "agrees"]


def test_stamps_refuse_another_plan(script, tmp_path, capsys):
    quick = study.PLANS["quick"]
    st = study.Stamps(tmp_path, quick, redo=False)
    st.mark("synth", 1.0)
    assert study.Stamps(tmp_path, quick, redo=False).done("synth")["seconds"] == 1.0
    with pytest.raises(SystemExit) as exc:
        study.Stamps(tmp_path, study.PLANS["full"], redo=False)
    assert exc.value.code == 2 and re.search("another plan", capsys.readouterr().err)
    assert study.Stamps(tmp_path, study.PLANS["full"], redo=True).done("synth") is None


def test_radar_trace_region_ratios_on_a_crafted_frame():
    """radar_trace.region_ratios: known medians per region of a 12x8 frame (GT 10 m everywhere)."""
    import numpy as np

    trace = load_script(SCRIPT.with_name("radar_trace.py"), "radar_trace")
    h, w = 12, 8
    gt = np.full((h, w), 10.0)
    gt[0, 0] = 0.0  # no GT: left out everywhere
    depth = np.full((h, w), 10.0)
    depth[: h // 3] = 5.0  # top third at half the depth
    depth[3 * h // 4:] = 20.0  # road band twice as far
    mask = np.zeros((h, w), bool)
    mask[5:7, 2:5] = True  # a supervised object, 1.5x too far
    depth[mask] = 15.0
    depth[5, 6] = 30.0  # its radar pixel r_j (row 5, col 6), outside W
    source = np.where(mask, 5 * w + 6, -1)
    target = np.where(mask, 9.0, 0.0)
    r = trace.region_ratios(depth, target, mask, source, gt)
    assert r["supervised"] == pytest.approx(1.5) and r["target"] == pytest.approx(0.9)
    assert r["radar_px"] == pytest.approx(3.0)
    assert r["top"] == pytest.approx(0.5) and r["road"] == pytest.approx(2.0)
    assert r["unsupervised"] == pytest.approx(1.0)  # 31 pixels at 0.5, 34 at 1.0, 24 at 2.0, one at 3.0


@pytest.fixture(scope="module")
def budget():
    return load_script(SCRIPT.with_name("radar_budget.py"), "radar_budget")


def test_radar_budget_reads_the_record_at_the_fork(budget):
    """radar_budget.record_at: the last validation at or before a step (the baseline's state at the radar start)."""
    records = [{"step": 50, "median_ratio": 0.9}, {"step": 100, "median_ratio": 1.1}, {"step": 150, "x": 2}]
    assert budget.record_at(records, 120)["median_ratio"] == 1.1
    assert budget.record_at(records, 100)["step"] == 100  # at the step itself
    assert budget.record_at(records, 49) is None


def test_radar_budget_refuses_bad_rows_before_training(budget, tmp_path, capsys):
    """Every row option is checked before the work folder is read (exit 2, one line naming the option)."""
    work = tmp_path / "no-study"
    for argv, needle in ((["--radar-weights", "0"], "--radar-weights must be positive"),
                         (["--epochs", "6"], "--epochs: multiples of 4"),
                         (["--sizes", "128x64"], "128x64 is the study's own input size"),
                         (["--sizes", "100x64"], "--sizes: data.size_wh must be multiples of 32"),
                         (["--sizes", "wide"], "size must look like 576x320")):
        with pytest.raises(SystemExit) as exc:
            budget.main(["--work", str(work), "--report", str(tmp_path / "r.md"), *argv])
        assert exc.value.code == 2 and needle in capsys.readouterr().err, argv
    assert not work.exists() and not (tmp_path / "r.md").exists()
    study_wh = (128, 64)
    assert budget.Row(40, study_wh).folder(study_wh) == "e40"  # the committed runs keep their folders
    assert budget.Row(4, (320, 192)).folder(study_wh) == "e4-320x192"
    assert budget.Row(4, study_wh, automask=False).folder(study_wh) == "e4-no-automask"
    assert budget.Row(4, (320, 192)).label(study_wh, " epochs") == "4 epochs at 320x192"


def test_train_resuming_continues_interrupted_runs_and_forks(script, synth_root, tmp_path):
    """The studies' one resume rule (train_resuming; train_until up to a fork checkpoint): a run with a last
    checkpoint continues it (a fork that started is its own run), a new one starts fresh or from its fork; every
    step is trained once."""
    from r4dyn.data import NuScenesDepth
    from r4dyn.train import load_preset

    cfg_l = load_preset("r4dyn-l").replace(size_wh=(64, 64), batch_size=2, epochs=2, radar_start_epoch=1,
                                           tensorboard=False, use_sweeps=True, target_stride=8)
    cfg_b = cfg_l.replace(radar_supervision=False, preset="baseline")
    data = NuScenesDepth(synth_root, "v1.0-synth", spec=cfg_l.data)  # 5 items: 2 steps per epoch

    def steps(run: Path) -> list[int]:
        return [r["step"] for r in study.read_jsonl(run / "train_log.jsonl")]

    def call(cfg, run, **kw) -> tuple[int, int]:  # (the step reached, the steps this call trained)
        info = study.train_resuming(cfg, data, run, "cpu", None, **kw)
        assert info["steps_per_epoch"] == 2
        return info["step"], info["steps_this_call"]

    base, fork_run = tmp_path / "baseline", tmp_path / "r4dyn-l"
    assert call(cfg_b, base, max_steps=1) == (1, 1)  # interrupted
    fork = study.train_until(cfg_b, data, base, "cpu", None, 2)  # to the fork step: continued, not restarted
    assert fork == base / "checkpoints" / "step_0000002.ckpt" and fork.is_file() and steps(base) == [1, 2]
    assert study.train_until(cfg_b, data, base, "cpu", None, 2, before=pytest.fail) == fork  # there: no training
    assert call(cfg_l, fork_run, fork_from=fork, max_steps=3) == (3, 1)
    assert call(cfg_l, fork_run, fork_from=fork) == (4, 1)  # the started fork continues; no second fork
    assert steps(fork_run) == [1, 2, 3, 4]
    assert call(cfg_b, base) == (4, 2) and steps(base) == [1, 2, 3, 4]


def test_a_study_in_sittings_trains_every_step_once_and_adds_up_the_time(script, tmp_path):
    """train_all over sittings that each end after one training step: every call stops with SittingOver at the
    step it reached (checkpointed), the next continues, and the runs' logs equal those of one uninterrupted call;
    a run's stamp holds the seconds of all its sittings. A sitting with no time left starts nothing."""
    from dataclasses import replace

    from simradar.synth.dataset import synthesize

    plan = replace(study.PLANS["quick"], name="sittings", scenes=2, seconds=3.0, seeds=(0,), batch_size=2,
                   target_stride=8, val_every=0, test_scenes=0, radar_weights=(0.2,))
    variants = ["baseline", "r4dyn-l"]

    class OneStep(study.Sitting):  # time left for one step of each training call, never for a second
        def left_s(self) -> float:
            return 1e-9

    def world(name: str) -> Path:
        work = tmp_path / name
        synthesize(work / "data", "nuscenes", plan.scenes, plan.seconds, 0, "tiny", ("clear",))
        return work

    def stamp_of(work: Path, stage: str) -> dict:
        return json.loads((work / "stamps" / f"{stage}.json").read_text())

    def logs(work: Path) -> dict[str, list[float]]:
        return {m: [r["loss"] for r in study.read_jsonl(work / "runs" / f"{m}-s0" / "train_log.jsonl")]
                for m in variants}

    whole = world("whole")
    study.train_all(plan, whole, study.Stamps(whole, plan, False), {}, 0.8, variants)
    total = len(logs(whole)["baseline"])
    fork = study.radar_start_step(plan, whole)
    assert total == 4 * stamp_of(whole, "train-baseline-s0")["steps_per_epoch"] and 0 < fork < total

    work = world("sat")
    with pytest.raises(study.SittingOver) as over:
        study.train_all(plan, work, study.Stamps(work, plan, False), {}, 0.8, variants, study.Sitting(0.0))
    assert over.value.stage == "train-baseline-s0" and not (work / "runs").exists()
    where = []
    for _ in range(3 * total):
        try:
            study.train_all(plan, work, study.Stamps(work, plan, False), {}, 0.8, variants, OneStep())
            break
        except study.SittingOver as e:
            where.append((e.stage, e.step))
    # one step a call: baseline up to the fork step, the fork to its end, then the rest of baseline (a call that
    # reaches a run's last step goes on to the next run)
    b, rest = "train-baseline-s0", range(fork + 1, total)
    assert where == [(b, s) for s in range(1, fork)] + [("train-r4dyn-l-s0", s) for s in rest] + [(b, s) for s in rest]
    for m in variants:
        assert logs(work)[m] == pytest.approx(logs(whole)[m], abs=1e-6)
    assert stamp_of(work, b)["step"] == total
    assert 0 < stamp_of(work, f"part-{b}")["seconds"] < stamp_of(work, b)["seconds"]


def test_study_commands_refuse_bad_options_before_any_stage(script, tmp_path, capsys):
    a_file = tmp_path / "a-file"
    a_file.write_text("not a folder")
    for argv, needle in ((["--quick", "--out", str(a_file)], "exists and is not a directory"),
                         (["--quick", "--out", str(a_file / "sub")], "a-file: exists and is not a directory"),
                         (["--quick", "--out", str(tmp_path / "w"), "--report", str(tmp_path)], "is a directory")):
        with pytest.raises(SystemExit) as exc:
            script.main(argv)
        assert exc.value.code == 2 and re.search(needle, capsys.readouterr().err)
    assert not (tmp_path / "w" / "stamps").exists()  # refused before the first stage
    for argv, needle in ((["--quick", "--workers", "0"], "--workers must be >= 1"),
                         (["--device", "tpu"], "--device must be cpu, cuda or cuda:N"),
                         (["--plan", "converged", "--quick"], "--plan converged contradicts --quick"),
                         (["--plan", "gpu"], "--plan gpu runs on CUDA"),
                         (["--sitting", "0"], "--sitting must be a positive number of minutes")):
        with pytest.raises(SystemExit) as exc:
            script.main(argv)
        assert exc.value.code == 2 and needle in capsys.readouterr().err


def test_variants_set_the_radar_weight_and_fork_from_baseline(script):
    plan = study.PLANS["full"]
    assert study.variant("r4dyn-l", 0.2) == "r4dyn-l" and study.variant("r4dyn-l", 0.02) == "r4dyn-l-w0.02"
    assert study.split_variant("r4dyn-li-w0.006") == ("r4dyn-li", 0.006)
    assert study.split_variant(study.ABLATION) == (study.ABLATION, 0.2)
    cfg = study.study_config(plan, "r4dyn-l-w0.006", 1, 0.8)
    assert cfg.loss.radar.weight == 0.006 and cfg.preset == "r4dyn-l" and cfg.seed == 1
    assert study.study_config(plan, "r4dyn-l", 1, 0.8).loss.radar.weight == 0.2
    assert "loss.radar.weight=0.006" in study.overrides(plan, "r4dyn-l-w0.006", 0, 0.8)
    from r4dyn.train.loop import check_fork

    check_fork(study.study_config(plan, "baseline", 1, 0.8), cfg, 30, 10)  # every grid fork is legal
    runs = study.first_runs(plan)
    assert runs[:2] == ["monodepth2", "baseline"] and runs[2:7] == ["r4dyn-l", "r4dyn-l-w0.06", "r4dyn-l-w0.02",
                                                                    "r4dyn-l-w0.006", "r4dyn-l-w0.002"]
    assert plan.radar_weights == (0.2, 0.06, 0.02, 0.006, 0.002) and plan.test_scenes >= 3


def test_radar_weight_selection_follows_the_declared_rule(script, monkeypatch):
    plan = study.PLANS["full"]
    ok, bad = 0.8, 0.2  # unscaled d1: passes / fails the scale check
    table = {"monodepth2": (0.3, 0.3, ok), "baseline": (0.3, 0.3, ok), "r4dyn-li": (0.3, 0.3, bad),
             "r4dyn-l": (0.4, 0.20, bad), "r4dyn-l-w0.06": (0.35, 0.22, ok), "r4dyn-l-w0.02": (0.3, 0.21, ok),
             "r4dyn-l-w0.006": (0.28, 0.25, ok), "r4dyn-l-w0.002": (0.27, 0.26, ok), study.ABLATION: (0.9, 0.9, bad)}

    def fake(plan_, work, split, variants):
        return {m: [_res(table[m][0], table[m][1], d1=table[m][2]) for _ in plan_.seeds] for m in variants}

    monkeypatch.setattr(study.synthetic, "load_results", fake)
    sel = study.select_radar_weight(plan, None)
    # 0.2 has the lowest Cars AbsRel but fails; of the passing weights 0.02 has the lowest
    assert sel["fallback"] and sel["paper_fails"] == ["r4dyn-l", "r4dyn-li"] and sel["selected"] == 0.02
    assert study.second_runs(sel) == ["r4dyn-li-w0.02"]
    assert study.claim_models(sel) == {"monodepth2": "monodepth2", "baseline": "baseline",
                                       "r4dyn-l": "r4dyn-l-w0.02", "r4dyn-li": "r4dyn-li-w0.02"}
    # one failing seed rules a weight out
    monkeypatch.setattr(study.synthetic, "load_results", lambda p, w, s, v: {
        m: [_res(table[m][0], table[m][1], d1=(bad if (m == "r4dyn-l-w0.02" and i == 1) else table[m][2]))
            for i in range(len(p.seeds))] for m in v})
    assert study.select_radar_weight(plan, None)["selected"] == 0.06
    # nothing passes: nothing selected, the paper's models stay the claim models
    table.update({k: (v[0], v[1], bad) for k, v in table.items() if k.startswith("r4dyn-l")})
    monkeypatch.setattr(study.synthetic, "load_results", fake)
    sel = study.select_radar_weight(plan, None)
    assert sel["selected"] is None and study.second_runs(sel) == [] and study.claim_models(sel)["r4dyn-l"] == "r4dyn-l"
    # everything passes at the paper's weight: no fallback, the paper's weight is kept
    table.update({k: (v[0], v[1], ok) for k, v in table.items()})
    sel = study.select_radar_weight(plan, None)
    assert not sel["fallback"] and sel["selected"] == 0.2 and study.second_runs(sel) == []


def test_claims_read_with_the_selected_variants(script):
    base = [_res(0.20, 0.40)] * 3
    results = {"monodepth2": base, "baseline": base, "r4dyn-l": [_res(0.5, 0.5)] * 3,
               "r4dyn-li": [_res(0.5, 0.5)] * 3, "r4dyn-l-w0.02": [_res(0.20, 0.30)] * 3,
               "r4dyn-li-w0.02": [_res(0.20, 0.28)] * 3}
    checks = dict.fromkeys(results, True) | {"r4dyn-l": False, "r4dyn-li": False}
    roles = {"r4dyn-l": "r4dyn-l-w0.02", "r4dyn-li": "r4dyn-li-w0.02"}
    rows = {r[0]: r for r in script.claim_rows(results, {}, checks, roles)}
    cars = rows["r4dyn-l lowers Cars AbsRel vs baseline (day-clear)"]
    assert cars[3].startswith("+25.0 %") and cars[5] == "agrees"
    assert rows["r4dyn-li lowers Cars AbsRel vs baseline (day-clear)"][3].startswith("+30.0 %")
    paper = {r[0]: r for r in script.claim_rows(results, {}, checks)}
    assert paper["r4dyn-l lowers Cars AbsRel vs baseline (day-clear)"][5].startswith("not read: r4dyn-l")


def test_the_transfer_stage_starts_from_an_empty_folder(tmp_path, monkeypatch):
    """transfer_all runs only when its stage is not stamped done: what an earlier call left in WORK/transfer (a
    pseudo-radar of another simulator version, which its conversion would refuse) is removed first; the first seed
    makes the pseudo-radar and the others read it."""
    import r4dyn.study.synthetic as synthetic

    stale = tmp_path / "transfer" / "s0" / "radar" / "old" / "meta.json"
    stale.parent.mkdir(parents=True)
    stale.write_text("{}")
    calls = []

    def fake_run_study(opts, out=None):
        assert not stale.exists()
        calls.append((opts.out.name, opts.radar_dir))
        return {"settings": {"frames": 7}}

    monkeypatch.setattr(synthetic, "run_study", fake_run_study)
    plan = study.PLANS["full"]
    res = synthetic.transfer_all(plan, tmp_path, ["baseline"])
    assert res == {"frames": {s: 7 for s in plan.seeds}, "variants": ["baseline"]}
    assert [c[0] for c in calls] == [f"s{s}" for s in plan.seeds]
    assert calls[0][1] is None and all(c[1] is not None and c[1].parent.parent.name == "s0" for c in calls[1:])


def test_study_world_is_kept_on_resume_and_rendered_again_under_redo(tmp_path):
    """A resumed study keeps the scenes it rendered (its training data must not change between sittings); --redo
    (``rerender``) renders them again with the simulator at hand instead of reusing another version's renders."""
    import dataclasses

    from r4dyn.study.synthetic import synth_worlds

    plan = dataclasses.replace(study.PLANS["quick"], scenes=1, seconds=1.0, kitti_drives=1, kitti_seconds=1.0,
                               test_scenes=0, conditions=("clear",), synth_preset="tiny")
    first = synth_worlds(plan, tmp_path, 1)
    assert first["nuscenes"]["skipped_scene_renders"] == 0 and first["kitti"]["skipped_scene_renders"] == 0
    again = synth_worlds(plan, tmp_path, 1)
    assert again["nuscenes"]["skipped_scene_renders"] == 1 and again["kitti"]["skipped_scene_renders"] == 1
    redo = synth_worlds(plan, tmp_path, 1, rerender=True)
    assert redo["nuscenes"]["skipped_scene_renders"] == 0 and redo["kitti"]["skipped_scene_renders"] == 0
