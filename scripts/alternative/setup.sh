#!/usr/bin/env bash
# Installs the "alternative" of `deepga bench`, idempotently (a second run takes
# seconds): the plain Python loop a researcher would write (scripts/alternative/loop.py)
# with ale-py and PyTorch, in its own venv, $DEEPGA_CACHE/alt-venv (default
# ~/.cache/deepga/alt-venv).
#   - ale-py==0.12.1 (the binary wheel from PyPI, with the ROMs) and numpy
#   - safetensors==0.8.0, for scripts/export/play.py (which checks and plays a
#     `deepga export` in this venv)
#   - torch 2.13.0: not downloaded again; the venv reuses the wheel that
#     scripts/setup.sh unpacked into $DEEPGA_CACHE/torch-2.13.0 (a .pth file), plus the
#     pure-Python packages torch needs at import
#   - CUDA stand-ins: scripts/setup.sh deletes the wheel's CUDA libraries (deepga is CPU
#     only), but torch's Python extension still links them (libtorch_cuda.so,
#     libc10_cuda.so, cuDNN, NCCL, cuFile). Small stub libraries with those names and
#     symbols, built here with cc (binutils' nm, readelf and c++filt list the symbols)
#     and preloaded at interpreter start, let `import torch` load; torch.distributed is
#     hidden, as in a build without it (its initialisation builds NCCL objects). Every
#     stub aborts with a message if called, which only CUDA code does (but
#     c10::cuda::device_count, which answers 0: torch.cuda.is_available() is False).
#     CPU tensors never reach them: the loop runs the same libtorch_cpu as deepga.
# Prints the venv's python on stdout at the end.
set -euo pipefail

here=$(cd "$(dirname "$0")/../.." && pwd)
cache=${DEEPGA_CACHE:-$HOME/.cache/deepga}
torch_ver=2.13.0
ale_ver=0.12.1
safetensors_ver=0.8.0
torch_dir="$cache/torch-$torch_ver"
venv="$cache/alt-venv"
stubs="$venv/cuda-stubs"

log() { printf 'alternative setup: %s\n' "$*" >&2; }
die() { printf 'alternative setup: error: %s\n' "$*" >&2; exit 1; }

# 1. torch from scripts/setup.sh
if [ ! -f "$torch_dir/.done" ] || [ ! -f "$torch_dir/torch/__init__.py" ]; then
  die "torch $torch_ver is not in $torch_dir: run bash scripts/setup.sh first"
fi
wheel_tag=$(sed -n 's/^Tag: \(cp[0-9]*\)-.*/\1/p' "$torch_dir"/torch-"$torch_ver".dist-info/WHEEL | head -n 1)
[ -n "$wheel_tag" ] || die "cannot read the Python tag of $torch_dir/torch-$torch_ver.dist-info/WHEEL: rerun bash scripts/setup.sh"
py_tag() { "$1" -S -c 'import sys; print("cp%d%d" % sys.version_info[:2])'; }

# 2. the venv, on the Python the torch wheel was built for
py=${PYTHON:-python3}
if [ -x "$venv/bin/python" ] && [ "$(py_tag "$venv/bin/python")" != "$wheel_tag" ]; then
  die "$venv runs $(py_tag "$venv/bin/python") but torch $torch_ver is built for $wheel_tag: rm -rf $venv and rerun with PYTHON set to that Python"
fi
if [ ! -x "$venv/bin/python" ]; then
  command -v "$py" >/dev/null 2>&1 || die "$py not found: install Python ($wheel_tag) or set PYTHON"
  tag=$(py_tag "$py") || die "$py does not run: set PYTHON to a working Python ($wheel_tag)"
  [ "$tag" = "$wheel_tag" ] || die "$py is $tag but torch $torch_ver is built for $wheel_tag: set PYTHON to that Python"
  log "creating venv $venv"
  "$py" -m venv "$venv" || die "$py -m venv failed: install python3-venv"
fi
vpy="$venv/bin/python"
vpip() { "$vpy" -m pip --disable-pip-version-check -q "$@"; }

