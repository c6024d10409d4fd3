#!/usr/bin/env bash
# Start a one-node Slurm cluster (munged + slurmctld + slurmd) for rakedem.
#
#   eval "$(ci/slurm/start.sh)"     # exports SLURM_CONF for this shell
#
# Idempotent: daemons that are already running (per the pid files in the
# state directory) are left alone. Only the `export SLURM_CONF=...` line goes
# to stdout; all progress and diagnostics go to stderr. Must run as root.
#
# Environment:
#   SLURM_STATE_DIR          state/log/spool directory (default /tmp/rakedem-slurm)
#   RAKEDEM_SLURM_CTLD_PORT  slurmctld port (default 16817)
#   RAKEDEM_SLURM_SLURMD_PORT slurmd port  (default 16818)
#   RAKEDEM_SLURM_CPUS       override the node's CPU count (default: detected)
#   RAKEDEM_SLURM_MEMORY_MB  override the node's RealMemory (default: 90% of detected)
#   RAKEDEM_SLURM_TIMEOUT    seconds to wait for the node to become idle (default 60)
#   RAKEDEM_SLURM_KEEP_STATE=1  keep old job state on a fresh slurmctld start
#                            (default: start with `slurmctld -c`, i.e. clean)
set -euo pipefail

log() { echo "start.sh: $*" >&2; }
die() { echo "start.sh: ERROR: $*" >&2; exit 1; }

HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
TEMPLATE="$HERE/slurm.conf.in"
STATE_DIR=${SLURM_STATE_DIR:-/tmp/rakedem-slurm}
PORT_CTLD=${RAKEDEM_SLURM_CTLD_PORT:-16817}
PORT_SLURMD=${RAKEDEM_SLURM_SLURMD_PORT:-16818}
TIMEOUT=${RAKEDEM_SLURM_TIMEOUT:-60}

[ "$(id -u)" -eq 0 ] || die "must run as root (daemons are started as root)"
[ -r "$TEMPLATE" ] || die "template not found: $TEMPLATE"
mkdir -p "$STATE_DIR"
STATE_DIR=$(cd "$STATE_DIR" && pwd -P)   # absolute, no symlinks
CONF="$STATE_DIR/slurm.conf"

# pid_alive PIDFILE NAME: true if PIDFILE names a live process whose comm is NAME
pid_alive() {
    local pid
    [ -s "$1" ] || return 1
    pid=$(tr -dc '0-9' < "$1")
    [ -n "$pid" ] && [ "$(cat "/proc/$pid/comm" 2>/dev/null)" = "$2" ] \
        && [ "$(awk '{print $3}' "/proc/$pid/stat" 2>/dev/null)" != Z ]   # not a zombie
}

# ---------------------------------------------------------------- packages
PKGS=(slurmctld slurmd slurm-client munge)
need_install=0
for b in slurmctld slurmd sinfo squeue sbatch munged munge unmunge; do
    command -v "$b" >/dev/null 2>&1 || [ -x "/usr/sbin/$b" ] || need_install=1
done
if [ "$need_install" = 1 ]; then
    log "installing ${PKGS[*]} (apt-get update + install --no-install-recommends)"
    # Keep the packages' maintainer scripts from starting the system
    # munge/slurmd/slurmctld services; we start our own daemons below.
    # Only done when no policy-rc.d exists (Docker images ship one already).
    added_policy=0
    if [ ! -e /usr/sbin/policy-rc.d ]; then
        printf '#!/bin/sh\nexit 101\n' > /usr/sbin/policy-rc.d
        chmod 755 /usr/sbin/policy-rc.d
        added_policy=1
    fi
    rc=0
    { DEBIAN_FRONTEND=noninteractive apt-get update -q \
      && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "${PKGS[@]}"; } >&2 || rc=$?
    [ "$added_policy" = 1 ] && rm -f /usr/sbin/policy-rc.d
    [ "$rc" = 0 ] || die "package installation failed (rc=$rc)"
fi
export PATH="/usr/sbin:/usr/bin:/sbin:/bin:$PATH"

# ---------------------------------------------------------------- munge
munge_ok() { munge -n </dev/null 2>/dev/null | unmunge >/dev/null 2>&1; }

if [ ! -s /etc/munge/munge.key ]; then
    log "creating /etc/munge/munge.key"
    install -d -o munge -g munge -m 0700 /etc/munge
    if command -v mungekey >/dev/null 2>&1; then
        mungekey --create --keyfile=/etc/munge/munge.key --force
    else
        dd if=/dev/urandom bs=1 count=1024 of=/etc/munge/munge.key status=none
    fi
    chown munge:munge /etc/munge/munge.key
    chmod 0400 /etc/munge/munge.key
fi

if munge_ok; then
    if pid_alive "$STATE_DIR/munged.started" munged; then
        log "munged already running (started by us, pid $(cat "$STATE_DIR/munged.started"))"
    else
        log "munged already running (not started by us; will be left alone by stop.sh)"
        rm -f "$STATE_DIR/munged.started"
    fi
else
    log "starting munged as user munge"
    install -d -o munge -g munge -m 0755 /run/munge
    install -d -o munge -g munge -m 0700 /var/log/munge /var/lib/munge
    # A stale socket/lock left by a killed munged makes a new one refuse to start.
    if ! pid_alive /run/munge/munged.pid munged; then
        rm -f /run/munge/munge.socket.2 /run/munge/munge.socket.2.lock /run/munge/munged.pid
    fi
    runuser -u munge -- munged >&2 || die "munged failed to start (see /var/log/munge/munged.log)"
    for _ in $(seq 50); do munge_ok && break; sleep 0.1; done
    munge_ok || { tail -n 30 /var/log/munge/munged.log >&2 || true; die "munged does not answer"; }
    cp /run/munge/munged.pid "$STATE_DIR/munged.started"
    log "munged running, pid $(cat "$STATE_DIR/munged.started")"
