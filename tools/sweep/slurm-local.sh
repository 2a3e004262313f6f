#!/usr/bin/env bash
# A single-node Slurm cluster on localhost (munged as the munge user, slurmctld -D,
# slurmd -D), private to a folder: config, state, spool, logs and a munge socket of its
# own, free ports. Used by the cluster test (tests/tools/slurm_cluster.sh, sourced) and
# by hand for sweeps (`softservo sweep ... --backend slurm`):
#
#   tools/sweep/slurm-local.sh start DIR    # starts the daemons in the background, prints the
#                                     # `export SLURM_CONF=...` line to use
#   tools/sweep/slurm-local.sh stop DIR     # stops them by PID (SIGTERM, then SIGKILL)
#
# Needs root and the packages slurm-wlm and munge (tools/install-deps.sh). The
# settings are those that worked here (docs: ../shared/notes/slurm-on-localhost.md).

# slurm_local_start: with $tmp (the folder), fills the array `daemons` with the PIDs
# (munged, slurmctld, slurmd), exports SLURM_CONF; calls `fail MESSAGE` on errors.
slurm_local_start() {
[[ $(id -u) -eq 0 ]] || fail "needs root (munged as the munge user, slurmd as root)"
for c in munged slurmctld slurmd sbatch squeue sinfo scancel setpriv; do
  command -v "$c" >/dev/null || fail "$c not found: install slurm-wlm and munge (tools/install-deps.sh)"
done
[[ -r /etc/munge/munge.key ]] || fail "/etc/munge/munge.key missing (the munge package creates it)"

mkdir -p "$tmp/munge" "$tmp/log" "$tmp/state" "$tmp/spool"
chown munge:munge "$tmp/munge"
chmod 755 "$tmp/munge"  # munged wants the socket folder searchable by all
touch "$tmp/log/munged.log"; chown munge:munge "$tmp/log/munged.log"
socket="$tmp/munge/munge.socket"

# two free TCP ports for slurmctld and slurmd
read -r ctld_port slurmd_port < <(/usr/bin/python3 -c '
import socket
s = [socket.socket() for _ in range(2)]
for x in s: x.bind(("127.0.0.1", 0))
print(*[x.getsockname()[1] for x in s])')

node="$(slurmd -C | head -n 1)"   # this machine's CPUs, sockets, cores, memory
node="NodeName=localhost NodeAddr=127.0.0.1 ${node#NodeName=* }"
cpus="$(sed -n 's/.*CPUs=\([0-9]*\).*/\1/p' <<<"$node")"
export SLURM_CONF="$tmp/slurm.conf"
cat > "$SLURM_CONF" <<CONF
ClusterName=softservo-test
SlurmctldHost=localhost
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$socket
CredType=cred/munge
StateSaveLocation=$tmp/state
SlurmdSpoolDir=$tmp/spool
SlurmctldPidFile=$tmp/slurmctld.pid
SlurmdPidFile=$tmp/slurmd.pid
SlurmctldLogFile=$tmp/log/slurmctld.log
SlurmdLogFile=$tmp/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
MailProg=/bin/true
ReturnToService=2
SchedulerParameters=batch_sched_delay=0,sched_min_interval=0,bf_interval=1
$node
PartitionName=test Nodes=localhost Default=YES MaxTime=INFINITE State=UP
CONF

start=$(date +%s%N)
setpriv --reuid=munge --regid=munge --init-groups /usr/sbin/munged -F --socket="$socket" \
  --log-file="$tmp/log/munged.log" --pid-file="$tmp/munge/munged.pid" --seed-file="$tmp/munge/munged.seed" >"$tmp/log/munged.out" 2>&1 &
daemons+=($!)
for _ in $(seq 100); do [[ -S "$socket" ]] && break; sleep 0.05; done
[[ -S "$socket" ]] || fail "munged did not create $socket"
slurmctld -D -f "$SLURM_CONF" >"$tmp/log/slurmctld.out" 2>&1 &
daemons+=($!)
slurmd -D -N localhost -f "$SLURM_CONF" >"$tmp/log/slurmd.out" 2>&1 &
daemons+=($!)
state=""
for _ in $(seq 300); do
  state="$(sinfo -h -o %T 2>/dev/null)"
  [[ "$state" == idle ]] && break
  for p in "${daemons[@]}"; do kill -0 "$p" 2>/dev/null || { cat "$tmp"/log/*.out; fail "a daemon (PID $p) stopped"; }; done
  sleep 0.1
done
[[ "$state" == idle ]] || { cat "$tmp"/log/*.out; fail "the node is not idle after 30 s (sinfo: '$state')"; }
echo "slurm_cluster: cluster up in $(( ($(date +%s%N) - start) / 1000000 )) ms ($cpus CPUs, ports $ctld_port/$slurmd_port)"
}

# slurm_local_stop PID...: stops the daemons (last started first) with SIGTERM, then
# SIGKILL after 5 s; a PID that is no longer one of munged, slurmctld, slurmd is skipped
# (it may have been reused after a crash or a reboot).
slurm_local_stop() {
  local pids=("$@") i pid comm
  for ((i = ${#pids[@]} - 1; i >= 0; i--)); do
    pid="${pids[$i]}"
    comm="$(cat "/proc/$pid/comm" 2>/dev/null)" || continue
    [[ "$comm" == munged || "$comm" == slurmctld || "$comm" == slurmd ]] || continue
    kill -TERM "$pid" 2>/dev/null
    for _ in $(seq 100); do kill -0 "$pid" 2>/dev/null || break; sleep 0.05; done
    kill -0 "$pid" 2>/dev/null && kill -KILL "$pid" 2>/dev/null
  done
}

if [[ "${BASH_SOURCE[0]}" == "$0" ]]; then
  set -u
  cmd="${1:-}"; tmp="${2:-}"
  [[ -n "$cmd" && -n "$tmp" ]] || { echo "usage: $0 start|stop DIR" >&2; exit 2; }
  daemons=()
  # a failed start stops what it started, so that nothing is left without a pids file
  fail() {
    echo "slurm-local: FAIL: $*" >&2
    for f in "$tmp"/log/*.log; do [[ -f "$f" ]] && { echo "---- $f"; tail -n 20 "$f"; }; done >&2
    [[ ${#daemons[@]} -gt 0 ]] && slurm_local_stop "${daemons[@]}"
    exit 1
  }
  case "$cmd" in
    start)
      mkdir -p "$tmp"; tmp="$(cd "$tmp" && pwd)"; chmod 755 "$tmp"
      [[ -f "$tmp/pids" ]] && fail "$tmp/pids exists: a cluster may already run there (stop it first)"
      slurm_local_start
      printf '%s\n' "${daemons[@]}" > "$tmp/pids"
      echo "export SLURM_CONF=$SLURM_CONF   # then: softservo sweep ... --backend slurm --partition test"
      ;;
    stop)
      [[ -f "$tmp/pids" ]] || fail "no $tmp/pids: nothing to stop"
      mapfile -t pids < "$tmp/pids"
      slurm_local_stop "${pids[@]}"
      rm -f "$tmp/pids"; echo "slurm-local: stopped"
      ;;
    *) echo "usage: $0 start|stop DIR" >&2; exit 2 ;;
  esac
fi
