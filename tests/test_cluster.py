"""Conversion on a cluster: `cluster/slurm_convert.sh` submits N shards as a job array and `simradar merge` as a
job that depends on it. Here a stand-in `sbatch` runs the array's tasks as parallel processes (the way nodes
would), then the merge: the bytes are those of one full run, and the merge refuses a missing shard, a sweep that
is not whole and shards that do not add up."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

from kitti_fixtures import make_raw_tree

from simradar.cli.main import main as simradar_main

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "cluster" / "slurm_convert.sh"
SIMRADAR = f"{sys.executable} -m simradar"

#: A stand-in for sbatch: ``--array=0-K --wrap CMD`` starts K+1 ``bash -c CMD`` at once (SLURM_ARRAY_TASK_ID set),
#: waits for all and fails when one failed; without --array it runs CMD. Prints a job id, as --parsable does.
FAKE_SBATCH = """#!/usr/bin/env python3
import os, subprocess, sys
args = sys.argv[1:]
wrap = args[args.index("--wrap") + 1]
array = next((a.split("=", 1)[1] for a in args if a.startswith("--array=")), None)
output = next(a.split("=", 1)[1] for a in args if a.startswith("--output="))
with open(os.environ["FAKE_SBATCH_LOG"], "a") as log:
    log.write(" ".join(a for a in args if a.startswith("--array") or a.startswith("--dependency")) + "\\n")

def start(task, job):
    log = open(output.replace("%A", job).replace("%a", str(task)).replace("%j", job), "w")
    env = {**os.environ, "SLURM_ARRAY_TASK_ID": str(task)}
    return subprocess.Popen(["bash", "-c", wrap], env=env, stdout=log, stderr=subprocess.STDOUT)

if array is None:
    code = start(0, "202").wait()
    print(202)
else:
    lo, hi = (int(v) for v in array.split("-"))
    code = max(p.wait() for p in [start(i, "101") for i in range(lo, hi + 1)])
    print(101)
