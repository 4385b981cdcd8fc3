#!/usr/bin/env bash
# A single-node Slurm cluster on this machine, for irlab's tests and for trying `irlab slurm`:
#
#   scripts/slurm-local.sh start    # prints SLURM_CONF=…; eval "export $(scripts/slurm-local.sh start)"
#   scripts/slurm-local.sh stop     # stops the daemons by their PID files
#
# munged, slurmctld and slurmd come from Debian's packages (installed if missing), and are started
# directly: no systemd needed. Everything — configuration, munge key, state, spool, logs, PID
# files — lives in one directory, $IRLAB_SLURM_DIR (default ${TMPDIR:-/tmp}/irlab-slurm); the
# daemons listen on $IRLAB_SLURM_PORT and the port after it (default 6817, Slurm's). `start` on a
# cluster that runs already only prints its SLURM_CONF.
set -euo pipefail

dir=${IRLAB_SLURM_DIR:-${TMPDIR:-/tmp}/irlab-slurm}
conf=$dir/slurm.conf
port=${IRLAB_SLURM_PORT:-6817}
export SLURM_CONF=$conf

say() { echo "slurm-local: $*" >&2; }

alive() { [[ -s $1 ]] && kill -0 "$(cat "$1")" 2>/dev/null; }

install_missing() {
    local need=()
    command -v munged >/dev/null || need+=(munge)
    command -v slurmctld >/dev/null || need+=(slurmctld)
    command -v slurmd >/dev/null || need+=(slurmd)
    command -v sbatch >/dev/null || need+=(slurm-client)
    ((${#need[@]} == 0)) && return 0
    say "installing ${need[*]} from the Debian packages"
    export DEBIAN_FRONTEND=noninteractive
    apt-get -o DPkg::Lock::Timeout=300 update -qq >&2
    apt-get -o DPkg::Lock::Timeout=300 install -y -qq --no-install-recommends "${need[@]}" >&2
}

# Stops one daemon by its PID file and waits (at most 20 s) until it has exited.
stop_one() {
    local name=$1 pidfile=$dir/$1.pid
    alive "$pidfile" || { rm -f "$pidfile"; return 0; }
    local pid
    pid=$(cat "$pidfile")
    kill "$pid" 2>/dev/null || true
    for _ in $(seq 200); do
        kill -0 "$pid" 2>/dev/null || break
        sleep 0.1
    done
    if kill -0 "$pid" 2>/dev/null; then
        say "$name ($pid) did not stop; killing it"
        kill -9 "$pid" 2>/dev/null || true
    fi
    rm -f "$pidfile"
}

stop() {
    if alive "$dir/slurmctld.pid"; then
        # Jobs still running would outlive their slurmd.
        timeout 10 scancel --user="$(id -un)" 2>/dev/null || true
    fi
    stop_one slurmd
    stop_one slurmctld
    stop_one munged
}

start() {
    if alive "$dir/munged.pid" && alive "$dir/slurmctld.pid" && alive "$dir/slurmd.pid"; then
        echo "SLURM_CONF=$conf"
        return 0
    fi
    stop
    install_missing
    mkdir -p "$dir"/{state,spool,log,munge}
    chmod 755 "$dir" "$dir/munge"
    local key=$dir/munge.key
    if [[ ! -s $key ]]; then
        head -c 1024 /dev/urandom >"$key"
    fi
    chmod 600 "$key"
    munged --key-file="$key" --socket="$dir/munge/munge.socket" --pid-file="$dir/munged.pid" \
        --log-file="$dir/log/munged.log" --seed-file="$dir/munge.seed"

    local host node
    host=$(hostname -s)
    node=$(slurmd -C | head -1)
    cat >"$conf" <<EOF
# A single-node cluster for irlab (scripts/slurm-local.sh).
ClusterName=irlab
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=$port
SlurmdPort=$((port + 1))
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$dir/munge/munge.socket,cred_expire=10
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
MinJobAge=600
MailProg=/bin/true
SchedulerParameters=batch_sched_delay=0,sched_min_interval=0
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
$node NodeAddr=127.0.0.1
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
    slurmctld -f "$conf"
    slurmd -f "$conf"
    for _ in $(seq 300); do
        if [[ $(sinfo -h -n "$host" -o %T 2>/dev/null) == idle ]]; then
            say "running: slurmctld, slurmd and munged, state in $dir"
            echo "SLURM_CONF=$conf"
            return 0
        fi
        sleep 0.1
    done
    say "the node did not become idle within 30 s; see $dir/log/"
    sinfo >&2 || true
    return 1
}

case ${1:-} in
start) start ;;
stop) stop ;;
*)
    echo "usage: $0 start|stop" >&2
    exit 2
    ;;
esac
