#!/usr/bin/env bash
# Starts a one-node Slurm cluster (slurmctld + slurmd, Debian's slurm-wlm)
# whose every file lives in DIR, runs COMMAND against it, and stops the
# daemons it started. Run it in a fresh network namespace (`unshare -n`):
# the daemons then talk over that namespace's loopback only.
#   local_cluster.sh DIR COMMAND [ARG...]
set -euo pipefail
dir=$(realpath "$1")
shift
mkdir -p "$dir/state" "$dir/spool"
# Slurm resolves its listen address with AI_ADDRCONFIG, which ignores
# loopback: give the namespace one private address (it never leaves it).
ip link set lo up
ip addr add 10.255.0.1/32 dev lo 2>/dev/null || true
cpus=$(nproc)
cat > "$dir/slurm.conf" <<CONF
ClusterName=empower-test
SlurmctldHost=localhost(127.0.0.1)
SlurmctldPort=16817
SlurmdPort=16818
AuthType=auth/none
CredType=cred/none
SlurmUser=root
SlurmdUser=root
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/slurmctld.log
SlurmdLogFile=$dir/slurmd.log
ProctrackType=proctrack/pgid
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
MpiDefault=none
JobCompType=jobcomp/none
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
NodeName=localhost NodeAddr=127.0.0.1 CPUs=$cpus State=UNKNOWN
PartitionName=local Nodes=localhost Default=YES MaxTime=INFINITE State=UP
CONF
export SLURM_CONF="$dir/slurm.conf"
slurmctld -D -i > "$dir/slurmctld.out" 2>&1 &
ctld=$!
slurmd -D -N localhost > "$dir/slurmd.out" 2>&1 &
sd=$!
stop() {
  kill "$sd" "$ctld" 2>/dev/null || true
  wait "$sd" "$ctld" 2>/dev/null || true
}
trap stop EXIT
# Ready when the node is idle (bounded: a daemon that fails shows its log).
for _ in $(seq 1 300); do
  if sinfo -h -N -o '%T' 2>/dev/null | grep -qx idle; then
    break
  fi
  if ! kill -0 "$ctld" 2>/dev/null || ! kill -0 "$sd" 2>/dev/null; then
    echo "a Slurm daemon exited:" >&2
    tail -n 20 "$dir"/slurmctld.log "$dir"/slurmd.log "$dir"/*.out >&2 || true
    exit 1
  fi
  sleep 0.1
done
if ! sinfo -h -N -o '%T' | grep -qx idle; then
  echo "the Slurm node did not become idle in 30 s:" >&2
  sinfo -N >&2 || true
  tail -n 20 "$dir"/slurmctld.log "$dir"/slurmd.log >&2 || true
  exit 1
fi
"$@"