fi

# ---------------------------------------------------------------- config
HOST=$(hostname -s)
[ -n "$HOST" ] || die "empty hostname"
# slurmd -C prints what slurmd itself will detect and register.
detected=$(slurmd -C 2>/dev/null | head -n1 || true)
det_cpus=$(sed -n 's/.*CPUs=\([0-9]*\).*/\1/p' <<<"$detected")
det_mem=$(sed -n 's/.*RealMemory=\([0-9]*\).*/\1/p' <<<"$detected")
[ -n "$det_cpus" ] || det_cpus=$(nproc)
[ -n "$det_mem" ] || det_mem=$(( $(awk '/^MemTotal:/{print $2}' /proc/meminfo) / 1024 ))
CPUS=${RAKEDEM_SLURM_CPUS:-$det_cpus}
# A bit below the real memory: a node whose RealMemory exceeds what slurmd
# finds is drained ("Low RealMemory").
MEMORY_MB=${RAKEDEM_SLURM_MEMORY_MB:-$(( det_mem * 9 / 10 ))}

mkdir -p "$STATE_DIR/ctld" "$STATE_DIR/spool" "$STATE_DIR/log"
chmod 0755 "$STATE_DIR" "$STATE_DIR/log"
sed -e "s|@HOSTNAME@|$HOST|g" \
    -e "s|@STATE_DIR@|$STATE_DIR|g" \
    -e "s|@CPUS@|$CPUS|g" \
    -e "s|@MEMORY_MB@|$MEMORY_MB|g" \
    -e "s|@PORT_CTLD@|$PORT_CTLD|g" \
    -e "s|@PORT_SLURMD@|$PORT_SLURMD|g" \
    "$TEMPLATE" > "$CONF.new"
grep -q '@[A-Z_]*@' "$CONF.new" && die "unrendered placeholder in $CONF.new"
# Empty SPANK stack: don't pick up plugins from /etc/slurm/plugstack.conf.
: > "$STATE_DIR/plugstack.conf"
if [ -f "$CONF" ] && ! cmp -s "$CONF" "$CONF.new" \
   && { pid_alive "$STATE_DIR/slurmctld.pid" slurmctld || pid_alive "$STATE_DIR/slurmd.pid" slurmd; }; then
    log "WARNING: rendered config differs from the one the running daemons use;" \
        "run ci/slurm/stop.sh first to apply it. Keeping the running cluster."
    rm -f "$CONF.new"
else
    mv "$CONF.new" "$CONF"
fi
export SLURM_CONF="$CONF"

# ---------------------------------------------------------------- daemons
print_logs() {
    local f
    for f in "$STATE_DIR/log/slurmctld.log" "$STATE_DIR/log/slurmd.log" /var/log/munge/munged.log; do
        echo "----- last lines of $f -----" >&2
        tail -n 40 "$f" >&2 2>/dev/null || echo "(missing)" >&2
    done
}

if pid_alive "$STATE_DIR/slurmctld.pid" slurmctld; then
    log "slurmctld already running (pid $(cat "$STATE_DIR/slurmctld.pid"))"
else
    clean=(-c)
    [ "${RAKEDEM_SLURM_KEEP_STATE:-0}" = 1 ] && clean=()
    rm -f "$STATE_DIR/slurmctld.pid"
    log "starting slurmctld ${clean[*]:-}"
    slurmctld -f "$CONF" "${clean[@]}" >&2 || { print_logs; die "slurmctld failed to start"; }
fi

if pid_alive "$STATE_DIR/slurmd.pid" slurmd; then
    log "slurmd already running (pid $(cat "$STATE_DIR/slurmd.pid"))"
else
    rm -f "$STATE_DIR/slurmd.pid"
    log "starting slurmd"
    slurmd -f "$CONF" >&2 || { print_logs; die "slurmd failed to start"; }
fi

# ---------------------------------------------------------------- wait
log "waiting up to ${TIMEOUT}s for node $HOST to be idle"
deadline=$(( SECONDS + TIMEOUT ))
state=""
while :; do
    state=$(sinfo -h -N -n "$HOST" -o '%T' 2>/dev/null | head -n1 || true)
    case "$state" in
        idle|mixed|allocated|completing) break ;;
    esac
    # A node left DOWN/DRAINED by an earlier run: try to resume it once.
    case "$state" in
        down*|drain*|fail*) scontrol update NodeName="$HOST" State=RESUME >/dev/null 2>&1 || true ;;
    esac
    if [ "$SECONDS" -ge "$deadline" ]; then
        print_logs
        sinfo -N -l >&2 2>&1 || true
        scontrol show node "$HOST" >&2 2>&1 || true
        die "node $HOST not idle after ${TIMEOUT}s (last state: '${state:-no answer from slurmctld}')"
    fi
    sleep 0.5
done
pid_alive "$STATE_DIR/slurmctld.pid" slurmctld || { print_logs; die "slurmctld died"; }
pid_alive "$STATE_DIR/slurmd.pid" slurmd || { print_logs; die "slurmd died"; }
log "cluster up: node $HOST is $state (CPUs=$CPUS RealMemory=${MEMORY_MB}MB, partition debug, ports $PORT_CTLD/$PORT_SLURMD)"
echo "export SLURM_CONF=$CONF"
