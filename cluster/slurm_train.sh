#!/usr/bin/env bash
# r4dyn train as a SLURM job that survives its time limit: SLURM sends SIGTERM 120 s before the limit, training
# saves a checkpoint at the next step boundary and exits 143, and the job requeues itself; the requeued job runs
# the same command, which resumes from that checkpoint. run.checkpoint_minutes (default 30) bounds what a node
# failure loses.
#
#   sbatch cluster/slurm_train.sh --preset r4dyn-li --data nuscenes:/data/nuscenes --cache /scratch/cache \
#       --out /shared/runs/li
#
#SBATCH --job-name=r4dyn-train
#SBATCH --gres=gpu:1
#SBATCH --cpus-per-task=8
#SBATCH --time=04:00:00
#SBATCH --signal=TERM@120
#SBATCH --requeue
#SBATCH --open-mode=append
#SBATCH --output=r4dyn-train-%j.log
set -u
# srun makes training a job step, the processes --signal reaches (the batch shell itself is not signalled).
${SRUN:-srun} ${R4DYN:-r4dyn} train "$@"
code=$?
if [ "$code" -eq 143 ] && [ -n "${SLURM_JOB_ID:-}" ]; then
    echo "r4dyn-train: stopped before the time limit with a checkpoint: requeueing job $SLURM_JOB_ID"
    ${SCONTROL:-scontrol} requeue "$SLURM_JOB_ID"
    exit 0
fi
exit "$code"
