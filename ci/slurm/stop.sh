#!/usr/bin/env bash
# Stop the one-node Slurm cluster started by ci/slurm/start.sh.
#
# Kills exactly the daemons named by the pid files in $SLURM_STATE_DIR
# (slurmctld.pid, slurmd.pid, and munged.started, which exists only if
# start.sh itself started munged), after cancelling any remaining jobs.
# Safe to run twice and when nothing is running. The state directory (logs,
# rendered slurm.conf) is kept for post-mortem; remove it yourself if wanted.
set -uo pipefail

log() { echo "stop.sh: $*" >&2; }

STATE_DIR=${SLURM_STATE_DIR:-/tmp/rakedem-slurm}
export PATH="/usr/sbin:/usr/bin:/sbin:/bin:$PATH"
if [ ! -d "$STATE_DIR" ]; then
    log "no state directory $STATE_DIR: nothing to stop"
    exit 0
fi
STATE_DIR=$(cd "$STATE_DIR" && pwd -P)
CONF="$STATE_DIR/slurm.conf"

# live_pid PIDFILE NAME: print the pid if PIDFILE names a live NAME process
live_pid() {
    local pid
    [ -s "$1" ] || return 1
    pid=$(tr -dc '0-9' < "$1")
    [ -n "$pid" ] && running "$pid" "$2" && echo "$pid"
}

# running PID NAME: PID is a live (non-zombie) process named NAME
running() {
    [ "$(cat "/proc/$1/comm" 2>/dev/null)" = "$2" ] || return 1
    # An exited daemon can linger as a zombie until init reaps it.
    [ "$(awk '{print $3}' "/proc/$1/stat" 2>/dev/null)" != Z ]
}

# stop_pid PID NAME: SIGTERM, wait up to 15 s, then SIGKILL
stop_pid() {
    local pid=$1 name=$2 i
    log "stopping $name (pid $pid)"
    kill -TERM "$pid" 2>/dev/null || return 0
    for i in $(seq 150); do
        running "$pid" "$name" || return 0
        sleep 0.1
    done
    log "$name (pid $pid) still alive after 15s: SIGKILL"
    kill -KILL "$pid" 2>/dev/null || true
    sleep 0.2
}

# Job step daemons of *this* cluster: slurmstepd processes holding files in
# our spool directory (their sockets live there).
our_stepds() {
    local p
    for p in $(pgrep -x slurmstepd 2>/dev/null); do
        if ls -l "/proc/$p/fd" 2>/dev/null | grep -q -- "$STATE_DIR/spool"; then echo "$p"; fi
    done
}

ctld=$(live_pid "$STATE_DIR/slurmctld.pid" slurmctld || true)
slurmd=$(live_pid "$STATE_DIR/slurmd.pid" slurmd || true)

# 1. Cancel remaining jobs so no job processes outlive the cluster.
if [ -n "$ctld" ] && [ -f "$CONF" ]; then
    jobs=$(SLURM_CONF=$CONF timeout 10 squeue -h -o '%A' 2>/dev/null | sort -u | tr '\n' ' ')
    if [ -n "${jobs// /}" ]; then
        log "cancelling jobs: $jobs"
        # shellcheck disable=SC2086
        SLURM_CONF=$CONF timeout 10 scancel $jobs 2>/dev/null || true
        for _ in $(seq 100); do
            [ -z "$(SLURM_CONF=$CONF timeout 5 squeue -h -t R,CG -o '%A' 2>/dev/null)" ] && break
            sleep 0.1
        done
    fi
fi

# 2. Daemons: slurmd first (so it does not log lost-controller errors), then slurmctld.
[ -n "$slurmd" ] && stop_pid "$slurmd" slurmd
[ -n "$ctld" ] && stop_pid "$ctld" slurmctld
for p in $(our_stepds); do
    log "killing leftover slurmstepd $p"
    kill -KILL "$p" 2>/dev/null || true
done
rm -f "$STATE_DIR/slurmd.pid" "$STATE_DIR/slurmctld.pid"

# 3. munged, only if start.sh started it.
munged=$(live_pid "$STATE_DIR/munged.started" munged || true)
if [ -n "$munged" ]; then
    stop_pid "$munged" munged
elif [ -f "$STATE_DIR/munged.started" ]; then
    log "munged started by start.sh is no longer running"
else
    log "no munged started by start.sh (any running munged is left alone)"
fi
rm -f "$STATE_DIR/munged.started"
log "stopped (state kept in $STATE_DIR)"
exit 0
