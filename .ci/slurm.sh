#!/usr/bin/env bash
# A throw-away, one-node Slurm cluster on this machine, for asdem's real-Slurm tests.
#
#   .ci/slurm.sh start    install (if missing) and start munged, slurmctld, slurmd; wait idle
#   .ci/slurm.sh stop     stop the daemons this script started (munged only if it started it)
#   .ci/slurm.sh status   print what is running, and sinfo
#   .ci/slurm.sh env      print `export SLURM_CONF=...` for a shell that wants to use it
#
# Everything (slurm.conf, state, spool, logs, pid files, job-completion log) lives under
# $ASDEM_SLURM_DIR (default /var/tmp/asdem-slurm); /etc/slurm is never touched. Clients
# find the cluster through SLURM_CONF=$ASDEM_SLURM_DIR/slurm.conf, which this script
# prints and the pytest fixture (tests/slurm_fixture.py) sets.
#
# No systemd: the daemons are started directly, as root, in their own daemon mode.
# No slurmdbd: accounting_storage/none + jobcomp/filetxt, so `sacct` cannot query jobs;
# asdem reads status from `squeue` (live jobs) and `scontrol show job` (recently finished
# jobs, kept for MinJobAge seconds), see docs/slurm.md.
#
# Must run as root (CI runs as root, CI=true, no stdin). Idempotent: start twice is fine,
# stop twice is fine, and start/stop/start/stop leaves nothing running.
set -euo pipefail

DIR="${ASDEM_SLURM_DIR:-/var/tmp/asdem-slurm}"
CONF="$DIR/slurm.conf"
PORT_CTLD="${ASDEM_SLURMCTLD_PORT:-6817}"
PORT_D="${ASDEM_SLURMD_PORT:-6818}"
MUNGE_SOCKET=/run/munge/munge.socket.2
export SLURM_CONF="$CONF"

log() { echo "slurm.sh: $*" >&2; }

need_root() {
    if [ "$(id -u)" != 0 ]; then
        log "must run as root (it starts slurmctld/slurmd as root)"; exit 1
    fi
}

install_packages() {
    local missing=()
    command -v slurmctld >/dev/null || missing+=(slurmctld)
    command -v slurmd >/dev/null || missing+=(slurmd)
    command -v munged >/dev/null || missing+=(munge)
    command -v sbatch >/dev/null || missing+=(slurm-client)
    if [ "${#missing[@]}" -gt 0 ]; then
        log "installing ${missing[*]}"
        export DEBIAN_FRONTEND=noninteractive
        apt-get update -qq >/dev/null
        apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
    fi
}

# A process that exited but was not reaped (a zombie: this machine's PID 1 does not reap
# orphans) still answers `kill -0`; count it as gone.
proc_alive() {
    kill -0 "$1" 2>/dev/null || return 1
    [ "$(awk '{print $3}' "/proc/$1/stat" 2>/dev/null)" != Z ]
}
pid_alive() { [ -f "$1" ] && proc_alive "$(cat "$1")"; }

start_munge() {
    if [ -S "$MUNGE_SOCKET" ] && munge -n </dev/null 2>/dev/null | unmunge >/dev/null 2>&1; then
        return 0   # a working munged is already there (ours or the machine's): use it
    fi
    if [ ! -s /etc/munge/munge.key ]; then
        log "creating /etc/munge/munge.key"
        install -d -o munge -g munge -m 0700 /etc/munge
        if command -v mungekey >/dev/null; then
            mungekey --create --keyfile=/etc/munge/munge.key
        else
            dd if=/dev/urandom of=/etc/munge/munge.key bs=1 count=1024 status=none
        fi
        chown munge:munge /etc/munge/munge.key
        chmod 0400 /etc/munge/munge.key
    fi
    install -d -o munge -g munge -m 0755 /run/munge
    install -d -o munge -g munge -m 0700 /var/lib/munge /var/log/munge
    # munged runs as the munge user, so its pid and log files go where that user can write.
    runuser -u munge -- munged --pid-file=/run/munge/munged.pid --log-file=/var/log/munge/munged.log
    for _ in $(seq 50); do
        if munge -n </dev/null 2>/dev/null | unmunge >/dev/null 2>&1; then
            # Remember that we, not the machine, started it: `stop` stops only that.
            cp /run/munge/munged.pid "$DIR/munged.pid"
            return 0
        fi
        sleep 0.1
    done
    log "munged did not come up; see /var/log/munge/munged.log"; exit 1
}

