#!/usr/bin/env bash
# Installs everything deepga needs, idempotently; a second run takes seconds.
#   - Debian cmake (to build the ALE C++ library)
#   - Debian redis-server (distributed evaluation over Redis Streams: its tests
#     and scripts/redis-local.sh start private servers on loopback)
#   - Debian slurm-wlm and munge (tests/slurm.rs starts a one-node SLURM on 127.0.0.1
#     and submits scripts/slurm/deepga-cluster.sbatch to it)
#   - a Python venv with scikit-build-core (to fetch the ale-py sdist quickly)
#   - PyPI torch==2.13.0 (--no-deps) for libtorch, used by tch 0.26
#   - the ale-py==0.12.1 sdist: ALE C++ sources and ROMs
#   - PyPI tensorboard in the venv (the tests read deepga's event files with it)
#   - PyPI rliable and scipy in the venv (tests/across_seeds.rs checks deepga's
#     across-seeds statistics against them)
#   - Debian chromium (the HTML report's test renders it headless)
# Heavy downloads live in a cache shared by all clones ($DEEPGA_CACHE, default
# ~/.cache/deepga); the repository gets symlinks in .deps/ and verified ROMs in ale_roms/.
set -euo pipefail

here=$(cd "$(dirname "$0")/.." && pwd)
cache=${DEEPGA_CACHE:-$HOME/.cache/deepga}
torch_ver=2.13.0
ale_ver=0.12.1
mkdir -p "$cache" "$here/.deps"

log() { printf 'setup: %s\n' "$*" >&2; }
die() { printf 'setup: error: %s\n' "$*" >&2; exit 1; }