# 3. ale-py, numpy, safetensors and torch's pure-Python dependencies (the lower bounds of the torch
# wheel's METADATA; sympy pulls mpmath, jinja2 MarkupSafe)
reqs=("ale-py==$ale_ver" "numpy" "safetensors==$safetensors_ver" "filelock" "typing-extensions>=4.10.0" "setuptools>=77.0.3"
      "sympy>=1.13.3" "networkx>=2.5.1" "jinja2" "fsspec>=0.8.5")
stamp="$venv/.deepga-reqs"
if [ "$(cat "$stamp" 2>/dev/null)" != "${reqs[*]}" ]; then
  log "installing ${reqs[*]}"
  vpip install "${reqs[@]}" || die "pip install ${reqs[*]} failed: check access to PyPI"
  printf '%s' "${reqs[*]}" >"$stamp"
fi
# (-S: no .pth runs yet; then sysconfig knows the venv only through these vars)
site=$("$vpy" -S -c 'import sys, sysconfig; print(sysconfig.get_path("purelib", vars={"base": sys.argv[1], "platbase": sys.argv[1]}))' "$venv")
case "$site" in "$venv"/*) ;; *) die "the venv's site-packages $site is outside $venv: rm -rf $venv and rerun" ;; esac

# 4. CUDA stand-ins, when the CUDA libraries were removed from the wheel
pth="$site/deepga-torch.pth"
if [ -f "$torch_dir/torch/lib/libtorch_cuda.so" ]; then
  rm -rf "$stubs" "$site/_deepga_cuda_stubs.py"
  printf '%s\n' "$torch_dir" >"$pth"
else
  if [ ! -f "$stubs/.done" ] || [ "$(cat "$stubs/.done")" != "$torch_dir" ]; then
    for tool in nm readelf c++filt; do
      command -v "$tool" >/dev/null 2>&1 || die "$tool not found: apt-get install binutils"
    done
    cc=${CC:-cc}
    command -v "$cc" >/dev/null 2>&1 || die "$cc not found: apt-get install gcc (or set CC)"
    log "building CUDA stand-ins in $stubs"
    rm -rf "$stubs"
    mkdir -p "$stubs"
    # Writes <soname>.c and <soname>.map for each missing library and the load order.
    "$vpy" -S - "$torch_dir/torch/lib" "$stubs" <<'PY' || die "could not work out the CUDA stand-ins: is $torch_dir/torch/lib complete? rerun bash scripts/setup.sh"
import os, re, subprocess, sys, sysconfig

lib_dir, out = sys.argv[1], sys.argv[2]

def run(*cmd, stdin=None):
    return subprocess.run(cmd, check=True, capture_output=True, text=True, input=stdin).stdout

ldcache = {}
try:
    for line in run("ldconfig", "-p").splitlines():
        m = re.match(r"\s*(\S+) \(([^)]*)\) => (\S+)", line)
        if m and "x86-64" in m.group(2):
            ldcache.setdefault(m.group(1), m.group(3))
except (OSError, subprocess.CalledProcessError):
    pass  # the standard folders below still count

def resolve(soname, needer):
    """Where the loader finds `soname` for `needer` (its RPATH, then the cache), or None."""
    dyn = run("readelf", "-d", needer)
    dirs = []
    for m in re.finditer(r"\((?:RPATH|RUNPATH)\)\s+Library r(?:un)?path: \[(.*?)\]", dyn):
        dirs += [d.replace("$ORIGIN", os.path.dirname(needer)) for d in m.group(1).split(":")]
    dirs += ["/lib/x86_64-linux-gnu", "/usr/lib/x86_64-linux-gnu", "/lib64", "/usr/lib64"]
    for d in dirs:
        p = os.path.join(d, soname)
        if os.path.isfile(p):
            return os.path.realpath(p)
    return ldcache.get(soname)

# Every object `import torch` maps, from the extension down; the sonames found nowhere.
start = os.path.join(os.path.dirname(lib_dir), "_C.cpython-%d%d-x86_64-linux-gnu.so" % sys.version_info[:2])
if not os.path.isfile(start):
    start = os.path.join(lib_dir, "libtorch_python.so")
found, missing, todo = {}, [], [start]
while todo:
    obj = todo.pop()
    if obj in found.values():
        continue
    found[os.path.basename(obj)] = obj
    for soname in re.findall(r"\(NEEDED\)\s+Shared library: \[(.+?)\]", run("readelf", "-d", obj)):
        p = resolve(soname, obj)
        if p is None:
            if soname not in missing:
                missing.append(soname)
        elif p not in found.values():
            todo.append(p)
if not missing:
    sys.exit(0)

# The symbols they would have provided: strong undefined symbols defined by no mapped
# object nor by the interpreter.
defined = set()
provider_objs = list(found.values())
libpy = os.path.join(sysconfig.get_config_var("LIBDIR") or "", sysconfig.get_config_var("LDLIBRARY") or "")
provider_objs += [os.path.realpath(sys.executable)] + ([libpy] if os.path.isfile(libpy) else [])
for obj in provider_objs:
    for line in run("nm", "-D", "--defined-only", obj).splitlines():
        defined.add(line.split()[-1].split("@")[0])
wanted = {}  # name -> version or None
for obj in found.values():
    for line in run("nm", "-D", "--undefined-only", obj).splitlines():
        kind, sym = line.split()[-2:]
        if kind != "U":
            continue
        name, _, ver = sym.partition("@")
        if name not in defined:
            wanted[name] = ver or None

# Versioned symbols go to the library whose version they name; the rest to the first.
ver_file = {}
for obj in found.values():
    cur = None
    for line in run("readelf", "-V", obj).splitlines():
        m = re.search(r"File: (\S+)", line)
        if m:
            cur = m.group(1)
        m = re.search(r"Name: (\S+)\s+Flags", line)
        if m and cur:
            ver_file[m.group(1)] = cur
per_lib = {s: [] for s in missing}
for name, ver in sorted(wanted.items()):
    lib = ver_file.get(ver) if ver else None
    per_lib[lib if lib in per_lib else missing[0]].append((name, ver))

# Functions `import torch` itself calls, each returning a reference to a global that it
# then sets (c10d's GIL checker, used only by NCCL): they get a zeroed slot.
SLOTS = {"_ZN4c10d15get_gil_checkerEv"}
# Functions that answer 0 (c10::cuda::device_count, so torch.cuda.is_available() is False).
ZEROS = {"_ZN3c104cuda12device_countEv"}
names = sorted(wanted)
plain = run("c++filt", stdin="\n".join(names) + "\n").splitlines()
demangled = dict(zip(names, plain))

head = """/* CUDA stand-in for deepga's alternative loop (generated by scripts/alternative/setup.sh). */
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
static void deepga_stub(const char *name) {
  const char *a = "deepga alt-venv: torch called the CUDA function ";
  const char *b = ", which this CPU-only torch lacks\\n";
  if (write(2, a, strlen(a)) < 0 || write(2, name, strlen(name)) < 0 || write(2, b, strlen(b)) < 0) {}
  abort();
}
extern void *_ZTVN10__cxxabiv117__class_type_infoE[];
struct deepga_typeinfo { void *vtable; const char *name; };
"""
for soname, syms in per_lib.items():
    body = [head]
    for name, _ in syms:
        d = demangled.get(name, name)
        if name.startswith("_ZTI"):
            body.append("const struct deepga_typeinfo %s = { &_ZTVN10__cxxabiv117__class_type_infoE[2], \"%s\" };\n" % (name, name[4:]))
        elif name.startswith("_ZTS"):
            body.append("const char %s[] = \"%s\";\n" % (name, name[4:]))
        elif name.startswith("_ZTV") or (name.startswith("_Z") and "(" not in d):
            body.append("__attribute__((aligned(64))) void *%s[64];\n" % name)
        elif name in ZEROS:
            body.append("long %s(void) { return 0; }\n" % name)
        elif name in SLOTS:
            body.append("static void *slot_%s[32];\nvoid *%s(void) { return slot_%s; }\n" % (name, name, name))
        else:
            body.append("void %s(void) { deepga_stub(\"%s\"); }\n" % (name, name))
    with open(os.path.join(out, soname + ".c"), "w") as f:
        f.write("".join(body))
    vers = sorted({v for _, v in syms if v})
    with open(os.path.join(out, soname + ".map"), "w") as f:
        for v in vers:
            f.write("%s { global: %s; };\n" % (v, " ".join(n for n, w in syms if w == v)))
        if not vers:
            f.write("{ global: *; };\n")
with open(os.path.join(out, "order"), "w") as f:
    f.write("\n".join(missing) + "\n")
PY
    if [ -f "$stubs/order" ]; then
      while read -r soname; do
        "$cc" -shared -fPIC -O1 -w -o "$stubs/$soname" "$stubs/$soname.c" \
          -Wl,-soname,"$soname" -Wl,--version-script,"$stubs/$soname.map" -l:libstdc++.so.6 \
          || die "building the CUDA stand-in $soname failed: install gcc and libstdc++"
      done <"$stubs/order"
    fi
    printf '%s' "$torch_dir" >"$stubs/.done"
  fi
  if [ -f "$stubs/order" ]; then
    # Preloaded (RTLD_GLOBAL) before anything imports torch: the loader then takes them
    # for torch's missing CUDA libraries by their sonames. torch.distributed is hidden
    # (as in a build without it): its initialisation constructs NCCL objects.
    cat >"$site/_deepga_cuda_stubs.py" <<EOF
"""Preloads the CUDA stand-ins of scripts/alternative/setup.sh and hides
torch.distributed, whose initialisation builds NCCL objects (see that script)."""
import ctypes as _ctypes
import importlib.machinery as _machinery
import sys as _sys

try:
    _names = open("$stubs/order").read().split()
except OSError:
    _names = []
    _sys.stderr.write("deepga alt-venv: the CUDA stand-ins are missing: run bash scripts/alternative/setup.sh\n")
for _name in _names:
    _ctypes.CDLL("$stubs/" + _name, mode=_ctypes.RTLD_GLOBAL)


class _HideC10d:
    """Removes torch._C's distributed initialisers, as in a build without them."""

    def find_spec(self, fullname, path=None, target=None):
        if fullname != "torch._C":
            return None
        spec = _machinery.PathFinder.find_spec(fullname, path)
        if spec is None or spec.loader is None:
            return spec
        create = spec.loader.create_module

        def create_module(s):
            module = create(s)
            for name in ("_c10d_init", "_rpc_init", "_dist_autograd_init", "_faulty_agent_init"):
                if hasattr(module, name):
                    delattr(module, name)
            return module

        spec.loader.create_module = create_module
        return spec


