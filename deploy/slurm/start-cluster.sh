#!/usr/bin/env bash
# A single-node Slurm cluster on this machine, from Debian's packages (slurm-wlm, munge).
#
#   deploy/slurm/start-cluster.sh        # install if needed, configure, start; waits for 'idle'
#   deploy/slurm/stop-cluster.sh         # stop the three daemons
#
# One node (this host, `hostname -s`, reached on 127.0.0.1), one partition `debug`, cons_tres,
# proctrack/linuxproc and task/none (no cgroups inside a container), no accounting. Daemons run
# as root in the background (no systemd); logs and state under $SLURM_STATE (/var/lib/catenary-
# slurm). Idempotent: when munged, slurmctld and slurmd run and the node answers, it does nothing.
# Needs root (apt-get, daemons). Environment: SLURM_STATE, SLURM_WAIT (seconds, default 60).
set -euo pipefail
# the daemons and slurmd -C live in /usr/sbin, which a minimal PATH may lack
export PATH="$PATH:/usr/local/sbin:/usr/sbin:/sbin"

STATE=${SLURM_STATE:-/var/lib/catenary-slurm}
WAIT=${SLURM_WAIT:-60}
CONF=/etc/slurm/slurm.conf
NODE=$(hostname -s)

log() { echo "start-cluster: $*"; }

if [ "$(id -u)" -ne 0 ]; then
  echo "start-cluster: must run as root (apt-get and the Slurm daemons)" >&2
  exit 2
fi

# a daemon runs when the pid in its pid file is alive and not a zombie
pidfile() { case "$1" in munged) echo /run/munge/munged.pid ;; *) echo "$STATE/$1.pid" ;; esac; }
running() {
  local pid
  pid=$(cat "$(pidfile "$1")" 2>/dev/null || true)
  [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null && ! grep -q '^State:.*Z' "/proc/$pid/status" 2>/dev/null
}

node_state() { sinfo -h -N -n "$NODE" -o '%t' 2>/dev/null | head -n1; }

if running munged && running slurmctld && running slurmd; then
  st=$(node_state || true)
  if [ "$st" = "idle" ] || [ "$st" = "mix" ] || [ "$st" = "alloc" ]; then
    log "already running (node $NODE: $st)"
    exit 0
  fi
fi

# 1. packages ----------------------------------------------------------------------------------
need=(slurm-wlm munge libpmix-dev)
missing=()
for p in "${need[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  log "installing ${missing[*]}"
  apt-get update -q
  DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "${missing[@]}"
fi

# 2. configuration -----------------------------------------------------------------------------
mkdir -p "$STATE"/{slurmctld,slurmd,log} /etc/slurm
cpus=$(nproc)
# slurmd -C reports the memory slurmd itself will see; a RealMemory above it drains the node.
mem=$(slurmd -C | sed -n 's/.*RealMemory=\([0-9]*\).*/\1/p')
mem=${mem:-$(free -m | awk '/^Mem:/ {print $2}')}
new_conf=$(mktemp)
cat >"$new_conf" <<EOF
# Written by deploy/slurm/start-cluster.sh (catenary-inverse): one node, this machine.
ClusterName=catenary
SlurmctldHost=${NODE}(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
MpiDefault=pmix
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/backfill
ReturnToService=2
SlurmctldPidFile=${STATE}/slurmctld.pid
SlurmdPidFile=${STATE}/slurmd.pid
StateSaveLocation=${STATE}/slurmctld
SlurmdSpoolDir=${STATE}/slurmd
SlurmctldLogFile=${STATE}/log/slurmctld.log
SlurmdLogFile=${STATE}/log/slurmd.log
SlurmctldPort=6817
SlurmdPort=6818
SlurmctldTimeout=30
SlurmdTimeout=60
InactiveLimit=0
KillWait=10
MinJobAge=300
NodeName=${NODE} NodeAddr=127.0.0.1 CPUs=${cpus} RealMemory=${mem} State=UNKNOWN
PartitionName=debug Nodes=${NODE} Default=YES MaxTime=INFINITE State=UP
EOF
if ! cmp -s "$new_conf" "$CONF"; then
  log "writing $CONF (node $NODE, CPUs=$cpus, RealMemory=$mem MiB)"
  install -m 0644 "$new_conf" "$CONF"
  # a changed configuration needs the daemons restarted
  for d in slurmd slurmctld; do
    if running "$d"; then
      log "restarting $d (new configuration)"
      "$(dirname "$0")/stop-cluster.sh" --only "$d"
    fi
  done
fi
rm -f "$new_conf"

# 3. daemons -----------------------------------------------------------------------------------
if ! running munged; then
  log "starting munged"
  mkdir -p /run/munge /var/log/munge /var/lib/munge
  chown munge:munge /run/munge /var/log/munge /var/lib/munge
  chmod 0755 /run/munge
  [ -s /etc/munge/munge.key ] || { /usr/sbin/mungekey --create; chown munge:munge /etc/munge/munge.key; }
  runuser -u munge -- /usr/sbin/munged
fi
for _ in $(seq 1 20); do munge -n 2>/dev/null | unmunge >/dev/null 2>&1 && break; sleep 0.5; done
munge -n | unmunge >/dev/null || { echo "start-cluster: munge does not answer" >&2; exit 1; }

if ! running slurmctld; then
  log "starting slurmctld"
  slurmctld -f "$CONF"      # daemonises; -c would drop saved state, keep it (jobs survive)
fi
t_slurmd=0
if ! running slurmd; then
  log "starting slurmd"
  t_slurmd=$(date +%s)
  slurmd -f "$CONF"
fi

# slurmctld recovers the node's last state from its state files: 'idle' alone may be stale, so
# when slurmd was (re)started here, also wait until it has registered (SlurmdStartTime).
registered() {
  [ "$t_slurmd" -eq 0 ] && return 0
  local t
  t=$(scontrol show node "$NODE" 2>/dev/null | sed -n 's/.*SlurmdStartTime=\([^ ]*\).*/\1/p')
  [ -n "$t" ] && [ "$t" != "None" ] && [ "$(date -d "$t" +%s 2>/dev/null || echo 0)" -ge $((t_slurmd - 1)) ]
}

# 4. wait until the node is idle ----------------------------------------------------------------
deadline=$((SECONDS + WAIT))
st=""
while [ $SECONDS -lt $deadline ]; do
  st=$(node_state || true)
  case "$st" in
    idle|mix|alloc)
      if registered; then log "node $NODE is $st"; sinfo; exit 0; fi ;;
    down*|drain*|inval*)
      # state left from an earlier run (e.g. machine restarted): return it to service
      scontrol update nodename="$NODE" state=resume 2>/dev/null || true ;;
  esac
  sleep 1
done
echo "start-cluster: node $NODE not idle after ${WAIT}s (state '${st}'); logs in $STATE/log" >&2
tail -n 20 "$STATE"/log/*.log >&2 || true
exit 1