sys.exit(1 if code else 0)
"""


def _submit(tmp_path: Path, n: int, out: Path, *command: str) -> subprocess.CompletedProcess:
    fake = tmp_path / "sbatch"
    fake.write_text(FAKE_SBATCH)
    fake.chmod(0o755)
    env = {**os.environ, "SBATCH": str(fake), "SIMRADAR": SIMRADAR, "CPUS": "1", "LOGS": str(tmp_path / "logs"),
           "FAKE_SBATCH_LOG": str(tmp_path / "sbatch.log")}
    return subprocess.run(["bash", str(SCRIPT), str(n), str(out), *command], env=env, capture_output=True,
                          text=True, timeout=600)


def _digest(root: Path, patterns: tuple[str, ...]) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha1(p.read_bytes()).hexdigest()
            for pat in patterns for p in sorted(root.glob(pat))}


KITTI_FILES = ("**/radar_sim/data/*.pcd", "**/radar_sim/provenance/*.npy", "**/proj_depth/radar_sim/**/*.png")


def test_kitti_shards_in_parallel_processes_give_the_bytes_of_one_full_run_and_merge(tmp_path, capsys):
    tree = make_raw_tree(tmp_path / "kitti", n_frames=9)
    opts = ["--seed", "4", "--depth-png", "--ghosts", "0.2"]
    assert simradar_main(["kitti", str(tree), *opts, "--out", str(tmp_path / "full")]) == 0
    run = _submit(tmp_path, 3, tmp_path / "sharded", sys.executable, "-m", "simradar", "kitti", str(tree), *opts)
    assert run.returncode == 0, run.stderr[-2000:]
    assert (tmp_path / "sbatch.log").read_text().split("\n")[:2] == ["--array=0-2", "--dependency=afterok:101"]
    want = _digest(tmp_path / "full", KITTI_FILES)
    assert len(want) == 27 and _digest(tmp_path / "sharded", KITTI_FILES) == want
    merge_log = next((tmp_path / "logs").glob("simradar-merge-*.log")).read_text()
    assert "9 sweeps, each converted once" in merge_log, merge_log
    assert len(list((tmp_path / "logs").glob("simradar-101-*.log"))) == 3
    full_meta = json.loads(next((tmp_path / "full").rglob("meta.json")).read_text())
    merged = json.loads(next((tmp_path / "sharded").rglob("meta.json")).read_text())
    assert merged["merged_from_shards"] == 3 and merged["shard"] == [0, 1]
    timing = ("seconds", "sweeps_per_second")
    assert {k: v for k, v in merged["summary"].items() if k not in timing} == \
        {k: v for k, v in full_meta["summary"].items() if k not in timing}
    assert merged["config"] == full_meta["config"]


def test_merge_refuses_a_missing_shard_a_broken_sweep_and_counts_that_do_not_add_up(tmp_path, capsys):
    tree = make_raw_tree(tmp_path / "kitti", n_frames=6)
    out = tmp_path / "out"
    for i in range(3):
        assert simradar_main(["kitti", str(tree), "--seed", "1", "--shard", f"{i}/3", "--out", str(out)]) == 0
    rdir = next(out.rglob("radar_sim"))
    capsys.readouterr()

    def refused(case: Path, *words: str) -> None:
        assert simradar_main(["merge", str(case)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "Traceback" not in err and all(w in err for w in words), err
        assert not list(case.rglob("meta.json"))  # nothing merged

    case = Path(shutil.copytree(out, tmp_path / "a"))
    next(case.rglob("meta.shard-1-of-3.json")).unlink()
    refused(case, "shard 1 of 3", "--shard 1/3")
    case = Path(shutil.copytree(out, tmp_path / "b"))
    pcd = sorted(case.rglob("data/*.pcd"))[2]
    pcd.write_bytes(pcd.read_bytes()[:-5])
    refused(case, pcd.name, "not whole")
    case = Path(shutil.copytree(out, tmp_path / "c"))
    meta = next(case.rglob("meta.shard-2-of-3.json"))
    doc = json.loads(meta.read_text())
    doc["summary"]["frames"] += 1
    meta.write_text(json.dumps(doc))
    refused(case, "converted 7 sweeps", "has 6")
    case = Path(shutil.copytree(out, tmp_path / "d"))
    meta = next(case.rglob("meta.shard-0-of-3.json"))
    doc = json.loads(meta.read_text())
    doc["seed"] = 2
    meta.write_text(json.dumps(doc))
    refused(case, "other settings", "seed")
    refused(tmp_path / "kitti", "no shard metas")
    bad = _submit(tmp_path, 0, out, "simradar", "kitti", str(tree))
    assert bad.returncode == 2 and "N must be a whole number >= 1" in bad.stderr
    assert simradar_main(["merge", str(out)]) == 0
    assert json.loads((rdir / "meta.json").read_text())["summary"]["frames"] == 6


def test_nuscenes_shards_in_parallel_write_the_full_runs_sweeps_and_the_derived_tables(synth_root, tmp_path):
    full = Path(shutil.copytree(synth_root, tmp_path / "full"))
    sharded = Path(shutil.copytree(synth_root, tmp_path / "sharded"))
    assert simradar_main(["nuscenes", str(full), "--version", "v1.0-synth", "--seed", "2"]) == 0
    run = _submit(tmp_path, 2, sharded, sys.executable, "-m", "simradar", "nuscenes", str(sharded), "--version",
                  "v1.0-synth", "--seed", "2")
    assert run.returncode == 0, run.stderr[-2000:]
    patterns = ("samples/RADAR_FRONT_SIM/*", "sweeps/RADAR_FRONT_SIM/*", "samples/RADAR_FRONT_SIM_PROVENANCE/*",
                "sweeps/RADAR_FRONT_SIM_PROVENANCE/*")
    want = _digest(full, patterns)
    assert len(want) > 10 and _digest(sharded, patterns) == want
    tables = "v1.0-synth-simradar"
    assert _digest(sharded / tables, ("*.json",)) == _digest(full / tables, ("*.json",))  # written by the last shard
    merged = json.loads((sharded / "RADAR_FRONT_SIM_meta.json").read_text())
    assert merged["merged_from_shards"] == 2 and merged["tables"] == tables


def test_the_training_job_requeues_itself_when_training_stopped_before_the_time_limit(tmp_path):
    """cluster/slurm_train.sh with stand-ins for srun, r4dyn and scontrol: exit 143 (SIGTERM handled, checkpoint
    saved) requeues the job, any other exit is the job's."""
    script = REPO / "cluster" / "slurm_train.sh"
    log = tmp_path / "calls.log"
    for name, body in (("srun", '"$@"'), ("scontrol", f'echo "scontrol $*" >> {log}')):
        (tmp_path / name).write_text(f"#!/usr/bin/env bash\n{body}\n")
        (tmp_path / name).chmod(0o755)
    for code, requeued in ((143, True), (0, False), (2, False)):
        fake = tmp_path / f"r4dyn{code}"
        fake.write_text(f'#!/usr/bin/env bash\necho "r4dyn $*" >> {log}\nexit {code}\n')
        fake.chmod(0o755)
        log.write_text("")
        env = {**os.environ, "SRUN": str(tmp_path / "srun"), "SCONTROL": str(tmp_path / "scontrol"),
               "R4DYN": str(fake), "SLURM_JOB_ID": "77"}
        run = subprocess.run(["bash", str(script), "--preset", "r4dyn-li", "--out", "/x"], env=env,
                             capture_output=True, text=True)
        calls = log.read_text().splitlines()
        assert calls[0] == "r4dyn train --preset r4dyn-li --out /x"
        assert ("scontrol requeue 77" in calls) == requeued
        assert run.returncode == (0 if requeued else code)
