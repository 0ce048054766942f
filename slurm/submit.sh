#!/usr/bin/env bash
# Submits an experiment to Slurm: a job array of N shards, then a merge job
# that runs only if every shard succeeded.
#   slurm/submit.sh EXPERIMENT.yaml N [RESULTS] [--wait] [-- SBATCH_ARG...]
# RESULTS defaults to results/<experiment name>; the merged results land in
# RESULTS/merged, each task's log in RESULTS/slurm-<job>_<task>.out.
# --wait blocks until the merge job ends: exit 0 when it completed.
# Arguments after `--` go to both sbatch calls (e.g. --partition=cpu).
# EMPOWER names the binary (default: `empower` on PATH, else this
# checkout's target/release/empower).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
usage() { sed -n 2,11p "$0" | sed 's/^# \{0,1\}//' >&2; exit 2; }
[ $# -ge 2 ] || usage
config=$(realpath "$1")
count=$2
shift 2
[[ $count =~ ^[1-9][0-9]*$ ]] || { echo "submit: N must be a positive integer, got '$count'" >&2; exit 2; }
[ -f "$config" ] || { echo "submit: no experiment file $config" >&2; exit 2; }
results=""
wait=""
extra=()
while [ $# -gt 0 ]; do
  case $1 in
    --wait) wait=--wait ;;
    --) shift; extra=("$@"); break ;;
    *) [ -z "$results" ] || usage; results=$1 ;;
  esac
  shift
done
if [ -z "${EMPOWER:-}" ]; then
  if command -v empower >/dev/null; then EMPOWER=$(command -v empower)
  else EMPOWER="$here/../target/release/empower"; fi
fi
EMPOWER=$(realpath "$EMPOWER")
[ -x "$EMPOWER" ] || { echo "submit: no empower binary at $EMPOWER (build it, or set EMPOWER)" >&2; exit 2; }
export EMPOWER
if [ -z "$results" ]; then
  name=$(sed -n 's/^name:[[:space:]]*//p' "$config" | head -1 | tr -d "\"'")
  results="results/${name:-experiment}"
fi
mkdir -p "$results"
results=$(realpath "$results")
array=$(sbatch --parsable --export=ALL --array="0-$((count - 1))" \
  --output="$results/slurm-%A_%a.out" "${extra[@]}" \
  "$here/experiment.sbatch" "$config" "$count" "$results")
array=${array%%;*}
echo "submitted shards: job array $array (0-$((count - 1)))"
merge_args=(--export=ALL --dependency="afterok:$array" --kill-on-invalid-dep=yes
  --output="$results/slurm-merge-%j.out" "${extra[@]}"
  "$here/merge.sbatch" "$results" "$count")
merge=$(sbatch --parsable "${merge_args[@]}")
merge=${merge%%;*}
echo "submitted merge: job $merge (after $array); results in $results/merged"
[ -n "$wait" ] || exit 0
# Wait for the merge job's end (sbatch --wait polls with a growing interval
# of up to ~30 s); a shard that failed cancels it.
unknown=0
while :; do
  state=$(scontrol show job -o "$merge" 2>/dev/null | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p')
  case $state in
    COMPLETED) echo "merged: $results/merged"; exit 0 ;;
    PENDING | RUNNING | CONFIGURING | COMPLETING | SUSPENDED | REQUEUED) unknown=0; sleep 2 ;;
    "")
      # Not (or no longer) known to scontrol: give up after a minute.
      unknown=$((unknown + 1))
      [ $unknown -lt 30 ] || { echo "submit: Slurm no longer knows the merge job $merge; see $results/slurm-*.out" >&2; exit 1; }
      sleep 2 ;;
    *) echo "submit: the merge job $merge ended $state; the task logs are $results/slurm-*.out" >&2; exit 1 ;;
  esac
done