# 1. Debian packages
need_apt=()
command -v cmake >/dev/null 2>&1 || need_apt+=(cmake)
[ -f /usr/include/zlib.h ] || need_apt+=(zlib1g-dev)
command -v g++ >/dev/null 2>&1 || need_apt+=(g++)
command -v pkg-config >/dev/null 2>&1 || need_apt+=(pkg-config)
# Charts (plotters' ttf backend) need fontconfig and freetype headers, and a font.
pkg-config --exists fontconfig freetype2 2>/dev/null || need_apt+=(libfontconfig1-dev libfreetype-dev)
[ -d /usr/share/fonts/truetype/dejavu ] || need_apt+=(fonts-dejavu-core)
# Distributed evaluation (deepga worker --redis) and its tests need redis-server (7.x; brings redis-cli).
command -v redis-server >/dev/null 2>&1 || need_apt+=(redis-server)
# tests/slurm.rs runs a private one-node SLURM (slurmctld, slurmd, munged) and submits
# scripts/slurm/deepga-cluster.sbatch with sbatch.
command -v slurmctld >/dev/null 2>&1 && command -v sbatch >/dev/null 2>&1 || need_apt+=(slurm-wlm)
command -v munged >/dev/null 2>&1 || need_apt+=(munge)
# openssl makes the throwaway certificates of the TLS test.
command -v openssl >/dev/null 2>&1 || need_apt+=(openssl)
# The HTML report's test (and docs' screenshot) renders the page in headless Chromium.
command -v chromium >/dev/null 2>&1 || need_apt+=(chromium)
if [ ${#need_apt[@]} -gt 0 ]; then
  log "installing Debian packages: ${need_apt[*]}"
  command -v apt-get >/dev/null 2>&1 || die "apt-get not found: install ${need_apt[*]} by hand"
  sudo_cmd=""
  [ "$(id -u)" -eq 0 ] || sudo_cmd="sudo"
  # Wait for another apt-get (up to 10 minutes) instead of failing on dpkg's lock.
  apt_wait=(-o DPkg::Lock::Timeout=600)
  $sudo_cmd apt-get "${apt_wait[@]}" update -qq || die "apt-get update failed: check the network to Debian's mirrors"
  DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get "${apt_wait[@]}" install -y -qq "${need_apt[@]}" >/dev/null \
    || die "apt-get install ${need_apt[*]} failed"
fi

# 2. Python venv
venv="$cache/venv"
py=${PYTHON:-python3}
if [ ! -x "$venv/bin/python" ]; then
  log "creating venv $venv"
  "$py" -m venv "$venv" || die "python3 -m venv failed: install python3-venv"
fi
vpip() { "$venv/bin/python" -m pip --disable-pip-version-check -q "$@"; }
ln -sfn "$venv" "$here/.deps/venv"
# TensorBoard reads the run folders' tb/ event files (tests/tensorboard.rs uses it).
"$venv/bin/python" -c "import tensorboard" 2>/dev/null || {
  log "installing tensorboard into $venv"
  vpip install "tensorboard>=2.20,<3" || die "pip install tensorboard failed: check access to PyPI"
}
# rliable (Agarwal et al. 2021) and scipy: the reference of tests/across_seeds.rs.
# arch (rliable's bootstrap) 7.2 fails to import with pandas 3 (deprecate_kwarg), so
# pandas stays at 2.3.
py_pins="rliable==1.2.0 scipy==1.17.1 arch==7.2.0 pandas==2.3.3"
"$venv/bin/python" - $py_pins 2>/dev/null <<'PY' || {
import sys
from importlib.metadata import version
import rliable.library  # imports arch.bootstrap and pandas
sys.exit(any(version(n) != v for n, v in (p.split("==") for p in sys.argv[1:])))
PY
  log "installing $py_pins into $venv"
  # shellcheck disable=SC2086
  vpip install $py_pins || die "pip install $py_pins failed: check access to PyPI"
}

# 3. libtorch from the torch wheel
torch_dir="$cache/torch-$torch_ver"
if [ ! -f "$torch_dir/.done" ]; then
  log "installing torch==$torch_ver (libtorch, about 1.2 GB)"
  rm -rf "$torch_dir"
  vpip install --no-deps --target "$torch_dir" "torch==$torch_ver" \
    "nvidia-cuda-runtime==13.0.96" "nvidia-cuda-cupti==13.0.85" \
    || die "pip install torch==$torch_ver failed: check access to PyPI"
  # CPU only: drop the CUDA libraries before the first build (torch-sys then links CPU only).
  rm -f "$torch_dir"/torch/lib/libtorch_cuda*.so "$torch_dir"/torch/lib/libc10_cuda.so \
        "$torch_dir"/torch/lib/libcaffe2_nvrtc.so "$torch_dir"/torch/lib/libtorch_nvshmem.so
  touch "$torch_dir/.done"
fi
ln -sfn "$torch_dir/torch" "$here/.deps/libtorch"

# 4. ALE sources and ROMs from the ale-py sdist
ale_dir="$cache/ale-py-$ale_ver"
if [ ! -f "$ale_dir/.done" ]; then
  log "fetching the ale-py==$ale_ver sdist (ALE C++ sources and ROMs)"
  vpip install "scikit-build-core" || die "pip install scikit-build-core failed"
  dl=$(mktemp -d)
  vpip download --no-deps --no-binary :all: --no-build-isolation -d "$dl" "ale-py==$ale_ver" \
    || die "pip download ale-py==$ale_ver failed: check access to PyPI"
  rm -rf "$ale_dir"
  mkdir -p "$ale_dir"
  tar -xzf "$dl"/ale_py-$ale_ver.tar.gz -C "$ale_dir" --strip-components=1 \
    || die "could not unpack the ale-py sdist"
  rm -rf "$dl"
  touch "$ale_dir/.done"
fi
ln -sfn "$ale_dir" "$here/.deps/ale-src"

# 5. ROMs into ale_roms/, each checked against md5.json
"$venv/bin/python" "$here/scripts/install_roms.py" "$ale_dir" "$here/ale_roms"
log "ready (libtorch $torch_ver, ALE $ale_ver, cache $cache)"

# 6. the comparison loop's venv (scripts/alternative/setup.sh: ale-py, the torch above,
# safetensors), where tests/export.rs runs scripts/export/play.py; seconds once done
PYTHON="$py" bash "$here/scripts/alternative/setup.sh" >/dev/null \
  || die "scripts/alternative/setup.sh failed (see above)"
