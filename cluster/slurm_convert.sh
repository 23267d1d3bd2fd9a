#!/usr/bin/env bash
# Convert a KITTI raw or nuScenes collection as a SLURM job array of N shards, then check and merge it.
#
#   cluster/slurm_convert.sh N OUT simradar kitti /data/kitti_raw --density 0.03%
#   cluster/slurm_convert.sh N /data/nuscenes simradar nuscenes /data/nuscenes --version v1.0-trainval
#
# Array task I runs the command with `--out OUT --shard I/N --workers CPUS` (shards partition the sweeps by their
# stable keys, so each is converted once and the bytes are those of one full run); a job that starts when every
# task succeeded runs `simradar merge OUT` (every shard finished with the same settings, every sweep converted
# once and whole; writes meta.json). A failed task can be rerun alone (`--shard I/N`, it resumes) before the merge.
# Environment: CPUS (cores per task, default 2), PARTITION, TIME (per task, default 04:00:00), LOGS (default
# ./slurm-logs), SBATCH (default sbatch), SIMRADAR (the command that runs the merge, default simradar).
set -euo pipefail
if [ $# -lt 3 ]; then
    echo "usage: $0 N OUT simradar (kitti|nuscenes) ROOT [options]" >&2
    exit 2
fi
n=$1
out=$2
shift 2
case "$n" in '' | *[!0-9]* | 0) echo "$0: N must be a whole number >= 1, got '$n'" >&2; exit 2 ;; esac
cpus=${CPUS:-2}
logs=${LOGS:-slurm-logs}
mkdir -p "$logs"
part=()
if [ -n "${PARTITION:-}" ]; then part=(--partition "$PARTITION"); fi
cmd=$(printf '%q ' "$@")
array=$("${SBATCH:-sbatch}" --parsable "${part[@]}" --array="0-$((n - 1))" --job-name=simradar \
    --cpus-per-task="$cpus" --time="${TIME:-04:00:00}" --output="$logs/simradar-%A-%a.log" \
    --wrap "$cmd --out $(printf '%q' "$out") --shard \$SLURM_ARRAY_TASK_ID/$n --workers $cpus")
merge=$("${SBATCH:-sbatch}" --parsable "${part[@]}" --dependency="afterok:${array%%;*}" --job-name=simradar-merge \
    --cpus-per-task=1 --time=01:00:00 --output="$logs/simradar-merge-%j.log" \
    --wrap "${SIMRADAR:-simradar} merge $(printf '%q' "$out")")
echo "submitted array ${array%%;*} ($n shards) and merge job ${merge%%;*}; logs in $logs/"
