#!/bin/bash
# deepga on a SLURM cluster: one master, one worker per node, Redis Streams in between.
#
#   sbatch scripts/slurm/deepga-cluster.sbatch CONFIG.toml [more `deepga train` arguments]
#
# UNTESTED HERE: the machine this was written on has no SLURM. The deepga side
# (`deepga train CONFIG --redis URL`, `deepga worker --redis URL --threads N`, the
# password from DEEPGA_REDIS_PASSWORD or DEEPGA_REDIS_PASSWORD_FILE) and
# scripts/redis-local.sh are the tested parts; a dry run on one machine with stub
# scontrol/srun/deepga checked this script's flow (Redis up on the resolved address, password
# file, workers stopped, master's exit status kept). Before the first real run, adapt:
#   - the #SBATCH lines below (partition/account, node count, CPUs per node, time);
#   - the paths: submit from the repository root (or set DEEPGA_REPO) on a filesystem
#     that every node mounts; the binary (DEEPGA_BIN, default target/release/deepga, built
#     beforehand on a login node with `make setup && cargo build --release`) has an rpath to
#     libtorch under $DEEPGA_CACHE (default ~/.cache/deepga), which the nodes must see too;
#   - redis-server (7.x) must be on PATH on the first node: Debian's package via
#     scripts/setup.sh where you are root, else e.g. `module load redis` or a conda
#     package, prepended to PATH here;
#   - the network: Redis listens on the first node's address (not 0.0.0.0) at port
#     DEEPGA_REDIS_PORT (default 6390), which the other nodes must reach; pick another
#     port if several jobs may share a node.
#
# Security:
#   - The password is random, made by scripts/redis-local.sh in DEEPGA_REDIS_DIR (default
#     a per-job directory under the submit directory, on the shared filesystem; mode 0700,
#     password mode 0600): the workers read it through DEEPGA_REDIS_PASSWORD_FILE, so it is
#     never on a command line or in the job's environment. Only user `deepga`, limited to
#     keys deepga:*, can log in; the `default` user is off.
#   - TLS: plain redis:// sends the AUTH password and all tasks/results in clear text over
#     the cluster network. That is acceptable only on a private, trusted interconnect.
#     Otherwise run Redis with TLS: give redis-server `--port 0 --tls-port P
#     --tls-cert-file F --tls-key-file K --tls-ca-cert-file CA --tls-auth-clients no`
#     (Debian's redis-server is built with TLS; add those lines to DIR/redis.conf or start
#     it by hand), use a `rediss://deepga@HOST:P` URL, and build deepga with its TLS feature
#     (redis crate feature `tls-rustls` plus a rustls crypto provider; a private CA has to
#     be handed to the client, which deepga does not do yet).
#   - The default per-job directory is removed at the end of the job (the password with it);
#     a DEEPGA_REDIS_DIR you set is kept.
#
#SBATCH --job-name=deepga
#SBATCH --nodes=4
#SBATCH --ntasks-per-node=1
#SBATCH --cpus-per-task=16
#SBATCH --time=12:00:00
#SBATCH --output=deepga-%j.out
# #SBATCH --partition=...
# #SBATCH --account=...
set -euo pipefail

log() { printf 'deepga-cluster: %s\n' "$*" >&2; }
die() { printf 'deepga-cluster: error: %s\n' "$*" >&2; exit 1; }

[ $# -ge 1 ] || die "usage: sbatch $0 CONFIG.toml [deepga train arguments]"
config=$1
shift
[ -n "${SLURM_JOB_ID:-}" ] || die "not inside a SLURM job: submit with sbatch"

repo=${DEEPGA_REPO:-${SLURM_SUBMIT_DIR:-$PWD}}
bin=${DEEPGA_BIN:-$repo/target/release/deepga}
port=${DEEPGA_REDIS_PORT:-6390}
own_redis_dir=0
[ -n "${DEEPGA_REDIS_DIR:-}" ] || own_redis_dir=1
redis_dir=${DEEPGA_REDIS_DIR:-$repo/.deepga-redis/job-$SLURM_JOB_ID}
threads=${SLURM_CPUS_PER_TASK:-$(nproc)}
cd "$repo"
[ -x "$bin" ] || die "$bin not found: build it first (cargo build --release) or set DEEPGA_BIN"
[ -f "$config" ] || die "config $config not found (relative to $repo)"

# The batch script runs on the first node of the allocation: Redis and the master live here.
head_node=$(scontrol show hostnames "$SLURM_JOB_NODELIST" | head -n 1)
head_addr=$(getent ahostsv4 "$head_node" | awk 'NR == 1 { print $1 }')
[ -n "$head_addr" ] || die "could not resolve $head_node to an IPv4 address"
log "job $SLURM_JOB_ID: $SLURM_JOB_NUM_NODES nodes ($SLURM_JOB_NODELIST), $threads threads each; Redis on $head_node ($head_addr:$port)"

redis_args=(--bind "$head_addr" --port "$port" --dir "$redis_dir")
workers_pid=""
cleanup() {
  status=$?
  if [ -n "$workers_pid" ] && kill -0 "$workers_pid" 2>/dev/null; then
    log "stopping the workers"
    kill -TERM "$workers_pid" 2>/dev/null || true   # srun forwards it to every task
    wait "$workers_pid" 2>/dev/null || true
  fi
  "$repo/scripts/redis-local.sh" stop "${redis_args[@]}" || true
  [ "$own_redis_dir" = 1 ] && rm -rf "$redis_dir"
  exit "$status"
}
trap cleanup EXIT
trap 'exit 143' TERM INT   # scancel / time limit: run cleanup

# Redis: password-protected (ACL file + random password in $redis_dir/password, 0600).
"$repo/scripts/redis-local.sh" start "${redis_args[@]}" >/dev/null
export DEEPGA_REDIS_PASSWORD_FILE=$redis_dir/password
url="redis://deepga@$head_addr:$port"
unset DEEPGA_REDIS_PASSWORD

# Workers: one task per node, all nodes (the first one too: the master mostly waits).
# --overlap lets the step share node 0 with the batch step where SLURM would otherwise queue it.
srun --nodes="$SLURM_JOB_NUM_NODES" --ntasks-per-node=1 --cpus-per-task="$threads" \
  --overlap --kill-on-bad-exit=0 --export=ALL \
  "$bin" worker --redis "$url" --threads "$threads" &
workers_pid=$!

# Master: on the first node, in the batch step. Its exit status is the job's.
log "master: $bin train $config --redis $url $*"
"$bin" train "$config" --redis "$url" "$@"
log "master finished"
