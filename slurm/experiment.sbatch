#!/usr/bin/env bash
# One shard of an experiment, as one task of a Slurm job array.
#   sbatch --array=0-$((N-1)) slurm/experiment.sbatch EXPERIMENT.yaml N RESULTS
# Task i runs `empower experiment EXPERIMENT.yaml --shard i/N` into
# RESULTS/shard-i-of-N. slurm/submit.sh submits this and the merge step.
#SBATCH --job-name=empower-experiment
#SBATCH --cpus-per-task=2
#SBATCH --time=04:00:00
set -euo pipefail
config=$1
count=$2
results=$3
index=${SLURM_ARRAY_TASK_ID:?run this as a job array (sbatch --array=0-N-1)}
# One rayon thread per CPU Slurm gave the task, not per CPU of the node.
export RAYON_NUM_THREADS=${SLURM_CPUS_PER_TASK:-1}
exec "${EMPOWER:-empower}" experiment "$config" --shard "$index/$count" \
  --out "$results/shard-$index-of-$count"
