"""Training stack: config presets, `r4dyn train` on one tiny synthetic scene, checkpoints, exact resume."""

from __future__ import annotations

import json
import re

import pytest
import torch

from r4dyn.cli import main
from r4dyn.train import PRESETS, TrainConfig, load_checkpoint, load_preset, train
from r4dyn.train.config import canonical_key

FAST = ["--batch-size", "2", "--set", "data.size_wh=[128,64]", "--set", "run.checkpoint_every=3", "--quiet"]


def _log(run):
    return [json.loads(line) for line in (run / "train_log.jsonl").read_text().splitlines()]


def test_presets_and_yaml_round_trip():
    for name in PRESETS:
        cfg = load_preset(name)
        assert cfg.preset == name
        assert TrainConfig.from_yaml(cfg.to_yaml()) == cfg
        assert (cfg.optim.lr, cfg.optim.betas, cfg.optim.batch_size) == (2e-4, (0.9, 0.999), 16)
        assert (cfg.schedule.epochs, cfg.schedule.lr_step_epochs, cfg.schedule.lr_gamma) == (40, 10, 0.5)
        assert cfg.data.size_wh == (576, 320)
    assert not load_preset("monodepth2").loss.velocity and load_preset("baseline").loss.velocity
    assert load_preset("r4dyn-l").data.radar_supervision and not load_preset("r4dyn-l").data.radar_input
    li = load_preset("r4dyn-li")
    assert li.data.radar_input and "radar input" in li.notes["summary"]
    with pytest.raises(ValueError):
        load_preset("nope")
    with pytest.raises(ValueError):
        TrainConfig.from_dict({"lr": 1e-3, "bogus": 1})
    with pytest.raises(ValueError):
        TrainConfig().replace({"data.size_wh": (100, 64)})


