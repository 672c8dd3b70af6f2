#!/usr/bin/env bash
# Runs a private, password-protected redis-server for distributed evaluation
# (deepga train --redis / deepga worker --redis).
#
#   scripts/redis-local.sh start|stop|status [--port P] [--dir D] [--bind ADDR]
#
#   --port P     TCP port (default 6390)
#   --dir D      state directory (default ${XDG_RUNTIME_DIR:-$HOME/.cache}/deepga-redis):
#                password, users.acl, redis.conf, redis.pid, redis.log
#   --bind ADDR  listen address (default 127.0.0.1). Anything but loopback sends the
#                password in clear text over the network unless you add TLS (see
#                scripts/slurm/deepga-cluster.sbatch); use it only on a trusted cluster network.
#
# `start` and `status` print the connection settings on stdout (logs go to stderr), so
#   eval "$(scripts/redis-local.sh start)"
# sets DEEPGA_REDIS_URL (redis://deepga@127.0.0.1:6390, no password in it) and
# DEEPGA_REDIS_PASSWORD_FILE for `deepga train --redis` / `deepga worker --redis`.
# `stop` and `status` need the same --port/--dir (and --bind) as `start`.
#
# Security: a random password is made once (DIR/password, mode 0600, reused by later
# starts; delete it to rotate). The ACL file (mode 0600, holds only its SHA-256)
# disables the `default` user and lets user `deepga` reach keys `deepga:*` only,
# with every command but the @dangerous ones (INFO is allowed back). The password
# never appears on a command line: redis-server reads the ACL file, and redis-cli
# gets it through REDISCLI_AUTH. No persistence (`save ""`, no AOF): the queue is
# scratch state that the master rebuilds.
set -euo pipefail

log() { printf 'redis-local: %s\n' "$*" >&2; }
die() { printf 'redis-local: error: %s\n' "$*" >&2; exit 1; }
usage() { sed -n '5,19s/^# \{0,1\}//p' "$0" >&2; exit 2; }

cmd=${1:-}
[ -n "$cmd" ] || usage
shift
port=6390
dir="${XDG_RUNTIME_DIR:-$HOME/.cache}/deepga-redis"
bind=127.0.0.1
while [ $# -gt 0 ]; do
  case "$1" in
    --port) [ $# -ge 2 ] || usage; port=$2; shift 2 ;;
    --port=*) port=${1#*=}; shift ;;
    --dir) [ $# -ge 2 ] || usage; dir=$2; shift 2 ;;
    --dir=*) dir=${1#*=}; shift ;;
    --bind) [ $# -ge 2 ] || usage; bind=$2; shift 2 ;;
    --bind=*) bind=${1#*=}; shift ;;
    -h|--help) usage ;;
    *) die "unknown argument: $1" ;;
  esac
done
case "$port" in ''|*[!0-9]*) die "--port needs a number, got '$port'" ;; esac
if [ "$port" -lt 1 ] || [ "$port" -gt 65535 ]; then die "--port out of range: $port"; fi

umask 077
mkdir -p "$dir"
dir=$(cd "$dir" && pwd)
chmod 700 "$dir"
pwfile="$dir/password"
aclfile="$dir/users.acl"
conf="$dir/redis.conf"
pidfile="$dir/redis.pid"
logfile="$dir/redis.log"
user=deepga

# The address clients use: a wildcard bind is reachable as this host's name.
client_host=$bind
case "$bind" in 0.0.0.0|'::'|'*') client_host=$(hostname -f 2>/dev/null || hostname) ;; esac

running_pid() {
  [ -f "$pidfile" ] || return 1
  local pid
  pid=$(cat "$pidfile" 2>/dev/null) || return 1
  case "$pid" in ''|*[!0-9]*) return 1 ;; esac
  kill -0 "$pid" 2>/dev/null || return 1
  # Guard against a stale pidfile whose pid was reused by another program.
  [ "$(cat "/proc/$pid/comm" 2>/dev/null)" = redis-server ] || return 1
  printf '%s\n' "$pid"
}

# redis-cli as user deepga; the password travels in the environment, never in argv.
cli() {
  REDISCLI_AUTH=$(cat "$pwfile") redis-cli --no-auth-warning --user "$user" \
    -h "$client_host" -p "$port" "$@"
}

ping_ok() { [ "$(cli PING 2>/dev/null)" = PONG ]; }

print_env() {
  printf 'export DEEPGA_REDIS_URL=redis://%s@%s:%s\n' "$user" "$client_host" "$port"
  printf 'export DEEPGA_REDIS_PASSWORD_FILE=%s\n' "$pwfile"
}

make_secrets() {
  if [ ! -s "$pwfile" ]; then
    log "generating a new password in $pwfile"
    rm -f "$pwfile"
    od -An -tx1 -N32 /dev/urandom | tr -d ' \n' > "$pwfile"
  fi
  chmod 600 "$pwfile"
  local pw hash
  pw=$(cat "$pwfile")
  case "$pw" in ''|*[!0-9A-Za-z_.-]*) die "$pwfile must hold one word of [0-9A-Za-z_.-]; delete it to make a new one" ;; esac
  hash=$(printf '%s' "$pw" | sha256sum | cut -d' ' -f1)
  {
    echo "user default off resetkeys resetchannels -@all"
    echo "user $user on #$hash resetkeys ~deepga:* resetchannels +@all -@dangerous +info"
  } > "$aclfile"
  chmod 600 "$aclfile"
  cat > "$conf" <<EOF
# Written by scripts/redis-local.sh; holds no secret (the ACL file has only a hash).
bind $bind
port $port
protected-mode yes
daemonize yes
pidfile $pidfile
logfile $logfile
dir $dir
save ""
appendonly no
aclfile $aclfile
EOF
  chmod 600 "$conf"
}

case "$cmd" in
  start)
    command -v redis-server >/dev/null 2>&1 || die "redis-server not found: run scripts/setup.sh"
    if pid=$(running_pid); then
      log "already running (pid $pid, port $port, dir $dir)"
      print_env
      exit 0
    fi
    rm -f "$pidfile"
    make_secrets
    redis-server "$conf" || die "redis-server failed to start; see $logfile"
    for i in $(seq 100); do
      if running_pid >/dev/null; then
        if ping_ok; then
          log "started on $client_host:$port (pid $(running_pid), dir $dir, log $logfile)"
          print_env
          exit 0
        fi
      elif [ "$i" -ge 10 ]; then
        break  # the daemon exited (port in use, bad address, ...)
      fi
      sleep 0.1
    done
    tail -n 5 "$logfile" >&2 2>/dev/null || true
    die "redis-server did not come up on $client_host:$port (port in use?); see $logfile"
    ;;
  stop)
    if ! pid=$(running_pid); then
      log "not running (dir $dir)"
      rm -f "$pidfile"
      exit 0
    fi
    # SIGTERM makes redis-server shut down cleanly (no save: persistence is off).
    kill -TERM "$pid"
    for _ in $(seq 100); do
      kill -0 "$pid" 2>/dev/null || { log "stopped (pid $pid)"; rm -f "$pidfile"; exit 0; }
      sleep 0.1
    done
    die "redis-server (pid $pid) did not stop within 10 s"
    ;;
  status)
    if pid=$(running_pid); then
      if ping_ok; then
        log "running (pid $pid, $client_host:$port, dir $dir)"
        print_env
        exit 0
      fi
      log "process $pid is up but does not answer PING as $user on $client_host:$port"
      exit 1
    fi
    log "not running (dir $dir)"
    exit 3
    ;;
  *) usage ;;
esac
