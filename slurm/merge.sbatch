#!/usr/bin/env bash
# The merge step after an experiment's job array: every shard's results
# into RESULTS/merged (evals.csv, summary.csv, curves.png, returns.png).
#   sbatch --dependency=afterok:ARRAY_JOB slurm/merge.sbatch RESULTS N
#SBATCH --job-name=empower-merge
#SBATCH --cpus-per-task=1
#SBATCH --time=00:30:00
set -euo pipefail
results=$1
count=$2
shards=()
for ((i = 0; i < count; i++)); do
  d="$results/shard-$i-of-$count"
  if [ ! -f "$d/evals.csv" ]; then
    echo "merge: shard $i of $count has no results ($d/evals.csv)" >&2
    exit 1
  fi
  shards+=("$d")
done
exec "${EMPOWER:-empower}" experiment merge "${shards[@]}" --out "$results/merged"