_sys.meta_path.insert(0, _HideC10d())
EOF
    printf '%s\nimport _deepga_cuda_stubs\n' "$torch_dir" >"$pth"
  else
    rm -f "$site/_deepga_cuda_stubs.py"
    printf '%s\n' "$torch_dir" >"$pth"
  fi
fi

# 5. check: all import, torch runs a convolution on one thread
OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 "$vpy" - >&2 <<'PY' || die "import torch, ale_py, safetensors failed in $venv (see above): rm -rf $venv and rerun bash scripts/alternative/setup.sh"
import torch, ale_py, safetensors.torch
torch.set_num_threads(1)
assert torch.get_num_threads() == 1, "torch.set_num_threads(1) did not take"
x = torch.nn.functional.conv2d(torch.ones(1, 4, 84, 84), torch.ones(32, 4, 8, 8), stride=4)
assert x.shape == (1, 32, 20, 20)
print("alternative setup: torch", torch.__version__, "ale_py", ale_py.__version__, "safetensors", safetensors.__version__, "threads", torch.get_num_threads())
PY
[ -f "$here/scripts/alternative/loop.py" ] || die "scripts/alternative/loop.py is missing from $here"
log "ready: run $vpy $here/scripts/alternative/loop.py --net large --frames 20000"
log "and $vpy $here/scripts/export/play.py STEM (a deepga export --out STEM)"
printf '%s\n' "$vpy"