write_conf() {
    local host cpus mem_mb
    host="$(hostname -s)"
    cpus="$(nproc --all)"
    # 95 % of physical memory, in MB: slurmd refuses to register if RealMemory > actual.
    mem_mb="$(awk '/^MemTotal:/ {printf "%d", $2 / 1024 * 0.95}' /proc/meminfo)"
    cat >"$CONF" <<EOF
# Written by asdem .ci/slurm.sh for local tests: one node, no accounting database.
ClusterName=asdem-ci
SlurmctldHost=${host}(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
SlurmctldPort=${PORT_CTLD}
SlurmdPort=${PORT_D}
StateSaveLocation=${DIR}/state
SlurmdSpoolDir=${DIR}/spool
SlurmctldPidFile=${DIR}/slurmctld.pid
SlurmdPidFile=${DIR}/slurmd.pid
SlurmctldLogFile=${DIR}/log/slurmctld.log
SlurmdLogFile=${DIR}/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/filetxt
JobCompLoc=${DIR}/log/jobcomp.txt
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
MpiDefault=none
SchedulerType=sched/backfill
ReturnToService=2
# Finished jobs stay visible to squeue/scontrol for an hour: asdem's status fallback.
MinJobAge=3600
# Quick scheduling and quick kill of timed-out jobs, so the tests run in seconds.
SchedulerParameters=sched_interval=1
KillWait=2
OverTimeLimit=0
InactiveLimit=0
SlurmctldTimeout=30
SlurmdTimeout=30
MessageTimeout=10
NodeName=${host} NodeAddr=127.0.0.1 CPUs=${cpus} RealMemory=${mem_mb} State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
}

wait_idle() {
    local host; host="$(hostname -s)"
    for _ in $(seq 300); do
        state="$(sinfo -h -n "$host" -o '%t' 2>/dev/null || true)"
        case "$state" in
            idle|mix|alloc) return 0 ;;
            down*|drain*) scontrol update nodename="$host" state=resume >/dev/null 2>&1 || true ;;
        esac
        sleep 0.2
    done
    log "node $host did not become idle (state '${state:-?}'); logs in $DIR/log"
    tail -n 20 "$DIR/log/slurmctld.log" "$DIR/log/slurmd.log" >&2 || true
    exit 1
}

cmd_start() {
    need_root
    install_packages
    if pid_alive "$DIR/slurmctld.pid" && pid_alive "$DIR/slurmd.pid"; then
        wait_idle; log "already running (SLURM_CONF=$CONF)"; return 0
    fi
    cmd_stop quiet
    mkdir -p "$DIR/state" "$DIR/spool" "$DIR/log"
    start_munge
    write_conf
    # -c: clear saved state, so a fresh start never resurrects jobs of an earlier run.
    slurmctld -f "$CONF" -c
    slurmd -f "$CONF"
    wait_idle
    log "running; export SLURM_CONF=$CONF"
}

stop_pidfile() {  # stop_pidfile FILE NAME: TERM, wait, then KILL
    local f="$1" name="$2" pid
    [ -f "$f" ] || return 0
    pid="$(cat "$f" 2>/dev/null || true)"
    [ -n "$pid" ] || { rm -f "$f"; return 0; }
    if proc_alive "$pid"; then
        kill -TERM "$pid" 2>/dev/null || true
        for _ in $(seq 50); do proc_alive "$pid" || break; sleep 0.1; done
        if proc_alive "$pid"; then
            log "$name ($pid) ignored TERM; killing"; kill -KILL "$pid" 2>/dev/null || true
        fi
    fi
    rm -f "$f"
}

cmd_stop() {
    need_root
    # Stop the node first (it would otherwise keep retrying the controller), then the
    # controller, and munged only if this script started it.
    stop_pidfile "$DIR/slurmd.pid" slurmd
    stop_pidfile "$DIR/slurmctld.pid" slurmctld
    stop_pidfile "$DIR/munged.pid" munged
    [ "${1:-}" = quiet ] || log "stopped"
}

cmd_status() {
    local rc=0
    for d in slurmctld slurmd munged; do
        if pid_alive "$DIR/$d.pid"; then echo "$d running (pid $(cat "$DIR/$d.pid"))"
        else echo "$d not running (by this script)"; rc=1; fi
    done
    [ "$rc" = 0 ] && sinfo || true
    return "$rc"
}

case "${1:-}" in
    start) cmd_start ;;
    stop) cmd_stop ;;
    status) cmd_status ;;
    env) echo "export SLURM_CONF=$CONF" ;;
    *) echo "usage: $0 start|stop|status|env" >&2; exit 2 ;;
esac