def test_cli_train_checkpoints_loss_falls_and_resume_is_exact(synth_root, tmp_path, capsys):
    data = f"nuscenes:{synth_root}"
    a = tmp_path / "a"
    assert main(["train", "--preset", "baseline", "--data", data, "--max-steps", "6", "--out", str(a), *FAST]) == 0
    assert (a / "config.yaml").is_file()
    cfg = TrainConfig.load(a / "config.yaml")
    assert cfg.optim.batch_size == 2 and cfg.data.size_wh == (128, 64) and cfg.loss.velocity
    assert "optim.batch_size: 16 -> 2" in cfg.notes["overrides"] and "data.size_wh" in cfg.notes["overrides"]
    assert cfg.notes["summary"] == load_preset("baseline").notes["summary"]
    for step in (3, 6):
        assert (a / "checkpoints" / f"step_{step:07d}.ckpt").is_file()
    ck = load_checkpoint(a / "checkpoints" / "last.ckpt")
    assert ck["step"] == 6 and ck["config"] == cfg.to_dict()
    assert {"depth_net", "pose_net", "optimizer", "scheduler", "rng", "epoch"} <= set(ck)
    assert ck["epoch"] == 6 // ck["steps_per_epoch"]
    assert ck["scheduler"]["last_epoch"] == ck["epoch"]
    log = _log(a)
    assert [r["step"] for r in log] == list(range(1, 7))
    assert all(r["velocity"] > 0 and r["radar"] == 0.0 for r in log)
    losses = [r["loss"] for r in log]
    assert sum(losses[-2:]) < sum(losses[:2])

    b = tmp_path / "b"
    assert main(["train", "--preset", "baseline", "--data", data, "--max-steps", "3", "--out", str(b), *FAST]) == 0
    assert main(["train", "--data", data, "--max-steps", "6", "--out", str(b), "--quiet",
                 "--resume", str(b / "checkpoints" / "step_0000003.ckpt")]) == 0
    assert [r["loss"] for r in _log(b)] == pytest.approx(losses, abs=1e-6)
    kb = load_checkpoint(b / "checkpoints" / "last.ckpt")
    for net in ("depth_net", "pose_net"):
        for key, value in ck[net].items():
            torch.testing.assert_close(kb[net][key], value, atol=1e-6, rtol=0)

    # another preset (or a fork) into a's folder: refused, a's run untouched
    capsys.readouterr()
    kept = {n: (a / n).read_bytes() for n in ("config.yaml", "train_log.jsonl", "checkpoints/last.ckpt")}
    assert main(["train", "--preset", "r4dyn-l", "--data", data, "--max-steps", "6", "--out", str(a), *FAST]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.strip().splitlines()[-1].startswith(
        f"r4dyn: error: {a} holds a training run of another config (preset baseline, step 6")
    assert f"pass --resume {a} to continue it or choose another --out" in err
    assert main(["train", "--preset", "r4dyn-l", "--data", data, "--max-steps", "6", "--out", str(a), *FAST,
                 "--fork-from", str(b)]) == 2
    assert "a fork needs a new --out" in capsys.readouterr().err
    assert {n: (a / n).read_bytes() for n in kept} == kept

    # the same command again continues the run in its folder (no --resume): each step logged once, the same result
    c = tmp_path / "c"
    assert main(["train", "--preset", "baseline", "--data", data, "--max-steps", "3", "--out", str(c), *FAST]) == 0
    for _ in range(2):  # the second rerun finds the run finished: nothing trained, nothing rewritten
        assert main(["train", "--preset", "baseline", "--data", data, "--max-steps", "6", "--out", str(c), *FAST]) == 0
        assert "holds this run at step" in capsys.readouterr().err
        assert [r["step"] for r in _log(c)] == list(range(1, 7))
    assert [r["loss"] for r in _log(c)] == pytest.approx(losses, abs=1e-6)
    kc = load_checkpoint(c / "checkpoints" / "last.ckpt")
    assert kc["step"] == 6
    for net in ("depth_net", "pose_net"):
        for key, value in ck[net].items():
            torch.testing.assert_close(kc[net][key], value, atol=1e-6, rtol=0)


def test_radar_input_preset_runs_one_step(synth_root, tmp_path):
    from r4dyn.data import NuScenesDepth

    cfg = load_preset("r4dyn-li").replace(size_wh=(64, 64), batch_size=2)
    ds = NuScenesDepth(synth_root, "v1.0-synth", spec=cfg.data.replace(augment=True))
    out = train(cfg, ds, tmp_path / "li", max_steps=1, progress=False)
    assert out["step"] == 1 and out["components"]["radar"] == 0.0
    assert out["depth_net"].radar_input
    assert (tmp_path / "li" / "checkpoints" / "step_0000001.ckpt").is_file()


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--data", "nuscenes:/nonexistent/root"], "dataroot not found"),
        (["--data", "carla:/tmp"], "bad --data spec"),
        (["--data", "kitti:/nonexistent/root"], "dataroot not found"),
        (["--data", "nuscenes"], "bad --data spec"),
        (["--data", "nuscenes:{root}", "--preset", "nope"], "unknown preset"),
        (["--data", "nuscenes:{root}", "--version", "v9"], "no table folder 'v9' (found: v1.0-synth"),
        (["--data", "nuscenes:{root}", "--set", "bogus=1"], "unknown config keys"),
    ],
)
def test_cli_user_errors_exit_2(synth_root, tmp_path, capsys, args, needle):
    args = [a.replace("{root}", str(synth_root)) for a in args]
    assert main(["train", *args, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("r4dyn: error:") and needle in err[0]


def test_cli_resume_or_fork_from_exported_weights_is_refused(synth_root, tmp_path, capsys):
    from r4dyn.train.checkpoint import EXPORT_FORMAT

    weights = tmp_path / "w.weights.pt"  # the layout `r4dyn export` writes: config and depth net, no training state
    torch.save({"format": EXPORT_FORMAT, "step": 1, "config": TrainConfig().to_dict(), "depth_net": {}}, weights)
    for flag, verb in (("--resume", "resume"), ("--fork-from", "fork")):
        assert main(["train", "--preset", "r4dyn-l", "--data", f"nuscenes:{synth_root}", flag, str(weights),
                     "--out", str(tmp_path / "run")]) == 2
        err = capsys.readouterr().err
        assert "Traceback" not in err and err.strip().splitlines() == [
            f"r4dyn: error: {weights} holds exported weights, not a training state: training cannot {verb} from it"]
    assert not (tmp_path / "run").exists()


def test_cli_ctrl_c_is_one_line_and_a_rerun_resumes(synth_root, tmp_path, capsys, monkeypatch):
    import r4dyn.cli
    import r4dyn.train.loop as loop

    real = loop._optimise

    def interrupt_at_step_3(run, batch, use_radar):
        if run.step == 2:
            raise KeyboardInterrupt
        return real(run, batch, use_radar)

    monkeypatch.setattr(loop, "_optimise", interrupt_at_step_3)
    args = ["train", "--data", f"nuscenes:{synth_root}", "--split", "all", "--batch-size", "1", "--set",
            "size_wh=[64,64]", "--set", "checkpoint_every=1", "--set", "tensorboard=false", "--quiet",
            "--max-steps", "3", "--out", str(tmp_path / "run")]
    assert main(args) == 130
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.strip().splitlines()[-1] == f"r4dyn: {r4dyn.cli.INTERRUPTED_LINES['train']}"
    ckpts = tmp_path / "run" / "checkpoints"
    assert sorted(p.name for p in ckpts.iterdir()) == ["last.ckpt", "step_0000001.ckpt", "step_0000002.ckpt"]
    monkeypatch.setattr(loop, "_optimise", real)
    assert main(args) == 0
    assert "holds this run at step 2: continuing it" in capsys.readouterr().err
    assert [r["step"] for r in _log(tmp_path / "run")] == [1, 2, 3]
    # every other command has its Ctrl-C line too
    for command in ("predict", "eval", "viz", "export"):
        monkeypatch.setattr(r4dyn.cli, f"_{command}", lambda args: (_ for _ in ()).throw(KeyboardInterrupt))
        extra = ["--out", "x"] if command in ("predict", "export") else []
        assert main([command, "ckpt", *extra]) == 130
        err = capsys.readouterr().err
        assert "Traceback" not in err and err.strip().splitlines() == [f"r4dyn: {r4dyn.cli.INTERRUPTED_LINES[command]}"]


def test_cli_version(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.startswith("r4dyn ")


def test_cli_r4dyn_li_end_to_end_radar_loss_falls_and_resumes(synth_root, tmp_path):
    """The full method through the CLI: radar supervision on from step 1, radar input, resume from a checkpoint."""
    data = f"nuscenes:{synth_root}"
    args = ["train", "--preset", "r4dyn-li", "--data", data, *FAST, "--set", "radar_start_epoch=0",
            "--set", "tensorboard=false"]
    a = tmp_path / "a"
    assert main([*args, "--max-steps", "6", "--out", str(a)]) == 0
    log = _log(a)
    assert [r["step"] for r in log] == list(range(1, 7))
    assert all(r["radar"] > 0 for r in log)  # the weak radar loss is active on every step
    losses = [r["loss"] for r in log]
    assert sum(losses[-2:]) < sum(losses[:2])
    ck = load_checkpoint(a / "checkpoints" / "last.ckpt")
    assert ck["step"] == 6 and ck["config"]["data"]["radar_input"] and ck["config"]["preset"] == "r4dyn-li"
    b = tmp_path / "b"
    assert main([*args, "--max-steps", "3", "--out", str(b)]) == 0
    assert main(["train", "--data", data, "--max-steps", "6", "--out", str(b), "--quiet",
                 "--resume", str(b / "checkpoints" / "step_0000003.ckpt")]) == 0
    assert [r["loss"] for r in _log(b)] == pytest.approx(losses, abs=1e-6)


def test_cli_r4dyn_li_on_the_real_scene(real_data, tmp_path):
    """r4dyn-li on the real nuScenes scene of shared/ (key frames only, real RADAR_FRONT): two steps."""
    root = real_data / "nuscenes-scene-0523"
    out = tmp_path / "real"
    assert main(["train", "--preset", "r4dyn-li", "--data", f"nuscenes:{root}", "--version", "v1.0-mini",
                 "--split", "all", "--max-steps", "2", "--out", str(out), *FAST, "--set", "radar_start_epoch=0",
                 "--set", "tensorboard=false"]) == 0
    log = _log(out)
    assert [r["step"] for r in log] == [1, 2]
    assert all(r["radar"] > 0 and r["velocity"] > 0 for r in log)
    assert load_checkpoint(out / "checkpoints" / "last.ckpt")["step"] == 2


def test_numbers_from_yaml_strings_are_coerced():
    """YAML 1.1 reads '5e-05' (no dot) as a string; --set radar_lr=5e-05 must still be the float 5e-5."""
    import yaml

    cfg = TrainConfig.from_dict({"radar_lr": yaml.safe_load("5e-05"), "epochs": "3", "lr": 1})
    assert cfg.optim.radar_lr == 5e-5 and isinstance(cfg.optim.radar_lr, float)
    assert cfg.schedule.epochs == 3 and cfg.optim.lr == 1.0 and isinstance(cfg.optim.lr, float)
    for bad, needle in (({"radar_lr": "abc"}, "optim.radar_lr must be a finite number"),
                        ({"epochs": 2.5}, "must be an integer"),
                        ({"optim": {"lr": True}}, "optim.lr must be a finite")):
        with pytest.raises(ValueError, match=needle):
            TrainConfig.from_dict(bad)


def test_train_and_sim_configs_refuse_a_bad_value_in_the_same_words():
    """One type check (simradar.typed.checked_value) behind TrainConfig and SimConfig: the same bad YAML value gets
    the same sentence, naming the field."""
    from simradar.config import SimConfig
    from simradar.errors import UserError

    for train_key, sim_key, value, words in (("augment", "measurement.quantise", "maybe", "must be true or false"),
                                             ("min_depth", "density.density_percent", float("nan"),
                                              "must be a finite number"),
                                             ("radar_input_channel", "spec", 5, "must be a string")):
        with pytest.raises(ValueError) as train_err:
            TrainConfig.from_dict({train_key: value})
        *section, field = sim_key.split(".")
        with pytest.raises(UserError) as sim_err:
            SimConfig.from_dict({section[0]: {field: value}} if section else {field: value})
        assert str(train_err.value) == f"{canonical_key(train_key)} {words}, got {value!r}"
        assert str(sim_err.value) == f"{sim_key} {words}, got {value!r}"


def test_config_rejects_non_finite_out_of_range_and_non_bool_values(synth_root, tmp_path, capsys):
    for changes, needle in (({"optim": {"lr": float("nan")}}, "optim.lr must be a finite number, got nan"),
                            ({"lr": float("inf")}, "optim.lr must be a finite number, got inf"),
                            ({"lr_gamma": float("nan")}, "schedule.lr_gamma must be a finite number"),
                            ({"lr_gamma": 1.5}, "schedule.lr_gamma must be in (0, 1]"), ({"lr_gamma": 0}, "schedule"),
                            ({"radar_lr": float("nan")}, "optim.radar_lr must be a finite number"),
                            ({"loss": {"radar": {"weight": float("nan")}}},
                             "loss.radar.weight must be a finite number"),
                            ({"smoothness_weight": -1}, "loss.smoothness_weight must be >= 0"),
                            ({"velocity_weight": -0.1}, "loss.velocity_weight must be >= 0"),
                            ({"betas": [1.5, 0.9]}, "optim.betas must be two numbers in [0, 1)"),
                            ({"betas": [0.9, float("nan")]}, "optim.betas must be two numbers in [0, 1)"),
                            ({"radar_supervision": "maybe"},
                             "data.radar_supervision must be true or false, got 'maybe'"),
                            ({"augment": 1}, "data.augment must be true or false"),
                            ({"data": {"radar_input_channel": 5}}, "data.radar_input_channel must be a string")):
        with pytest.raises(ValueError, match=f"^{re.escape(needle)}"):
            TrainConfig.from_dict(changes)
    ok = TrainConfig().replace({"schedule.lr_gamma": 1.0, "optim.betas": (0.0, 0.5), "loss.smoothness_weight": 0.0})
    assert ok.optim.betas == (0.0, 0.5)
    # a preset file's bad field, unknown key or unknown base is reported against the file
    for text, needle in (("base: r4dyn-li\nradar_supervision: \"maybe\"\n",
                          "data.radar_supervision must be true or false"),
                         ("base: baseline\noptim: {batch_size: sixteen}\n",
                          "optim.batch_size must be an integer, got 'sixteen'"),
                         ("base: baseline\nbogus_field: 3\n", "unknown config keys: bogus_field"),
                         ("base: baseline\nloss: {bogus: 3}\n", "unknown config keys: loss.bogus"),
                         ("base: nosuch\n", "base nosuch: unknown preset 'nosuch'"),
                         ("base: baseline\nmin_depth: .nan\n", "model.min_depth must be a finite number")):
        bad = tmp_path / "bad.yaml"
        bad.write_text(text)
        with pytest.raises(ValueError, match=f"^preset {re.escape(str(bad))}: {re.escape(needle)}"):
            load_preset(bad)
    # and through the CLI: one line, exit 2, before any training
    for item, needle in (("optim.lr=.nan", "optim.lr must be a finite number, got nan"),
                         ("betas=[1.5,0.9]", "optim.betas must be two numbers in [0, 1)")):
        assert main(["train", "--data", f"nuscenes:{synth_root}", "--set", item, "--out", str(tmp_path / "x")]) == 2
        err = capsys.readouterr().err
        lines = err.strip().splitlines()
        assert "Traceback" not in err and len(lines) == 1 and lines[0].startswith(f"r4dyn: error: {needle}")
    assert not (tmp_path / "x").exists()


def test_presets_inherit_and_files_work(tmp_path):
    from r4dyn.train.config import PRESET_DIR

    files = [PRESET_DIR / f"{n}.yaml" for n in PRESETS]
    assert sum(len(f.read_text().splitlines()) for f in files) < 300
    assert all("base:" in f.read_text() for f in files if f.name != "baseline.yaml")
    li = load_preset("r4dyn-li")
    assert (li.data.radar_input, li.data.radar_supervision, li.loss.velocity, li.preset) == (True, True, True,
                                                                                             "r4dyn-li")
    assert load_preset("i3").data.input_sweeps == 1 and load_preset("i3").data.radar_supervision  # i3 -> i2 -> baseline
    mine = tmp_path / "mine.yaml"
    mine.write_text("base: r4dyn-li\noptim: {lr: 1.0e-4}\ndata: {size_wh: [128, 64]}\n")
    cfg = load_preset(mine)
    assert cfg.preset == "mine" and cfg.optim.lr == 1e-4 and cfg.data.size_wh == (128, 64) and cfg.data.radar_input
    child = tmp_path / "child.yaml"
    child.write_text("base: mine\nepochs: 4\n")  # a base next to the file; a flat key of a config before the tree
    assert load_preset(str(child)).schedule.epochs == 4 and load_preset(child).optim.lr == 1e-4
    loop = tmp_path / "loop.yaml"
    loop.write_text("base: loop\n")
    for bad, match in ((loop, "loops"), (tmp_path / "none.yaml", "not found"), ("nope", "unknown preset")):
        with pytest.raises(ValueError, match=match):
            load_preset(bad)
    typo = tmp_path / "typo.yaml"
    typo.write_text("base: baseline\nlearning_rate: 1\n")
    with pytest.raises(ValueError, match="unknown config keys: learning_rate"):
        load_preset(typo)


def test_cli_train_takes_a_preset_file(synth_root, tmp_path):
    preset = tmp_path / "tiny.yaml"
    preset.write_text("base: baseline\nbatch_size: 2\nsize_wh: [64, 64]\n")
    run = tmp_path / "run"
    assert main(["train", "--preset", str(preset), "--data", f"nuscenes:{synth_root}", "--out", str(run),
                 "--max-steps", "1", "--quiet"]) == 0
    cfg = TrainConfig.load(run / "config.yaml")
    assert cfg.preset == "tiny" and cfg.optim.batch_size == 2 and cfg.loss.velocity


def test_note_overrides_lists_what_differs_from_the_preset():
    from r4dyn.train.config import note_overrides

    base = load_preset("r4dyn-l")
    assert "overrides" not in note_overrides(base, base).notes
    cfg = note_overrides(base.replace({"loss.radar.weight": 0.5, "schedule.epochs": 8}), base)
    assert cfg.notes["overrides"].startswith("schedule.epochs: 40 -> 8; loss.radar.weight: 0.2 -> 0.5")
    again = note_overrides(cfg.replace({"schedule.epochs": 40}), base)  # recomputed, not appended: exact after
    assert again.notes["overrides"].startswith("loss.radar.weight: 0.2 -> 0.5 (")
    assert again.notes["summary"] == base.notes["summary"]



def test_tensorboard_images_show_the_input_and_a_colour_depth_with_its_key_at_validation_steps(synth_root, tmp_path):
    """TensorBoard had a greyscale depth at step 1 only: now the input beside a colour-mapped depth with its key in
    metres, at the first step, every image_every steps and every validation step."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from r4dyn.colormap import KEY_ROWS_PX
    from r4dyn.data import NuScenesDepth
    from r4dyn.train import train
    from r4dyn.train.config import TrainConfig

    cfg = TrainConfig().replace({"data.size_wh": (64, 64), "optim.batch_size": 1, "run.val_every": 2,
                                 "run.image_every": 100})
    ds = NuScenesDepth(synth_root, "v1.0-synth", split="all", spec=cfg.data)
    train(cfg, ds, tmp_path / "tb", max_steps=4, progress=False)
    acc = EventAccumulator(str(tmp_path / "tb" / "tensorboard"), size_guidance={"images": 0})
    acc.Reload()
    assert {"input", "depth"} <= set(acc.Tags()["images"])
    depth = acc.Images("depth")
    assert [e.step for e in depth] == [1, 2, 4]  # the first step, then every validation step (2, 4)
    assert (depth[0].width, depth[0].height) == (64, 64 + KEY_ROWS_PX)
    assert [e.step for e in acc.Images("input")] == [1, 2, 4]
